//! Receding-horizon ergodic MPC (thesis section 5.3.1, Algorithm 1; the controller of [127]
//! recast as sequential convex programming).
//!
//! Each control step plans `horizon` piecewise-constant inputs ("knots", each held for
//! `substeps` model steps). The cost is the ergodic metric of the whole trajectory so far
//! (the running sum of the past, [`RunningSum`], plus the predicted future), a control cost,
//! and a barrier that keeps the task coordinates inside the domain:
//!
//! `J(U) = q_eff sum_k Lambda_k (c_k(U) - phi_k)^2 + R dt_knot sum |u|^2 + w_b sum_t hinge^2
//!        + w_n dt sum_t max(0, -rho(x_t))^2`.
//!
//! The last term is optional, off by default: `rho(x) = sum_k phi_k F_k(x)` is the definition's
//! reconstructed density, which negative demonstrations make negative where they went (SPEC
//! section 5's `(P - beta N) / (1 - beta)`). The metric only matches coefficients, and a short
//! visit to a small negative region moves them little, so the term penalizes the visit itself.
//! It reads nothing but the definition. Its weight is given as `w_n` itself or relative to the
//! ergodic term ([`NegativeDensityWeight::Relative`]): `w_n = c q V / T_h` makes the term
//! `c q V <(rho^-)^2>_h`, the ergodic weight times the horizon's time average of the squared
//! negative density in the metric's own unit (a squared density times the domain's volume
//! `V`), the same for any domain size, horizon length or `q`.
//! [`PlannerConfig::with_negative_density_rule`] applies `c = 1` to a definition with negative
//! demonstrations (a positive-only one's negative lobes are only the truncation's ripples). It
//! is not the default: with it the cart-pole's posneg plans stopped inverting the pole
//! (docs/tasks-results.md, 2026-12-15).
//!
//! Every term is a sum of squared residuals, so each iteration is a Gauss-Newton step: the
//! residuals are linearized in the inputs through the model's sensitivities and the step
//! solves the convex QP `min 1/2 d'(G'G)d + (G'r)'d` under the input bounds, a trust region
//! and linearized obstacle constraints, with Clarabel. A backtracking line search on the true
//! cost accepts or rejects the step. When the first solve fails or the time budget runs out
//! before any step is accepted, the plan is the previous one shifted by a knot.
//!
//! `q_eff = q (T_total / T_horizon)^2`: the horizon's share of the time average shrinks as the
//! past grows, and so does the gradient of the metric in the inputs; the factor keeps the
//! ergodic term's curvature, measured against the control cost, independent of elapsed time.

use std::time::{Duration, Instant};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use dyad_kit::{Error, Result};

use crate::basis::{Basis, Scratch};
use crate::coefficients::RunningSum;
use crate::definition::Kind;
use crate::models::Model;

/// Largest horizon in knots (the QP is dense in the knots).
pub const MAX_HORIZON: usize = 200;

/// A disc in the first two task coordinates the plan must stay out of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    pub center: [f64; 2],
    pub radius: f64,
}

/// The planner's tuning.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerConfig {
    /// Knots in the horizon.
    pub horizon: usize,
    /// Model steps per knot (the control period is `substeps * dt`).
    pub substeps: usize,
    /// `q`, the weight of the ergodic metric.
    pub ergodic_weight: f64,
    /// `R`, the weight of the control effort per second.
    pub control_weight: f64,
    /// Weight of the domain barrier.
    pub barrier_weight: f64,
    /// The barrier starts this fraction of each non-wrapping dimension's length inside it.
    pub barrier_margin: f64,
    /// `w_n`, the weight of the penalty on time spent where the definition's density is
    /// negative.
    pub negative_density_weight: NegativeDensityWeight,
    /// Initial and largest trust-region radius on each input change.
    pub trust_radius: f64,
    /// Gauss-Newton iterations per control step.
    pub max_iterations: usize,
    /// Wall-clock budget of one control step's planning.
    pub time_budget: Duration,
    pub obstacles: Vec<Obstacle>,
}

/// The relative weight `c` of [`PlannerConfig::with_negative_density_rule`]: `w_n = 1 * q V /
/// T_h` (module documentation).
pub const NEGATIVE_DENSITY_RULE_RELATIVE_WEIGHT: f64 = 1.0;

/// How the planner weighs time spent where the definition's density is negative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NegativeDensityWeight {
    /// `w_n` itself (per second, on the squared negative part); 0 turns the term off.
    Absolute(f64),
    /// `w_n = c q V / T_h`: `c` times the ergodic weight `q`, with the task domain's volume `V`
    /// (the product of its dimensions' lengths) and the horizon's length `T_h` in seconds.
    Relative(f64),
}

impl NegativeDensityWeight {
    fn value(self) -> f64 {
        match self {
            NegativeDensityWeight::Absolute(v) | NegativeDensityWeight::Relative(v) => v,
        }
    }
}

