//! Model predictive control of the SLIP hopper on models learned from data alone (thesis
//! section 6.3.2): NCD finds the hopper's modes in a training run, one Koopman model with
//! control is fitted per NCD mode, and a per-hop MPC chooses the next hop's foot placement
//! and leg thrust by optimising the learned models' prediction of the next apex. The
//! analytic guard and the true dynamics are used only by the plant being controlled.
//!
//! - Training data ([`simulate_excited`]): a Raibert-style controller with random per-hop
//!   perturbations of its foot placement and thrust (so every input is excited in every
//!   mode) and a changing commanded speed, with both control channels computed at every
//!   sample and held for one sample period (the plant uses the channel of its mode).
//! - Learned models ([`LearnedSlip`]): NCD on the translation-invariant state
//!   s = [ẋ_m, z_m, ż_m, x_t − x_m]; for each NCD mode, EDMD with control on a dictionary of
//!   all monomials of the scaled state up to degree 3 (35 functions, the constant
//!   included) plus the two inputs, from the consecutive sample pairs inside the mode:
//!   s_{k+1} − s_k = W [Ψ(s_k); u_k]. These are the state rows of the lifted operator; a
//!   prediction re-lifts the predicted state at every step. The mode of each predicted
//!   state comes from the NCD indicator function (the SVM), not from the guard.
//! - The MPC ([`SlipMpc`]): at each apex (ż_m crossing zero downwards) it searches the
//!   placement p (toe position relative to the mass before touchdown) and the thrust T
//!   (applied while the leg extends) of a [`HopPolicy`], predicting the hop up to the next
//!   apex with the learned models, and minimises the thesis's Q weights (50 on the speed
//!   error, 100 on the height error to 1.6 m) on the predicted apex plus a small R on T.

use dyad_kit::Error;
use nalgebra::DMatrix;

use crate::ncd::{self, Fit, Model, NcdConfig, Series};
use crate::rng::Rng;
use crate::slip::{Mode, Slip, SlipParams, SlipRun};
use crate::svm::{LinearSvm, SvmParams};

/// Number of dictionary functions: monomials of 4 variables up to degree 3.
pub const DICTIONARY: usize = 35;
/// Regressors of a per-mode model: the dictionary and the two inputs.
pub const REGRESSORS: usize = DICTIONARY + 2;

/// The translation-invariant state [ẋ_m, z_m, ż_m, x_t − x_m] of a full state.
pub fn relative_state(x: &[f64; 5]) -> [f64; 4] {
    [x[1], x[2], x[3], x[4] - x[0]]
}

/// The control law of one hop: the toe is driven to `placement` (m, relative to the mass)
/// during flight, and the leg thrusts with `thrust` (N/kg) whenever it extends. Both
/// channels are computed from the state alone, at every sample; the plant uses the one of
/// its mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HopPolicy {
    /// Toe position relative to the mass to reach before touchdown (m).
    pub placement: f64,
    /// Leg thrust while extending (N per kg).
    pub thrust: f64,
}

/// Radial velocity of the mass away from the toe (> 0 while the leg extends).
fn radial_velocity(s: &[f64; 4]) -> f64 {
    let (xd, z, zd, r) = (s[0], s[1], s[2], s[3]);
    let l = (r * r + z * z).sqrt().max(1e-6);
    (-r * xd + z * zd) / l
}

impl HopPolicy {
    /// [u_stance, u_flight] for the relative state `s`.
    pub fn control(&self, s: &[f64; 4]) -> [f64; 2] {
        let thrust = if radial_velocity(s) > 0.0 {
            self.thrust
        } else {
            0.0
        };
        // Toe velocity: follow the mass and close the placement error in ~50 ms.
        let toe = (s[0] + 20.0 * (self.placement - s[3])).clamp(-8.0, 8.0);
        [thrust, toe]
    }
}

/// A hopping run with the control applied at each sample.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlledRun {
    /// States and guard modes.
    pub run: SlipRun,
    /// [u_stance, u_flight] held from each sample to the next.
    pub controls: Vec<[f64; 2]>,
}

