//! The cart-pole runs of `tasks_study` for one definition, with the run length and planner
//! horizon as knobs, and a breakdown by the pole's energy of where the definition puts its
//! mass and where the planned run spends its time (docs/tasks-results.md, "negonly"):
//!
//! `[HORIZON=KNOTS] [SECONDS=s] [PEOPLE=i,j,..] [DUMP=DIR] cargo run --release -p dyad-task-library --example tasks_cartpole_probe -- posonly|negonly|posneg`
//!
//! Same 24 people and demonstrations as the study (`examples/shared`), the planner's default
//! (negative-density term off) unless HORIZON changes its knots. The energy per unit
//! `m l^2` is `E = theta_dot^2 / 2 + (g / l) cos(theta)` (theta = 0 upright): -g/l hanging at
//! rest, g/l upright at rest. Bands: "low" E < 0 (swinging below the horizontal), "mid"
//! 0 <= E < E_in (high swings that cannot reach the inverted box), "top" E_in <= E <= E_out
//! (the energies of the inverted box, |theta| < 0.4, |theta_dot| < 0.75), "spin" E > E_out
//! (the pole goes over the top too fast to be in the box). Per person it prints whether and
//! when the run reached the box, the first time it reached the top band, the time it spent
//! in each band, the definition's mass in each band (the time a perfectly ergodic 30 s run
//! would spend there), the negatives' time in each band, and the definition's density at the
//! hanging rest and in the box relative to the uniform density. DUMP writes each run's
//! (t, theta, theta_dot) and each definition's density on a 121 x 81 grid as CSV.
mod shared;

use dyad_task_library::coefficients::Trajectory;
use dyad_task_library::definition::{Label, Summary, combine};
use dyad_task_library::demonstrators::*;
use dyad_task_library::models::{G, Model};
use dyad_task_library::planner::*;
use shared::{Penalty, cartpole_basis, cartpole_people, config, par, pick, run, summary};

const PI: f64 = std::f64::consts::PI;

/// The energy band of a state: 0 low, 1 mid, 2 top, 3 spin.
fn band(theta: f64, theta_dot: f64, g_l: f64) -> usize {
    let e = 0.5 * theta_dot * theta_dot + g_l * theta.cos();
    let e_in = g_l * 0.4f64.cos();
    let e_out = g_l + 0.5 * 0.75 * 0.75;
    if e < 0.0 {
        0
    } else if e < e_in {
        1
    } else if e <= e_out {
        2
    } else {
        3
    }
}

/// Seconds spent in each band by a sampled (theta, theta_dot, ...) run of `stride` values a
/// state.
fn band_seconds(times: &[f64], states: &[f64], stride: usize, g_l: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    for j in 1..times.len() {
        let x = &states[(j - 1) * stride..];
        out[band(x[0], x[1], g_l)] += times[j] - times[j - 1];
    }
    out
}

fn fmt4(v: [f64; 4]) -> String {
    format!("{:.1}/{:.1}/{:.1}/{:.1}", v[0], v[1], v[2], v[3])
}