impl PlannerConfig {
    /// The scale-free negative-density rule: the term on with relative weight
    /// [`NEGATIVE_DENSITY_RULE_RELATIVE_WEIGHT`] when the definition has negative
    /// demonstrations, the configuration unchanged for a positive-only one.
    pub fn with_negative_density_rule(mut self, kind: Kind) -> PlannerConfig {
        if kind != Kind::PosOnly {
            self.negative_density_weight =
                NegativeDensityWeight::Relative(NEGATIVE_DENSITY_RULE_RELATIVE_WEIGHT);
        }
        self
    }

    /// Defaults that suit each model (section "Planner" of docs/tasks-results.md), with the
    /// negative-density term off.
    pub fn for_model(model: &Model) -> PlannerConfig {
        match model {
            Model::DoubleIntegrator(_) => PlannerConfig {
                horizon: 20,
                substeps: 1,
                ergodic_weight: 50.0,
                control_weight: 1e-3,
                barrier_weight: 1e3,
                barrier_margin: 0.02,
                negative_density_weight: NegativeDensityWeight::Absolute(0.0),
                trust_radius: model.max_input(),
                max_iterations: 2,
                time_budget: Duration::from_millis(50),
                obstacles: Vec::new(),
            },
            Model::CartPole(_) => PlannerConfig {
                horizon: 30,
                substeps: 5,
                ergodic_weight: 50.0,
                control_weight: 1e-3,
                barrier_weight: 10.0,
                barrier_margin: 0.1,
                negative_density_weight: NegativeDensityWeight::Absolute(0.0),
                trust_radius: model.max_input(),
                max_iterations: 2,
                time_budget: Duration::from_millis(50),
                obstacles: Vec::new(),
            },
        }
    }

    fn check(&self) -> Result<()> {
        if self.horizon == 0 || self.horizon > MAX_HORIZON {
            return Err(Error::invalid(
                "horizon",
                self.horizon,
                &format!("must be 1 to {MAX_HORIZON} knots"),
            ));
        }
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(Error::invalid(
                "substeps",
                self.substeps,
                "must be 1 to 1000",
            ));
        }
        if self.max_iterations == 0 || self.max_iterations > 100 {
            return Err(Error::invalid(
                "max_iterations",
                self.max_iterations,
                "must be 1 to 100",
            ));
        }
        for (name, v) in [
            ("ergodic_weight", self.ergodic_weight),
            ("control_weight", self.control_weight),
            ("barrier_weight", self.barrier_weight),
            ("trust_radius", self.trust_radius),
            (
                "negative_density_weight",
                self.negative_density_weight.value(),
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(name, v, "must be finite and >= 0"));
            }
        }
        if self.trust_radius <= 0.0 {
            return Err(Error::invalid(
                "trust_radius",
                self.trust_radius,
                "must be > 0",
            ));
        }
        if !(0.0..0.5).contains(&self.barrier_margin) {
            return Err(Error::invalid(
                "barrier_margin",
                self.barrier_margin,
                "must be in [0, 0.5)",
            ));
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if !(o.radius > 0.0 && o.radius.is_finite() && o.center.iter().all(|c| c.is_finite())) {
                return Err(Error::invalid(
                    &format!("obstacles[{i}]"),
                    format!("{:?} r {}", o.center, o.radius),
                    "need a finite centre and radius > 0",
                ));
            }
        }
        Ok(())
    }
}

/// What one control step planned.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// The input to apply for the next knot.
    pub control: Vec<f64>,
    /// The planned inputs, `horizon x m`.
    pub plan: Vec<f64>,
    /// The predicted states at the end of each knot, `horizon x 4`.
    pub predicted: Vec<f64>,
    pub solve_seconds: f64,
    pub iterations: usize,
    /// The shifted previous plan was used (the first solve failed or the budget ran out).
    pub fell_back: bool,
    /// The true cost of the returned plan.
    pub cost: f64,
}

/// The ergodic MPC controller of one run.
#[derive(Debug, Clone)]
pub struct Planner {
    model: Model,
    basis: Basis,
    phi: Vec<f64>,
    config: PlannerConfig,
    memory: RunningSum,
    plan: Vec<f64>,
    trust: f64,
    /// `w_n` resolved against the domain and the horizon.
    wn: f64,
    scratch: Scratch,
}

/// A rollout of a plan: states after every model step and, if asked, their sensitivities to
/// the plan's inputs.
struct Rollout {
    /// `(steps + 1) x 4`, starting at the initial state.
    states: Vec<f64>,
    /// `steps x 4 x nv`: `d x_{t+1} / d U`.
    sens: Vec<f64>,
}

