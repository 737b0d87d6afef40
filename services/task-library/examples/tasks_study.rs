//! The chapter-5 studies on simulated demonstrators (docs/tasks-results.md):
//! cart-pole inversion for 24 novices (3 positive + 3 negative demonstrations each),
//! reaching around an obstacle from 10 random starts, and table cleaning around an object.
//!
//! `cargo run --release -p dyad-task-library --example tasks_study -- OUTDIR`
//! writes OUTDIR/results.json and the SVG plots.

use std::path::PathBuf;

mod shared;

use dyad_task_library::basis::{Basis, Domain};
use dyad_task_library::coefficients::{Trajectory, trajectory_coefficients};
use dyad_task_library::definition::{Label, combine};
use dyad_task_library::demonstrators::*;
use dyad_task_library::density::marginal_image;
use dyad_task_library::metric::ergodic_metric;
use dyad_task_library::models::Model;
use dyad_task_library::planner::*;
use dyad_task_library::plot::{Line, density_svg, groups_svg};
use serde_json::json;
use shared::{
    Cleaning, Penalty, cartpole_basis, cartpole_people, config, median, par, pick, run, summary,
};

const PI: f64 = std::f64::consts::PI;

/// The cleaning task's coefficient order K (a property of its state space, issue 10). A basis
/// of order K resolves features down to half a wavelength, `L / K`: 0.1 m at K = 10, the
/// object's radius, so the hole at the object is about as wide again as the object. K = 20
/// (0.05 m) was tried (`examples/tasks_clean_probe.rs`, docs/tasks-results.md): the hole's
/// wall is sharper but the ring of Gibbs ripples around it and the metric's weights,
/// `(1 + |k|^2)^(-3/2)`, which leave the sharp part of the hole almost free to cross, gave
/// more posneg plans that touched the object, not fewer. K stays 10.
const CLEAN_ORDER: usize = 10;

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, nine terms; about 1e-15 relative).
#[allow(clippy::excessive_precision)]
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        return (PI / (PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularized incomplete beta function `I_x(a, b)`, by its continued fraction (modified
/// Lentz), on the side of `x` where it converges fast.
fn beta_inc(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - beta_inc(b, a, 1.0 - x);
    }
    let front =
        (a * x.ln() + b * (1.0 - x).ln() - (ln_gamma(a) + ln_gamma(b) - ln_gamma(a + b))).exp() / a;
    let tiny = 1e-300;
    let fix = |v: f64| if v.abs() < tiny { tiny } else { v };
    let (mut c, mut d) = (1.0, 1.0 / fix(1.0 - (a + b) * x / (a + 1.0)));
    let mut h = d;
    for m in 1..500 {
        let m = m as f64;
        let num = m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m));
        d = 1.0 / fix(1.0 + num * d);
        c = fix(1.0 + num / c);
        h *= d * c;
        let num = -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0));
        d = 1.0 / fix(1.0 + num * d);
        c = fix(1.0 + num / c);
        let step = d * c;
        h *= step;
        if (step - 1.0).abs() < 1e-16 {
            break;
        }
    }
    front * h
}

/// Two-sided p of Student's t with `df` degrees of freedom.
fn t_p_two_sided(t: f64, df: f64) -> f64 {
    beta_inc(0.5 * df, 0.5, df / (df + t * t))
}

fn variance(v: &[f64]) -> f64 {
    let m = mean(v);
    v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0)
}

/// A t-test's statistic, degrees of freedom and two-sided p, with the two means; `null`
/// statistics when the differences have no spread.
fn t_json(t: f64, df: f64, a: &[f64], b: &[f64], test: &str) -> serde_json::Value {
    let ok = t.is_finite() && df.is_finite() && df > 0.0;
    json!({
        "test": test, "n_a": a.len(), "n_b": b.len(), "mean_a": mean(a), "mean_b": mean(b),
        "t": if ok { json!(t) } else { json!(null) },
        "df": if ok { json!(df) } else { json!(null) },
        "p_two_sided": if ok { json!(t_p_two_sided(t, df)) } else { json!(null) },
    })
}

/// Paired t-test of `a - b` (scipy.stats.ttest_rel).
fn paired_t(a: &[f64], b: &[f64]) -> serde_json::Value {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let n = d.len() as f64;
    let t = mean(&d) / (variance(&d) / n).sqrt();
    t_json(t, n - 1.0, a, b, "paired")
}

