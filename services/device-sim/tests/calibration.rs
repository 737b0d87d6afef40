//! Calibration of the simulated cohort against the thesis's results (issue "device
//! simulator", Done when: the calibration test), through the assessment library's standard
//! method: per seed, 7 able-bodied and 13 stroke participants (thesis Table 3.1 UE-FMA),
//! about 455 trials. See `tests/support/cohort_eval.rs` for what is run and checked, and
//! docs/benchmarks.md for the seed sweeps.
//!
//! The model's constants were tuned on seeds 1-3 (`examples/calibrate.rs`' default) and the
//! sweep of seeds 1-30 was looked at while tuning, so this test checks seeds that neither
//! ever saw: 101, 102 and 103, fixed before they were first run (issue 8). Held-out seeds
//! show whether the trends are the model's or the tuning seeds'.

mod support;

use support::cohort_eval::{check, run_cohort};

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
/// calibration -- --ignored --nocapture`): prints every trend that misses, per seed. The
/// run of docs/benchmarks.md held every trend for 29 of seeds 1-30 (seed 29 missed two bands
/// by under 2 points), so this asserts at most one miss.
#[test]
#[ignore = "thirty whole cohorts: run in release"]
fn sweep_thirty_seeds() {
    let mut failures = Vec::new();
    for seed in 1..=30 {
        let bad = check(&run_cohort(seed));
        if !bad.is_empty() {
            println!("seed {seed}: {bad:#?}");
            failures.push((seed, bad));
        }
    }
    assert!(failures.len() <= 1, "{failures:#?}");
}
