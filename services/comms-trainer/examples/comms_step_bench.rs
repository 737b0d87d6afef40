//! One training step of the speaker's network on the hand-written backend (forward,
//! backward, global-norm clip and Adam: `QNetwork::train_batch`), timed on one thread, for
//! the numpy reference `scripts/bench/comms_step_numpy.py`, which times the same step and
//! checks its numbers against the dump this writes.
//!
//! ```text
//! cargo run --release -p dyad-comms-trainer --example comms_step_bench -- \
//!     [--features 16] [--hidden 32] [--batch 64] [--steps 2000] [--reps 7] [--dump FILE]
//! ```
//!
//! The network is the situated speaker's (9x9x3 view, two 3x3 convolutions of 8 channels,
//! a dense layer to `features`, one extra input, a head of `hidden` units to 5 symbols,
//! leaky ReLUs of slope 0.1); the batch is real T-maze speaker views with random symbols
//! and targets. Prints one JSON line: the median and best microseconds per step over
//! `reps` repetitions of `steps` steps, in this thread's CPU time (what a busy machine
//! does not inflate) and in wall time. With `--dump FILE`, writes the inputs, the
//! parameters before, and the loss and parameters after each of the first 3 steps.
use dyad_comms_trainer::agent::{HandNet, QNetwork};
use dyad_comms_trainer::env::{Env, EnvKind, Heading, Layout, SIZE, SPEAKER_VIEW};
use dyad_comms_trainer::rng::Rng;
use std::sync::Arc;

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// This thread's CPU time in seconds (Linux: /proc/thread-self/schedstat, nanoseconds on a
/// CPU), so that the timing does not count the time other processes of a busy machine take.
fn thread_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let features: usize = arg(&args, "--features", 16);
    let hidden: usize = arg(&args, "--hidden", 32);
    let batch: usize = arg(&args, "--batch", 64);
    let steps: usize = arg(&args, "--steps", 2000);
    let reps: usize = arg(&args, "--reps", 7);
    let dump: Option<String> = args
        .iter()
        .position(|a| a == "--dump")
        .and_then(|i| args.get(i + 1).cloned());
    let (leak, lr) = (0.1f32, 3e-4f32);

    // Real speaker views: random T-maze states.
    let layout = Arc::new(Layout::new(EnvKind::TMaze));
    let mut rng = Rng::new(7);
    let mut obs = vec![0.0; batch * SPEAKER_VIEW];
    let mut actions = Vec::with_capacity(batch);
    let mut targets = Vec::with_capacity(batch);
    let mut env = Env::new(layout.clone(), 0);
    for b in 0..batch {
        loop {
            let (r, c) = (rng.below(SIZE), rng.below(SIZE));
            if !layout.wall[r][c] {
                env.pos = (r, c);
                break;
            }
        }
        env.heading = Heading::from_index(rng.below(4));
        env.goal_index = rng.below(layout.goals.len());
        env.speaker_view(&mut obs[b * SPEAKER_VIEW..(b + 1) * SPEAKER_VIEW]);
        actions.push(rng.below(5));
        targets.push(rng.uniform());
    }
    let extra = vec![1.0f32; batch];
    let fresh = || HandNet::speaker_with(features, hidden, 1, 5, leak, &mut Rng::new(11));

    if let Some(path) = dump {
        let mut net = fresh();
        let n_params = (net.save().len() - 2) / 3;
        let before = net.save()[..n_params].to_vec();
        let mut after = Vec::new();
        let mut losses = Vec::new();
        for _ in 0..3 {
            losses.push(net.train_batch(&obs, &extra, batch, &actions, &targets, lr));
            after.push(net.save()[..n_params].to_vec());
        }
        let j = serde_json::json!({
            "features": features, "hidden": hidden, "batch": batch, "leak": leak, "lr": lr,
            "grad_clip": 10.0, "obs": obs, "extra": extra, "actions": actions,
            "targets": targets, "params_before": before, "losses": losses,
            "params_after": after,
        });
        std::fs::write(&path, serde_json::to_vec(&j)?)?;
    }

    let mut net = fresh();
    for _ in 0..steps.min(200) {
        net.train_batch(&obs, &extra, batch, &actions, &targets, lr);
    }
    let (mut wall, mut cpu) = (Vec::with_capacity(reps), Vec::with_capacity(reps));
    for _ in 0..reps {
        let c0 = thread_cpu_seconds();
        let t0 = std::time::Instant::now();
        for _ in 0..steps {
            std::hint::black_box(net.train_batch(&obs, &extra, batch, &actions, &targets, lr));
        }
        wall.push(t0.elapsed().as_secs_f64() * 1e6 / steps as f64);
        if let (Some(a), Some(b)) = (c0, thread_cpu_seconds()) {
            cpu.push((b - a) * 1e6 / steps as f64);
        }
    }
    wall.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    println!(
        "{}",
        serde_json::json!({
            "backend": "rust-hand", "features": features, "hidden": hidden, "batch": batch,
            "steps": steps, "reps": reps,
            "median_cpu_us_per_step": cpu.get(cpu.len() / 2),
            "best_cpu_us_per_step": cpu.first(),
            "median_wall_us_per_step": wall[reps / 2], "best_wall_us_per_step": wall[0],
        })
    );
    Ok(())
}
