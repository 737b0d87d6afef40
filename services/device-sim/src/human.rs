//! The simulated human operator (SPEC §1, last bullets; thesis chapters 2 and 3).
//!
//! One model plays every task. Its parts, each a documented field of [`ArmParams`]:
//! - **Delays.** The ball is seen 0.2 s late (vision) or felt 0.1 s late (touch, with haptics
//!   on and the ball slow enough for haptic timing, below `haptic_bandwidth_hz`: thesis §2.3.3
//!   finds the haptic benefit fading between 1.5 and 2.5 Hz). An internal model, learned in
//!   training, predicts most of the delay away (`prediction_fraction`).
//! - **A rhythm generator with a bandwidth limit.** Periodic motion (settling the ball,
//!   hammering, the open-loop test) comes from an internal oscillator. On the ball it is
//!   phase-locked to the predicted ball phase (Adler coupling `lock_gain_per_s`); its rate is
//!   soft-limited by `rhythm_cap_hz`, `rate = d / (1 + (d / cap)^4)^(1/4)` for a desired rate
//!   d. So a task rhythm well below the cap is followed exactly, one near or above it cannot
//!   be: the lock slips and the motion runs below the task's frequency (thesis §3.5.3: the
//!   moderate-severe paretic arm "exhibit\[s\] a peak to the left of 2.5 Hz"). With no task
//!   rhythm (open loop, "as fast as possible") the oscillator runs at the cap itself: the
//!   open-loop ceiling, 3-5 Hz for able-bodied people (thesis Fig. 2.4).
//! - **Timing noise.** The oscillator's phase diffuses (`phase_diffusion_*`); vision gives a
//!   noisier phase than touch, which is how haptics sharpen the peak at resonance (thesis
//!   §2.3.3: "haptic stimuli help guide timing").
//! - **Target reaching** at a rhythm near 1 Hz (a PD with natural frequency
//!   `reach_frequency_hz`; thesis Fig. 2.4: with a still ball motion "largely centers around
//!   1 Hz").
//! - **Hammering**: feedforward ballistic strokes through the nail at the preferred rhythm
//!   (soft-capped like every rhythm).
//! - **Motor output.** Strength limits, signal-dependent noise (Harris & Wolpert 1998) and a
//!   first-order low-pass at `motor_cutoff_hz`. The task behaviour updates at
//!   [`CONTROL_RATE_HZ`]; noise, low-pass and the height hold run at the physics rate.
//!
//! Stroke (the paretic arm only) lowers the cap with severity, `impairment = 1 - UE-FMA/66`,
//! and shoulder loading lowers it further (thesis §3.5.4: loading "may be contributing to a
//! decrease in motion bandwidth"); it also adds motor noise, slows target reaching, and
//! shrinks strength and the reachable workspace. The nonparetic arm is modelled as unaffected. Individual
//! variation (open-loop ceiling, delays, noise, strength, reach) comes from
//! [`PersonTraits::drawn`], seeded per person.

use serde::Serialize;

use crate::ball_in_bowl::{BallView, GRAVITY_M_PER_S2, nearest};
use crate::nail_and_hammer::NailView;
use crate::object_hit::ObjectHitView;
use crate::open_loop::OpenLoopView;
use crate::participant::{HandForces, Observation, Participant, Scene};
use crate::rng::{Rng, Stream};
use crate::robot::{X, Y, Z};
use crate::trial::{ArmRole, Group};

/// Soft rate limit of the rhythm generator: `d / (1 + (d / cap)^4)^(1/4)` (rad/s or Hz alike).
/// Close to `d` well below the cap, tends to `cap` as `d` grows; never above either.
pub fn soft_cap(desired: f64, cap: f64) -> f64 {
    if desired <= 0.0 || cap <= 0.0 {
        return 0.0;
    }
    let r = desired / cap;
    let r2 = r * r;
    // Fourth root by two square roots: this runs twice per physics step.
    desired / (1.0 + r2 * r2).sqrt().sqrt()
}

/// What differs from person to person, independent of stroke; drawn once per person.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PersonTraits {
    /// Open-loop ceiling of an unaffected arm, Hz (thesis Fig. 2.4: 3-5 Hz; drawn 3.3-4.7).
    pub open_loop_ceiling_hz: f64,
    /// Multiplier on the feedback delays (0.9-1.1).
    pub delay_scale: f64,
    /// Multiplier on the timing noise (0.8-1.2).
    pub timing_noise_scale: f64,
    /// Hammering stroke rhythm the person prefers when the arm allows it, Hz (thesis §3.5.1:
    /// the median frequency is "around 2 Hz" for nonparetic arms; drawn 1.85-2.15).
    pub hammer_rhythm_hz: f64,
    /// Reach radius of an unaffected arm on the table, m (0.18-0.22).
    pub reach_radius_m: f64,
    /// Maximum shoulder abduction force of an unaffected arm, N (35-45).
    pub max_abduction_force_n: f64,
    /// Weight of the arm on the robot, N (20-30).
    pub arm_weight_n: f64,
}

