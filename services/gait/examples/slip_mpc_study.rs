//! The MPC on learned per-mode models (thesis section 6.3.2): NCD and per-mode models from a
//! 30 s excited training run, then the true hopper under the MPC at a commanded speed, from
//! rest at 2 m (as in the thesis), and its mean forward speed over hops 10-30.
//!
//!     cargo run --release -p dyad-gait --example slip_mpc_study [-- PLACEMENT_SD THRUST_SD OVERLAP RATE_HZ SECONDS WINDOW]
use dyad_gait::slip::{self, SlipParams};
use dyad_gait::slip_mpc::{self, LearnedSlip, SlipMpc};
use dyad_gait::{Basis, NcdConfig};
use std::time::Instant;

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("a number"))
        .collect();
    let psd = args.first().copied().unwrap_or(0.04);
    let tsd = args.get(1).copied().unwrap_or(6.0);
    let overlap = args.get(2).copied().unwrap_or(0.8);
    let rate = args.get(3).copied().unwrap_or(500.0);
    let duration = args.get(4).copied().unwrap_or(30.0);
    let window = args.get(5).map_or(25, |w| *w as usize);
    let p = SlipParams::default();
    let t0 = Instant::now();
    let speeds = [0.0, 0.4, 0.2, 0.4, -0.2, 0.4];
    let train = slip_mpc::simulate_perturbed(&p, &speeds, duration, rate, 1, psd, tsd);
    let check = slip_mpc::simulate_perturbed(&p, &speeds, duration, rate, 2, psd, tsd);
    let cfg = NcdConfig {
        basis: Basis::parse("quadratic").unwrap(),
        window: Some(window),
        overlap,
        ..NcdConfig::default()
    };
    let (model, fit) = LearnedSlip::learn(&train, &cfg).expect("learn");
    println!(
        "training (perturbation sd: placement {psd} m, thrust {tsd} N/kg): {} samples at {rate} Hz, window {window}, overlap {overlap}; NCD: {} modes, agreement with the guard {:.2} %; pairs per mode {:?}; learned in {:.2} s",
        train.run.modes.len(),
        fit.mode_count,
        100.0 * slip::agreement(&fit.modes, &train.run.modes),
        model.pairs,
        t0.elapsed().as_secs_f64()
    );
    println!(
        "regimes: {} after {} refinement passes (agreement of the training labels with the guard {:.2} %; merges (label, label, residual ratio) {:?}; smallest ratio left {:.1}); inlier pairs {:?}",
        model.weights.len(),
        model.refine_iterations,
        100.0 * slip::agreement(&model.regime, &train.run.modes),
        model.merges,
        model.next_ratio,
        model.pairs
    );
    for (name, run) in [("training run", &train), ("held-out run (seed 2)", &check)] {
        let r = model.regimes(&slip::relative_series(&run.run));
        println!(
            "regime classifier against the guard, {name}: {:.2} %",
            100.0 * slip::agreement(&r, &run.run.modes)
        );
        let h = model.hop_prediction(run);
        println!(
            "hop prediction, {name}: {} hops, {} failed, apex speed error {:.3} m/s, apex height error {:.3} m",
            h.hops, h.failed, h.speed_error, h.height_error
        );
    }
    println!(
        "| commanded (m/s) | upright | hops | mean speed, hops 10-30 (m/s) | error | mean apex height (m) | run (s) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let v = 0.4;
    let mpc = SlipMpc {
        speed: v,
        ..SlipMpc::default()
    };
    let t = Instant::now();
    let run = slip_mpc::run_mpc(&p, &model, &mpc, 2.0, 30, 40.0);
    let hops = run.apexes.len() - 1;
    let apex = if run.apexes.len() > 11 {
        run.apexes[11..].iter().map(|a| a[3]).sum::<f64>() / (run.apexes.len() - 11) as f64
    } else {
        f64::NAN
    };
    match run.mean_speed(10, 30) {
        Some(m) => println!(
            "| {v} | {} | {hops} | {m:.3} | {:+.1} % | {apex:.3} | {:.2} |",
            run.upright,
            100.0 * (m - v) / v,
            t.elapsed().as_secs_f64()
        ),
        None => println!(
            "| {v} | {} | {hops} | fewer than 30 hops | | | {:.2} |",
            run.upright,
            t.elapsed().as_secs_f64()
        ),
    }
    for (i, a) in run.apexes.iter().enumerate() {
        let plan = run.plans.get(i);
        eprintln!(
            "apex t {:.2} x {:.3} xd {:.3} z {:.3} plan {:?}",
            a[0], a[1], a[2], a[3], plan
        );
    }
}
