//! The ball-in-bowl task (thesis chapters 2 and 3; SPEC §1): a ball rolling in a virtual bowl
//! that moves with the robot's end-effector, with a resonant frequency set by the bowl's size.
//!
//! The ball is two decoupled planar pendulums (x and y) of length `h`, without damping
//! (thesis ch. 2, methods: "there is no damping or friction in the simulated ball-in-bowl system"):
//!
//! `theta_dd = -(g/h) sin(theta) - (u/h) cos(theta)`,
//!
//! with `u` the bowl's acceleration on that axis (the thesis prints `sin(theta_dot)`: a typo,
//! SPEC §1). Each axis is integrated with classical RK4 at the physics rate, holding `u`
//! constant over the step (the robot's acceleration is piecewise constant in its integrator).
//!
//! This module holds the task engine ([`BallInBowl`]): it owns the robot, the ball and the
//! targets, takes the participant's force each physics step and knows nothing about where
//! that force comes from (SPEC §1: simulated participant, replay, or a device in the loop).

use serde::Serialize;

use crate::rng::{Rng, Stream};
use crate::robot::{Robot, RobotParams, X, Y, Z};
use crate::workspace::Workspace;

/// Standard gravity used by the lab's task, m/s^2 (SPEC §1).
pub const GRAVITY_M_PER_S2: f64 = 9.81;

/// Pendulum length `h` in m that gives resonance `f0` in Hz: `f0 = sqrt(g/h) / (2 pi)`.
pub fn length_for_resonance(resonance_hz: f64) -> f64 {
    let w0 = std::f64::consts::TAU * resonance_hz;
    GRAVITY_M_PER_S2 / (w0 * w0)
}

/// Small-angle resonance in Hz of a pendulum of length `h` m (SPEC §1).
pub fn resonance_for_length(length_m: f64) -> f64 {
    (GRAVITY_M_PER_S2 / length_m).sqrt() / std::f64::consts::TAU
}

/// Every constant of the task, recorded in `config_json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BallParams {
    /// Resonant frequency of the bowl in Hz (the trial condition).
    pub resonance_hz: f64,
    /// Pendulum length h = g / (2 pi f0)^2 in m (0.995, 0.249, 0.111, 0.04 m for the study's
    /// 0.5, 1, 1.5, 2.5 Hz; thesis ch. 2, methods).
    pub length_m: f64,
    /// Gravity in m/s^2.
    pub gravity_m_per_s2: f64,
    /// Ball mass in kg. It scales the energy only (the dynamics do not depend on it); 1 kg
    /// makes `ball_energy` read directly as J per kg.
    pub mass_kg: f64,
    /// The ball is green (safe) below the energy of rising to this fraction of the bowl's
    /// height h: 0.3 (SPEC §1; the thesis text says one third).
    pub green_height_fraction: f64,
    /// Total tilt of a kick in rad: pi / 3.5 (SPEC §1), split between the axes.
    pub kick_tilt_rad: f64,
    /// Magnitude of the rendered haptic force in N: constant 0.5 N (thesis ch. 2, methods).
    pub haptic_force_n: f64,
    /// Targets visible at once: 5 (SPEC §1; the lab's code used 3).
    pub visible_targets: usize,
    /// A target is collected when the bowl centre is within this distance, m.
    pub target_radius_m: f64,
    /// A new target is not placed closer than this to the bowl, m, so a collection never
    /// triggers another one in place; after `target_placement_tries` tries the last draw is kept.
    pub target_min_distance_m: f64,
    /// Bound on the rejection sampling above.
    pub target_placement_tries: u32,
}

impl BallParams {
    /// The task's constants for a bowl with resonance `resonance_hz`.
    pub fn for_resonance(resonance_hz: f64) -> Self {
        BallParams {
            resonance_hz,
            length_m: length_for_resonance(resonance_hz),
            gravity_m_per_s2: GRAVITY_M_PER_S2,
            mass_kg: 1.0,
            green_height_fraction: 0.3,
            kick_tilt_rad: std::f64::consts::PI / 3.5,
            haptic_force_n: 0.5,
            visible_targets: 5,
            target_radius_m: 0.02,
            target_min_distance_m: 0.05,
            target_placement_tries: 32,
        }
    }