impl PersonTraits {
    /// The population's typical person (the middle of every range): used when no person
    /// seed is given, e.g. by `RunTrial`, whose participant message carries a trial seed only.
    pub fn typical() -> Self {
        PersonTraits {
            open_loop_ceiling_hz: 4.0,
            delay_scale: 1.0,
            timing_noise_scale: 1.0,
            hammer_rhythm_hz: 2.0,
            reach_radius_m: 0.2,
            max_abduction_force_n: 40.0,
            arm_weight_n: 25.0,
        }
    }

    /// A person drawn from the population with `person_seed`.
    pub fn drawn(person_seed: u64) -> Self {
        let mut rng = Rng::new(person_seed, Stream::Person);
        PersonTraits {
            open_loop_ceiling_hz: rng.range(3.3, 4.5),
            delay_scale: rng.range(0.9, 1.1),
            timing_noise_scale: rng.range(0.8, 1.2),
            hammer_rhythm_hz: rng.range(1.85, 2.15),
            reach_radius_m: rng.range(0.18, 0.22),
            max_abduction_force_n: rng.range(35.0, 45.0),
            arm_weight_n: rng.range(20.0, 30.0),
        }
    }
}

/// Who performs the trial with which arm, under which loading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    pub group: Group,
    /// UE-FMA total 0-66; used for the paretic arm only.
    pub ue_fma: u32,
    pub arm_role: ArmRole,
    pub loading_fraction: f64,
    pub traits: PersonTraits,
}

/// Parameters of one arm of the simulated operator, derived by [`ArmParams::derive`] and
/// recorded in full in every recording's `config_json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArmParams {
    /// The person's traits the parameters were derived from.
    pub traits: PersonTraits,
    /// 0 (none) to 1: `1 - UE-FMA / 66` for a paretic arm, 0 otherwise.
    pub impairment: f64,
    /// Rate limit of the rhythm generator, Hz (see the module docs): the open-loop ceiling,
    /// lowered by `1 - 1.2 impairment^1.5` (mild stroke, impairment < 0.32, loses under
    /// 22 %) and by `1 - loading (0.05 + 1.4 impairment)`, and never below 1.15 Hz.
    pub rhythm_cap_hz: f64,
    /// First-order low-pass of the motor output, Hz: 1.5 times the rhythm cap, so it shapes
    /// but does not set the bandwidth.
    pub motor_cutoff_hz: f64,
    /// Visual delay, s (SPEC §1: about 0.2 s).
    pub visual_delay_s: f64,
    /// Haptic delay, s (SPEC §1: shorter than the visual one).
    pub haptic_delay_s: f64,
    /// Haptic timing cues are used only for ball rhythms up to this, Hz.
    pub haptic_bandwidth_hz: f64,
    /// Fraction of the feedback delay the internal model predicts away.
    pub prediction_fraction: f64,
    /// Phase diffusion of the rhythm generator with visual timing, rad^2/s per Hz of the
    /// rhythm: timing variability grows with the pace (a constant phase error per cycle).
    pub phase_diffusion_visual: f64,
    /// Phase diffusion with haptic timing, rad^2/s per Hz of the rhythm.
    pub phase_diffusion_haptic: f64,
    /// Adler coupling of the oscillator to the predicted ball phase, rad/s per rad.
    pub lock_gain_per_s: f64,
    /// Fraction of the ball's energy removed per ball cycle when locked (the linear limit of
    /// `u = k h theta_dot`, `k = this f0`).
    pub ball_damping_per_cycle: f64,
    /// How long, in ball periods, the ball must look green before the participant turns to
    /// the targets (the lab's energy formula flickers near the threshold when both axes swing).
    pub settle_dwell_cycles: f64,
    /// The participant's estimate of the robot's inertia, kg.
    pub inertia_estimate_kg: f64,
    /// Arm viscosity while settling the ball, N s/m: keeps the bowl from drifting.
    pub hold_damping_n_s_per_m: f64,
    /// Natural frequency of target reaching, Hz (SPEC §1: a rhythm near 1 Hz).
    pub reach_frequency_hz: f64,
    /// Damping ratio of target reaching.
    pub reach_damping_ratio: f64,
    /// Height the arm is held at, m, with a PD of the next two fields.
    pub lift_height_m: f64,
    pub lift_stiffness_n_per_m: f64,
    pub lift_damping_n_s_per_m: f64,
    /// Largest planar force, N (thesis ch. 2: forces rarely exceed 10 N); `1 - 0.4 impairment`.
    pub max_planar_force_n: f64,
    /// Maximum shoulder abduction force, N (what calibration measures); `1 - 0.5 impairment`.
    pub max_abduction_force_n: f64,
    /// Weight of the arm on the robot, N.
    pub arm_weight_n: f64,
    /// Reach radius on the table, m (thesis Fig. 3.4: smaller for more severe impairment);
    /// `1 - 0.5 impairment`.
    pub reach_radius_m: f64,
    /// Preferred hammering rhythm, Hz (before the soft cap).
    pub hammer_rhythm_hz: f64,
    /// Motor noise floor after the low-pass, N per axis.
    pub noise_floor_n: f64,
    /// Signal-dependent noise: standard deviation as a fraction of the command.
    pub noise_signal_fraction: f64,
}

