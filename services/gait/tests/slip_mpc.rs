//! The SLIP MPC on learned models (issue 11): NCD and the per-regime models with control are
//! learned from a 30 s excited run; the regimes' classifier must agree with the analytic
//! guard on a held-out run, and the MPC on the learned models alone must hop the true
//! hopper at 0.4 m/s commanded within 10 %. The study with 30 hops is
//! `cargo run --release -p dyad-gait --example slip_mpc_study`.

use dyad_gait::slip::{self, SlipParams};
use dyad_gait::slip_mpc::{self, LearnedSlip, SlipMpc};
use dyad_gait::{Basis, NcdConfig};

#[test]
fn mpc_on_learned_models_hops_at_the_commanded_speed() {
    let p = SlipParams::default();
    let speeds = [0.0, 0.4, 0.2, 0.4, -0.2, 0.4];
    let train = slip_mpc::simulate_excited(&p, &speeds, 30.0, 500.0, 1);
    let held_out = slip_mpc::simulate_excited(&p, &speeds, 30.0, 500.0, 2);
    let cfg = NcdConfig {
        basis: Basis::parse("quadratic").unwrap(),
        window: Some(25),
        overlap: 0.8,
        ..NcdConfig::default()
    };
    let (model, _) = LearnedSlip::learn(&train, &cfg).unwrap();
    let regimes = model.regimes(&slip::relative_series(&held_out.run));
    let agree = slip::agreement(&regimes, &held_out.run.modes);
    println!("regimes {}, agreement {agree:.4}", model.weights.len());
    assert!(agree >= 0.99, "agreement with the guard {agree}");
    let h = model.hop_prediction(&held_out);
    println!("{h:?}");
    assert_eq!(h.failed, 0);
    assert!(h.speed_error < 0.05 && h.height_error < 0.02, "{h:?}");

    let run = slip_mpc::run_mpc(&p, &model, &SlipMpc::default(), 2.0, 14, 20.0);
    assert!(run.upright);
    let v = run.mean_speed(6, 14).expect("14 hops");
    println!("mean speed over hops 6-14: {v:.3} m/s");
    assert!((v - 0.4).abs() <= 0.04, "mean speed {v}");
}