    /// Energy in J below which the ball is green: `m g (fraction h)`.
    pub fn green_energy_j(&self) -> f64 {
        self.mass_kg * self.gravity_m_per_s2 * self.green_height_fraction * self.length_m
    }
}

/// Time derivative of one axis's pendulum state (theta, omega) under bowl acceleration `u`.
fn pendulum_rate(theta: f64, omega: f64, u: f64, g: f64, h: f64) -> (f64, f64) {
    // Without input (arm down, or ball green) the cosine term vanishes: skip its cost.
    if u == 0.0 {
        return (omega, -(g / h) * theta.sin());
    }
    (omega, -(g / h) * theta.sin() - (u / h) * theta.cos())
}

/// One classical RK4 step of one axis, `u` held constant over the step.
pub fn pendulum_rk4(theta: f64, omega: f64, u: f64, g: f64, h: f64, dt: f64) -> (f64, f64) {
    let (k1t, k1w) = pendulum_rate(theta, omega, u, g, h);
    let (k2t, k2w) = pendulum_rate(theta + 0.5 * dt * k1t, omega + 0.5 * dt * k1w, u, g, h);
    let (k3t, k3w) = pendulum_rate(theta + 0.5 * dt * k2t, omega + 0.5 * dt * k2w, u, g, h);
    let (k4t, k4w) = pendulum_rate(theta + dt * k3t, omega + dt * k3w, u, g, h);
    (
        theta + dt / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t),
        omega + dt / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w),
    )
}

/// The ball's state: tilt angles (rad) and angular velocities (rad/s) on x and y.
/// Positive theta means the ball sits on the + side of the bowl's bottom.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Ball {
    pub theta: [f64; 2],
    pub omega: [f64; 2],
}

impl Ball {
    /// At rest at the bottom of the bowl (the "still" condition's start).
    pub fn at_rest() -> Self {
        Ball::default()
    }

    /// Advances both axes by `dt` under bowl acceleration `u` (m/s^2).
    pub fn step(&mut self, u: [f64; 2], p: &BallParams, dt: f64) {
        for (axis, &u_axis) in u.iter().enumerate() {
            let (t, w) = pendulum_rk4(
                self.theta[axis],
                self.omega[axis],
                u_axis,
                p.gravity_m_per_s2,
                p.length_m,
                dt,
            );
            self.theta[axis] = t;
            self.omega[axis] = w;
        }
    }

    /// Ball energy in J (SPEC §1):
    /// `E = m g h (1 - cos tx cos ty) + 1/2 m h^2 (tx_d^2 + ty_d^2)`.
    ///
    /// Note: with both axes moving, this is not exactly the invariant of the decoupled
    /// dynamics (that is the sum of the per-axis energies, larger by
    /// `m g h (1 - cos tx)(1 - cos ty)`); it is the lab's formula, so the green rule uses it.
    pub fn energy(&self, p: &BallParams) -> f64 {
        let (m, g, h) = (p.mass_kg, p.gravity_m_per_s2, p.length_m);
        let potential = m * g * h * (1.0 - self.theta[0].cos() * self.theta[1].cos());
        let kinetic = 0.5 * m * h * h * (self.omega[0].powi(2) + self.omega[1].powi(2));
        potential + kinetic
    }

    /// Green (safe): energy below that of rising to 0.3 of the bowl's height (SPEC §1).
    pub fn green(&self, p: &BallParams) -> bool {
        self.energy(p) < p.green_energy_j()
    }

