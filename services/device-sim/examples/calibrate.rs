//! Runs the simulated thesis cohort for several seeds and prints every calibrated trend:
//! `cargo run --release -p dyad-device-sim --example calibrate -- 1 2 3`.

#[path = "../tests/support/cohort_eval.rs"]
mod cohort_eval;

fn main() {
    let seeds: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let seeds = if seeds.is_empty() {
        vec![1, 2, 3]
    } else {
        seeds
    };
    let mut failed = 0;
    for seed in seeds {
        let t = std::time::Instant::now();
        let r = cohort_eval::run_cohort(seed);
        println!(
            "seed {seed}: {} trials in {:.1} s",
            r.trials,
            t.elapsed().as_secs_f64()
        );
        for h in 0..2 {
            println!("  haptics {h}: E@R {:.3?}", r.able_e_at_r[h]);
            for f in 0..4 {
                println!(
                    "    task {} Hz E@F {:.3?}",
                    cohort_eval::FREQS[f],
                    r.energy_at_frequency[h][f]
                );
            }
        }
        println!("  still E@R {:.3?}", r.able_still_e_at_r);
        println!(
            "  loss mod-sev median {:.1?} each {:.0?}",
            r.loss_moderate_severe, r.losses_moderate_severe
        );
        println!(
            "  loss mild median {:.1?} each {:.0?}",
            r.loss_mild, r.losses_mild
        );
        println!(
            "  nail median freq: nonparetic {:.2} mod-sev paretic {:.2} mild paretic {:.2}",
            r.nail_nonparetic_hz, r.nail_moderate_severe_paretic_hz, r.nail_mild_paretic_hz
        );
        println!(
            "  nail mild paretic vs nonparetic paired p {:.3}; vs mod-sev paretic {:+.2} Hz, Welch p {:.4}",
            r.nail_mild_paired_p,
            r.nail_mild_minus_moderate_severe_hz,
            r.nail_mild_vs_moderate_severe_p
        );
        println!("  open-loop peaks {:.2?}", r.open_loop_peaks_hz);
        let bad = cohort_eval::check(&r);
        for b in &bad {
            println!("  FAIL {b}");
        }
        if !bad.is_empty() {
            failed += 1;
        }
    }
    std::process::exit(if failed == 0 { 0 } else { 1 });
}