fn main() {
    let which = std::env::args().nth(1).unwrap_or_else(|| "negonly".into());
    let env = |name: &str| -> Option<f64> { std::env::var(name).ok().and_then(|v| v.parse().ok()) };
    let seconds = env("SECONDS").unwrap_or(30.0);
    let dump = std::env::var("DUMP").ok().map(std::path::PathBuf::from);
    if let Some(dir) = &dump {
        std::fs::create_dir_all(dir).unwrap();
    }
    let cp = Model::from_name("cart-pole").unwrap();
    let g_l = match &cp {
        Model::CartPole(m) => G / m.length,
        Model::DoubleIntegrator(_) => unreachable!("the cart-pole model"),
    };
    let basis = cartpole_basis();
    let mut cfg0 = config(
        &cp,
        dyad_task_library::Kind::NegOnly,
        vec![],
        Penalty::Default,
    );
    if let Some(h) = env("HORIZON") {
        cfg0.horizon = h as usize;
    }
    let steps = (seconds / (cfg0.substeps as f64 * cp.dt())).round() as usize;
    let (people, _) = cartpole_people();
    let only: Option<Vec<usize>> = std::env::var("PEOPLE")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.parse().ok()).collect());
    let chosen: Vec<usize> = (0..people.len())
        .filter(|i| only.as_ref().is_none_or(|o| o.contains(i)))
        .collect();
    println!(
        "{which}, {seconds} s, horizon {} knots; bands low/mid/top/spin (s of the run)",
        cfg0.horizon
    );
    let uniform = 1.0 / (2.0 * PI * 14.0);
    let rows = par(chosen.len(), |n| {
        let i = chosen[n];
        let demos = &people[i].2;
        let task = |t: &Trajectory| t.select(&[0, 1]).unwrap();
        let sums: Vec<Summary> = demos
            .positives
            .iter()
            .map(|t| summary(&basis, Label::Positive, &task(t)))
            .chain(
                demos
                    .negatives
                    .iter()
                    .map(|t| summary(&basis, Label::Negative, &task(t))),
            )
            .collect();
        let (phi, _) = combine(&basis, &pick(&sums, &which), 0.5).unwrap();
        let dens = |x: [f64; 2]| -> f64 {
            basis
                .evaluate(&x)
                .iter()
                .zip(&phi)
                .map(|(a, b)| a * b)
                .sum()
        };
        // The definition's mass per band, by the midpoint rule on a 240 x 240 grid.
        let mut mass = [0.0; 4];
        let mut grid = String::from("theta,theta_dot,density\n");
        let cells = 240;
        for a in 0..cells {
            for b in 0..cells {
                let th = -PI + 2.0 * PI * (a as f64 + 0.5) / cells as f64;
                let om = -7.0 + 14.0 * (b as f64 + 0.5) / cells as f64;
                let f = dens([th, om]);
                mass[band(th, om, g_l)] += f * (2.0 * PI * 14.0) / (cells * cells) as f64;
                if a % 2 == 0 && b % 3 == 0 {
                    grid.push_str(&format!("{th},{om},{f}\n"));
                }
            }
        }
        let neg = demos
            .negatives
            .iter()
            .map(|t| band_seconds(&t.times, &t.states, 4, g_l))
            .fold([0.0; 4], |a, b| {
                [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]
            });
        let mut cfg = cfg0.clone();
        cfg.negative_density_weight = NegativeDensityWeight::Absolute(0.0);
        let (r, _) = run(&cp, &basis, &phi, &[PI, 0.0, 0.0, 0.0], steps, cfg);
        let first_in = (0..r.times.len())
            .find(|&j| inverted(r.states[j * 4], r.states[j * 4 + 1]))
            .map(|j| r.times[j]);
        let first_top = (0..r.times.len())
            .find(|&j| band(r.states[j * 4], r.states[j * 4 + 1], g_l) >= 2)
            .map(|j| r.times[j]);
        let spent = band_seconds(&r.times, &r.states, 4, g_l);
        if let Some(dir) = &dump {
            let mut csv = String::from("t,theta,theta_dot\n");
            for (t, x) in r.times.iter().zip(r.states.chunks(4)) {
                csv.push_str(&format!("{t},{},{}\n", x[0], x[1]));
            }
            std::fs::write(dir.join(format!("{which}_{i}.csv")), csv).unwrap();
            std::fs::write(dir.join(format!("{which}_{i}_density.csv")), grid).unwrap();
        }
        format!(
            "person {i:2}: box {} (first {}), top band first {}, time inverted {:.2} s | run {} | definition x{seconds} s {} | negatives {} | density/uniform hanging {:.2}, upright {:.2} | fallbacks {}",
            first_in.is_some(),
            first_in.map_or("-".into(), |t| format!("{t:.1} s")),
            first_top.map_or("-".into(), |t| format!("{t:.1} s")),
            time_inverted(&r.times, &r.states),
            fmt4(spent),
            fmt4(mass.map(|m| m * seconds)),
            fmt4(neg),
            dens([PI, 0.0]) / uniform,
            dens([0.0, 0.0]) / uniform,
            r.fallbacks,
        )
    });
    for row in rows {
        println!("{row}");
    }
}
