//! The cleaning study of `tasks_study` alone, with the basis order, run length and planner
//! horizon as knobs, for the checks outside the study in docs/tasks-results.md:
//!
//! `[HORIZON=KNOTS] [QW=q] [NEGW=w_n] [STARTS_SEED=s] cargo run --release -p dyad-task-library --example tasks_clean_probe -- K SECONDS STARTS LABEL`
//!
//! Same demonstrations (seeds 99, 98) and, unless STARTS_SEED says otherwise, starts (seed 97)
//! as the study. For each definition
//! it prints the mean success m, then per start `m / nearest approach to the object's centre
//! (m) / 5 x 5 cells visited / fallbacks / median step time`, and the definition's density averaged on circles
//! of radius r around the object. Runs two starts at a time.
use dyad_task_library::basis::{Basis, Domain};
use dyad_task_library::coefficients::{Trajectory, trajectory_coefficients};
use dyad_task_library::definition::{Label, Summary, combine};
use dyad_task_library::demonstrators::*;
use dyad_task_library::models::Model;
use dyad_task_library::planner::*;

fn summary(basis: &Basis, label: Label, t: &Trajectory) -> Summary {
    Summary {
        label,
        weight: 1.0,
        duration: t.duration(),
        coefficients: trajectory_coefficients(basis, t).unwrap(),
    }
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let k: usize = a[1].parse().unwrap();
    let secs: f64 = a[2].parse().unwrap();
    let nstarts: usize = a[3].parse().unwrap();
    let style = a[4].clone();
    let di = Model::from_name("double-integrator").unwrap();
    let plane = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), k).unwrap();
    let clean = CleanScene::default();
    let mut noise = Noise::new(99);
    let pos_t: Vec<Trajectory> = (0..5).map(|_| clean_positive(&clean, &mut noise)).collect();
    let dist = |p: &[f64]| (p[0] - clean.object[0]).hypot(p[1] - clean.object[1]);
    for t in &pos_t {
        let on = t.states.chunks(2).filter(|p| dist(p) < 0.1).count();
        let md = t.states.chunks(2).map(dist).fold(9.0, f64::min);
        eprintln!(
            "pos {:.1}s on-object {} samples, min dist {:.3}, m {:.2}",
            t.duration(),
            on,
            md,
            cleaning_success(
                &clean,
                &t.states.chunks(2).map(|p| [p[0], p[1]]).collect::<Vec<_>>()
            )
        );
    }
    let pos: Vec<Summary> = pos_t
        .iter()
        .map(|t| summary(&plane, Label::Positive, t))
        .collect();
    let mut noise = Noise::new(98);
    let neg: Vec<Summary> = (0..2)
        .map(|_| summary(&plane, Label::Negative, &clean_negative(&clean, &mut noise)))
        .collect();
    let sets: [(&str, Vec<Summary>); 3] = [
        ("posonly", pos.clone()),
        ("negonly", neg.clone()),
        (
            "posneg",
            pos[..3].iter().chain(neg.iter()).cloned().collect(),
        ),
    ];
    // STARTS_SEED draws other starts than the study's (a check held out from the seeds the
    // study's settings were chosen on).
    let starts_seed = std::env::var("STARTS_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(97);
    let mut noise = Noise::new(starts_seed);
    let starts: Vec<[f64; 2]> = (0..10)
        .map(|_| {
            loop {
                let p = [noise.uniform(0.05, 0.95), noise.uniform(0.05, 0.95)];
                if dist(&p) > 0.2 {
                    break p;
                }
            }
        })
        .collect();
    let steps = (secs / di.dt()).round() as usize;
    for (which, set) in &sets {
        let (phi, _) = combine(&plane, set, 0.5).unwrap();
        // The definition's density at the object's centre, at its edge and in the ring.
        let dens = |x: [f64; 2]| -> f64 {
            plane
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
        let t0 = std::time::Instant::now();
        let mut outs: Vec<(f64, f64, usize, usize, f64)> = Vec::new();
        for chunk in starts[..nstarts].chunks(2) {
            let got: Vec<(f64, f64, usize, usize, f64)> = std::thread::scope(|s| {
                let hs: Vec<_> = chunk
                    .iter()
                    .map(|st| {
                        let phi = phi.clone();
                        let plane = plane.clone();
                        let di = di.clone();
                        s.spawn(move || {
                            let mut cfg = PlannerConfig::for_model(&di);
                            if let Some(h) =
                                std::env::var("HORIZON").ok().and_then(|v| v.parse().ok())
                            {
                                cfg.horizon = h;
                            }
                            if let Some(h) = std::env::var("QW").ok().and_then(|v| v.parse().ok()) {
                                cfg.ergodic_weight = h;
                            }
                            if let Some(w) = std::env::var("NEGW").ok().and_then(|v| v.parse().ok())
                            {
                                cfg.negative_density_weight = w;
                            }
                            let mut p = Planner::new(di.clone(), plane, phi, cfg).unwrap();
                            let r = run_closed_loop(
                                &mut p,
                                &[st[0], st[1], 0.0, 0.0],
                                steps,
                                |_, _, _| true,
                            )
                            .unwrap();
                            let pts: Vec<[f64; 2]> =
                                r.states.chunks(4).map(|x| [x[0], x[1]]).collect();
                            let md = pts.iter().map(|p| dist(p)).fold(9.0, f64::min);
                            let m = cleaning_success(&clean, &pts);
                            let mut seen = [false; 25];
                            for p in &pts {
                                let c = |v: f64| (v * 5.0).floor().clamp(0.0, 4.0) as usize;
                                seen[c(p[1]) * 5 + c(p[0])] = true;
                            }
                            let cells = seen.iter().filter(|s| **s).count();
                            let mut solve = r.solve_seconds.clone();
                            solve.sort_by(f64::total_cmp);
                            (m, md, cells, r.fallbacks, solve[solve.len() / 2])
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
            "K{k} {secs}s {style} {which}: mean m {mean:.3} | {} | dens {} | {:.0}s",
            outs.iter()
                .map(|o| format!("{:.2}/{:.3}/{}c/{}f/{:.2}ms", o.0, o.1, o.2, o.3, o.4 * 1e3))
                .collect::<Vec<_>>()
                .join(" "),
            ring.join(" "),
            t0.elapsed().as_secs_f64()
        );
    }
}
