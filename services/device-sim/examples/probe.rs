//! Prints per-trial statistics of single ball-in-bowl conditions (a calibration aid):
//! `cargo run --release -p dyad-device-sim --example probe -- F0 GROUP FMA ROLE LOADING`.

#[path = "../tests/support/cohort_eval.rs"]
mod cohort_eval;

use dyad_device_sim::trial::*;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let f0: f64 = a.first().and_then(|s| s.parse().ok()).unwrap_or(1.5);
    let fma: u32 = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(66);
    let loading: f64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    for haptics in [false, true] {
        for role in if fma < 66 { vec![ArmRole::Nonparetic, ArmRole::Paretic] } else { vec![ArmRole::Unaffected] } {
            let mut stats = Vec::new();
            for seed in 0..8u64 {
                let spec = TrialSpec::new(
                    Conditions { task: TaskKind::BallInBowl, resonance_hz: f0, haptics, ball: BallMotion::Moving, side: Side::Left, arm_role: role, loading_fraction: loading, duration_s: 0.0 },
                    ParticipantSpec { group: if fma < 66 { Group::Stroke } else { Group::AbleBodied }, ue_fma: fma, seed, person_seed: None },
                );
                let rec = run_trial(&spec).unwrap();
                let sc = cohort_eval::score(&rec, f0, 0.4);
                let green = rec.channel("green").unwrap();
                let bursts = green.windows(2).filter(|w| w[0] > 0.5 && w[1] < 0.5).count();
                let peak = sc.spectrum.frequencies.iter().zip(&sc.spectrum.amplitude).max_by(|a, b| a.1.total_cmp(b.1)).map(|p| *p.0).unwrap_or(0.0);
                stats.push((sc.energy_at_resonance.unwrap_or(0.0), sc.valid_seconds, rec.summary.score, bursts, peak));
            }
            let n = stats.len() as f64;
            println!("haptics {haptics} {role:?}: E@R {:.3} valid {:.1} s score {:.1} bursts {:.1} peaks {:?}",
                stats.iter().map(|s| s.0).sum::<f64>() / n, stats.iter().map(|s| s.1).sum::<f64>() / n,
                stats.iter().map(|s| f64::from(s.2)).sum::<f64>() / n, stats.iter().map(|s| s.3 as f64).sum::<f64>() / n,
                stats.iter().map(|s| (s.4 * 100.0).round() / 100.0).collect::<Vec<_>>());
        }
    }
}
