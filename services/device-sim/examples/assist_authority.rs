//! What limits assist-as-needed on the simulated participant (docs/assist-results.md,
//! "Diagnosis"): for the 13 moderate-severe participants of `assist_study` at 1.5 and 2.5 Hz,
//! trials at fixed assistance levels (haptics off, and on at 0, 0.01, 0.25, 0.5, 0.75, 1),
//! several trial seeds each, and the streaming energy@resonance over windows of 5, 10 and 20 s.
//!
//! `cargo run --release -p dyad-device-sim --example assist_authority -- [DURATION_S] [SEEDS]`
//! (defaults 60 and 3). Prints, per frequency and window, the metric's spread at a fixed
//! level (within-trial SD over windows, the share of windows within 0.05 of the trial's own
//! mean, and the SD of trial means across seeds), and its range over the levels (the
//! controller's authority: mean metric at level 1 minus at level 0, per participant).

use dyad_assessment::Params;
use dyad_assessment::stream::{Estimator, StreamConfig};
use dyad_device_sim::Participant;
use dyad_device_sim::trial::{
    ArmRole, BallMotion, Conditions, Group, ParticipantSpec, Recording, Side, TaskKind, TrialRun,
    TrialSpec, simulated_setup,
};
use serde_json::json;

const UE_FMA: [u32; 13] = [31, 30, 17, 13, 32, 26, 7, 9, 21, 38, 44, 24, 11];
const WINDOWS_S: [f64; 3] = [5.0, 10.0, 20.0];
/// None: haptics off; Some(level): haptics on at that fixed level.
const LEVELS: [Option<f64>; 7] = [
    None,
    Some(0.0),
    Some(0.01),
    Some(0.25),
    Some(0.5),
    Some(0.75),
    Some(1.0),
];

fn spec(f0: f64, fma: u32, haptics: bool, person: u64, trial_seed: u64, dur: f64) -> TrialSpec {
    TrialSpec::new(
        Conditions {
            task: TaskKind::BallInBowl,
            resonance_hz: f0,
            haptics,
            ball: BallMotion::Moving,
            side: if person.is_multiple_of(2) {
                Side::Left
            } else {
                Side::Right
            },
            arm_role: ArmRole::Paretic,
            loading_fraction: 0.0,
            duration_s: dur,
        },
        ParticipantSpec {
            group: Group::Stroke,
            ue_fma: fma,
            seed: trial_seed,
            person_seed: Some(9100 + person),
        },
    )
}

fn run_fixed(sp: &TrialSpec, level: Option<f64>) -> anyhow::Result<Recording> {
    let (mut participant, setup) = simulated_setup(sp)?;
    let mut run = TrialRun::new(sp, setup, participant.describe())?;
    if let Some(l) = level {
        run.set_assistance(l)?;
    }
    while !run.is_done() {
        run.advance(&mut participant, None)?;
    }
    Ok(run.finish(None)?)
}