    /// Haptic force on the hand in N: the direction of the ball's normal force on the bowl,
    /// projected on the xy plane, `(sin tx, sin ty)`, rendered at a constant magnitude
    /// (thesis ch. 2, methods: "consistently rendered as a 0.5 N vector"). Zero when the ball
    /// is exactly at the bottom, where that direction is undefined.
    pub fn haptic_force(&self, magnitude_n: f64) -> [f64; 2] {
        let (sx, sy) = (self.theta[0].sin(), self.theta[1].sin());
        let norm = (sx * sx + sy * sy).sqrt();
        if norm > 0.0 {
            [magnitude_n * sx / norm, magnitude_n * sy / norm]
        } else {
            [0.0, 0.0]
        }
    }

    /// A kick (SPEC §1): total tilt `k` split between the axes by a random angle phi,
    /// `tx = k |cos phi|`, `ty = k |sin phi|` with random signs, at zero angular velocity.
    /// (A linear split `tx = a k, ty = (1 - a) k` would leave the ball green for some splits:
    /// with k = pi/3.5 the energy is 0.35-0.38 m g h for every phi, above the 0.3 threshold.)
    pub fn kicked(rng: &mut Rng, tilt_rad: f64) -> Self {
        let phi = rng.range(0.0, std::f64::consts::FRAC_PI_2);
        let tx = rng.sign() * tilt_rad * phi.cos();
        let ty = rng.sign() * tilt_rad * phi.sin();
        Ball {
            theta: [tx, ty],
            omega: [0.0, 0.0],
        }
    }
}

/// Everything the task engine needs besides the seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BallInBowlConfig {
    pub ball: BallParams,
    pub robot: RobotParams,
    /// Whether the haptic force is rendered.
    pub haptics: bool,
    /// Whether the ball moves: kicked at the start and at every collection ("moving"), or
    /// resting at the bottom for the whole trial ("still": thesis §2.2, "the ball rests at
    /// the bottom of the bowl, while the participant is asked to collect targets without
    /// needing to consider the ball's movements").
    pub ball_moving: bool,
    /// Where targets appear: the participant's calibrated reachable workspace (SPEC §1:
    /// "targets are placed only inside it").
    pub workspace: Workspace,
    /// Downward shoulder-abduction load on z in N (loading fraction times the participant's
    /// calibrated maximum abduction force); 0 means full gravity support (SPEC §1).
    pub loading_force_n: f64,
    /// Physics integration rate in Hz.
    pub physics_rate_hz: f64,
}

/// What the engine applied during one physics step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Haptic force rendered on x, y, N.
    pub haptic_force: [f64; 2],
    /// Whether a target was collected at the end of the step.
    pub collected: bool,
}

/// The ball-in-bowl task engine: robot, ball, targets and score.
#[derive(Debug, Clone)]
pub struct BallInBowl {
    cfg: BallInBowlConfig,
    dt: f64,
    robot: Robot,
    ball: Ball,
    targets: Vec<[f64; 2]>,
    score: u32,
    step_index: u64,
    rng: Rng,
    /// Whether the ball is green, kept in step with `ball` (the energy costs two cosines and
    /// is asked for several times per physics step).
    green: bool,
    /// The haptic force for the current ball state, kept in step likewise.
    haptic: [f64; 2],
    /// Assistance level in [0, 1] scaling the rendered haptic force (1: the lab's haptics
    /// on; set per period by a client or the assist-as-needed controller, [`crate::assist`]).
    assistance: f64,
}

impl BallInBowl {
    /// A new trial at t = 0: the arm rests on the table at the workspace centre (the thesis's
    /// home position, z = 0), targets are placed, and the ball is kicked if the ball moves.
    /// `cfg` is assumed validated (see `TrialSpec::validated`).
    pub fn new(cfg: BallInBowlConfig, seed: u64) -> Self {
        let mut rng = Rng::new(seed, Stream::Task);
        let robot = Robot::new(cfg.robot.clone(), [0.0, 0.0, 0.0]);
        let ball = if cfg.ball_moving {
            Ball::kicked(&mut rng, cfg.ball.kick_tilt_rad)
        } else {
            Ball::at_rest()
        };
        let mut engine = BallInBowl {
            dt: 1.0 / cfg.physics_rate_hz,
            cfg,
            robot,
            ball,
            targets: Vec::new(),
            score: 0,
            step_index: 0,
            rng,
            green: false,
            haptic: [0.0; 2],
            assistance: 1.0,
        };
        engine.green = engine.ball.green(&engine.cfg.ball);
        engine.haptic = engine.rendered_haptic_force();
        for _ in 0..engine.cfg.ball.visible_targets {
            let t = engine.place_target();
            engine.targets.push(t);
        }
        engine
    }

