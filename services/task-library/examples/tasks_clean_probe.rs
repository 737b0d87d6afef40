//! The cleaning study of `tasks_study` alone, with the basis order, run length and planner
//! horizon as knobs, for the checks outside the study in docs/tasks-results.md:
//!
//! `[HORIZON=KNOTS] [QW=q] [NEGW=w_n | RULE=1] [STARTS_SEED=s] cargo run --release -p dyad-task-library --example tasks_clean_probe -- K SECONDS STARTS LABEL`
//!
//! Same demonstrations (seeds 99, 98) and, unless STARTS_SEED says otherwise, starts (seed 97)
//! as the study (`examples/shared`). Each definition runs with the planner's default (the
//! negative-density term off) unless NEGW gives its weight `w_n` itself or RULE=1 asks for the
//! scale-free rule (`PlannerConfig::with_negative_density_rule`). For each
//! definition it prints the mean success m, then per start `m / nearest approach to the
//! object's centre (m) / 5 x 5 cells visited / fallbacks / median step time / time of the first
//! contact with the object (s, NaN when none)`, the weight used, and the definition's density
//! averaged on circles of radius r around the object. Runs two starts at a time. `BUDGET_MS`
//! sets the planner's time budget per step (50 ms by default), `DUMP=DIR` writes the
//! demonstrations, each definition's density on a 101 x 101 grid and each planned path as CSV
//! files into DIR (for `scripts/reference/tasks_clean_plots.py`).
mod shared;