impl ArmParams {
    /// How much of the rhythm cap stroke takes, times `impairment^1.5` (mild stroke is nearly
    /// unaffected, thesis §3.5.2). Calibrated with `examples/calibrate.rs` so the
    /// moderate-severe median percent loss is near the thesis's 0 / 10 / 40 % at 1 / 1.5 /
    /// 2.5 Hz (§3.5.3).
    const CAP_LOSS_AT_FULL_IMPAIRMENT: f64 = 1.2;
    /// Loading's cost to the cap: `loading (LOAD_BASE + LOAD_IMPAIRED impairment)`. Large for
    /// impaired arms: at 1.5 Hz the loaded paretic peak shows "a secondary peak below
    /// resonance" (thesis Fig. 3.11), which is where most of the 1.5 Hz loss comes from.
    const LOAD_BASE: f64 = 0.05;
    const LOAD_IMPAIRED: f64 = 1.4;
    /// No arm's cap falls below this: thesis §3.5.4, "at 1 Hz all stroke survivors are able
    /// to complete the task".
    const MIN_RHYTHM_CAP_HZ: f64 = 1.15;

    /// The parameters of an arm with `profile`.
    pub fn derive(profile: &Profile) -> Self {
        let t = profile.traits;
        let impairment = match (profile.group, profile.arm_role) {
            (Group::Stroke, ArmRole::Paretic) => 1.0 - f64::from(profile.ue_fma.min(66)) / 66.0,
            _ => 0.0,
        };
        let loading = profile.loading_fraction.clamp(0.0, 1.0);
        let rhythm_cap_hz = (t.open_loop_ceiling_hz
            * (1.0 - Self::CAP_LOSS_AT_FULL_IMPAIRMENT * impairment.powf(1.5))
            * (1.0 - loading * (Self::LOAD_BASE + Self::LOAD_IMPAIRED * impairment)))
            .max(Self::MIN_RHYTHM_CAP_HZ);
        ArmParams {
            traits: t,
            impairment,
            rhythm_cap_hz,
            motor_cutoff_hz: 1.5 * rhythm_cap_hz,
            visual_delay_s: 0.2 * t.delay_scale,
            haptic_delay_s: 0.1 * t.delay_scale,
            haptic_bandwidth_hz: 2.0,
            prediction_fraction: 0.8,
            phase_diffusion_visual: 8.0 * t.timing_noise_scale,
            phase_diffusion_haptic: 0.8 * t.timing_noise_scale,
            lock_gain_per_s: std::f64::consts::TAU * 1.5,
            ball_damping_per_cycle: 0.2,
            settle_dwell_cycles: 0.6,
            inertia_estimate_kg: 4.0,
            hold_damping_n_s_per_m: 15.0,
            reach_frequency_hz: 1.0 * (1.0 - 0.3 * impairment),
            reach_damping_ratio: 1.0,
            lift_height_m: 0.05,
            lift_stiffness_n_per_m: 300.0,
            lift_damping_n_s_per_m: 50.0,
            max_planar_force_n: 10.0 * (1.0 - 0.4 * impairment),
            max_abduction_force_n: t.max_abduction_force_n * (1.0 - 0.5 * impairment),
            arm_weight_n: t.arm_weight_n,
            reach_radius_m: t.reach_radius_m * (1.0 - 0.5 * impairment),
            hammer_rhythm_hz: t.hammer_rhythm_hz,
            noise_floor_n: 0.1,
            noise_signal_fraction: 0.05 * (1.0 + impairment),
        }
    }
}