/// The streaming energy@resonance of every full window (hop one sample), None when excluded.
fn metric(rec: &Recording, f0: f64, window_s: f64) -> Vec<Option<f64>> {
    let fs = rec.sample_rate_hz;
    let ch = |n: &str| rec.channel(n).expect("channel");
    let (fx, fy, lifted, green) = (ch("fx"), ch("fy"), ch("lifted"), ch("green"));
    let mut e = Estimator::new(StreamConfig {
        sample_rate_hz: fs,
        window_samples: (window_s * fs).round() as usize,
        hop_samples: 1,
        params: Params::resonant(f0, 0.6),
    })
    .expect("stream config");
    let mut out = Vec::new();
    for i in 0..fx.len() {
        if let Some(u) = e.push(fx[i], fy[i], lifted[i] == 1.0 && green[i] == 0.0) {
            out.push(if u.excluded.is_some() {
                None
            } else {
                u.energy_at_resonance
            });
        }
    }
    out
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn sd(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64).sqrt()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dur: f64 = args.first().map_or(Ok(60.0), |a| a.parse())?;
    let seeds: u64 = args.get(1).map_or(Ok(3), |a| a.parse())?;
    let started = std::time::Instant::now();
    let mut rows = Vec::new();
    let mut count = 0;
    for f0 in [1.5, 2.5] {
        // [window][participant][level] -> per-seed (trial mean, within-trial sd, share near own mean)
        let mut stats = vec![vec![vec![Vec::new(); LEVELS.len()]; UE_FMA.len()]; WINDOWS_S.len()];
        for (p, fma) in UE_FMA.iter().enumerate() {
            for (li, level) in LEVELS.iter().enumerate() {
                for s in 0..seeds {
                    let sp = spec(
                        f0,
                        *fma,
                        level.is_some(),
                        p as u64,
                        7000 + p as u64 + 100 * s,
                        dur,
                    );
                    let rec = run_fixed(&sp, *level)?;
                    count += 1;
                    for (wi, w) in WINDOWS_S.iter().enumerate() {
                        let m: Vec<f64> = metric(&rec, f0, *w).into_iter().flatten().collect();
                        let mu = mean(&m);
                        let near = m.iter().filter(|x| (*x - mu).abs() <= 0.05).count() as f64
                            / m.len().max(1) as f64;
                        stats[wi][p][li].push((mu, sd(&m), near));
                    }
                }
            }
        }
        for (wi, w) in WINDOWS_S.iter().enumerate() {
            println!("\n## {f0} Hz, window {w} s ({seeds} trial seeds per cell)\n");
            println!(
                "| participant | UE-FMA | mean metric: off | 0 | 0.01 | 0.25 | 0.5 | 0.75 | 1 | range 1 - 0 | within-trial SD at 1 | share within 0.05 of own mean at 1 | SD of trial means at 1 |"
            );
            println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
            let mut ranges = Vec::new();
            let mut sds = Vec::new();
            let mut nears = Vec::new();
            let mut between = Vec::new();
            for (p, fma) in UE_FMA.iter().enumerate() {
                let cell = &stats[wi][p];
                let means: Vec<f64> = cell
                    .iter()
                    .map(|c| mean(&c.iter().map(|x| x.0).collect::<Vec<_>>()))
                    .collect();
                let full = &cell[LEVELS.len() - 1];
                let wsd = mean(&full.iter().map(|x| x.1).collect::<Vec<_>>());
                let near = mean(&full.iter().map(|x| x.2).collect::<Vec<_>>());
                let bsd = sd(&full.iter().map(|x| x.0).collect::<Vec<_>>());
                let range = means[LEVELS.len() - 1] - means[1];
                ranges.push(range);
                sds.push(wsd);
                nears.push(near);
                between.push(bsd);
                println!(
                    "| P{} | {fma} | {} | {range:+.3} | {wsd:.3} | {:.0}% | {bsd:.3} |",
                    p + 1,
                    means
                        .iter()
                        .map(|m| format!("{m:.3}"))
                        .collect::<Vec<_>>()
                        .join(" | "),
                    100.0 * near
                );
                rows.push(
                    json!({"f0_hz": f0, "window_s": w, "participant": format!("P{}", p + 1),
                    "ue_fma": fma, "mean_metric_by_level": means, "range_1_minus_0": range,
                    "within_trial_sd_at_1": wsd, "share_near_own_mean_at_1": near,
                    "between_seed_sd_at_1": bsd}),
                );
            }
            println!(
                "\nmedians: range 1 - 0 {:+.3}, within-trial SD {:.3}, share within 0.05 of own mean {:.0}%, SD of trial means {:.3}",
                median(ranges),
                median(sds),
                100.0 * median(nears),
                median(between)
            );
        }
    }
    println!(
        "\nassist_authority: {count} trials of {dur} s in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    println!("{}", serde_json::to_string(&rows)?);
    Ok(())
}