/// Welch's t-test (scipy.stats.ttest_ind with equal_var=False).
fn welch_t(a: &[f64], b: &[f64]) -> serde_json::Value {
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (va, vb) = (variance(a) / na, variance(b) / nb);
    let t = (mean(a) - mean(b)) / (va + vb).sqrt();
    let df = (va + vb).powi(2) / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
    t_json(t, df, a, b, "welch")
}

fn main() {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "docs/tasks-results".into()),
    );
    std::fs::create_dir_all(&out).unwrap();
    let started = std::time::Instant::now();
    let mut results = serde_json::Map::new();

    // ---- cart-pole inversion, 24 simulated novices ---------------------------------------
    let cp = Model::from_name("cart-pole").unwrap();
    let cp_basis = cartpole_basis();
    // The true task (thesis section 5.3.2): a delta at the upright, theta = theta_dot = 0.
    let truth = cp_basis.evaluate(&[0.0, 0.0]);
    let seconds = 30.0;
    let cp_steps =
        (seconds / (PlannerConfig::for_model(&cp).substeps as f64 * cp.dt())).round() as usize;
    let (included, candidates_drawn) = cartpole_people();
    let people = par(included.len(), |i| {
        let (c, skill, demos) = (included[i].0, included[i].1, included[i].2.clone());
        let task = |t: &Trajectory| t.select(&[0, 1]).unwrap();
        let mut sums = Vec::new();
        for t in &demos.positives {
            sums.push(summary(&cp_basis, Label::Positive, &task(t)));
        }
        for t in &demos.negatives {
            sums.push(summary(&cp_basis, Label::Negative, &task(t)));
        }
        let demo_up: Vec<f64> = demos
            .positives
            .iter()
            .map(|t| time_inverted(&t.times, &t.states))
            .collect();
        let demo_metric: Vec<f64> = demos
            .positives
            .iter()
            .map(|t| {
                ergodic_metric(
                    &cp_basis,
                    &trajectory_coefficients(&cp_basis, &task(t)).unwrap(),
                    &truth,
                )
                .unwrap()
            })
            .collect();
        // Failed attempts that swung the pole over the top (|theta| < 0.4 at some point)
        // rather than never getting high.
        let over_top = demos
            .negatives
            .iter()
            .filter(|t| t.states.chunks(4).any(|x| x[0].abs() < 0.4))
            .count();
        let mut row = json!({
            "participant": i, "candidate": c, "skill": skill, "negatives_over_the_top": over_top,
            "positives": demos.positives.len(), "negatives": demos.negatives.len(),
            "demo_time_inverted_s": demo_up, "demo_ergodic_metric_vs_truth": demo_metric,
        });
        let mut traj = None;
        // Each definition with the scale-free negative-density rule (the term on for the two
        // with negatives, off for posonly), and the two with negatives again with the
        // planner's default (the term off).
        for (which, key, weight) in [
            ("posonly", "posonly", Penalty::Rule),
            ("posneg", "posneg", Penalty::Rule),
            ("negonly", "negonly", Penalty::Rule),
            ("posneg", "posneg_without_penalty", Penalty::Default),
            ("negonly", "negonly_without_penalty", Penalty::Default),
        ] {
            let chosen = pick(&sums, which);
            if chosen.is_empty() {
                row[key] = json!(null);
                continue;
            }
            let (phi, kind) = combine(&cp_basis, &chosen, 0.5).unwrap();
            let (r, wn) = run(
                &cp,
                &cp_basis,
                &phi,
                &[PI, 0.0, 0.0, 0.0],
                cp_steps,
                config(&cp, kind, vec![], weight),
            );
            let tt = Trajectory::new(
                2,
                r.times.clone(),
                r.states.chunks(4).flat_map(|x| [x[0], x[1]]).collect(),
            )
            .unwrap();
            let metric = ergodic_metric(
                &cp_basis,
                &trajectory_coefficients(&cp_basis, &tt).unwrap(),
                &truth,
            )
            .unwrap();
            // The share of the definition's mass in the inverted region: the time an ergodic
            // trajectory of the definition would spend inverted, as a fraction of the run.
            let cells = 40;
            let mut mass_inverted = 0.0;
            for i in 0..cells {
                for j in 0..cells {
                    let x = [
                        -0.4 + 0.8 * (i as f64 + 0.5) / cells as f64,
                        -0.75 + 1.5 * (j as f64 + 0.5) / cells as f64,
                    ];
                    let f: f64 = cp_basis
                        .evaluate(&x)
                        .iter()
                        .zip(&phi)
                        .map(|(a, b)| a * b)
                        .sum();
                    mass_inverted += f * 0.8 * 1.5 / (cells * cells) as f64;
                }
            }
            let first_inverted = (0..r.times.len())
                .find(|&j| inverted(r.states[j * 4], r.states[j * 4 + 1]))
                .map(|j| r.times[j]);
            row[key] = json!({
                "negative_density_weight": wn,
                "reached_inverted": first_inverted.is_some(),
                "first_inverted_s": first_inverted,
                "definition_mass_inverted": mass_inverted,
                "time_inverted_s": time_inverted(&r.times, &r.states),
                "ergodic_metric_vs_truth": metric,
                "fallbacks": r.fallbacks,
                "solve_ms_median": median(&r.solve_seconds) * 1e3,
            });
            // The plot shows a run with the planner's default.
            if key == "posneg_without_penalty" {
                traj = Some((phi, r));
            }
        }
        (row, traj)
    });
    let get = |which: &str| -> Vec<f64> {
        people
            .iter()
            .filter_map(|p| p.0[which]["time_inverted_s"].as_f64())
            .collect()
    };
    let demo_best: Vec<f64> = people
        .iter()
        .map(|p| {
            p.0["demo_time_inverted_s"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(|v| v.as_f64())
                .fold(0.0, f64::max)
        })
        .collect();
    let demo_mean: Vec<f64> = people
        .iter()
        .map(|p| {
            mean(
                &p.0["demo_time_inverted_s"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter_map(|v| v.as_f64())
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    let (posonly, posneg, negonly) = (get("posonly"), get("posneg"), get("negonly"));
    let (posneg_off, negonly_off) = (
        get("posneg_without_penalty"),
        get("negonly_without_penalty"),
    );
    let paired = |a: &str, b: &str| -> usize {
        people
            .iter()
            .filter(|p| {
                match (
                    p.0[a]["time_inverted_s"].as_f64(),
                    p.0[b]["time_inverted_s"].as_f64(),
                ) {
                    (Some(x), Some(y)) => x > y,
                    _ => false,
                }
            })
            .count()
    };
    let reached = |which: &str| -> usize {
        people
            .iter()
            .filter(|p| p.0[which]["reached_inverted"].as_bool() == Some(true))
            .count()
    };
    let metric = |which: &str| -> Vec<f64> {
        people
            .iter()
            .filter_map(|p| p.0[which]["ergodic_metric_vs_truth"].as_f64())
            .collect()
    };
    let first_inverted_median = |which: &str| -> f64 {
        median(
            &people
                .iter()
                .filter_map(|p| p.0[which]["first_inverted_s"].as_f64())
                .collect::<Vec<_>>(),
        )
    };
    let negonly_mass: Vec<f64> = people
        .iter()
        .filter_map(|p| p.0["negonly"]["definition_mass_inverted"].as_f64())
        .collect();
    // The demonstration whose time inverted is a person's best, and its metric.
    let demo_best_metric: Vec<f64> = people
        .iter()
        .map(|p| {
            let up = p.0["demo_time_inverted_s"].as_array().unwrap();
            let m = p.0["demo_ergodic_metric_vs_truth"].as_array().unwrap();
            // The first of equal bests (numpy's argmax in scripts/reference/tasks_stats.py).
            let best = (0..up.len()).fold(0, |b, i| {
                if up[i].as_f64() > up[b].as_f64() {
                    i
                } else {
                    b
                }
            });
            m[best].as_f64().unwrap()
        })
        .collect();
    let negatives_over_top: usize = people
        .iter()
        .map(|p| p.0["negatives_over_the_top"].as_u64().unwrap_or(0) as usize)
        .sum();
    let posneg_beats_best_demo = people
        .iter()
        .zip(&demo_best)
        .filter(|(p, best)| {
            p.0["posneg"]["time_inverted_s"]
                .as_f64()
                .is_some_and(|x| x > **best)
        })
        .count();
    results.insert(
        "cartpole".into(),
        json!({
            "participants": people.iter().map(|p| p.0.clone()).collect::<Vec<_>>(),
            "candidates_drawn": candidates_drawn,
            "seconds": seconds,
            "mean_time_inverted_s": {
                "demonstrations_mean": mean(&demo_mean), "demonstrations_best": mean(&demo_best),
                "posonly": mean(&posonly), "posneg": mean(&posneg), "negonly": mean(&negonly),
            },
            "median_time_inverted_s": {
                "demonstrations_best": median(&demo_best),
                "posonly": median(&posonly), "posneg": median(&posneg), "negonly": median(&negonly),
            },
            "participants_where_posneg_beats_posonly": paired("posneg", "posonly"),
            "participants_where_posonly_beats_posneg": paired("posonly", "posneg"),
            "participants_where_posneg_beats_best_demo": posneg_beats_best_demo,
            "negonly_runs_that_invert": negonly.iter().filter(|v| **v > 0.0).count(),
            "negonly_runs_that_reach_inverted": reached("negonly"),
            "negonly_first_inverted_s_median": first_inverted_median("negonly"),
            "posonly_runs_that_reach_inverted": reached("posonly"),
            "posneg_runs_that_reach_inverted": reached("posneg"),
            "negonly_runs": negonly.len(),
            "negonly_definition_seconds_inverted_mean": mean(&negonly_mass) * seconds,
            "negonly_definition_seconds_inverted_max": negonly_mass.iter().cloned().fold(0.0, f64::max) * seconds,
            "negonly_time_inverted_max_s": negonly.iter().cloned().fold(0.0, f64::max),
            "negonly_demonstrations_over_the_top": negatives_over_top,
            "t_tests": {
                "time_inverted_posneg_vs_posonly": paired_t(&posneg, &posonly),
                "time_inverted_posneg_vs_best_demo": paired_t(&posneg, &demo_best),
                "time_inverted_posonly_vs_best_demo": paired_t(&posonly, &demo_best),
                "ergodic_metric_posneg_vs_posonly": paired_t(&metric("posneg"), &metric("posonly")),
                "ergodic_metric_posneg_vs_best_demo": paired_t(&metric("posneg"), &demo_best_metric),
                "ergodic_metric_posonly_vs_best_demo": paired_t(&metric("posonly"), &demo_best_metric),
            },
            // The same definitions with the planner's default (the negative-density term off),
            // in the same run.
            "without_negative_density_penalty": {
                "mean_time_inverted_s": {"posneg": mean(&posneg_off), "negonly": mean(&negonly_off)},
                "median_time_inverted_s": {"posneg": median(&posneg_off), "negonly": median(&negonly_off)},
                "participants_where_posneg_beats_posonly": paired("posneg_without_penalty", "posonly"),
                "posneg_runs_that_reach_inverted": reached("posneg_without_penalty"),
                "negonly_runs_that_reach_inverted": reached("negonly_without_penalty"),
                "negonly_first_inverted_s_median": first_inverted_median("negonly_without_penalty"),
                "negonly_time_inverted_max_s": negonly_off.iter().cloned().fold(0.0, f64::max),
                "t_tests": {
                    "time_inverted_posneg_vs_posonly": paired_t(&posneg_off, &posonly),
                    "time_inverted_posneg_vs_best_demo": paired_t(&posneg_off, &demo_best),
                    "time_inverted_posneg_with_vs_without_penalty": paired_t(&posneg, &posneg_off),
                    "time_inverted_negonly_with_vs_without_penalty": paired_t(&negonly, &negonly_off),
                },
            },
        }),
    );
    std::fs::write(
        out.join("cartpole_time_inverted.svg"),
        groups_svg(
            "Cart-pole: seconds inverted in 30 s (24 simulated novices)",
            "time inverted (s)",
            &[
                ("demos (mean)", demo_mean.clone()),
                ("demos (best)", demo_best.clone()),
                ("posonly", posonly.clone()),
                ("posneg", posneg_off.clone()),
                ("negonly", negonly_off.clone()),
            ],
        ),
    )
    .unwrap();
    if let Some((phi, r)) = people.iter().filter_map(|p| p.1.as_ref()).nth(6) {
        let img = marginal_image(&cp_basis, phi, (0, 1), 96, 96).unwrap();
        let pts = r.states.chunks(4).map(|x| [x[0], x[1]]).collect();
        std::fs::write(
            out.join("cartpole_posneg_example.svg"),
            density_svg(
                &img,
                [-PI, PI, -7.0, 7.0],
                &[Line {
                    points: pts,
                    color: "white",
                    width: 1.0,
                }],
                &[],
                "Cart-pole posneg definition (participant 6) and the planned trajectory",
                ("theta (rad)", "theta_dot (rad/s)"),
            ),
        )
        .unwrap();
    }
    eprintln!("cart-pole done in {:.0} s", started.elapsed().as_secs_f64());

    // ---- reaching with an obstacle --------------------------------------------------------
    let di = Model::from_name("double-integrator").unwrap();
    let plane = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), 10).unwrap();
    let scene = ReachScene::default();
    let mut noise = Noise::new(77);
    let mut sums = Vec::new();
    for _ in 0..13 {
        sums.push(summary(
            &plane,
            Label::Positive,
            &reach_positive(&scene, &mut noise),
        ));
    }
    for _ in 0..3 {
        sums.push(summary(
            &plane,
            Label::Negative,
            &reach_negative(&scene, &mut noise),
        ));
    }
    let starts: Vec<[f64; 2]> = (0..10)
        .map(|_| [noise.uniform(0.05, 0.3), noise.uniform(0.05, 0.3)])
        .collect();
    let reach_steps = (15.0 / di.dt()).round() as usize;
    let mut reach = serde_json::Map::new();
    // The scale-free negative-density rule for each kind, and posneg once more with the
    // planner's default (the term off).
    for (which, constrained, weight) in [
        ("posneg", true, Penalty::Rule),
        ("posonly", true, Penalty::Rule),
        ("posneg", false, Penalty::Rule),
        ("posonly", false, Penalty::Rule),
        ("posneg", true, Penalty::Default),
    ] {
        let (phi, kind) = combine(&plane, &pick(&sums, which), 0.5).unwrap();
        let obstacles = if constrained {
            vec![Obstacle {
                center: scene.obstacle,
                radius: scene.obstacle_radius,
            }]
        } else {
            vec![]
        };
        let runs = par(starts.len(), |i| {
            run(
                &di,
                &plane,
                &phi,
                &[starts[i][0], starts[i][1], 0.0, 0.0],
                reach_steps,
                config(&di, kind, obstacles.clone(), weight),
            )
        });
        let mut rows = Vec::new();
        let mut lines = Vec::new();
        for (r, _) in &runs {
            let pos: Vec<[f64; 2]> = r.states.chunks(4).map(|x| [x[0], x[1]]).collect();
            let dist = |p: &[f64; 2], c: [f64; 2]| (p[0] - c[0]).hypot(p[1] - c[1]);
            let collided = pos
                .iter()
                .any(|p| dist(p, scene.obstacle) < scene.obstacle_radius);
            let reached = pos
                .iter()
                .position(|p| dist(p, scene.target) < scene.target_radius);
            rows.push(json!({
                "reached": reached.is_some(), "collided": collided,
                "success": reached.is_some() && !collided,
                "time_to_target_s": reached.map(|j| r.times[j]),
                "min_obstacle_clearance_m": pos.iter().map(|p| dist(p, scene.obstacle) - scene.obstacle_radius).fold(f64::INFINITY, f64::min),
            }));
            lines.push(Line {
                points: pos,
                color: "white",
                width: 1.0,
            });
        }
        let ok = rows
            .iter()
            .filter(|r| r["success"].as_bool() == Some(true))
            .count();
        let key = format!(
            "{which}{}{}",
            if constrained {
                ""
            } else {
                "_no_obstacle_constraint"
            },
            if weight == Penalty::Default {
                "_without_penalty"
            } else {
                ""
            }
        );
        if weight == Penalty::Rule && (constrained || which == "posneg") {
            let img = marginal_image(&plane, &phi, (0, 1), 80, 80).unwrap();
            std::fs::write(
                out.join(format!("reach_{key}.svg")),
                density_svg(
                    &img,
                    [0.0, 1.0, 0.0, 1.0],
                    &lines,
                    &[
                        (
                            scene.obstacle[0],
                            scene.obstacle[1],
                            scene.obstacle_radius,
                            "red",
                        ),
                        (
                            scene.target[0],
                            scene.target[1],
                            scene.target_radius,
                            "cyan",
                        ),
                    ],
                    &format!("Reaching, {key}: {ok}/10 succeed"),
                    ("x (m)", "y (m)"),
                ),
            )
            .unwrap();
        }
        reach.insert(
            key,
            json!({"runs": rows, "successes": ok, "negative_density_weight": runs[0].1}),
        );
    }
    results.insert("reaching".into(), serde_json::Value::Object(reach));
    eprintln!("reaching done in {:.0} s", started.elapsed().as_secs_f64());

    // ---- table cleaning around an object --------------------------------------------------
    let cl = Cleaning::new(CLEAN_ORDER, 97);
    let clean = &cl.scene;
    let neg_away: Vec<f64> = cl
        .negatives
        .iter()
        .map(|t| {
            t.states
                .chunks(2)
                .filter(|p| cl.distance_to_object(p) > 2.0 * clean.object_radius)
                .count() as f64
                / t.len() as f64
        })
        .collect();
    let clean_steps = (60.0 / di.dt()).round() as usize;
    // The scale-free negative-density rule (the term on for negonly and posneg), then the
    // same definitions and starts with the planner's default (the term off).
    let mut cleaning = serde_json::Map::new();
    for (variant, weight) in [("rule", Penalty::Rule), ("off", Penalty::Default)] {
        let mut block = serde_json::Map::new();
        let mut groups = Vec::new();
        for (which, set) in &cl.sets {
            let (phi, kind) = cl.definition(set);
            let runs = par(cl.starts.len(), |i| {
                run(
                    &di,
                    &cl.table,
                    &phi,
                    &[cl.starts[i][0], cl.starts[i][1], 0.0, 0.0],
                    clean_steps,
                    config(&di, kind, vec![], weight),
                )
            });
            let measured: Vec<(f64, f64, usize)> = runs.iter().map(|r| cl.measure(&r.0)).collect();
            let scores: Vec<f64> = measured.iter().map(|m| m.0).collect();
            if variant == "off" {
                let img = marginal_image(&cl.table, &phi, (0, 1), 80, 80).unwrap();
                let lines: Vec<Line> = runs
                    .iter()
                    .take(1)
                    .map(|r| Line {
                        points: r.0.states.chunks(4).map(|x| [x[0], x[1]]).collect(),
                        color: "white",
                        width: 1.0,
                    })
                    .collect();
                std::fs::write(
                    out.join(format!("clean_{which}.svg")),
                    density_svg(
                        &img,
                        [0.0, 1.0, 0.0, 1.0],
                        &lines,
                        &[(clean.object[0], clean.object[1], clean.object_radius, "red")],
                        &format!("Cleaning, {which}: median success {:.2}", median(&scores)),
                        ("x (m)", "y (m)"),
                    ),
                )
                .unwrap();
            }
            block.insert(
                which.to_string(),
                json!({
                    "success": scores, "mean": mean(&scores), "median": median(&scores),
                    "failures": scores.iter().filter(|s| **s == 0.0).count(),
                    "nearest_to_object_centre_m": measured.iter().map(|m| m.1).collect::<Vec<_>>(),
                    "cells_visited": measured.iter().map(|m| m.2).collect::<Vec<_>>(),
                    "negative_density_weight": runs[0].1,
                    "fallbacks": runs.iter().map(|r| r.0.fallbacks).collect::<Vec<_>>(),
                    "solve_ms_median": median(&runs.iter().flat_map(|r| r.0.solve_seconds.iter().copied()).collect::<Vec<_>>()) * 1e3,
                }),
            );
            groups.push((*which, scores));
        }
        if variant == "off" {
            std::fs::write(
                out.join("clean_success.svg"),
                groups_svg(
                    "Table cleaning: success m (10 random starts each)",
                    "success",
                    &groups,
                ),
            )
            .unwrap();
        }
        let score = |w: &str| -> Vec<f64> {
            groups
                .iter()
                .find(|g| g.0 == w)
                .map(|g| g.1.clone())
                .unwrap()
        };
        block.insert(
            "t_tests".into(),
            json!({
                "posneg_vs_negonly": welch_t(&score("posneg"), &score("negonly")),
                "posneg_vs_posonly": welch_t(&score("posneg"), &score("posonly")),
            }),
        );
        if variant == "rule" {
            cleaning = block;
        } else {
            cleaning.insert(
                "without_negative_density_penalty".into(),
                serde_json::Value::Object(block),
            );
        }
    }
    // How much of each negative lies away from the object (beyond twice its radius).
    cleaning.insert(
        "negatives_fraction_away_from_object".into(),
        json!(neg_away),
    );
    results.insert("cleaning".into(), serde_json::Value::Object(cleaning));
    results.insert(
        "wall_seconds".into(),
        json!(started.elapsed().as_secs_f64()),
    );
    let text = serde_json::to_string_pretty(&serde_json::Value::Object(results)).unwrap();
    std::fs::write(out.join("results.json"), &text).unwrap();
    println!("{text}");
}