/// Training data: `duration_s` of hopping at `rate_hz` (a divisor of 1000; the plant
/// integrates at 1 ms and the control is held for a sample period), the commanded speed
/// stepping through `speeds`, under a Raibert-style controller whose placement and thrust are
/// perturbed at random once per hop (seeded).
pub fn simulate_excited(
    p: &SlipParams,
    speeds: &[f64],
    duration_s: f64,
    rate_hz: f64,
    seed: u64,
) -> ControlledRun {
    simulate_perturbed(p, speeds, duration_s, rate_hz, seed, 0.04, 6.0)
}

/// [`simulate_excited`] with the standard deviations of the per-hop perturbations of the
/// placement (m) and of the thrust (N/kg).
pub fn simulate_perturbed(
    p: &SlipParams,
    speeds: &[f64],
    duration_s: f64,
    rate_hz: f64,
    seed: u64,
    placement_sd: f64,
    thrust_sd: f64,
) -> ControlledRun {
    let dt = 1e-3;
    let every = (1.0 / (rate_hz * dt)).round().max(1.0) as usize;
    let steps = (duration_s / dt).round() as usize;
    let mut rng = Rng::new(seed);
    let mut s = Slip::dropped(2.0);
    let mut ch: Vec<Vec<f64>> = (0..5).map(|_| Vec::new()).collect();
    let mut modes = Vec::new();
    let mut controls = Vec::new();
    let stance_s = 1.5 * std::f64::consts::PI / p.stiffness.sqrt();
    let (mut placement, mut thrust_offset) = (0.0, 0.0);
    let mut u = [0.0, 0.0];
    let mut prev_zd = 0.0;
    for k in 0..steps {
        if k % every == 0 {
            let part = (k * speeds.len().max(1)) / steps.max(1);
            let speed = speeds.get(part).copied().unwrap_or(0.0);
            let rel = relative_state(&s.x);
            if prev_zd > 0.0 && rel[2] <= 0.0 || k == 0 {
                // Apex: the Raibert placement and energy thrust, perturbed for this hop.
                placement = (rel[0] * stance_s / 2.0 + 0.2 * (rel[0] - speed))
                    .clamp(-0.4 * p.rest_length, 0.4 * p.rest_length)
                    + placement_sd * rng.normal();
                thrust_offset = thrust_sd * rng.normal();
            }
            prev_zd = rel[2];
            let l = (rel[3] * rel[3] + rel[1] * rel[1]).sqrt();
            let spring = if l < p.rest_length {
                0.5 * p.stiffness * (p.rest_length - l).powi(2)
            } else {
                0.0
            };
            let e = 0.5 * (rel[0] * rel[0] + rel[2] * rel[2]) + p.gravity * rel[1] + spring;
            let e_des = p.gravity * 1.6 + 0.5 * speed * speed;
            let thrust = if radial_velocity(&rel) > 0.0 {
                (4.0 * (e_des - e) + thrust_offset).clamp(-30.0, 60.0)
            } else {
                0.0
            };
            let toe = HopPolicy {
                placement,
                thrust: 0.0,
            }
            .control(&rel)[1];
            u = [thrust, toe];
            for (c, v) in ch.iter_mut().zip(s.x) {
                c.push(v);
            }
            modes.push(s.mode);
            controls.push(u);
        }
        s.step(p, u, dt);
    }
    ControlledRun {
        run: SlipRun {
            series: Series {
                rate_hz,
                names: ["x_m", "xd_m", "z_m", "zd_m", "x_t"]
                    .iter()
                    .map(|n| n.to_string())
                    .collect(),
                channels: ch,
            },
            modes,
        },
        controls,
    }
}

/// Writes the monomials of `x` up to degree 3 (1, x_i, x_i x_j for i ≤ j, x_i x_j x_k for
/// i ≤ j ≤ k) into `out`.
pub fn dictionary(x: &[f64; 4], out: &mut [f64; DICTIONARY]) {
    out[0] = 1.0;
    out[1..5].copy_from_slice(x);
    let mut at = 5;
    for i in 0..4 {
        for j in i..4 {
            out[at] = x[i] * x[j];
            at += 1;
        }
    }
    for i in 0..4 {
        for j in i..4 {
            for k in j..4 {
                out[at] = x[i] * x[j] * x[k];
                at += 1;
            }
        }
    }
}

