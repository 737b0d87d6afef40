//! Benchmark: how much faster than real time a 30 s ball-in-bowl trial with a simulated
//! participant runs on one core (simulated calibration included).
//! `cargo run --release -p dyad-device-sim --example bench_trial -- [TRIALS]`

use dyad_proto::study::{MAX_UE_FMA, RESONANCES_HZ};

use dyad_device_sim::trial::{
    ArmRole, BallMotion, Conditions, Group, ParticipantSpec, Side, TaskKind, TrialSpec, run_trial,
};

fn main() {
    let trials: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(40);
    let mut times = Vec::new();
    for seed in 0..trials {
        let spec = TrialSpec::new(
            Conditions {
                task: TaskKind::BallInBowl,
                resonance_hz: RESONANCES_HZ[(seed % 4) as usize],
                haptics: seed % 2 == 0,
                ball: BallMotion::Moving,
                side: Side::Right,
                arm_role: ArmRole::Unaffected,
                loading_fraction: 0.0,
                duration_s: 30.0,
            },
            ParticipantSpec {
                group: Group::AbleBodied,
                ue_fma: MAX_UE_FMA,
                seed,
                person_seed: Some(seed),
            },
        );
        let t = std::time::Instant::now();
        let rec = run_trial(&spec).expect("trial");
        times.push(t.elapsed().as_secs_f64());
        assert_eq!(rec.len(), 600);
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    println!(
        "{trials} trials of 30 s (1 kHz physics, 20 Hz recording): median {:.2} ms, slowest {:.2} ms; {:.0}x real time (median), {:.0}x (slowest)",
        median * 1e3,
        times[times.len() - 1] * 1e3,
        30.0 / median,
        30.0 / times[times.len() - 1]
    );
}