impl Planner {
    pub fn new(
        model: Model,
        basis: Basis,
        phi: Vec<f64>,
        config: PlannerConfig,
    ) -> Result<Planner> {
        config.check()?;
        if basis.dims() != model.task_components().len() {
            return Err(Error::invalid(
                "dimensions",
                basis.dims(),
                &format!(
                    "the {} model's task space has {} dimensions",
                    model.name(),
                    model.task_components().len()
                ),
            ));
        }
        if phi.len() != basis.len() {
            return Err(Error::invalid(
                "coefficients",
                phi.len(),
                &format!("the basis has {} coefficients", basis.len()),
            ));
        }
        let memory = RunningSum::new(&basis);
        let plan = vec![0.0; config.horizon * model.input_dim()];
        let trust = config.trust_radius;
        let wn = match config.negative_density_weight {
            NegativeDensityWeight::Absolute(w) => w,
            NegativeDensityWeight::Relative(c) => {
                let d = basis.domain();
                let volume: f64 = (0..d.dims()).map(|i| d.length(i)).product();
                let t_h = (config.horizon * config.substeps) as f64 * model.dt();
                c * config.ergodic_weight * volume / t_h
            }
        };
        Ok(Planner {
            model,
            basis,
            phi,
            config,
            memory,
            plan,
            trust,
            wn,
            scratch: Scratch::default(),
        })
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// `w_n`, the negative-density term's weight per second (0 when it is off).
    pub fn negative_density_weight(&self) -> f64 {
        self.wn
    }

    /// Seconds per knot.
    pub fn control_period(&self) -> f64 {
        self.config.substeps as f64 * self.model.dt()
    }

    /// Adds an observed state at time `t` to the memory of the past.
    pub fn observe(&mut self, t: f64, x: &[f64]) {
        let task: Vec<f64> = self.model.task_components().iter().map(|&c| x[c]).collect();
        self.memory.push(&self.basis, t, &task);
    }

    fn rollout(&self, x0: &[f64], plan: &[f64], sensitivities: bool) -> Rollout {
        let m = self.model.input_dim();
        let nv = plan.len();
        let steps = self.config.horizon * self.config.substeps;
        let mut states = Vec::with_capacity((steps + 1) * 4);
        states.extend_from_slice(x0);
        let mut sens = if sensitivities {
            vec![0.0; steps * 4 * nv]
        } else {
            Vec::new()
        };
        let mut a = [0.0; 16];
        let mut b = vec![0.0; 4 * m];
        let mut next = [0.0; 4];
        for t in 0..steps {
            let knot = t / self.config.substeps;
            let u = &plan[knot * m..(knot + 1) * m];
            let x = &states[t * 4..t * 4 + 4];
            if sensitivities {
                self.model.step(x, u, &mut next, Some((&mut a, &mut b)));
                // S_{t+1} = A S_t + B E_knot, where S_0 = 0 and only knots <= `knot` have
                // moved the state so far.
                let cols = (knot + 1) * m;
                let (done, rest) = sens.split_at_mut(t * 4 * nv);
                let prev = if t == 0 {
                    None
                } else {
                    Some(&done[(t - 1) * 4 * nv..])
                };
                let cur = &mut rest[..4 * nv];
                for i in 0..4 {
                    if let Some(prev) = prev {
                        for j in 0..4 {
                            let aij = a[i * 4 + j];
                            if aij != 0.0 {
                                for c in 0..cols {
                                    cur[i * nv + c] += aij * prev[j * nv + c];
                                }
                            }
                        }
                    }
                    for l in 0..m {
                        cur[i * nv + knot * m + l] += b[i * m + l];
                    }
                }
            } else {
                self.model.step(x, u, &mut next, None);
            }
            states.extend_from_slice(&next);
        }
        Rollout { states, sens }
    }

    /// Residuals of the cost (their squares sum to it) and, when `jac` is given, their
    /// Jacobian in the plan's inputs (`rows x nv`, row-major).
    fn residuals(&mut self, ro: &Rollout, plan: &[f64], jac: Option<&mut Vec<f64>>) -> Vec<f64> {
        let nv = plan.len();
        let dt = self.model.dt();
        let steps = ro.states.len() / 4 - 1;
        let comps = self.model.task_components();
        let nd = comps.len();
        let nk = self.basis.len();
        let t_h = steps as f64 * dt;
        let t_total = self.memory.duration() + t_h;
        let q_eff = self.config.ergodic_weight * (t_total / t_h).powi(2);
        let want_jac = jac.is_some();
        let sub = self.config.substeps;
        let m = self.model.input_dim();

        let mut integral = self.memory.integral().to_vec();
        let mut value = vec![0.0; nk];
        let mut grad = vec![0.0; nk * nd];
        // dc_k/dU, accumulated over the horizon (nk x nv).
        let mut dc = if want_jac {
            vec![0.0; nk * nv]
        } else {
            Vec::new()
        };
        let mut task = vec![0.0; nd];
        let mut barrier_rows: Vec<(f64, Vec<f64>)> = Vec::new();
        let dom = self.basis.domain().clone();
        let wb = self.config.barrier_weight.sqrt();
        let wn = self.wn;
        // The cost samples every model step; the Jacobian pass samples knot ends only, each
        // standing for its knot's `substeps` steps, as the metric's slope does.
        let wn_step = (wn * dt).sqrt();
        let wn_knot = (wn * dt * sub as f64).sqrt();
        let mut grad_rho = vec![0.0; nd];
        for t in 1..=steps {
            let x = &ro.states[t * 4..t * 4 + 4];
            for (d, &c) in comps.iter().enumerate() {
                task[d] = x[c];
            }
            // The metric's Jacobian is sampled at knot ends only, each sample standing for its
            // knot's `substeps` model steps: the Gauss-Newton model needs the slope, not the
            // exact quadrature (the line search checks every step against the true cost), and
            // it divides the dominant cost of a step by `substeps`.
            let knot_end = want_jac && t % sub == 0;
            if knot_end {
                self.basis
                    .evaluate_with_gradient(&task, &mut value, &mut grad, &mut self.scratch);
                let s = &ro.sens[(t - 1) * 4 * nv..t * 4 * nv];
                // Inputs after this step's knot have not moved the state yet.
                let cols = (t / sub) * m;
                if wn > 0.0 {
                    let rho: f64 = value.iter().zip(&self.phi).map(|(a, b)| a * b).sum();
                    if rho < 0.0 {
                        grad_rho.fill(0.0);
                        for (k, p) in self.phi.iter().enumerate() {
                            for (d, g) in grad_rho.iter_mut().enumerate() {
                                *g += p * grad[k * nd + d];
                            }
                        }
                        // r = wn_knot * (-rho), dr/dU = -wn_knot * grad rho . dx/dU.
                        let mut row = vec![0.0; nv];
                        for (d, &c) in comps.iter().enumerate() {
                            let g = -wn_knot * grad_rho[d];
                            for (r, sv) in row[..cols].iter_mut().zip(&s[c * nv..c * nv + cols]) {
                                *r += g * sv;
                            }
                        }
                        barrier_rows.push((-wn_knot * rho, row));
                    }
                }
                for k in 0..nk {
                    let row = &mut dc[k * nv..k * nv + cols];
                    for (d, &c) in comps.iter().enumerate() {
                        let g = grad[k * nd + d] * dt * sub as f64;
                        if g != 0.0 {
                            for (r, sv) in row.iter_mut().zip(&s[c * nv..c * nv + cols]) {
                                *r += g * sv;
                            }
                        }
                    }
                }
            } else {
                value.fill(0.0);
                self.basis
                    .accumulate(&task, 1.0, &mut value, &mut self.scratch);
                if wn > 0.0 && !want_jac {
                    let rho: f64 = value.iter().zip(&self.phi).map(|(a, b)| a * b).sum();
                    if rho < 0.0 {
                        barrier_rows.push((-wn_step * rho, Vec::new()));
                    }
                }
            }
            for (acc, v) in integral.iter_mut().zip(&value) {
                *acc += dt * v;
            }
            // The domain barrier: a hinge past the margin on each non-wrapping dimension.
            for (d, &c) in comps.iter().enumerate() {
                if dom.wraps[d] || wb == 0.0 {
                    continue;
                }
                let pad = self.config.barrier_margin * dom.length(d);
                let (lo, hi) = (dom.lo[d] + pad, dom.hi[d] - pad);
                let (excess, sign) = if x[c] > hi {
                    (x[c] - hi, 1.0)
                } else if x[c] < lo {
                    (lo - x[c], -1.0)
                } else {
                    continue;
                };
                let row = if want_jac {
                    let s = &ro.sens[(t - 1) * 4 * nv..t * 4 * nv];
                    s[c * nv..(c + 1) * nv]
                        .iter()
                        .map(|v| wb * sign * v)
                        .collect()
                } else {
                    Vec::new()
                };
                barrier_rows.push((wb * excess, row));
            }
        }
        let mut r = Vec::with_capacity(nk + nv + barrier_rows.len());
        let lambda = self.basis.lambda();
        for k in 0..nk {
            let w = (q_eff * lambda[k]).sqrt();
            r.push(w * (integral[k] / t_total - self.phi[k]));
        }
        let wr = (self.config.control_weight * self.control_period()).sqrt();
        r.extend(plan.iter().map(|u| wr * u));
        r.extend(barrier_rows.iter().map(|b| b.0));
        if let Some(jac) = jac {
            jac.clear();
            jac.resize(r.len() * nv, 0.0);
            for k in 0..nk {
                let w = (q_eff * lambda[k]).sqrt() / t_total;
                for (o, d) in jac[k * nv..(k + 1) * nv]
                    .iter_mut()
                    .zip(&dc[k * nv..(k + 1) * nv])
                {
                    *o = w * d;
                }
            }
            for v in 0..nv {
                jac[(nk + v) * nv + v] = wr;
            }
            for (i, (_, row)) in barrier_rows.iter().enumerate() {
                jac[(nk + nv + i) * nv..(nk + nv + i + 1) * nv].copy_from_slice(row);
            }
        }
        r
    }

    fn cost(&mut self, x0: &[f64], plan: &[f64]) -> f64 {
        let ro = self.rollout(x0, plan, false);
        let r = self.residuals(&ro, plan, None);
        let mut c: f64 = r.iter().map(|v| v * v).sum();
        c += self.obstacle_penalty(&ro);
        c
    }

    /// A steep penalty on entering an obstacle, so the line search never accepts a step that
    /// the linearized constraints let through.
    fn obstacle_penalty(&self, ro: &Rollout) -> f64 {
        let comps = self.model.task_components();
        let mut p = 0.0;
        for x in ro.states.chunks(4).skip(1) {
            for o in &self.config.obstacles {
                let d = (x[comps[0]] - o.center[0]).hypot(x[comps[1]] - o.center[1]);
                if d < o.radius {
                    p += 1e6 * (o.radius - d).powi(2);
                }
            }
        }
        p
    }

    /// Plans from state `x0`; the memory holds the past up to `x0`.
    pub fn plan(&mut self, x0: &[f64]) -> StepReport {
        let start = Instant::now();
        let m = self.model.input_dim();
        let h = self.config.horizon;
        let umax = self.model.max_input();
        // Warm start: the previous plan shifted by one knot, its last knot repeated.
        let mut plan = self.plan.clone();
        plan.copy_within(m.., 0);
        let last = plan[(h - 1) * m..].to_vec();
        if h > 1 {
            plan[(h - 1) * m..].copy_from_slice(&last);
        }
        let mut cost = self.cost(x0, &plan);
        let mut accepted = 0;
        let mut iterations = 0;
        let mut failed = false;
        let mut jac = Vec::new();
        for _ in 0..self.config.max_iterations {
            let remaining = self.config.time_budget.saturating_sub(start.elapsed());
            if remaining.is_zero() {
                failed = accepted == 0;
                break;
            }
            iterations += 1;
            let ro = self.rollout(x0, &plan, true);
            let r = self.residuals(&ro, &plan, Some(&mut jac));
            let step = match self.solve_qp(&ro, &plan, &r, &jac, umax, remaining) {
                Some(s) => s,
                None => {
                    failed = accepted == 0;
                    break;
                }
            };
            let mut improved = false;
            for alpha in [1.0, 0.5, 0.25] {
                let cand: Vec<f64> = plan
                    .iter()
                    .zip(&step)
                    .map(|(u, d)| (u + alpha * d).clamp(-umax, umax))
                    .collect();
                let c = self.cost(x0, &cand);
                if c < cost {
                    plan = cand;
                    cost = c;
                    improved = true;
                    self.trust = if alpha == 1.0 {
                        (self.trust * 2.0).min(self.config.trust_radius)
                    } else {
                        self.trust
                    };
                    break;
                }
            }
            if improved {
                accepted += 1;
            } else {
                self.trust = (self.trust * 0.5).max(1e-3 * self.config.trust_radius);
                break;
            }
        }
        self.plan = plan.clone();
        let ro = self.rollout(x0, &plan, false);
        let predicted = (1..=h)
            .flat_map(|k| {
                ro.states[k * self.config.substeps * 4..k * self.config.substeps * 4 + 4].to_vec()
            })
            .collect();
        StepReport {
            control: plan[..m].to_vec(),
            plan,
            predicted,
            solve_seconds: start.elapsed().as_secs_f64(),
            iterations,
            fell_back: failed,
            cost,
        }
    }

    /// The Gauss-Newton QP in the input change `d`; `None` when Clarabel does not solve it.
    fn solve_qp(
        &self,
        ro: &Rollout,
        plan: &[f64],
        r: &[f64],
        jac: &[f64],
        umax: f64,
        budget: Duration,
    ) -> Option<Vec<f64>> {
        let nv = plan.len();
        let rows = r.len();
        // P = G'G (upper triangle, column-major for CSC) plus a tiny ridge, q = G'r.
        let mut gtg = vec![0.0; nv * nv];
        let mut gtr = vec![0.0; nv];
        for i in 0..rows {
            let g = &jac[i * nv..(i + 1) * nv];
            let ri = r[i];
            for a in 0..nv {
                let ga = g[a];
                if ga == 0.0 {
                    continue;
                }
                gtr[a] += ga * ri;
                for b in a..nv {
                    gtg[a * nv + b] += ga * g[b];
                }
            }
        }
        let mut colptr = Vec::with_capacity(nv + 1);
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        colptr.push(0);
        for col in 0..nv {
            for row in 0..=col {
                let v = gtg[row * nv + col] + if row == col { 1e-9 } else { 0.0 };
                rowval.push(row);
                nzval.push(v);
            }
            colptr.push(rowval.len());
        }
        let p = CscMatrix::new(nv, nv, colptr, rowval, nzval);

        // Constraints A d <= b (Clarabel: A d + s = b, s in the nonnegative cone). Rows: the
        // box (input bounds intersected with the trust region), then one row per obstacle and
        // knot end that the plan comes near.
        let mut trip_i = Vec::new();
        let mut trip_j = Vec::new();
        let mut trip_v = Vec::new();
        let mut b = Vec::new();
        for (v, &u) in plan.iter().enumerate() {
            trip_i.push(b.len());
            trip_j.push(v);
            trip_v.push(1.0);
            b.push((umax - u).min(self.trust).max(0.0));
            trip_i.push(b.len());
            trip_j.push(v);
            trip_v.push(-1.0);
            b.push((umax + u).min(self.trust).max(0.0));
        }
        let comps = self.model.task_components();
        for k in 1..=self.config.horizon {
            let t = k * self.config.substeps;
            let x = &ro.states[t * 4..t * 4 + 4];
            let s = &ro.sens[(t - 1) * 4 * nv..t * 4 * nv];
            for o in &self.config.obstacles {
                let (dx, dy) = (x[comps[0]] - o.center[0], x[comps[1]] - o.center[1]);
                let d = dx.hypot(dy);
                if d > 3.0 * o.radius || d == 0.0 {
                    continue;
                }
                let (nx, ny) = (dx / d, dy / d);
                // n'(p + S_p d - o) >= radius  <=>  -n' S_p d <= n'(p - o) - radius
                let row = b.len();
                for v in 0..nv {
                    let coef = -(nx * s[comps[0] * nv + v] + ny * s[comps[1] * nv + v]);
                    if coef != 0.0 {
                        trip_i.push(row);
                        trip_j.push(v);
                        trip_v.push(coef);
                    }
                }
                b.push(d - o.radius);
            }
        }
        let a = CscMatrix::new_from_triplets(b.len(), nv, trip_i, trip_j, trip_v);
        let cones = [SupportedConeT::NonnegativeConeT(b.len())];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(60)
            .time_limit(budget.as_secs_f64())
            .build()
            .ok()?;
        let mut solver = DefaultSolver::new(&p, &gtr, &a, &b, &cones, settings).ok()?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Some(solver.solution.x.clone()),
            _ => None,
        }
    }
}