/// The hopper's dynamics learned from a run: the NCD fit's modes grouped into dynamical
/// regimes, a classifier of the regime, and one model with control per regime.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedSlip {
    /// The NCD fit's model on the relative state (its basis and scaling lift the state for
    /// the regime classifier).
    pub ncd: Model,
    /// The regime of each training sample (NCD's modes refined by the models with control,
    /// then grouped).
    pub regime: Vec<usize>,
    /// Refinement passes made.
    pub refine_iterations: usize,
    /// The indicator function of the regimes, on the NCD lift of the state.
    pub svm: LinearSvm,
    /// Per-channel mean and scale of the state for the dictionary.
    pub mean: [f64; 4],
    /// See `mean`.
    pub scale: [f64; 4],
    /// Per regime: 4 x [`REGRESSORS`] weights of s_{k+1} − s_k on [Ψ(s̃_k); u_k].
    pub weights: Vec<DMatrix<f64>>,
    /// Inlier pairs behind each regime's model.
    pub pairs: Vec<usize>,
    /// The merges made: (regime a, regime b, residual ratio), and the smallest ratio left
    /// unmerged (infinite when one regime is left).
    pub merges: Vec<(usize, usize, f64)>,
    /// See `merges`.
    pub next_ratio: f64,
    /// Sample period (s).
    pub dt: f64,
}

/// The relative series of a run (channels xd_m, z_m, zd_m, toe_rel).
pub fn relative_series(run: &SlipRun) -> Series {
    crate::slip::relative_series(run)
}

/// Two NCD modes (or groups of them) are one regime when a single model with control
/// explains their pooled pairs with a residual sum of squares at most this many times the
/// sum of their separate models' residuals.
pub const MERGE_RATIO: f64 = 2.0;

/// Most passes of the switched-regression refinement of NCD's modes.
pub const MAX_REFINE: usize = 12;

/// Normal equations of a set of pairs.
#[derive(Debug, Clone)]
struct Normal {
    g: DMatrix<f64>,
    y: DMatrix<f64>,
    dd: f64,
    count: usize,
}

impl Normal {
    fn of(regs: &[[f64; REGRESSORS]], targets: &[[f64; 4]], which: &[usize]) -> Normal {
        let mut g = DMatrix::<f64>::zeros(REGRESSORS, REGRESSORS);
        let mut y = DMatrix::<f64>::zeros(REGRESSORS, 4);
        let mut dd = 0.0;
        for &k in which {
            let (r, d) = (&regs[k], &targets[k]);
            for i in 0..REGRESSORS {
                for j in i..REGRESSORS {
                    g[(i, j)] += r[i] * r[j];
                }
                for c in 0..4 {
                    y[(i, c)] += r[i] * d[c];
                }
            }
            dd += d.iter().map(|v| v * v).sum::<f64>();
        }
        for i in 0..REGRESSORS {
            for j in 0..i {
                g[(i, j)] = g[(j, i)];
            }
        }
        Normal {
            g,
            y,
            dd,
            count: which.len(),
        }
    }

    fn add(&self, o: &Normal) -> Normal {
        Normal {
            g: &self.g + &o.g,
            y: &self.y + &o.y,
            dd: self.dd + o.dd,
            count: self.count + o.count,
        }
    }

    /// Ridge solution (REGRESSORS x 4) and its residual sum of squares.
    fn solve(&self) -> Option<(DMatrix<f64>, f64)> {
        let ridge = 1e-8 * self.g.trace() / REGRESSORS as f64 + 1e-12;
        let reg = &self.g + DMatrix::identity(REGRESSORS, REGRESSORS) * ridge;
        let w = reg.cholesky()?.solve(&self.y);
        // RSS = Σ|d|² − 2 tr(Wᵀ Y) + tr(Wᵀ G W).
        let rss = self.dd - 2.0 * w.dot(&self.y) + (&self.g * &w).dot(&w);
        Some((w, rss.max(0.0)))
    }
}