/// What the participant saw of the ball at one step, kept for the feedback delay.
#[derive(Debug, Clone, Copy, Default)]
struct Percept {
    theta: [f64; 2],
    omega: [f64; 2],
    green: bool,
}

/// A fixed-capacity ring buffer: `delayed(n)` is what was pushed n steps ago (or the oldest,
/// before n steps have passed: the scene is taken as unchanged before the trial started).
#[derive(Debug, Clone)]
struct DelayLine {
    buf: Vec<Percept>,
    head: usize,
    len: usize,
}

impl DelayLine {
    fn new(max_delay_steps: usize) -> Self {
        DelayLine {
            buf: vec![Percept::default(); max_delay_steps + 1],
            head: 0,
            len: 0,
        }
    }

    fn push(&mut self, p: Percept) {
        self.head = (self.head + 1) % self.buf.len();
        self.buf[self.head] = p;
        self.len = (self.len + 1).min(self.buf.len());
    }

    fn delayed(&self, steps: usize) -> Percept {
        let n = self.buf.len();
        let back = steps.min(self.len.saturating_sub(1)) % n;
        self.buf[(self.head + n - back) % n]
    }
}

/// Strength limits, signal-dependent noise and the motor low-pass of one hand.
#[derive(Debug, Clone)]
struct Motor {
    alpha: f64,
    noise_gain: f64,
    output: [f64; 3],
}

impl Motor {
    fn new(p: &ArmParams, dt: f64) -> Self {
        let alpha = 1.0 - (-std::f64::consts::TAU * p.motor_cutoff_hz * dt).exp();
        // A first-order filter y += alpha (x - y) fed white noise of variance s^2 has
        // stationary variance s^2 alpha / (2 - alpha): scale so the output noise is s.
        Motor {
            alpha,
            noise_gain: ((2.0 - alpha) / alpha).sqrt(),
            output: [0.0; 3],
        }
    }

    fn drive(&mut self, p: &ArmParams, rng: &mut Rng, mut command: [f64; 3]) -> [f64; 3] {
        // No overflow is possible at these magnitudes, so skip hypot's care (and cost).
        let planar = (command[X] * command[X] + command[Y] * command[Y]).sqrt();
        if planar > p.max_planar_force_n {
            let s = p.max_planar_force_n / planar;
            command[X] *= s;
            command[Y] *= s;
        }
        command[Z] = command[Z].clamp(-p.max_abduction_force_n, p.max_abduction_force_n);
        for (axis, c) in command.iter().enumerate() {
            let sd = p.noise_floor_n + p.noise_signal_fraction * c.abs();
            let noisy = c + sd * self.noise_gain * rng.normal();
            self.output[axis] += self.alpha * (noisy - self.output[axis]);
        }
        self.output
    }
}

/// Wraps an angle to [-pi, pi] (`round` is much cheaper than `rem_euclid` per step).
fn wrap(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    a - tau * (a / tau).round()
}

/// Ball-in-bowl behaviour state.
#[derive(Debug, Clone, Default)]
struct BallState {
    /// Oscillator phase per axis, rad.
    psi: [f64; 2],
    /// Whether the oscillators are running (reset when settling starts).
    stabilising: bool,
    green_since: Option<f64>,
    settled: bool,
    committed_target: Option<[f64; 2]>,
    /// Time at which the last seen set of targets changed (a collection), for the reaction delay.
    targets_changed_at: f64,
    last_targets: Vec<[f64; 2]>,
}

/// Nail-and-hammer behaviour state: the nail being hammered (seen with the visual delay).
#[derive(Debug, Clone, Default)]
struct NailState {
    current: Option<NailView>,
    pending: Option<(f64, NailView)>,
}

/// Rate at which the operator's task behaviour updates its commands, Hz: a 2 ms control
/// step, far finer than the model's 0.1-0.2 s delays and its < 5 Hz rhythms; the motor
/// noise, the low-pass and the height hold still run at the physics rate. (It halves the
/// cost of a trial at 1 kHz physics.)
pub const CONTROL_RATE_HZ: f64 = 500.0;

/// The simulated human operator (module docs). Deterministic given its parameters and seed.
#[derive(Debug, Clone)]
pub struct SimulatedParticipant {
    params: ArmParams,
    /// The other hand's parameters (object hit only).
    other_params: ArmParams,
    seed: u64,
    rng: Rng,
    physics_rate_hz: f64,
    visual_delay_steps: usize,
    haptic_delay_steps: usize,
    percepts: DelayLine,
    motor: Motor,
    other_motor: Motor,
    ball: BallState,
    nail: NailState,
    /// Phase of the free rhythm (hammering, open loop), rad.
    rhythm_phase: f64,
    /// Physics steps per control update, and steps so far.
    control_every: u64,
    steps: u64,
    /// The planar commands of the last control update (held between updates).
    command: [f64; 2],
    other_command: [f64; 2],
}