    pub fn config(&self) -> &BallInBowlConfig {
        &self.cfg
    }

    /// Physics step in s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Time of the current state in s (computed from the step count, so it does not drift).
    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.dt
    }

    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    pub fn ball(&self) -> &Ball {
        &self.ball
    }

    pub fn targets(&self) -> &[[f64; 2]] {
        &self.targets
    }

    pub fn score(&self) -> u32 {
        self.score
    }

    pub fn lifted(&self) -> bool {
        self.robot.lifted()
    }

    pub fn green(&self) -> bool {
        self.green
    }

    pub fn energy(&self) -> f64 {
        self.ball.energy(&self.cfg.ball)
    }

    /// The haptic force the task renders in the current state (zero with haptics off).
    pub fn haptic_force(&self) -> [f64; 2] {
        self.haptic
    }

    /// The assistance level scaling the haptic force.
    pub fn assistance(&self) -> f64 {
        self.assistance
    }

    /// Sets the assistance level (in [0, 1], checked by the caller) from the next step on.
    pub fn set_assistance(&mut self, level: f64) {
        self.assistance = level;
        self.haptic = self.rendered_haptic_force();
    }

    fn rendered_haptic_force(&self) -> [f64; 2] {
        if self.cfg.haptics {
            self.ball
                .haptic_force(self.assistance * self.cfg.ball.haptic_force_n)
        } else {
            [0.0, 0.0]
        }
    }

    /// The visible target nearest to the bowl centre.
    pub fn nearest_target(&self) -> [f64; 2] {
        let p = self.robot.state().position;
        nearest(&self.targets, [p[X], p[Y]]).map_or([p[X], p[Y]], |(_, t)| t)
    }

    /// What the participant (simulated, replayed or real) sees of the task now.
    pub fn view(&self) -> BallView<'_> {
        BallView {
            resonance_hz: self.cfg.ball.resonance_hz,
            theta: self.ball.theta,
            omega: self.ball.omega,
            green: self.green(),
            ball_moving: self.cfg.ball_moving,
            targets: &self.targets,
            target_radius_m: self.cfg.ball.target_radius_m,
        }
    }

    /// Mutable robot, for a device that reports its own height (`Interact`'s `z`).
    pub fn robot_mut(&mut self) -> &mut Robot {
        &mut self.robot
    }

    /// Advances one physics step with the participant's force `participant_force` (N, x y z,
    /// what the load cell measures).
    pub fn step(&mut self, participant_force: [f64; 3]) -> StepReport {
        let haptic = self.haptic_force();
        // The input reaches the ball only while the arm is lifted and the ball is not green
        // (the lab's rule, SPEC §1), judged on the state at the start of the step.
        let input_on = self.lifted() && !self.green();
        let force = [
            participant_force[X] + haptic[0],
            participant_force[Y] + haptic[1],
            participant_force[Z] - self.cfg.loading_force_n,
        ];
        let a = self.robot.step(force, self.dt);
        let u = if input_on { [a[X], a[Y]] } else { [0.0, 0.0] };
        if u != [0.0, 0.0] || self.ball != Ball::at_rest() {
            self.ball.step(u, &self.cfg.ball, self.dt);
            self.green = self.ball.green(&self.cfg.ball);
            self.haptic = self.rendered_haptic_force();
        }
        self.step_index += 1;
        let collected = self.collect_if_reached();
        StepReport {
            haptic_force: haptic,
            collected,
        }
    }

    /// Collects the nearest target if the arm is lifted, the ball green and the bowl centre
    /// within the target radius (SPEC §1): score +1, the target is replaced and the ball kicked.
    fn collect_if_reached(&mut self) -> bool {
        if !(self.lifted() && self.green()) {
            return false;
        }
        let p = self.robot.state().position;
        let Some((index, target)) = nearest(&self.targets, [p[X], p[Y]]) else {
            return false;
        };
        let r = self.cfg.ball.target_radius_m;
        if (target[0] - p[X]).powi(2) + (target[1] - p[Y]).powi(2) > r * r {
            return false;
        }
        self.score += 1;
        let replacement = self.place_target();
        self.targets[index] = replacement;
        if self.cfg.ball_moving {
            self.ball = Ball::kicked(&mut self.rng, self.cfg.ball.kick_tilt_rad);
            self.green = self.ball.green(&self.cfg.ball);
            self.haptic = self.rendered_haptic_force();
        }
        true
    }

    /// A uniformly random target in the workspace, away from the bowl when possible.
    fn place_target(&mut self) -> [f64; 2] {
        let b = &self.cfg.ball;
        let p = self.robot.state().position;
        let mut candidate = [0.0, 0.0];
        for _ in 0..b.target_placement_tries.max(1) {
            candidate = self.cfg.workspace.sample(&mut self.rng);
            if (candidate[0] - p[X]).hypot(candidate[1] - p[Y]) >= b.target_min_distance_m {
                break;
            }
        }
        candidate
    }
}