/// Least squares with trimming: two refits without the pairs whose residual exceeds three
/// standard deviations (pairs that straddle a mode change the labels missed).
fn trimmed(regs: &[[f64; REGRESSORS]], targets: &[[f64; 4]], pairs: &[usize]) -> Vec<usize> {
    let mut inliers = pairs.to_vec();
    for _ in 0..2 {
        let Some((w, rss)) = Normal::of(regs, targets, &inliers).solve() else {
            return inliers;
        };
        let var = rss / inliers.len().max(1) as f64;
        inliers = pairs
            .iter()
            .copied()
            .filter(|&k| {
                let e: f64 = (0..4)
                    .map(|c| {
                        let p: f64 = (0..REGRESSORS).map(|i| w[(i, c)] * regs[k][i]).sum();
                        (targets[k][c] - p).powi(2)
                    })
                    .sum();
                e <= 9.0 * var
            })
            .collect();
    }
    inliers
}

impl LearnedSlip {
    /// NCD with `config` on the run's relative state, then the regimes and their models.
    pub fn learn(data: &ControlledRun, config: &NcdConfig) -> Result<(LearnedSlip, Fit), Error> {
        let series = relative_series(&data.run);
        let fit = ncd::fit(&series, config)?;
        let n = series.len();
        if n < 3 || data.controls.len() != n {
            return Err(Error::invalid(
                "controls",
                data.controls.len(),
                &format!("one control per sample of the {n} samples is needed"),
            ));
        }
        let states: Vec<[f64; 4]> = (0..n)
            .map(|i| std::array::from_fn(|c| series.channels[c][i]))
            .collect();
        let mut mean = [0.0; 4];
        let mut scale = [0.0; 4];
        for c in 0..4 {
            let m = series.channels[c].iter().sum::<f64>() / n as f64;
            let v = series.channels[c]
                .iter()
                .map(|x| (x - m) * (x - m))
                .sum::<f64>()
                / n as f64;
            mean[c] = m;
            scale[c] = v.sqrt().max(1e-9);
        }
        // Increments scaled per channel so that every channel weighs the same in residuals.
        let mut inc_scale = [0.0; 4];
        for c in 0..4 {
            let v = (0..n - 1)
                .map(|k| (states[k + 1][c] - states[k][c]).powi(2))
                .sum::<f64>()
                / (n - 1) as f64;
            inc_scale[c] = v.sqrt().max(1e-12);
        }
        let regs: Vec<[f64; REGRESSORS]> = (0..n - 1)
            .map(|k| {
                let x: [f64; 4] = std::array::from_fn(|c| (states[k][c] - mean[c]) / scale[c]);
                let mut psi = [0.0; DICTIONARY];
                dictionary(&x, &mut psi);
                let mut r = [0.0; REGRESSORS];
                r[..DICTIONARY].copy_from_slice(&psi);
                r[DICTIONARY] = data.controls[k][0];
                r[DICTIONARY + 1] = data.controls[k][1];
                r
            })
            .collect();
        let targets: Vec<[f64; 4]> = (0..n - 1)
            .map(|k| std::array::from_fn(|c| (states[k + 1][c] - states[k][c]) / inc_scale[c]))
            .collect();
        // Refinement of NCD's sample modes by the models with control (switched
        // regression): fit one model per label, give each pair the label whose model
        // predicts it best, filter the labels for the minimum dwell, repeat.
        let count = fit.mode_count;
        let mut labels: Vec<usize> = fit.modes[..n - 1].to_vec();
        let residual = |w: &DMatrix<f64>, k: usize| -> f64 {
            (0..4)
                .map(|c| {
                    let p: f64 = (0..REGRESSORS).map(|i| w[(i, c)] * regs[k][i]).sum();
                    (targets[k][c] - p).powi(2)
                })
                .sum()
        };
        let mut refine_iterations = 0;
        for _ in 0..MAX_REFINE {
            let mut models: Vec<Option<DMatrix<f64>>> = vec![None; count];
            for (l, slot) in models.iter_mut().enumerate() {
                let pairs: Vec<usize> = (0..n - 1).filter(|&k| labels[k] == l).collect();
                if pairs.len() >= 4 * REGRESSORS {
                    let inl = trimmed(&regs, &targets, &pairs);
                    *slot = Normal::of(&regs, &targets, &inl).solve().map(|(w, _)| w);
                }
            }
            let mut next: Vec<usize> = (0..n - 1)
                .map(|k| {
                    models
                        .iter()
                        .enumerate()
                        .filter_map(|(l, w)| Some((l, residual(w.as_ref()?, k))))
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .map_or(labels[k], |(l, _)| l)
                })
                .collect();
            ncd::dwell_filter(&mut next, fit.resolved.min_dwell);
            refine_iterations += 1;
            if next == labels {
                break;
            }
            labels = next;
        }
        // Groups of labels, merged greedily while one model explains a pair of groups about
        // as well as two.
        let mut groups: Vec<(Vec<usize>, Vec<usize>, Normal, f64)> = Vec::new();
        for l in 0..count {
            let pairs: Vec<usize> = (0..n - 1).filter(|&k| labels[k] == l).collect();
            if pairs.len() < 4 * REGRESSORS {
                continue;
            }
            let inl = trimmed(&regs, &targets, &pairs);
            let ne = Normal::of(&regs, &targets, &inl);
            let rss = ne.solve().map_or(f64::INFINITY, |(_, r)| r);
            groups.push((vec![l], pairs, ne, rss));
        }
        if groups.is_empty() {
            return Err(Error::FailedPrecondition(
                "no NCD mode lasts long enough to fit a model with control".into(),
            ));
        }
        let mut merges = Vec::new();
        let mut next_ratio = f64::INFINITY;
        while groups.len() > 1 {
            let mut best = (f64::INFINITY, 0, 0);
            for i in 0..groups.len() {
                for j in i + 1..groups.len() {
                    let merged = groups[i].2.add(&groups[j].2);
                    if let Some((_, rss)) = merged.solve() {
                        let ratio = rss / (groups[i].3 + groups[j].3).max(1e-300);
                        if ratio < best.0 {
                            best = (ratio, i, j);
                        }
                    }
                }
            }
            let (ratio, i, j) = best;
            if ratio > MERGE_RATIO {
                next_ratio = ratio;
                break;
            }
            let (mj, pj, _, _) = groups.remove(j);
            let (mut mi, mut pi, _, _) = groups.remove(i);
            merges.push((mi[0], mj[0], ratio));
            mi.extend(mj);
            pi.extend(pj);
            let inl = trimmed(&regs, &targets, &pi);
            let ne = Normal::of(&regs, &targets, &inl);
            let rss = ne.solve().map_or(f64::INFINITY, |(_, r)| r);
            groups.insert(i, (mi, pi, ne, rss));
        }
        let solved: Vec<DMatrix<f64>> = groups
            .iter()
            .map(|(_, _, ne, _)| {
                ne.solve()
                    .map(|(w, _)| w)
                    .unwrap_or_else(|| DMatrix::zeros(REGRESSORS, 4))
            })
            .collect();
        // Each sample's regime: its label's group, or (a label too short for a model) the
        // group whose model predicts its pair best.
        let mut group_of_label = vec![usize::MAX; count];
        for (g, (ls, ..)) in groups.iter().enumerate() {
            for &l in ls {
                group_of_label[l] = g;
            }
        }
        let mut regime: Vec<usize> = (0..n - 1)
            .map(|k| {
                let g = group_of_label[labels[k]];
                if g != usize::MAX {
                    g
                } else {
                    (0..solved.len())
                        .min_by(|&a, &b| {
                            residual(&solved[a], k).total_cmp(&residual(&solved[b], k))
                        })
                        .unwrap_or(0)
                }
            })
            .collect();
        regime.push(*regime.last().unwrap_or(&0));
        // Weights back in unscaled increments (4 x REGRESSORS).
        let weights: Vec<DMatrix<f64>> = solved
            .iter()
            .map(|w| DMatrix::from_fn(4, REGRESSORS, |c, i| w[(i, c)] * inc_scale[c]))
            .collect();
        let pairs = groups.iter().map(|g| g.2.count).collect();
        // The regimes' indicator function on the NCD lift of the state.
        let nb = fit.model.basis.len(4);
        let lift = |s: &[f64; 4]| -> Vec<f64> {
            let mut x = *s;
            fit.model.scaler.apply(&mut x);
            let mut psi = vec![0.0; nb];
            fit.model.basis.lift_into(&x, &mut psi);
            psi[1..].to_vec()
        };
        let xs: Vec<Vec<f64>> = states.iter().map(lift).collect();
        let svm = LinearSvm::train(&xs, &regime, groups.len(), &SvmParams::default());
        Ok((
            LearnedSlip {
                ncd: fit.model.clone(),
                regime,
                refine_iterations,
                svm,
                mean,
                scale,
                weights,
                pairs,
                merges,
                next_ratio,
                dt: 1.0 / series.rate_hz,
            },
            fit,
        ))
    }