impl SimulatedParticipant {
    /// A participant whose tested arm has `params` and other hand `other_params`, noise seeded
    /// by `seed`, called at `physics_rate_hz`.
    pub fn new(
        params: ArmParams,
        other_params: ArmParams,
        seed: u64,
        physics_rate_hz: f64,
    ) -> Self {
        let dt = 1.0 / physics_rate_hz;
        let steps = |s: f64| (s * physics_rate_hz).round().max(0.0) as usize;
        let visual_delay_steps = steps(params.visual_delay_s);
        let haptic_delay_steps = steps(params.haptic_delay_s);
        SimulatedParticipant {
            percepts: DelayLine::new(visual_delay_steps.max(haptic_delay_steps)),
            motor: Motor::new(&params, dt),
            other_motor: Motor::new(&other_params, dt),
            params,
            other_params,
            seed,
            rng: Rng::new(seed, Stream::Participant),
            physics_rate_hz,
            visual_delay_steps,
            haptic_delay_steps,
            ball: BallState::default(),
            nail: NailState::default(),
            rhythm_phase: 0.0,
            control_every: ((physics_rate_hz / CONTROL_RATE_HZ).round() as u64).max(1),
            steps: 0,
            command: [0.0; 2],
            other_command: [0.0; 2],
        }
    }

    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// Vertical command: hold the lift height and carry the loading.
    fn hold_lift(&self, obs: &Observation<'_>) -> f64 {
        let p = &self.params;
        obs.loading_force_n + p.lift_stiffness_n_per_m * (p.lift_height_m - obs.position[Z])
            - p.lift_damping_n_s_per_m * obs.velocity[Z]
    }

    /// A PD toward `goal` with the reaching rhythm, on x and y of the primary hand.
    fn reach_force(
        p: &ArmParams,
        here: [f64; 2],
        vel: [f64; 2],
        goal: Option<[f64; 2]>,
    ) -> [f64; 2] {
        let wn = std::f64::consts::TAU * p.reach_frequency_hz;
        let kp = p.inertia_estimate_kg * wn * wn;
        let kd = 2.0 * p.reach_damping_ratio * wn * p.inertia_estimate_kg;
        match goal {
            Some(g) => [
                kp * (g[0] - here[0]) - kd * vel[0],
                kp * (g[1] - here[1]) - kd * vel[1],
            ],
            None => [-kd * vel[0], -kd * vel[1]],
        }
    }

    /// Advances one free-running rhythm step at `desired_hz` (soft-capped) with phase noise.
    fn advance_rhythm(&mut self, desired_hz: f64, diffusion: f64, dt: f64) -> f64 {
        let rate = soft_cap(
            std::f64::consts::TAU * desired_hz,
            std::f64::consts::TAU * self.params.rhythm_cap_hz,
        );
        self.rhythm_phase += rate * dt + (2.0 * diffusion * dt).sqrt() * self.rng.normal();
        rate
    }