/// What the participant sees of the ball-in-bowl task.
#[derive(Debug, Clone, Copy)]
pub struct BallView<'a> {
    /// The bowl's resonance in Hz (participants train on each bowl before the trials).
    pub resonance_hz: f64,
    /// Ball tilt angles in rad on x and y, and angular velocities in rad/s.
    pub theta: [f64; 2],
    pub omega: [f64; 2],
    /// Whether the ball is green (safe).
    pub green: bool,
    /// Whether the ball moves in this trial (the "moving" condition).
    pub ball_moving: bool,
    /// Visible targets, m.
    pub targets: &'a [[f64; 2]],
    /// Collection radius of a target, m.
    pub target_radius_m: f64,
}

/// Index and position of the target nearest to `p`, or `None` when there is none.
pub fn nearest(targets: &[[f64; 2]], p: [f64; 2]) -> Option<(usize, [f64; 2])> {
    let dist2 = |t: &[f64; 2]| (t[0] - p[0]).powi(2) + (t[1] - p[1]).powi(2);
    targets
        .iter()
        .enumerate()
        .min_by(|a, b| dist2(a.1).total_cmp(&dist2(b.1)))
        .map(|(i, t)| (i, *t))
}

#[cfg(test)]
mod tests {
    use dyad_proto::study::RESONANCES_HZ;

    use super::*;

    /// Frequency of free oscillation from the upward zero crossings of theta, interpolated
    /// within the step, and the largest relative energy drift, over `seconds`.
    fn free_oscillation(p: &BallParams, theta0: f64, seconds: f64, dt: f64) -> (f64, f64) {
        let mut ball = Ball {
            theta: [theta0, 0.0],
            omega: [0.0, 0.0],
        };
        let e0 = ball.energy(p);
        let mut crossings = Vec::new();
        let mut max_drift: f64 = 0.0;
        let steps = (seconds / dt).round() as u64;
        for k in 0..steps {
            let before = ball.theta[0];
            ball.step([0.0, 0.0], p, dt);
            let after = ball.theta[0];
            if before < 0.0 && after >= 0.0 {
                crossings.push((k as f64 + before / (before - after)) * dt);
            }
            max_drift = max_drift.max((ball.energy(p) - e0).abs() / e0);
        }
        let (first, last) = (crossings[0], crossings[crossings.len() - 1]);
        let periods = (crossings.len() - 1) as f64;
        (periods / (last - first), max_drift)
    }