    /// The regime of each sample of `series` (relative state), as the model sees it.
    pub fn regimes(&self, series: &Series) -> Vec<usize> {
        (0..series.len())
            .map(|i| self.mode(&std::array::from_fn(|c| series.channels[c][i])))
            .collect()
    }

    /// The learned regime of `s` (the regimes' indicator function, no dwell filter).
    pub fn mode(&self, s: &[f64; 4]) -> usize {
        let mut x: [f64; 4] = *s;
        self.ncd.scaler.apply(&mut x);
        let mut psi = vec![0.0; self.ncd.basis.len(4)];
        self.ncd.basis.lift_into(&x, &mut psi);
        self.svm.predict(&psi[1..])
    }

    /// One predicted sample period from `s` under `u`.
    pub fn step(&self, s: &[f64; 4], u: [f64; 2]) -> [f64; 4] {
        let w = &self.weights[self.mode(s).min(self.weights.len() - 1)];
        let x: [f64; 4] = std::array::from_fn(|c| (s[c] - self.mean[c]) / self.scale[c]);
        let mut psi = [0.0; DICTIONARY];
        dictionary(&x, &mut psi);
        std::array::from_fn(|c| {
            let mut d = w[(c, DICTIONARY)] * u[0] + w[(c, DICTIONARY + 1)] * u[1];
            for (j, v) in psi.iter().enumerate() {
                d += w[(c, j)] * v;
            }
            s[c] + d
        })
    }