    fn ball_in_bowl(&mut self, obs: &Observation<'_>, b: &BallView<'_>) -> [f64; 2] {
        let p = self.params.clone();
        let here = [obs.position[X], obs.position[Y]];
        let vel = [obs.velocity[X], obs.velocity[Y]];
        if b.targets != self.ball.last_targets.as_slice() {
            self.ball.last_targets = b.targets.to_vec();
            self.ball.targets_changed_at = obs.t;
        }
        let haptic_timing = obs.haptics_on && b.resonance_hz <= p.haptic_bandwidth_hz;
        let (delay_steps, delay_s, diffusion) = if haptic_timing {
            (
                self.haptic_delay_steps,
                p.haptic_delay_s,
                p.phase_diffusion_haptic * b.resonance_hz,
            )
        } else {
            (
                self.visual_delay_steps,
                p.visual_delay_s,
                p.phase_diffusion_visual * b.resonance_hz,
            )
        };
        let seen = self.percepts.delayed(delay_steps);
        self.ball.green_since = match (seen.green, self.ball.green_since) {
            (true, Some(since)) => Some(since),
            (true, None) => Some(obs.t),
            (false, _) => None,
        };
        let dwell_s = p.settle_dwell_cycles / b.resonance_hz;
        let settled = self
            .ball
            .green_since
            .is_some_and(|since| obs.t - since >= dwell_s);
        let just_settled = settled && !self.ball.settled;
        self.ball.settled = settled;
        if settled {
            self.ball.stabilising = false;
            // Choose a target when turning to them, and again a visual delay after a
            // collection changed them (the participant sees the new target late).
            let reaction_due = obs.t - self.ball.targets_changed_at >= p.visual_delay_s;
            let lost = self
                .ball
                .committed_target
                .is_none_or(|g| !b.targets.contains(&g));
            if just_settled || (lost && reaction_due) {
                self.ball.committed_target = nearest(b.targets, here).map(|(_, t)| t);
            }
            let goal = self
                .ball
                .committed_target
                .filter(|g| b.targets.contains(g) || !reaction_due);
            return Self::reach_force(&p, here, vel, goal);
        }
        // Settle the ball: a phase-locked oscillator per axis drives the bowl with the ball's
        // predicted angular velocity, u = k h theta_dot, which drains the ball's energy
        // (dE/dt = -m h u cos(theta) theta_dot, SPEC §1's dynamics).
        let w0 = std::f64::consts::TAU * b.resonance_hz;
        let h = GRAVITY_M_PER_S2 / (w0 * w0);
        let k = p.ball_damping_per_cycle * b.resonance_hz;
        let cap = std::f64::consts::TAU * p.rhythm_cap_hz;
        let dt = obs.dt;
        let mut f = [0.0; 2];
        for axis in 0..2 {
            // Linear pendulum: theta = A cos(phi), theta_dot = -A w0 sin(phi).
            let a = seen.theta[axis];
            let bq = -seen.omega[axis] / w0;
            let amplitude = (a * a + bq * bq).sqrt();
            let phase_now = bq.atan2(a) + w0 * delay_s * p.prediction_fraction;
            if !self.ball.stabilising {
                self.ball.psi[axis] = phase_now;
            }
            let err = wrap(phase_now - self.ball.psi[axis]);
            let rate = soft_cap(w0 + p.lock_gain_per_s * err, cap);
            self.ball.psi[axis] += rate * dt + (2.0 * diffusion * dt).sqrt() * self.rng.normal();
            let u = -k * h * w0 * amplitude * self.ball.psi[axis].sin();
            f[axis] = p.inertia_estimate_kg * u - p.hold_damping_n_s_per_m * vel[axis];
        }
        self.ball.stabilising = true;
        self.ball.committed_target = None;
        f
    }

    fn nail_and_hammer(&mut self, obs: &Observation<'_>, n: &NailView) -> [f64; 2] {
        let p = self.params.clone();
        // A new nail is seen a visual delay after it appears.
        match (&self.nail.current, &self.nail.pending) {
            (None, _) => self.nail.current = Some(*n),
            (Some(cur), None) if cur.nail_index != n.nail_index => {
                self.nail.pending = Some((obs.t + p.visual_delay_s, *n));
            }
            _ => {}
        }
        if let Some((due, next)) = self.nail.pending
            && obs.t >= due
        {
            self.nail.current = Some(next);
            self.nail.pending = None;
        }
        let Some(nail) = self.nail.current else {
            return [0.0, 0.0];
        };
        // Strike along the nail's axis: the hand tracks a point swinging between a stroke
        // length behind the head and 1.5 cm past it (a strike through the nail,
        // stopped by the rendered head), at the hammering rhythm.
        let dt = obs.dt;
        let rate = self.advance_rhythm(
            p.hammer_rhythm_hz,
            p.phase_diffusion_visual * p.hammer_rhythm_hz,
            dt,
        );
        let m = p.inertia_estimate_kg;
        let stroke = (2.0 * 0.8 * p.max_planar_force_n / (m * rate * rate)).min(0.04);
        let (u, nrm) = (nail.axis, [-nail.axis[1], nail.axis[0]]);
        let c = self.rhythm_phase.cos();
        let s = self.rhythm_phase.sin();
        let head_s = nail.head[0] * u[0] + nail.head[1] * u[1];
        let s_cmd = head_s + 0.015 - stroke * (1.0 + c) / 2.0;
        let v_cmd = stroke * rate * s / 2.0;
        let a_cmd = stroke * rate * rate * c / 2.0;
        let here = [obs.position[X], obs.position[Y]];
        let vel = [obs.velocity[X], obs.velocity[Y]];
        let s_now = here[0] * u[0] + here[1] * u[1];
        let v_now = vel[0] * u[0] + vel[1] * u[1];
        let lat = here[0] * nrm[0] + here[1] * nrm[1];
        let v_lat = vel[0] * nrm[0] + vel[1] * nrm[1];
        // Strokes are driven feedforward (a ballistic swing, m a + b v of the planned stroke)
        // with only a slow correction of where the swing sits (0.7 Hz), so the rendered head
        // stops the hand without the arm's feedback ringing against it; the hand is held on
        // the nail's axis by a stiffer lateral hold (2 Hz).
        let wa = std::f64::consts::TAU * 0.7;
        let axial = m * a_cmd
            + 3.0 * v_cmd
            + m * wa * wa * (s_cmd - s_now)
            + 2.0 * 0.7 * wa * m * (v_cmd - v_now);
        let wl = std::f64::consts::TAU * 2.0;
        let lateral = m * wl * wl * (0.0 - lat) - 2.0 * 0.7 * wl * m * v_lat;
        [
            axial * u[0] + lateral * nrm[0],
            axial * u[1] + lateral * nrm[1],
        ]
    }

