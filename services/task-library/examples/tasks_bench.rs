//! Per-step planning time of the ergodic MPC, side by side with the numpy/scipy reference of
//! the same controller (scripts/reference/tasks_planner.py), in one run, one thread each.
//!
//! `[RULE=1] OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 cargo run --release -p dyad-task-library --example tasks_bench -- [STEPS]`

use std::io::Write;
use std::process::{Command, Stdio};

mod shared;

use dyad_task_library::basis::{Basis, Domain};
use dyad_task_library::definition::{Label, combine};
use dyad_task_library::demonstrators::*;
use dyad_task_library::models::Model;
use dyad_task_library::planner::*;
use serde_json::json;
use shared::summary;

/// This thread's on-CPU time in ns, from the scheduler's accounting (Linux
/// `/proc/thread-self/schedstat`, first field).
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// Control steps over which the Rust and numpy closed loops are compared.
const PARITY_STEPS: usize = 20;

fn quantile(v: &[f64], p: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(300);
    let pi = std::f64::consts::PI;
    let mut rows = Vec::new();
    for name in ["double-integrator", "cart-pole"] {
        let model = Model::from_name(name).unwrap();
        let (basis, phi, kind, x0) = match &model {
            Model::DoubleIntegrator(_) => {
                let b = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), 10).unwrap();
                let scene = CleanScene::default();
                let mut n = Noise::new(5);
                let d = [
                    summary(&b, Label::Positive, &clean_positive(&scene, &mut n)),
                    summary(&b, Label::Negative, &clean_negative(&scene, &mut n)),
                ];
                let (phi, kind) = combine(&b, &d, 0.5).unwrap();
                (b, phi, kind, vec![0.2, 0.2, 0.0, 0.0])
            }
            Model::CartPole(_) => {
                let b = Basis::new(
                    Domain::new(vec![-pi, -7.0], vec![pi, 7.0], vec![true, false]).unwrap(),
                    10,
                )
                .unwrap();
                let demos = cartpole_participant(0.5, 3, 1012);
                let mut d = Vec::new();
                for t in &demos.positives {
                    d.push(summary(&b, Label::Positive, &t.select(&[0, 1]).unwrap()));
                }
                for t in &demos.negatives {
                    d.push(summary(&b, Label::Negative, &t.select(&[0, 1]).unwrap()));
                }
                let (phi, kind) = combine(&b, &d, 0.5).unwrap();
                (b, phi, kind, vec![pi, 0.0, 0.0, 0.0])
            }
        };
        // The planner's default; RULE=1 adds the scale-free negative-density rule (on for these
        // posneg definitions), which the numpy reference implements too.
        let cfg = if std::env::var("RULE").is_ok_and(|v| v == "1") {
            PlannerConfig::for_model(&model).with_negative_density_rule(kind)
        } else {
            PlannerConfig::for_model(&model)
        };
        let mut planner =
            Planner::new(model.clone(), basis.clone(), phi.clone(), cfg.clone()).unwrap();
        let wn = planner.negative_density_weight();
        // The closed loop of `run_closed_loop`, spelled out so each plan call is timed in
        // wall-clock and in this thread's on-CPU time (the machine is shared; CPU time is
        // what the step costs when it has a core to itself).
        let mut first = None;
        let mut controls = Vec::with_capacity(steps);
        let mut rust = Vec::with_capacity(steps);
        let mut rust_cpu = Vec::with_capacity(steps);
        let mut fallbacks = 0;
        let (mut x, mut t) = (x0.clone(), 0.0);
        planner.observe(t, &x);
        let mut next = vec![0.0; 4];
        for _ in 0..steps {
            let c0 = thread_cpu_ns();
            let r = planner.plan(&x);
            rust_cpu.push((thread_cpu_ns() - c0) as f64 * 1e-9);
            rust.push(r.solve_seconds);
            fallbacks += usize::from(r.fell_back);
            if first.is_none() {
                first = Some(r.control.clone());
            }
            controls.push(r.control.clone());
            for _ in 0..cfg.substeps {
                model.step(&x, &r.control, &mut next, None);
                x.copy_from_slice(&next);
                t += model.dt();
                planner.observe(t, &x);
            }
        }

        let model_json = match &model {
            Model::DoubleIntegrator(m) => {
                json!({"name": name, "dt": m.dt, "max_accel": m.max_accel})
            }
            Model::CartPole(m) => {
                json!({"name": name, "dt": m.dt, "max_accel": m.max_accel, "mass": m.mass, "damping": m.damping, "length": m.length})
            }
        };
        let d = basis.domain();
        let case = json!({
            "model": model_json, "phi": phi, "order": basis.order(), "lo": d.lo, "hi": d.hi, "wraps": d.wraps,
            "x0": x0, "steps": steps,
            "config": {"horizon": cfg.horizon, "substeps": cfg.substeps, "ergodic_weight": cfg.ergodic_weight,
                       "control_weight": cfg.control_weight, "barrier_weight": cfg.barrier_weight,
                       "barrier_margin": cfg.barrier_margin, "trust_radius": cfg.trust_radius,
                       "max_iterations": cfg.max_iterations, "negative_density_weight": wn},
        });
        let mut child = Command::new("python3")
            .arg("scripts/reference/tasks_planner.py")
            .env("OMP_NUM_THREADS", "1")
            .env("OPENBLAS_NUM_THREADS", "1")
            .env("MKL_NUM_THREADS", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("python3 scripts/reference/tasks_planner.py (run from the repository root)");
        child
            .stdin
            .take()
            .unwrap()
            .write_all(case.to_string().as_bytes())
            .unwrap();
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "reference failed");
        let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let numpy: Vec<f64> = py["solve_seconds"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let numpy_cpu: Vec<f64> = py["cpu_seconds"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let first_py: Vec<f64> = py["first_control"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let first_rs = first.unwrap();
        let diff = first_rs
            .iter()
            .zip(&first_py)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // The two closed loops side by side over their first 20 control steps (a check of the
        // whole cost, the negative-density term included, beyond the first step).
        let compared = PARITY_STEPS.min(steps);
        let controls_diff = py["controls"]
            .as_array()
            .unwrap()
            .iter()
            .zip(&controls)
            .take(compared)
            .flat_map(|(p, r)| {
                p.as_array()
                    .unwrap()
                    .iter()
                    .zip(r)
                    .map(|(a, b)| (a.as_f64().unwrap() - b).abs())
                    .collect::<Vec<_>>()
            })
            .fold(0.0, f64::max);
        let row = json!({
            "model": name, "order": basis.order(), "coefficients": basis.len(),
            "horizon_knots": cfg.horizon, "substeps": cfg.substeps, "steps": steps,
            "negative_density_weight": wn,
            "rust_ms": {"median": quantile(&rust, 0.5) * 1e3, "p99": quantile(&rust, 0.99) * 1e3},
            "numpy_ms": {"median": quantile(&numpy, 0.5) * 1e3, "p99": quantile(&numpy, 0.99) * 1e3},
            // Mean, not quantiles: the kernel's per-thread accounting read here advances at
            // scheduler ticks, too coarse for one step but unbiased over all of them.
            "rust_cpu_ms_mean": rust_cpu.iter().sum::<f64>() / steps as f64 * 1e3,
            "numpy_cpu_ms_mean": numpy_cpu.iter().sum::<f64>() / steps as f64 * 1e3,
            "speedup_median": quantile(&numpy, 0.5) / quantile(&rust, 0.5),
            "speedup_cpu_mean": numpy_cpu.iter().sum::<f64>() / rust_cpu.iter().sum::<f64>(),
            "first_control_rust": first_rs, "first_control_numpy": first_py, "first_control_max_abs_diff": diff,
            "controls_compared": compared, "controls_max_abs_diff": controls_diff,
            // Plan steps whose candidate plans met negative density (the numpy side's count).
            "numpy_steps_meeting_negative_density": py["steps_meeting_negative_density"],
            "rust_fallbacks": fallbacks,
        });
        eprintln!("{row}");
        rows.push(row);
    }
    println!("{}", serde_json::to_string_pretty(&rows).unwrap());
}