    /// The predicted next apex from the apex state `s0` under `policy`: the state there and
    /// the time to it, or `None` if the prediction falls (z below 0.3 m) or finds no apex
    /// within 2 s.
    pub fn predict_hop(&self, s0: &[f64; 4], policy: &HopPolicy) -> Option<([f64; 4], f64)> {
        let mut s = *s0;
        let mut rose = false;
        let max = (2.0 / self.dt) as usize;
        for k in 1..=max {
            let next = self.step(&s, policy.control(&s));
            if !next.iter().all(|v| v.is_finite()) || next[1] < 0.3 {
                return None;
            }
            if next[2] > 0.0 {
                rose = true;
            } else if rose {
                return Some((next, k as f64 * self.dt));
            }
            s = next;
        }
        None
    }
}

/// How well a learned model predicts whole hops of a recorded run: from each apex of the
/// run, the model is rolled forward under the recorded controls up to its own next apex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HopPrediction {
    /// Hops compared.
    pub hops: usize,
    /// Hops whose prediction fell or found no apex.
    pub failed: usize,
    /// Mean absolute error of the predicted apex speed (m/s).
    pub speed_error: f64,
    /// Mean absolute error of the predicted apex height (m).
    pub height_error: f64,
}

impl LearnedSlip {
    /// Compares the model's hop predictions with the run (see [`HopPrediction`]).
    pub fn hop_prediction(&self, data: &ControlledRun) -> HopPrediction {
        let series = relative_series(&data.run);
        let n = series.len();
        let state = |k: usize| -> [f64; 4] { std::array::from_fn(|c| series.channels[c][k]) };
        let apexes: Vec<usize> = (1..n)
            .filter(|&k| series.channels[2][k - 1] > 0.0 && series.channels[2][k] <= 0.0)
            .collect();
        let (mut hops, mut failed, mut se, mut he) = (0, 0, 0.0, 0.0);
        for w in apexes.windows(2) {
            let (a, b) = (w[0], w[1]);
            hops += 1;
            let mut s = state(a);
            let mut rose = false;
            let mut done = None;
            for k in a..(a + 2 * (b - a)).min(n) {
                let next = self.step(&s, data.controls[k]);
                if !next.iter().all(|v| v.is_finite()) || next[1] < 0.3 {
                    break;
                }
                if next[2] > 0.0 {
                    rose = true;
                } else if rose {
                    done = Some(next);
                    break;
                }
                s = next;
            }
            match done {
                Some(p) => {
                    let t = state(b);
                    se += (p[0] - t[0]).abs();
                    he += (p[1] - t[1]).abs();
                }
                None => failed += 1,
            }
        }
        let ok = (hops - failed).max(1) as f64;
        HopPrediction {
            hops,
            failed,
            speed_error: se / ok,
            height_error: he / ok,
        }
    }
}