    fn open_loop(&mut self, obs: &Observation<'_>, o: &OpenLoopView) -> [f64; 2] {
        let p = self.params.clone();
        let m = p.inertia_estimate_kg;
        let here = [obs.position[X], obs.position[Y]];
        let vel = [obs.velocity[X], obs.velocity[Y]];
        if !o.active {
            return Self::reach_force(&p, here, vel, Some([0.0, 0.0]));
        }
        // "As fast as you can": the desired rate is far above any cap, so the oscillator
        // runs at the cap (the open-loop ceiling).
        // Proprioceptive timing (no screen): the haptic channel's noise.
        let rate = self.advance_rhythm(
            10.0 * p.rhythm_cap_hz,
            p.phase_diffusion_haptic * p.rhythm_cap_hz,
            obs.dt,
        );
        // Small amplitude (thesis §2.2), within the arm's strength at this rate.
        let amp = (0.8 * p.max_planar_force_n / (m * rate * rate)).min(0.01);
        let (c, s) = (self.rhythm_phase.cos(), self.rhythm_phase.sin());
        let x_cmd = amp * c;
        let v_cmd = -amp * rate * s;
        let a_cmd = -amp * rate * rate * c;
        let wn = std::f64::consts::TAU * 2.0;
        let (kp, kd) = (m * wn * wn, 2.0 * 0.7 * wn * m);
        [
            m * a_cmd + 3.0 * v_cmd + kp * (x_cmd - here[0]) + kd * (v_cmd - vel[0]),
            kp * (0.0 - here[1]) - kd * vel[1],
        ]
    }

    /// Object hit: each hand intercepts the nearest ball on its own half of the screen.
    fn object_hit(&mut self, obs: &Observation<'_>, v: &ObjectHitView<'_>) -> ([f64; 2], [f64; 2]) {
        let intercept = |hand_x: f64, params: &ArmParams, here: [f64; 2], vel: [f64; 2]| {
            let home_x = hand_x;
            let goal = v
                .balls
                .iter()
                .filter(|b| (b.position[0] - home_x).abs() <= 0.15 && b.position[1] > -0.01)
                .min_by(|a, b| a.position[1].total_cmp(&b.position[1]))
                .map(|b| [b.position[0], v.paddle_y_m])
                .unwrap_or([home_x, v.paddle_y_m]);
            let mut fast = params.clone();
            fast.reach_frequency_hz =
                1.6 * params.rhythm_cap_hz / params.traits.open_loop_ceiling_hz;
            Self::reach_force(&fast, here, vel, Some(goal))
        };
        let primary = intercept(
            v.primary_home_x_m,
            &self.params,
            [obs.position[X], obs.position[Y]],
            [obs.velocity[X], obs.velocity[Y]],
        );
        let other = intercept(
            -v.primary_home_x_m,
            &self.other_params,
            obs.other_position,
            obs.other_velocity,
        );
        (primary, other)
    }
}

impl Participant for SimulatedParticipant {
    fn force(&mut self, obs: &Observation<'_>) -> HandForces {
        if let Scene::BallInBowl(b) = &obs.scene {
            // Seen every physics step, so the delays are exact to the step.
            self.percepts.push(Percept {
                theta: b.theta,
                omega: b.omega,
                green: b.green,
            });
        }
        let update = self.steps.is_multiple_of(self.control_every);
        self.steps += 1;
        if update {
            // The task behaviour runs at the control rate, integrating over its own step.
            let mut o = *obs;
            o.dt = obs.dt * self.control_every as f64;
            (self.command, self.other_command) = self.behave(&o);
        }
        let (planar, mut other) = (self.command, self.other_command);
        let z = self.hold_lift(obs);
        let primary = self
            .motor
            .drive(&self.params, &mut self.rng, [planar[0], planar[1], z]);
        if matches!(obs.scene, Scene::ObjectHit(_)) {
            let o = self.other_motor.drive(
                &self.other_params,
                &mut self.rng,
                [other[0], other[1], 0.0],
            );
            other = [o[0], o[1]];
        }
        HandForces { primary, other }
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "model": "human_operator_v2",
            "seed": self.seed,
            "physics_rate_hz": self.physics_rate_hz,
            "control_rate_hz": self.physics_rate_hz / self.control_every as f64,
            "params": self.params,
            "other_hand_params": self.other_params,
        })
    }
}