use dyad_task_library::models::Model;
use dyad_task_library::planner::*;
use shared::{Cleaning, Penalty, median, run};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let k: usize = a[1].parse().unwrap();
    let secs: f64 = a[2].parse().unwrap();
    let nstarts: usize = a[3].parse().unwrap();
    let style = a[4].clone();
    let env = |name: &str| -> Option<f64> { std::env::var(name).ok().and_then(|v| v.parse().ok()) };
    // STARTS_SEED draws other starts than the study's (a check held out from the seeds the
    // study's settings were chosen on).
    let cl = Cleaning::new(k, env("STARTS_SEED").map(|s| s as u64).unwrap_or(97));
    for t in &cl.positives {
        let on = t
            .states
            .chunks(2)
            .filter(|p| cl.distance_to_object(p) < 0.1)
            .count();
        let md = t
            .states
            .chunks(2)
            .map(|p| cl.distance_to_object(p))
            .fold(9.0, f64::min);
        let pts: Vec<[f64; 2]> = t.states.chunks(2).map(|p| [p[0], p[1]]).collect();
        eprintln!(
            "pos {:.1}s on-object {} samples, min dist {:.3}, m {:.2}",
            t.duration(),
            on,
            md,
            dyad_task_library::demonstrators::cleaning_success(&cl.scene, &pts)
        );
    }
    let dump = std::env::var("DUMP").ok().map(std::path::PathBuf::from);
    if let Some(dir) = &dump {
        std::fs::create_dir_all(dir).unwrap();
        let names = ["x".to_string(), "y".to_string()];
        for (label, demos) in [("positive", &cl.positives), ("negative", &cl.negatives)] {
            for (i, t) in demos.iter().enumerate() {
                let csv = dyad_task_library::formats::to_csv(t, &names);
                std::fs::write(dir.join(format!("{label}_{i}.csv")), csv).unwrap();
            }
        }
    }
    let di = Model::from_name("double-integrator").unwrap();
    let steps = (secs / di.dt()).round() as usize;
    // NEGW gives w_n itself; RULE=1 the scale-free rule; else the planner's default (off).
    let penalty = match (env("NEGW"), env("RULE")) {
        (Some(w), _) => Penalty::Weight(NegativeDensityWeight::Absolute(w)),
        (None, Some(r)) if r != 0.0 => Penalty::Rule,
        _ => Penalty::Default,
    };
    for (which, set) in &cl.sets {
        let (phi, kind) = cl.definition(set);
        // The definition's density at the object's centre, at its edge and in the ring.
        let dens = |x: [f64; 2]| -> f64 {
            cl.table
                .evaluate(&x)
                .iter()
                .zip(&phi)
                .map(|(a, b)| a * b)
                .sum()
        };
        let ring: Vec<String> = [0.0, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4]
            .iter()
            .map(|r| {
                let m: f64 = (0..16)
                    .map(|q| {
                        let a = std::f64::consts::TAU * q as f64 / 16.0;
                        dens([0.5 + r * a.cos(), 0.5 + r * a.sin()])
                    })
                    .sum::<f64>()
                    / 16.0;
                format!("r{r}:{m:.2}")
            })
            .collect();
        if let Some(dir) = &dump {
            let mut grid = String::from("x,y,density\n");
            for i in 0..=100 {
                for j in 0..=100 {
                    let (x, y) = (j as f64 / 100.0, i as f64 / 100.0);
                    grid.push_str(&format!("{x},{y},{}\n", dens([x, y])));
                }
            }
            std::fs::write(dir.join(format!("density_{which}.csv")), grid).unwrap();
        }
        let t0 = std::time::Instant::now();
        let mut outs: Vec<(f64, f64, usize, usize, f64, f64, f64)> = Vec::new();
        for chunk in cl.starts[..nstarts].chunks(2) {
            let got: Vec<_> = std::thread::scope(|s| {
                let hs: Vec<_> = chunk
                    .iter()
                    .map(|st| {
                        let (phi, di, cl, dump) = (&phi, &di, &cl, &dump);
                        s.spawn(move || {
                            let mut cfg = shared::config(di, kind, vec![], penalty);
                            if let Some(h) = env("HORIZON") {
                                cfg.horizon = h as usize;
                            }
                            if let Some(q) = env("QW") {
                                cfg.ergodic_weight = q;
                            }
                            if let Some(b) = env("BUDGET_MS") {
                                cfg.time_budget = std::time::Duration::from_secs_f64(b * 1e-3);
                            }
                            let (r, wn) =
                                run(di, &cl.table, phi, &[st[0], st[1], 0.0, 0.0], steps, cfg);
                            let (m, md, cells) = cl.measure(&r);
                            let contact = r
                                .times
                                .iter()
                                .zip(r.states.chunks(4))
                                .find(|(_, x)| cl.distance_to_object(x) < cl.scene.object_radius)
                                .map_or(f64::NAN, |(t, _)| *t);
                            if let Some(dir) = dump {
                                let mut csv = String::from("t,x,y\n");
                                for (t, x) in r.times.iter().zip(r.states.chunks(4)) {
                                    csv.push_str(&format!("{t},{},{}\n", x[0], x[1]));
                                }
                                let name = format!("plan_{which}_{:.3}_{:.3}.csv", st[0], st[1]);
                                std::fs::write(dir.join(name), csv).unwrap();
                            }
                            (
                                m,
                                md,
                                cells,
                                r.fallbacks,
                                median(&r.solve_seconds),
                                wn,
                                contact,
                            )
                        })
                    })
                    .collect();
                hs.into_iter().map(|h| h.join().unwrap()).collect()
            });
            outs.extend(got);
        }
        let ms: Vec<f64> = outs.iter().map(|o| o.0).collect();
        let mean = ms.iter().sum::<f64>() / ms.len() as f64;
        println!(
            "K{k} {secs}s {style} {which}: mean m {mean:.3} | {} | w_n {:.1} | dens {} | {:.0}s",
            outs.iter()
                .map(|o| format!(
                    "{:.2}/{:.3}/{}c/{}f/{:.2}ms/{:.1}s",
                    o.0,
                    o.1,
                    o.2,
                    o.3,
                    o.4 * 1e3,
                    o.6
                ))
                .collect::<Vec<_>>()
                .join(" "),
            outs.first().map(|o| o.5).unwrap_or(0.0),
            ring.join(" "),
            t0.elapsed().as_secs_f64()
        );
    }
}
