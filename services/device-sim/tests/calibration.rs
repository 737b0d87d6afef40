//! Calibration of the simulated cohort against the thesis's results (issue "device
//! simulator", Done when: the calibration test), through the assessment library's standard
//! method: per seed, 7 able-bodied and 13 stroke participants (thesis Table 3.1 UE-FMA),
//! about 455 trials. See `tests/support/cohort_eval.rs` for what is run and checked, and
//! docs/benchmarks.md for the seed sweeps.
//!
//! The model's constants were tuned on seeds 1-3 (`examples/calibrate.rs`' default) and the
//! sweep of seeds 1-30 was looked at while tuning, so this test checks seeds that neither
//! ever saw: 101, 102 and 103, fixed before they were first run (issue 8). Held-out seeds
//! show whether the trends are the model's or the tuning seeds'. All three hold every trend,
//! including the mild survivors' nail-and-hammer comparisons added in issue 8; those miss on
//! other seeds, though (2 of 1-30 with model v6, see `sweep_thirty_seeds`, and
//! docs/benchmarks.md for held-out seeds 104-123), so a pass here is not a pass on every seed.

mod support;

use support::cohort_eval::{check, check_mild_nail, check_trends, margins, run_cohort};

/// Seeds the tuning never used (each is a whole cohort, about 455 trials).
const HELD_OUT_SEEDS: [u64; 3] = [101, 102, 103];

#[test]
fn the_simulated_cohort_shows_the_thesis_trends_on_seeds_the_tuning_never_used() {
    for seed in HELD_OUT_SEEDS {
        let report = run_cohort(seed);
        let bad = check(&report);
        assert!(bad.is_empty(), "seed {seed}: {bad:#?}\n{report:#?}");
    }
}

/// The sweep of the seeds seen while tuning (`cargo test -p dyad-device-sim --release --test
/// calibration -- --ignored --nocapture`): prints every trend that misses, per seed.
///
/// The trends checked before issue 8 hold for all 30 of seeds 1-30 since model v6, whose
/// hammering is timed by touch (v4 and v5: 29 of 30, seed 29's nail-and-hammer gap; v6's
/// smallest gap is 0.55 Hz against the 0.2 checked; docs/benchmarks.md), so none may miss.
/// The mild survivors' nail-and-hammer comparisons, checked since issue 8, missed on 5 of
/// seeds 1-30 with v4 and v5 (seeds 3, 7, 12, 16 and 24: the mild paretic median frequency
/// not significantly above the moderate-severe one at 5 %) and miss on 2 with v6 (seeds 20
/// and 28: the mild paretic arms' median differs from the nonparetic arms', paired p 0.028
/// and 0.021); the sweep asserts that gets no worse.
#[test]
#[ignore = "thirty whole cohorts: run in release"]
fn sweep_thirty_seeds() {
    let (mut trend_misses, mut mild_nail_misses) = (Vec::new(), Vec::new());
    // Per trend: the smallest margin over the seeds and its seed (reported, not asserted).
    let mut worst: Vec<(&'static str, f64, u64)> = Vec::new();
    for seed in 1..=30 {
        let report = run_cohort(seed);
        let m = margins(&report);
        if worst.is_empty() {
            worst = m.iter().map(|(n, _)| (*n, f64::INFINITY, 0)).collect();
        }
        for (w, (_, v)) in worst.iter_mut().zip(&m) {
            if v.is_nan() || *v < w.1 {
                w.1 = *v;
                w.2 = seed;
            }
        }
        let trends = check_trends(&report);
        let mild_nail = check_mild_nail(&report);
        if !trends.is_empty() || !mild_nail.is_empty() {
            println!("seed {seed}: {trends:#?} {mild_nail:#?}");
        }
        if !trends.is_empty() {
            trend_misses.push((seed, trends));
        }
        if !mild_nail.is_empty() {
            mild_nail_misses.push((seed, mild_nail));
        }
    }
    println!("smallest margin per trend over seeds 1-30 (negative: missed):");
    for (name, m, seed) in &worst {
        println!("  {m:>8.3}  seed {seed:>4}  {name}");
    }
    assert!(trend_misses.is_empty(), "{trend_misses:#?}");
    assert!(mild_nail_misses.len() <= 2, "{mild_nail_misses:#?}");
}
