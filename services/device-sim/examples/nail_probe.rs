//! The nail-and-hammer trials of the simulated thesis cohort only (the same trial seeds as
//! the whole cohort of `examples/calibrate.rs`), for tuning the hammering model: per seed
//! the three group medians, the nail checks' margins, and with `--trials` every trial with
//! its arm's soft-capped hammering rhythm beside the measured median frequency:
//! `cargo run --release -p dyad-device-sim --example nail_probe -- [--trials] 1 2 3 29`

use dyad_device_sim::cohort::thesis_cohort;
use dyad_device_sim::human::{ArmParams, PersonTraits, Population, Profile, soft_cap};
use dyad_device_sim::trial::{ArmRole, Group};

#[path = "../tests/support/cohort_eval.rs"]
mod cohort_eval;

fn main() {
    let mut trials = false;
    let mut seeds: Vec<u64> = Vec::new();
    for a in std::env::args().skip(1) {
        if a == "--trials" {
            trials = true;
        } else if let Ok(s) = a.parse() {
            seeds.push(s);
        } else {
            eprintln!("not a seed: {a}");
            std::process::exit(2);
        }
    }
    let population = Population::default();
    let mut all_paretic_ratio = Vec::new();
    for seed in seeds {
        let r = cohort_eval::run_nail_only(seed, &population);
        let paretic: Vec<f64> = r
            .nail_trials
            .iter()
            .filter(|t| t.2 == ArmRole::Paretic)
            .map(|t| t.4)
            .collect();
        let all_paretic = cohort_eval::median(&paretic);
        all_paretic_ratio.push(all_paretic / r.nail_nonparetic_hz);
        let m = cohort_eval::margins(&r);
        let nail: Vec<String> = m
            .iter()
            .filter(|(n, _)| n.contains("nail"))
            .map(|(n, v)| format!("{v:+.3} {n}"))
            .collect();
        println!(
            "seed {seed}: nonparetic {:.3} mod-sev paretic {:.3} mild paretic {:.3} all paretic {:.3} \
             (ratio {:.3}); mild paired p {:.3}, mild vs mod-sev Welch p {:.2e}\n  {}",
            r.nail_nonparetic_hz,
            r.nail_moderate_severe_paretic_hz,
            r.nail_mild_paretic_hz,
            all_paretic,
            all_paretic / r.nail_nonparetic_hz,
            r.nail_mild_paired_p,
            r.nail_mild_vs_moderate_severe_p,
            nail.join("\n  ")
        );
        if trials {
            let stroke: Vec<_> = thesis_cohort(seed)
                .into_iter()
                .filter(|m| m.group == Group::Stroke)
                .collect();
            for (k, (who, fma, role, loading, median)) in r.nail_trials.iter().enumerate() {
                let arm = ArmParams::derive_with(
                    &Profile {
                        group: Group::Stroke,
                        ue_fma: *fma,
                        arm_role: *role,
                        loading_fraction: *loading,
                        traits: PersonTraits::drawn(stroke[*who].person_seed),
                    },
                    &population.params,
                );
                println!(
                    "  S{:<2} FMA {fma:>2} {role:?} load {loading:.2}: cap {:.2} rhythm {:.2} \
                     (preferred {:.2}) median {median:.3}; energy in 0-1/1-1.5/1.5-2.5/2.5+ Hz {}",
                    who + 1,
                    arm.rhythm_cap_hz,
                    soft_cap(arm.hammer_rhythm_hz, arm.rhythm_cap_hz),
                    arm.hammer_rhythm_hz,
                    bands(&r.nail_spectra[k])
                );
            }
        }
    }
    println!(
        "all-paretic over nonparetic median, per seed: {:.3?} (thesis 3.5.1: about 1.7 / 2)",
        all_paretic_ratio
    );
}

/// Energy shares of a spectrum below 1, 1-1.5, 1.5-2.5 and above 2.5 Hz, and its grid.
fn bands(s: &dyad_assessment::Spectrum) -> String {
    let mut e = [0.0; 4];
    for (f, a) in s.frequencies.iter().zip(&s.amplitude) {
        let k = if *f < 1.0 {
            0
        } else if *f < 1.5 {
            1
        } else if *f < 2.5 {
            2
        } else {
            3
        };
        e[k] += a * a * s.bin_width_hz;
    }
    format!(
        "{:.2?} (grid {:.2}-{:.2} Hz)",
        e,
        s.frequencies.first().copied().unwrap_or(0.0),
        s.frequencies.last().copied().unwrap_or(0.0)
    )
}