impl SimulatedParticipant {
    /// The task behaviour's planar commands for the tested hand and the other one.
    fn behave(&mut self, obs: &Observation<'_>) -> ([f64; 2], [f64; 2]) {
        let mut other = [0.0; 2];
        let planar = match &obs.scene {
            Scene::BallInBowl(b) => {
                let b = *b;
                self.ball_in_bowl(obs, &b)
            }
            Scene::NailAndHammer(n) => {
                let n = *n;
                self.nail_and_hammer(obs, &n)
            }
            Scene::OpenLoop(o) => {
                let o = *o;
                self.open_loop(obs, &o)
            }
            Scene::ObjectHit(v) => {
                let v = *v;
                let (p, o) = self.object_hit(obs, &v);
                other = o;
                p
            }
        };
        (planar, other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile(group: Group, ue_fma: u32, arm_role: ArmRole, loading: f64) -> Profile {
        Profile {
            group,
            ue_fma,
            arm_role,
            loading_fraction: loading,
            traits: PersonTraits::typical(),
        }
    }

    #[test]
    fn paretic_arm_is_slower_and_weaker_with_severity_and_loading() {
        let able = ArmParams::derive(&profile(Group::AbleBodied, 0, ArmRole::Unaffected, 0.0));
        let nonparetic = ArmParams::derive(&profile(Group::Stroke, 20, ArmRole::Nonparetic, 0.0));
        let mild = ArmParams::derive(&profile(Group::Stroke, 60, ArmRole::Paretic, 0.0));
        let severe = ArmParams::derive(&profile(Group::Stroke, 20, ArmRole::Paretic, 0.0));
        let severe_loaded = ArmParams::derive(&profile(Group::Stroke, 20, ArmRole::Paretic, 0.35));
        assert_eq!(able.rhythm_cap_hz, 4.0);
        assert_eq!(
            nonparetic, able,
            "the nonparetic arm is modelled as unaffected"
        );
        assert!(mild.rhythm_cap_hz > 3.7, "mild stroke nearly unaffected");
        assert!(severe.rhythm_cap_hz < mild.rhythm_cap_hz);
        assert!(severe_loaded.rhythm_cap_hz < severe.rhythm_cap_hz);
        assert!(severe.max_planar_force_n < able.max_planar_force_n);
        let able_fma = ArmParams::derive(&profile(Group::AbleBodied, 10, ArmRole::Unaffected, 0.0));
        assert_eq!(
            able_fma, able,
            "UE-FMA is ignored for able-bodied participants"
        );
    }

    #[test]
    fn soft_cap_follows_slow_rhythms_and_never_exceeds_the_cap() {
        assert!((soft_cap(1.0, 4.0) - 1.0).abs() < 0.01);
        assert!(soft_cap(4.0, 4.0) < 4.0 && soft_cap(4.0, 4.0) > 3.3);
        assert!((soft_cap(1e6, 4.0) - 4.0).abs() < 1e-6);
        assert_eq!(soft_cap(-1.0, 4.0), 0.0);
    }

    #[test]
    fn person_traits_are_seeded_and_in_range() {
        let a = PersonTraits::drawn(3);
        assert_eq!(a, PersonTraits::drawn(3));
        assert_ne!(a, PersonTraits::drawn(4));
        for s in 0..200 {
            let t = PersonTraits::drawn(s);
            assert!((3.3..4.7).contains(&t.open_loop_ceiling_hz));
        }
    }

    #[test]
    fn delay_line_returns_what_was_seen_n_steps_ago() {
        let mut d = DelayLine::new(3);
        let percept = |v: f64| Percept {
            theta: [v, 0.0],
            omega: [0.0; 2],
            green: false,
        };
        d.push(percept(1.0));
        assert_eq!(d.delayed(3).theta[0], 1.0, "oldest before the buffer fills");
        for v in 2..=10 {
            d.push(percept(f64::from(v)));
        }
        assert_eq!(d.delayed(0).theta[0], 10.0);
        assert_eq!(d.delayed(3).theta[0], 7.0);
        assert_eq!(d.delayed(9).theta[0], 7.0, "clamped to the capacity");
    }
}