    #[test]
    fn free_pendulum_oscillates_at_resonance_and_conserves_energy() {
        for f0 in RESONANCES_HZ {
            let p = BallParams::for_resonance(f0);
            let (f, drift) = free_oscillation(&p, 0.05, 30.0, 1e-3);
            assert!((f - f0).abs() / f0 < 0.01, "f0 {f0}: measured {f} Hz");
            assert!(drift < 1e-3, "f0 {f0}: energy drift {drift}");
        }
    }

    #[test]
    fn study_lengths_give_study_resonances() {
        // Thesis ch. 2, methods: h = 0.995, 0.249, 0.111, 0.04 m for 0.5, 1, 1.5, 2.5 Hz.
        for (h, f0) in [0.995, 0.249, 0.111, 0.04].into_iter().zip(RESONANCES_HZ) {
            assert!((resonance_for_length(h) - f0).abs() / f0 < 0.01, "h {h}");
            let mut p = BallParams::for_resonance(f0);
            p.length_m = h;
            let (f, _) = free_oscillation(&p, 0.05, 30.0, 1e-3);
            assert!(
                (f - f0).abs() / f0 < 0.01,
                "h {h}: measured {f} Hz, want {f0}"
            );
            assert!((length_for_resonance(f0) - h).abs() / h < 0.02, "h {h}");
        }
    }

    #[test]
    fn large_kick_conserves_per_axis_energy() {
        // At the kick's amplitude (pi/3.5 rad) the motion is far from linear; RK4 at 1 kHz
        // must still conserve each axis's own energy.
        let p = BallParams::for_resonance(2.5);
        let (_, drift) = free_oscillation(&p, std::f64::consts::PI / 3.5, 30.0, 1e-3);
        assert!(drift < 1e-6, "drift {drift}");
    }

    #[test]
    fn green_threshold_is_rising_to_three_tenths_of_the_bowl() {
        let p = BallParams::for_resonance(1.0);
        // Tilt whose height h (1 - cos theta) is exactly 0.3 h.
        let theta = (1.0_f64 - 0.3).acos();
        let just_below = Ball {
            theta: [theta - 1e-6, 0.0],
            omega: [0.0, 0.0],
        };
        let just_above = Ball {
            theta: [theta + 1e-6, 0.0],
            omega: [0.0, 0.0],
        };
        assert!(just_below.green(&p));
        assert!(!just_above.green(&p));
        assert!(Ball::at_rest().green(&p));
        // Kinetic energy counts too: at the bottom with 1/2 m h^2 w^2 = 0.31 m g h.
        let w = (2.0 * 0.31 * p.gravity_m_per_s2 / p.length_m).sqrt();
        assert!(
            !Ball {
                theta: [0.0, 0.0],
                omega: [0.0, w]
            }
            .green(&p)
        );
        let e = Ball {
            theta: [theta, 0.0],
            omega: [0.0, 0.0],
        }
        .energy(&p);
        assert!((e - p.green_energy_j()).abs() < 1e-12);
    }

    #[test]
    fn every_kick_starts_outside_green_with_the_full_tilt() {
        let p = BallParams::for_resonance(1.5);
        let mut rng = Rng::new(3, Stream::Task);
        let mut signs = [[false; 2]; 2];
        for _ in 0..2000 {
            let b = Ball::kicked(&mut rng, p.kick_tilt_rad);
            assert!(!b.green(&p), "{b:?}");
            assert_eq!(b.omega, [0.0, 0.0]);
            let tilt = b.theta[0].hypot(b.theta[1]);
            assert!((tilt - p.kick_tilt_rad).abs() < 1e-12);
            signs[0][usize::from(b.theta[0] > 0.0)] = true;
            signs[1][usize::from(b.theta[1] > 0.0)] = true;
        }
        assert_eq!(signs, [[true; 2]; 2], "both signs on both axes");
    }