/// The per-hop MPC on learned models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipMpc {
    /// Commanded forward speed (m/s).
    pub speed: f64,
    /// Commanded apex height (m).
    pub apex_z: f64,
    /// Weight on the squared speed error at the predicted apex (thesis Q: 50).
    pub q_speed: f64,
    /// Weight on the squared height error at the predicted apex (thesis Q: 100).
    pub q_height: f64,
    /// Weight on the squared thrust (per (N/kg)²).
    pub r_thrust: f64,
    /// Placement search range, ± (m).
    pub max_placement: f64,
    /// Thrust search range, [−max, max] (N/kg; a negative thrust pulls the leg in while it
    /// extends, which takes energy out: the spring alone conserves it).
    pub max_thrust: f64,
}

impl Default for SlipMpc {
    fn default() -> Self {
        SlipMpc {
            speed: 0.4,
            apex_z: 1.6,
            q_speed: 50.0,
            q_height: 100.0,
            r_thrust: 1e-5,
            max_placement: 0.25,
            max_thrust: 30.0,
        }
    }
}

impl SlipMpc {
    /// The predicted cost of `policy` from the apex state `s0`.
    pub fn cost(&self, model: &LearnedSlip, s0: &[f64; 4], policy: &HopPolicy) -> f64 {
        match model.predict_hop(s0, policy) {
            Some((s, _)) => {
                self.q_speed * (s[0] - self.speed).powi(2)
                    + self.q_height * (s[1] - self.apex_z).powi(2)
                    + self.r_thrust * policy.thrust * policy.thrust
            }
            None => f64::INFINITY,
        }
    }

    /// The policy for the hop starting at apex state `s0`: a 9 x 9 grid over placement and
    /// thrust, then a pattern search that halves its step four times.
    pub fn plan(&self, model: &LearnedSlip, s0: &[f64; 4]) -> HopPolicy {
        let mut best = HopPolicy {
            placement: 0.0,
            thrust: 0.0,
        };
        let mut best_cost = f64::INFINITY;
        let steps = 8;
        for i in 0..=steps {
            for j in 0..=steps {
                let cand = HopPolicy {
                    placement: -self.max_placement
                        + 2.0 * self.max_placement * i as f64 / steps as f64,
                    thrust: -self.max_thrust + 2.0 * self.max_thrust * j as f64 / steps as f64,
                };
                let c = self.cost(model, s0, &cand);
                if c < best_cost {
                    best_cost = c;
                    best = cand;
                }
            }
        }
        let (mut dp, mut dt) = (
            self.max_placement / steps as f64,
            self.max_thrust / steps as f64,
        );
        for _ in 0..4 {
            loop {
                let mut improved = false;
                for (a, b) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
                    let cand = HopPolicy {
                        placement: (best.placement + a * dp)
                            .clamp(-self.max_placement, self.max_placement),
                        thrust: (best.thrust + b * dt).clamp(-self.max_thrust, self.max_thrust),
                    };
                    let c = self.cost(model, s0, &cand);
                    if c < best_cost {
                        best_cost = c;
                        best = cand;
                        improved = true;
                    }
                }
                if !improved {
                    break;
                }
            }
            dp /= 2.0;
            dt /= 2.0;
        }
        best
    }
}

