//! Set-up shared by the task library's study examples (`tasks_study`, `tasks_clean_probe`,
//! `tasks_bench`): demonstration summaries and the cleaning study's demonstrations, definitions,
//! starts and measures, so that the probe runs exactly what the study runs.
// Each example uses a part of this module.
#![allow(dead_code)]

use dyad_task_library::basis::{Basis, Domain};
use dyad_task_library::coefficients::{Trajectory, trajectory_coefficients};
use dyad_task_library::definition::{Kind, Label, Summary, combine};
use dyad_task_library::demonstrators::*;
use dyad_task_library::models::Model;
use dyad_task_library::planner::*;

/// A demonstration's summary with weight 1.
pub fn summary(basis: &Basis, label: Label, t: &Trajectory) -> Summary {
    Summary {
        label,
        weight: 1.0,
        duration: t.duration(),
        coefficients: trajectory_coefficients(basis, t).unwrap(),
    }
}

/// Which negative-density weight a run uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Penalty {
    /// The planner's default (off).
    Default,
    /// The scale-free rule, `PlannerConfig::with_negative_density_rule` (on for definitions
    /// with negative demonstrations).
    Rule,
    /// This weight.
    Weight(NegativeDensityWeight),
}

/// The planner's configuration for a definition of `kind` with the given obstacles and
/// negative-density weight.
pub fn config(
    model: &Model,
    kind: Kind,
    obstacles: Vec<Obstacle>,
    penalty: Penalty,
) -> PlannerConfig {
    let mut cfg = PlannerConfig::for_model(model);
    cfg.obstacles = obstacles;
    match penalty {
        Penalty::Default => cfg,
        Penalty::Rule => cfg.with_negative_density_rule(kind),
        Penalty::Weight(w) => {
            cfg.negative_density_weight = w;
            cfg
        }
    }
}

/// A closed-loop run of the planner, with the negative-density weight `w_n` it resolved.
pub fn run(
    model: &Model,
    basis: &Basis,
    phi: &[f64],
    x0: &[f64],
    steps: usize,
    cfg: PlannerConfig,
) -> (ClosedLoop, f64) {
    let mut p = Planner::new(model.clone(), basis.clone(), phi.to_vec(), cfg).unwrap();
    let wn = p.negative_density_weight();
    (
        run_closed_loop(&mut p, x0, steps, |_, _, _| true).unwrap(),
        wn,
    )
}

/// The cleaning study's demonstrations, definitions and starts (docs/tasks-results.md).
pub struct Cleaning {
    pub scene: CleanScene,
    pub table: Basis,
    pub positives: Vec<Trajectory>,
    pub negatives: Vec<Trajectory>,
    /// posonly from 5 positives, negonly from 2 negatives, posneg from 3 + 2 (the thesis's).
    pub sets: Vec<(&'static str, Vec<Summary>)>,
    pub starts: Vec<[f64; 2]>,
}

impl Cleaning {
    /// Positives, negatives and starts from seed streams of their own (99, 98 and
    /// `starts_seed`, 97 in the study), so a change to one leaves the others as they were.
    pub fn new(order: usize, starts_seed: u64) -> Cleaning {
        let scene = CleanScene::default();
        let table = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), order).unwrap();
        let mut noise = Noise::new(99);
        let positives: Vec<Trajectory> =
            (0..5).map(|_| clean_positive(&scene, &mut noise)).collect();
        let mut noise = Noise::new(98);
        let negatives: Vec<Trajectory> =
            (0..2).map(|_| clean_negative(&scene, &mut noise)).collect();
        let pos: Vec<Summary> = positives
            .iter()
            .map(|t| summary(&table, Label::Positive, t))
            .collect();
        let neg: Vec<Summary> = negatives
            .iter()
            .map(|t| summary(&table, Label::Negative, t))
            .collect();
        let sets = vec![
            ("posonly", pos.clone()),
            ("negonly", neg.clone()),
            (
                "posneg",
                pos[..3].iter().chain(neg.iter()).cloned().collect(),
            ),
        ];
        let mut noise = Noise::new(starts_seed);
        let starts = (0..10)
            .map(|_| {
                loop {
                    let p = [noise.uniform(0.05, 0.95), noise.uniform(0.05, 0.95)];
                    if (p[0] - scene.object[0]).hypot(p[1] - scene.object[1])
                        > 2.0 * scene.object_radius
                    {
                        break p;
                    }
                }
            })
            .collect();
        Cleaning {
            scene,
            table,
            positives,
            negatives,
            sets,
            starts,
        }
    }

    /// The definition of one set, with its kind.
    pub fn definition(&self, set: &[Summary]) -> (Vec<f64>, Kind) {
        combine(&self.table, set, 0.5).unwrap()
    }

    /// The distance of a point from the object's centre.
    pub fn distance_to_object(&self, p: &[f64]) -> f64 {
        (p[0] - self.scene.object[0]).hypot(p[1] - self.scene.object[1])
    }

    /// A run's success m, its nearest approach to the object's centre (m) and the 5 x 5 cells
    /// it visited.
    pub fn measure(&self, r: &ClosedLoop) -> (f64, f64, usize) {
        let pts: Vec<[f64; 2]> = r.states.chunks(4).map(|x| [x[0], x[1]]).collect();
        let nearest = pts
            .iter()
            .map(|p| self.distance_to_object(p))
            .fold(f64::INFINITY, f64::min);
        let cell = |v: f64| (v * 5.0).floor().clamp(0.0, 4.0) as usize;
        let mut seen = [false; 25];
        for p in &pts {
            seen[cell(p[1]) * 5 + cell(p[0])] = true;
        }
        (
            cleaning_success(&self.scene, &pts),
            nearest,
            seen.iter().filter(|s| **s).count(),
        )
    }
}