    #[test]
    fn haptic_force_has_constant_magnitude_along_the_ball() {
        let b = Ball {
            theta: [0.3, -0.1],
            omega: [1.0, 0.0],
        };
        let f = b.haptic_force(0.5);
        assert!((f[0].hypot(f[1]) - 0.5).abs() < 1e-12);
        assert!(f[0] > 0.0 && f[1] < 0.0);
        assert_eq!(Ball::at_rest().haptic_force(0.5), [0.0, 0.0]);
    }

    #[test]
    fn moving_the_bowl_with_the_ball_velocity_removes_energy() {
        // dE/dt = -m h u cos(theta) theta_dot: u proportional to theta_dot must drain energy.
        let p = BallParams::for_resonance(1.0);
        let mut ball = Ball {
            theta: [0.6, 0.0],
            omega: [0.0, 0.0],
        };
        let e0 = ball.energy(&p);
        for _ in 0..5000 {
            let u = 0.5 * p.length_m * ball.omega[0];
            ball.step([u, 0.0], &p, 1e-3);
        }
        assert!(ball.energy(&p) < 0.2 * e0);
    }

    fn config(haptics: bool, kick: bool) -> BallInBowlConfig {
        BallInBowlConfig {
            ball: BallParams::for_resonance(1.0),
            robot: RobotParams::default(),
            haptics,
            ball_moving: kick,
            workspace: Workspace::rectangle([-0.15, 0.15], [-0.15, 0.15]),
            loading_force_n: 0.0,
            physics_rate_hz: 1000.0,
        }
    }

    #[test]
    fn input_is_ignored_while_the_arm_rests_on_the_table() {
        let mut task = BallInBowl::new(config(false, true), 1);
        let mut reference = BallInBowl::new(config(false, true), 1);
        for _ in 0..500 {
            task.step([5.0, -5.0, 0.0]);
            reference.step([0.0, 0.0, 0.0]);
        }
        assert!(!task.lifted());
        assert!(task.robot().state().position[X] > 0.01, "the bowl moved");
        assert_eq!(
            task.ball(),
            reference.ball(),
            "but the ball did not feel it"
        );
    }

    #[test]
    fn a_green_ball_on_a_target_is_collected_and_kicked() {
        let mut task = BallInBowl::new(config(false, true), 9);
        task.ball = Ball::at_rest();
        task.green = true;
        task.haptic = [0.0; 2];
        assert!(task.green());
        assert_eq!(task.targets().len(), 5);
        // Drive the robot with a stiff PD to the nearest target while lifted.
        let goal = task.nearest_target();
        for _ in 0..5000 {
            let s = *task.robot().state();
            let f = [
                400.0 * (goal[0] - s.position[X]) - 80.0 * s.velocity[X],
                400.0 * (goal[1] - s.position[Y]) - 80.0 * s.velocity[Y],
                400.0 * (0.05 - s.position[Z]) - 80.0 * s.velocity[Z],
            ];
            let before = task.targets().to_vec();
            if task.step(f).collected {
                let p = task.robot().state().position;
                let changed: Vec<usize> = (0..5)
                    .filter(|i| before[*i] != task.targets()[*i])
                    .collect();
                assert_eq!(changed.len(), 1, "exactly one target replaced");
                let old = before[changed[0]];
                assert!(
                    (old[0] - p[X]).hypot(old[1] - p[Y]) <= 0.02,
                    "within the radius"
                );
                let new = task.targets()[changed[0]];
                assert!((new[0] - p[X]).hypot(new[1] - p[Y]) >= 0.05, "placed away");
                assert!(
                    new[0].abs() <= 0.15 && new[1].abs() <= 0.15,
                    "in the workspace"
                );
                assert!(task.lifted());
                assert_eq!(task.score(), 1);
                assert!(!task.green(), "kicked");
                assert_eq!(task.ball().omega, [0.0, 0.0]);
                return;
            }
        }
        panic!("no target collected");
    }
}