/// What a closed-loop MPC run did.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcRun {
    /// Time (s), forward position (m), forward speed (m/s) and height (m) at each apex of
    /// the plant, the start included.
    pub apexes: Vec<[f64; 4]>,
    /// Whether the hopper stayed up (mass above 0.5 m throughout).
    pub upright: bool,
    /// The plant's states at each control sample (for plots).
    pub states: Vec<[f64; 5]>,
    /// The plant's guard mode at each control sample.
    pub modes: Vec<Mode>,
    /// Each hop's plan and the learned models' prediction of its apex (speed, height).
    pub plans: Vec<(HopPolicy, Option<[f64; 2]>)>,
}

impl MpcRun {
    /// Mean forward speed from apex `from` to apex `to` (indices into `apexes`).
    pub fn mean_speed(&self, from: usize, to: usize) -> Option<f64> {
        let (a, b) = (self.apexes.get(from)?, self.apexes.get(to)?);
        (b[0] > a[0]).then(|| (b[1] - a[1]) / (b[0] - a[0]))
    }
}

/// Runs the true hopper (RK4 at 1 ms, analytic guard) for `hops` apexes or `max_s` seconds,
/// from rest at `z0` m, with the MPC planning at every apex on the learned model and the
/// control held for the model's sample period.
pub fn run_mpc(
    p: &SlipParams,
    model: &LearnedSlip,
    mpc: &SlipMpc,
    z0: f64,
    hops: usize,
    max_s: f64,
) -> MpcRun {
    let dt = 1e-3;
    let every = (model.dt / dt).round().max(1.0) as usize;
    let mut s = Slip::dropped(z0);
    let mut apexes = vec![[0.0, s.x[0], s.x[1], s.x[2]]];
    let mut plans = Vec::new();
    let mut plan = |rel: &[f64; 4]| -> HopPolicy {
        let pol = mpc.plan(model, rel);
        let pred = model.predict_hop(rel, &pol).map(|(a, _)| [a[0], a[1]]);
        plans.push((pol, pred));
        pol
    };
    let mut policy = plan(&relative_state(&s.x));
    let mut u = [0.0, 0.0];
    let mut prev_zd = 0.0;
    let mut upright = true;
    let (mut states, mut modes) = (Vec::new(), Vec::new());
    let steps = (max_s / dt) as usize;
    for k in 0..steps {
        if k % every == 0 {
            let rel = relative_state(&s.x);
            if k > 0 && prev_zd > 0.0 && rel[2] <= 0.0 {
                apexes.push([k as f64 * dt, s.x[0], s.x[1], s.x[2]]);
                if apexes.len() > hops {
                    break;
                }
                policy = plan(&rel);
            }
            prev_zd = rel[2];
            u = policy.control(&rel);
            states.push(s.x);
            modes.push(s.mode);
        }
        s.step(p, u, dt);
        if s.x[2] < 0.5 || !s.x.iter().all(|v| v.is_finite()) {
            upright = false;
            break;
        }
    }
    MpcRun {
        apexes,
        upright,
        states,
        modes,
        plans,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dictionary_has_every_monomial_once() {
        let mut out = [0.0; DICTIONARY];
        dictionary(&[2.0, 3.0, 5.0, 7.0], &mut out);
        // Distinct primes: every monomial of degree <= 3 is a distinct product.
        let mut v: Vec<i64> = out.iter().map(|x| *x as i64).collect();
        v.sort_unstable();
        v.dedup();
        assert_eq!(v.len(), DICTIONARY);
        assert!(out.contains(&(2.0 * 5.0 * 7.0)) && out.contains(&49.0) && out.contains(&343.0));
    }

    #[test]
    fn policy_thrusts_only_while_extending_and_tracks_the_placement() {
        let pol = HopPolicy {
            placement: 0.1,
            thrust: 20.0,
        };
        // Mass rising straight above the toe: extending.
        assert_eq!(pol.control(&[0.0, 1.3, 0.5, 0.0])[0], 20.0);
        assert_eq!(pol.control(&[0.0, 1.3, -0.5, 0.0])[0], 0.0);
        // Toe behind its target: it moves forward faster than the mass.
        let u = pol.control(&[0.4, 1.6, 0.0, 0.0]);
        assert!((u[1] - (0.4 + 2.0)).abs() < 1e-12);
    }
}