/// The median of `v` (NaN when empty).
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        f64::NAN
    } else if s.len() % 2 == 1 {
        s[s.len() / 2]
    } else {
        0.5 * (s[s.len() / 2 - 1] + s[s.len() / 2])
    }
}

/// The demonstrations of `which` definition ("posonly", "negonly" or "posneg") among `all`.
pub fn pick(all: &[Summary], which: &str) -> Vec<Summary> {
    all.iter()
        .filter(|s| match which {
            "posneg" => true,
            "posonly" => s.label == Label::Positive,
            _ => s.label == Label::Negative,
        })
        .cloned()
        .collect()
}

/// Runs `f` over `0..n` on all cores, results in index order.
pub fn par<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let threads = std::thread::available_parallelism()
        .map(|t| t.get())
        .unwrap_or(1);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<(usize, T)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if i >= n {
                            break mine;
                        }
                        mine.push((i, f(i)));
                    }
                })
            })
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    out.sort_by_key(|p| p.0);
    out.into_iter().map(|p| p.1).collect()
}

/// The cart-pole task's state space: theta in [-pi, pi) wrapping, theta_dot in [-7, 7] rad/s,
/// K = 10.
pub fn cartpole_basis() -> Basis {
    let pi = std::f64::consts::PI;
    Basis::new(
        Domain::new(vec![-pi, -7.0], vec![pi, 7.0], vec![true, false]).unwrap(),
        10,
    )
    .unwrap()
}

/// The cart-pole study's people as (candidate, skill, demonstrations), and how many candidates
/// were drawn for them. Inclusion, as in the lab study where every participant gave 3 positive
/// and 3 negative demonstrations: simulated candidates (skills spread over the lower 60 % of
/// the simulated range) are drawn in seed order, and the first 24 whose 30 + 30 attempts hold
/// at least 3 successes in the last set and 3 failures in the first are included.
pub fn cartpole_people() -> (Vec<(usize, f64, CartPoleDemos)>, usize) {
    let candidates = 72;
    let drawn = par(candidates, |c| {
        let skill = 0.6 * ((c * 7) % 24) as f64 / 23.0;
        let demos = cartpole_participant(skill, 3, 1000 + c as u64);
        (c, skill, demos)
    });
    let included: Vec<_> = drawn
        .into_iter()
        .filter(|(_, _, d)| d.positives.len() == 3 && d.negatives.len() == 3)
        .take(24)
        .collect();
    let drawn = included.last().map(|l| l.0 + 1).unwrap_or(candidates);
    (included, drawn)
}
