//! Runs the simulated thesis cohort for several seeds and prints every calibrated trend,
//! each trend's margin per seed and the smallest margin per trend over the seeds:
//! `cargo run --release -p dyad-device-sim --example calibrate -- 1 2 3`
//! (`--population FILE` draws the participants from a population file instead of the
//! shipped default).

use dyad_device_sim::human::Population;

#[path = "../tests/support/cohort_eval.rs"]
mod cohort_eval;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut population = Population::default();
    let mut seeds: Vec<u64> = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--population" {
            let Some(path) = it.next() else {
                eprintln!("--population needs a file");
                std::process::exit(2);
            };
            population = Population::load(std::path::Path::new(path)).unwrap_or_else(|e| {
                eprintln!("{e}");
                std::process::exit(2)
            });
        } else {
            match a.parse() {
                Ok(s) => seeds.push(s),
                Err(_) => {
                    eprintln!("not a seed: {a}");
                    std::process::exit(2);
                }
            }
        }
    }
    println!("population {}", population.id());
    let seeds = if seeds.is_empty() {
        vec![1, 2, 3]
    } else {
        seeds
    };
    let mut failed = 0;
    let n_seeds = seeds.len();
    let started = std::time::Instant::now();
    // Per trend: the smallest margin so far and its seed.
    let mut worst: Vec<(&'static str, f64, u64)> = Vec::new();
    for seed in seeds {
        let t = std::time::Instant::now();
        let r = cohort_eval::run_cohort_with(seed, &population);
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
        let margins = cohort_eval::margins(&r);
        println!(
            "  margins {:.3?}",
            margins.iter().map(|m| m.1).collect::<Vec<_>>()
        );
        if worst.is_empty() {
            worst = margins
                .iter()
                .map(|(n, _)| (*n, f64::INFINITY, 0))
                .collect();
        }
        for (w, (_, m)) in worst.iter_mut().zip(&margins) {
            // A NaN margin (a number not finite) is the worst of all.
            if m.is_nan() || *m < w.1 {
                w.1 = *m;
                w.2 = seed;
            }
        }
        let bad = cohort_eval::check(&r);
        for b in &bad {
            println!("  FAIL {b}");
        }
        if !bad.is_empty() {
            failed += 1;
        }
    }
    println!(
        "{} of {n_seeds} seeds hold every trend, {:.0} s; smallest margin per trend:",
        n_seeds - failed,
        started.elapsed().as_secs_f64()
    );
    for (name, m, seed) in &worst {
        println!("  {m:>8.3}  seed {seed:>4}  {name}");
    }
    std::process::exit(if failed == 0 { 0 } else { 1 });
}
