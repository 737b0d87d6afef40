//! Diagnostic: trains a T-maze pair (partial visibility) in chunks and prints, after each
//! chunk, the success rate over the metric window and the listener's Q values (up, down,
//! right, left, stay) in the start corridor and at the first junction, with no message and
//! with each symbol, and the speaker's greedy symbol there for each goal when asked, so one
//! sees when and how the listener's values collapse. Keys `vis_none=1` (no visibility) and
//! `sreplay=N` (the situated speaker's decision replay) besides the training settings.
//!
//! `cargo run --release -p dyad-comms-trainer --example listener_watch -- REGIME SEED STEPS CHUNK [train flags as KEY=VALUE: gamma, lr, speaker_lr, eps_start, eps_decay, epsilon]`
use dyad_comms_trainer::env::{Env, EnvKind, Heading, Layout};
use dyad_comms_trainer::train::{Config, Regime, Trainer, Visibility};
use std::sync::Arc;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        eprintln!("usage: listener_watch REGIME SEED STEPS CHUNK [KEY=VALUE...]");
        std::process::exit(2);
    }
    let regime = Regime::from_name(&a[1]).expect("REGIME");
    let mut c = Config::new(
        EnvKind::TMaze,
        regime,
        Visibility::Partial,
        a[2].parse().expect("SEED"),
    );
    let total: u64 = a[3].parse().expect("STEPS");
    let chunk: u64 = a[4].parse().expect("CHUNK");
    for kv in &a[5..] {
        let (k, v) = kv.split_once('=').expect("KEY=VALUE");
        let f: f64 = v.parse().expect("VALUE");
        match k {
            "gamma" => c.gamma = f as f32,
            "lr" => {
                c.lr_listener = f as f32;
                c.lr_speaker = f as f32;
            }
            "llr" => c.lr_listener = f as f32,
            "slr" => c.lr_speaker = f as f32,
            "eps_start" => c.epsilon_start = f as f32,
            "eps_decay" => c.epsilon_decay_steps = f as u64,
            "epsilon" => c.epsilon = f as f32,
            "speaker_table" => c.speaker_table = f > 0.0,
            "listener_table" => c.listener_table = f > 0.0,
            "table_lr" => c.table_lr = f as f32,
            "watkins" => c.watkins = f > 0.0,
            "leak" => c.listener_leak = f as f32,
            "sleak" => c.speaker_leak = f as f32,
            "replay" => c.replay = f as usize,
            "oracle_speaker" => c.oracle_speaker = f > 0.0,
            "oracle_listener" => c.oracle_listener = f > 0.0,
            "mscale" => c.message_scale = f as f32,
            "gate" => c.listener_gate = f > 0.0,
            "adam_eps" => c.adam_eps = f as f32,
            "target" => c.target_every = f as u64,
            "hidden" => c.hidden = f as usize,
            "features" => c.features = f as usize,
            "envs" => c.n_envs = f as usize,
            "rollout" => c.rollout = f as usize,
            "epochs" => c.epochs = f as usize,
            "minibatches" => c.minibatches = f as usize,
            "sreplay" => c.speaker_replay = f as usize,
            "vis_none" => {
                c.visibility = if f > 0.0 {
                    Visibility::None
                } else {
                    Visibility::Partial
                }
            }
            _ => panic!("unknown key {k}"),
        }
    }
    let mut t = Trainer::new(c).expect("config");
    let mut env = Env::new(Arc::new(Layout::new(EnvKind::TMaze)), 5);
    let mut done = 0;
    while done < total {
        done = (done + chunk).min(total);
        t.cfg.steps = done;
        let r = t.run(|_| Ok(true)).expect("run");
        let m = &r.metrics;
        let (sd, ld) = t.dead_units();
        println!(
            "steps {} mean_return {:.3} msgs {:.2} dead units speaker {:?} listener {:?}",
            r.steps, m.mean_return, m.messages_per_episode, sd, ld
        );
        for (pos, h, name) in [((6, 4), 0, "corridor"), ((4, 4), 0, "junction")] {
            env.pos = pos;
            env.heading = Heading::from_index(h);
            for msg in [None, Some(0), Some(1), Some(2), Some(3), Some(4)] {
                let q: Vec<String> = t
                    .listener_q(&env, msg)
                    .iter()
                    .map(|x| format!("{x:6.3}"))
                    .collect();
                println!("  {name} {msg:?}: {}", q.join(" "));
            }
            // The speaker's greedy symbol here when asked, for each goal.
            let symbols: Vec<usize> = (0..env.layout.goals.len())
                .map(|g| {
                    env.goal_index = g;
                    t.greedy_message(&env, true)
                })
                .collect();
            println!("  {name} speaker's symbol per goal when asked: {symbols:?}");
        }
    }
}