/// A closed-loop run: every model step's time, state and input, and every control step's
/// planning report.
#[derive(Debug, Clone, Default)]
pub struct ClosedLoop {
    pub times: Vec<f64>,
    /// `len x 4`.
    pub states: Vec<f64>,
    /// `len x m`: the input applied from each time to the next (the last row repeats).
    pub controls: Vec<f64>,
    pub solve_seconds: Vec<f64>,
    pub fallbacks: usize,
}

/// Runs the planner against its own model for `steps` control steps from `x0`, calling
/// `on_step` after each (the CLI's progress bar, the gRPC stream); `on_step` returning false
/// stops the run there.
pub fn run_closed_loop(
    planner: &mut Planner,
    x0: &[f64],
    steps: usize,
    mut on_step: impl FnMut(usize, &StepReport, &[f64]) -> bool,
) -> Result<ClosedLoop> {
    if steps == 0 {
        return Err(Error::invalid("steps", 0, "must be at least 1"));
    }
    if x0.len() != planner.model().state_dim() || x0.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "initial_state",
            format!("{x0:?}"),
            &format!("need {} finite values", planner.model().state_dim()),
        ));
    }
    let model = planner.model().clone();
    let m = model.input_dim();
    let dt = model.dt();
    let sub = planner.config().substeps;
    let mut out = ClosedLoop::default();
    let mut x = x0.to_vec();
    let mut t = 0.0;
    planner.observe(t, &x);
    out.times.push(t);
    out.states.extend_from_slice(&x);
    let mut next = vec![0.0; 4];
    for step in 0..steps {
        let report = planner.plan(&x);
        out.solve_seconds.push(report.solve_seconds);
        out.fallbacks += usize::from(report.fell_back);
        for _ in 0..sub {
            model.step(&x, &report.control, &mut next, None);
            x.copy_from_slice(&next);
            t += dt;
            planner.observe(t, &x);
            out.controls.extend_from_slice(&report.control);
            out.times.push(t);
            out.states.extend_from_slice(&x);
        }
        if !on_step(step, &report, &x) {
            break;
        }
    }
    let tail = out.controls[out.controls.len() - m..].to_vec();
    out.controls.extend_from_slice(&tail);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::basis::Domain;

    fn target_definition(basis: &Basis, at: [f64; 2]) -> Vec<f64> {
        basis.evaluate(&at)
    }

    fn di_planner(obstacles: Vec<Obstacle>, budget: Duration) -> Planner {
        let model = Model::from_name("double-integrator").unwrap();
        let basis = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), 6).unwrap();
        let phi = target_definition(&basis, [0.8, 0.8]);
        let mut cfg = PlannerConfig::for_model(&model);
        cfg.obstacles = obstacles;
        cfg.time_budget = budget;
        Planner::new(model, basis, phi, cfg).unwrap()
    }

    #[test]
    fn reaches_a_concentrated_definition_around_an_obstacle() {
        let obstacle = Obstacle {
            center: [0.5, 0.5],
            radius: 0.1,
        };
        let mut p = di_planner(vec![obstacle], Duration::from_secs(5));
        let run = run_closed_loop(&mut p, &[0.2, 0.2, 0.0, 0.0], 160, |_, _, _| true).unwrap();
        let end = &run.states[run.states.len() - 4..];
        let closest = run
            .states
            .chunks(4)
            .map(|x| (x[0] - 0.8).hypot(x[1] - 0.8))
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest < 0.1,
            "came within {closest} of the target; ended at {end:?}"
        );
        let clearance = run
            .states
            .chunks(4)
            .map(|x| (x[0] - 0.5).hypot(x[1] - 0.5) - 0.1)
            .fold(f64::INFINITY, f64::min);
        assert!(clearance >= -1e-3, "entered the obstacle by {clearance}");
        assert!(
            run.controls.iter().all(|u| u.abs() <= 2.0 + 1e-9),
            "input bounds hold"
        );
        assert_eq!(run.fallbacks, 0);
    }

    /// `2 U - F(x0)`: twice the uniform density with a delta's reconstruction at `x0` taken
    /// out, negative around `x0` (a negative-only definition of one point-like negative).
    fn holed_definition(basis: &Basis, at: [f64; 2]) -> Vec<f64> {
        basis
            .uniform()
            .iter()
            .zip(basis.evaluate(&at))
            .map(|(u, f)| 2.0 * u - f)
            .collect()
    }

    fn density(basis: &Basis, phi: &[f64], x: &[f64]) -> f64 {
        basis.evaluate(x).iter().zip(phi).map(|(a, b)| a * b).sum()
    }

    #[test]
    fn the_negative_density_term_has_the_gradient_of_the_cost() {
        let model = Model::from_name("double-integrator").unwrap();
        let basis = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), 6).unwrap();
        let phi = holed_definition(&basis, [0.5, 0.5]);
        let mut cfg = PlannerConfig::for_model(&model);
        cfg.negative_density_weight = NegativeDensityWeight::Absolute(40.0);
        let mut p = Planner::new(model, basis.clone(), phi.clone(), cfg).unwrap();
        // A plan that drives from the left through the hole (the substeps are 1, so the
        // Jacobian pass samples every step, as the cost does).
        let x0 = [0.3, 0.48, 0.4, 0.05];
        let plan: Vec<f64> = (0..40).map(|i| 0.3 * ((i as f64) * 0.7).sin()).collect();
        let ro = p.rollout(&x0, &plan, false);
        let inside = ro
            .states
            .chunks(4)
            .filter(|x| density(&basis, &phi, &x[..2]) < 0.0)
            .count();
        assert!(inside >= 5, "the plan visits the hole ({inside} states)");
        let ro = p.rollout(&x0, &plan, true);
        let mut jac = Vec::new();
        let r = p.residuals(&ro, &plan, Some(&mut jac));
        let nv = plan.len();
        let with = p.cost(&x0, &plan);
        let rsq: f64 = r.iter().map(|v| v * v).sum();
        assert!((rsq - with).abs() <= 1e-9 * with, "{rsq} against {with}");
        p.wn = 0.0;
        let without = p.cost(&x0, &plan);
        assert!(
            with > without + 1e-6,
            "the term adds cost: {with} {without}"
        );
        p.wn = 40.0;
        for v in [0, 3, 11, 25] {
            let analytic: f64 = 2.0 * (0..r.len()).map(|i| jac[i * nv + v] * r[i]).sum::<f64>();
            let h = 1e-6;
            let mut up = plan.clone();
            up[v] += h;
            let mut down = plan.clone();
            down[v] -= h;
            let numeric = (p.cost(&x0, &up) - p.cost(&x0, &down)) / (2.0 * h);
            assert!(
                (analytic - numeric).abs() <= 1e-5 * (1.0 + numeric.abs()),
                "input {v}: {analytic} against {numeric}"
            );
        }
    }

    #[test]
    fn the_negative_density_term_keeps_plans_out_of_the_hole() {
        let model = Model::from_name("double-integrator").unwrap();
        let basis = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), 6).unwrap();
        let phi = holed_definition(&basis, [0.5, 0.5]);
        let time_in_hole = |w: f64| -> usize {
            let mut cfg = PlannerConfig::for_model(&model);
            cfg.negative_density_weight = NegativeDensityWeight::Absolute(w);
            cfg.time_budget = Duration::from_secs(5);
            let mut p = Planner::new(model.clone(), basis.clone(), phi.clone(), cfg).unwrap();
            let run = run_closed_loop(&mut p, &[0.1, 0.5, 0.0, 0.0], 400, |_, _, _| true).unwrap();
            run.states
                .chunks(4)
                .filter(|x| density(&basis, &phi, &x[..2]) < 0.0)
                .count()
        };
        let off = time_in_hole(0.0);
        let on = time_in_hole(100.0);
        assert!(
            on < off,
            "steps in the hole: {on} with the term, {off} without"
        );
    }

    #[test]
    fn the_rule_weighs_negative_density_only_with_negatives_and_by_scale() {
        let unit = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), 4).unwrap();
        let wide = Basis::new(Domain::boxed(&[(0.0, 3.0), (-1.0, 1.0)]).unwrap(), 4).unwrap();
        let di = Model::from_name("double-integrator").unwrap();
        let cp = Model::from_name("cart-pole").unwrap();
        let resolved = |model: &Model, basis: &Basis, cfg: PlannerConfig| -> f64 {
            Planner::new(model.clone(), basis.clone(), basis.uniform(), cfg)
                .unwrap()
                .negative_density_weight()
        };
        let posonly = PlannerConfig::for_model(&di).with_negative_density_rule(Kind::PosOnly);
        assert_eq!(resolved(&di, &unit, posonly), 0.0);
        for kind in [Kind::PosNeg, Kind::NegOnly] {
            let cfg = PlannerConfig::for_model(&di).with_negative_density_rule(kind);
            // q = 50, V = 1 m^2, T_h = 20 knots of 0.05 s.
            assert!((resolved(&di, &unit, cfg.clone()) - 50.0).abs() < 1e-12);
            // Six times the area: six times the weight, so that V <rho^2> is unchanged.
            assert!((resolved(&di, &wide, cfg.clone()) - 300.0).abs() < 1e-12);
            // Half the horizon: twice the weight (a time average over the horizon).
            let mut short = cfg.clone();
            short.horizon = 10;
            assert!((resolved(&di, &unit, short) - 100.0).abs() < 1e-12);
            let mut q = cfg;
            q.ergodic_weight = 5.0;
            assert!((resolved(&di, &unit, q) - 5.0).abs() < 1e-12);
        }
        // The cart-pole's task space, 2 pi rad x 14 rad/s, over 30 knots of 0.05 s.
        let cp_basis = Basis::new(
            Domain::new(
                vec![-std::f64::consts::PI, -7.0],
                vec![std::f64::consts::PI, 7.0],
                vec![true, false],
            )
            .unwrap(),
            4,
        )
        .unwrap();
        let w = resolved(
            &cp,
            &cp_basis,
            PlannerConfig::for_model(&cp).with_negative_density_rule(Kind::NegOnly),
        );
        let want = 50.0 * std::f64::consts::TAU * 14.0 / 1.5;
        assert!((w - want).abs() < 1e-9 * want, "{w} against {want}");
        // An explicit weight is taken as given.
        let mut abs = PlannerConfig::for_model(&di).with_negative_density_rule(Kind::PosNeg);
        abs.negative_density_weight = NegativeDensityWeight::Absolute(7.0);
        assert_eq!(resolved(&di, &wide, abs), 7.0);
        let mut bad = PlannerConfig::for_model(&di);
        bad.negative_density_weight = NegativeDensityWeight::Relative(f64::NAN);
        let e = Planner::new(di.clone(), unit.clone(), unit.uniform(), bad).unwrap_err();
        assert!(
            e.to_string().starts_with("negative_density_weight = NaN"),
            "{e}"
        );
    }

    #[test]
    fn an_exhausted_budget_falls_back_to_the_shifted_plan() {
        let mut p = di_planner(vec![], Duration::ZERO);
        let r = p.plan(&[0.2, 0.2, 0.0, 0.0]);
        assert!(r.fell_back);
        assert_eq!(r.iterations, 0);
        assert!(r.plan.iter().all(|u| *u == 0.0), "the shifted initial plan");
    }

    #[test]
    fn bad_configurations_are_refused() {
        let model = Model::from_name("cart-pole").unwrap();
        let basis = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap(), 3).unwrap();
        let phi = basis.uniform();
        let mut cfg = PlannerConfig::for_model(&model);
        cfg.horizon = 0;
        let e = Planner::new(model.clone(), basis.clone(), phi.clone(), cfg).unwrap_err();
        assert!(e.to_string().starts_with("horizon = 0"), "{e}");
        let one_d = Basis::new(Domain::boxed(&[(0.0, 1.0)]).unwrap(), 3).unwrap();
        let e = Planner::new(
            model.clone(),
            one_d.clone(),
            one_d.uniform(),
            PlannerConfig::for_model(&model),
        )
        .unwrap_err();
        assert!(e.to_string().contains("task space has 2 dimensions"), "{e}");
        let mut p = Planner::new(
            model,
            basis,
            phi,
            PlannerConfig::for_model(&Model::from_name("cart-pole").unwrap()),
        )
        .unwrap();
        let e = run_closed_loop(&mut p, &[0.0; 4], 0, |_, _, _| true).unwrap_err();
        assert!(e.to_string().starts_with("steps = 0"), "{e}");
    }
}
