//! The simulated human operator (SPEC §1, last bullets; thesis chapters 2 and 3).
//!
//! One model plays every task. Its parts, each a documented field of [`ArmParams`]:
//! - **Delays.** The ball is seen 0.2 s late (vision) or felt 0.1 s late (touch, with haptics
//!   on). An internal model, learned in training, predicts most of the delay away
//!   (`prediction_fraction`).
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
//!   §2.3.3: "haptic stimuli help guide timing"). With haptics on the two channels are
//!   combined by their precision (inverse phase diffusion, as in optimal cue combination),
//!   and the felt cue's share fades with the ball's rhythm and with the cue's strength
//!   ([`haptic_share`]): its extra precision over vision is scaled by a roll-off of order
//!   `haptic_rolloff_order` around the person's haptic tracking bandwidth
//!   `haptic_bandwidth_hz` (thesis §2.3.3: the benefit fades between 1.5 and 2.5 Hz, "a
//!   limited perception bandwidth for haptic feedback") and in proportion to the rendered
//!   level (a modelling choice: no data here says how people use a partial cue). The delay
//!   moves from the visual to the haptic one with the share.
//! - **The settling push** (v7). The oscillator drives the bowl with the ball's predicted
//!   velocity, `u = k h w0 A (sin(psi) - a3 sin(3 psi))`: with `a3 = 0` a sinusoid (v6), with
//!   `a3 > 0` a pulse concentrated around the ball's fastest moment, whose third harmonic
//!   `a3` ([`push_third_harmonic`]) fades as the ball's rhythm rises above
//!   `push_harmonic_corner_hz` (the recorded 0.5 and 1 Hz spectra have a second peak at three
//!   times the first). The harmonic removes no net energy from the linear pendulum per cycle;
//!   the drain, `ball_damping_per_cycle`, varies from person to person by
//!   `exp(strength_spread strength_z)`.
//! - **Target reaching** at a rhythm near 1 Hz (a PD with natural frequency
//!   `reach_frequency_hz`; thesis Fig. 2.4: with a still ball motion "largely centers around
//!   1 Hz").
//! - **Hammering**: feedforward ballistic strokes through the nail at the preferred rhythm
//!   (soft-capped like every rhythm), aimed `hammer_follow_through_m` past the head, timed by
//!   touch (each strike is felt on the rendered head: the haptic channel's phase diffusion,
//!   as in the open-loop test). v5 timed them by vision: a phase diffusion of 8 rad^2/s per
//!   Hz spreads the strokes' line over about +-1.3 Hz, so every arm's median frequency sat
//!   near the middle of the 0-4 Hz band whatever its rhythm, and the paretic arm's slower
//!   rhythm barely showed (seed 29: 1.70 against 1.90 Hz).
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

mod params;
pub mod population;
mod senses;

use crate::ball_in_bowl::{BallView, GRAVITY_M_PER_S2, nearest};
use crate::nail_and_hammer::NailView;
use crate::object_hit::ObjectHitView;
use crate::open_loop::OpenLoopView;
use crate::participant::{HandForces, Observation, Participant, Scene};
use crate::rng::{Rng, Stream};
use crate::robot::{X, Y, Z};
use senses::{DelayLine, Motor, Percept, wrap};

pub use params::{ArmParams, PersonTraits, Profile, soft_cap};
pub use population::{MODEL_VERSION, Population, PopulationParams};

/// The share of the ball's timing the felt cue carries at ball rhythm `f0_hz` with the cue
/// rendered at `level` (0 to 1, the lab's haptics at 1): the roll-off
/// `1 / (1 + (f0 / haptic_bandwidth_hz)^(2 haptic_rolloff_order))` times `level` (module
/// docs). 1 is full haptic timing, 0 vision only.
pub fn haptic_share(p: &ArmParams, f0_hz: f64, level: f64) -> f64 {
    if level <= 0.0 || !level.is_finite() {
        return 0.0;
    }
    let rolloff = 1.0 / (1.0 + (f0_hz / p.haptic_bandwidth_hz).powf(2.0 * p.haptic_rolloff_order));
    let cue = level.min(1.0);
    rolloff * cue
}

/// The settling push's third harmonic, relative to its fundamental, at ball rhythm `f0_hz`:
/// `push_harmonic / (1 + (f0 / push_harmonic_corner_hz)^2)` (module docs). 0 when the
/// population's `push_harmonic` is 0 (v6's sinusoidal push).
pub fn push_third_harmonic(p: &ArmParams, f0_hz: f64) -> f64 {
    if p.push_harmonic == 0.0 {
        return 0.0;
    }
    let r = f0_hz / p.push_harmonic_corner_hz;
    p.push_harmonic / (1.0 + r * r)
}

/// The timing the settling oscillator runs on: the haptic share, the combined delay, s, and
/// the phase diffusion, rad^2/s per Hz of the rhythm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingChannel {
    pub haptic_share: f64,
    pub delay_s: f64,
    pub diffusion: f64,
}

/// Vision and the felt cue combined by precision (the inverse phase diffusion): the
/// combination's precision is vision's plus `haptic_share` of what full haptic timing adds
/// over vision, so share 1 gives `phase_diffusion_haptic` and share 0 `phase_diffusion_visual`;
/// the delay moves from the visual to the haptic one in proportion to the share.
pub fn timing_channel(p: &ArmParams, f0_hz: f64, level: f64) -> TimingChannel {
    let share = haptic_share(p, f0_hz, level);
    let visual = 1.0 / p.phase_diffusion_visual;
    let full = 1.0 / p.phase_diffusion_haptic;
    // The felt cue's own precision: what full haptic timing adds to vision (never negative).
    let felt = share * (full - visual).max(0.0);
    let precision = visual + felt;
    TimingChannel {
        haptic_share: share,
        delay_s: share * p.haptic_delay_s + (1.0 - share) * p.visual_delay_s,
        diffusion: 1.0 / precision,
    }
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
    /// Where the reach plan has the hand going now (lagging the committed target by
    /// `reach_smoothing_s`); `None` when not reaching.
    planned_goal: Option<[f64; 2]>,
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
        let level = if obs.haptics_on {
            obs.haptic_level
        } else {
            0.0
        };
        let timing = timing_channel(&p, b.resonance_hz, level);
        let (delay_s, diffusion) = (timing.delay_s, timing.diffusion * b.resonance_hz);
        // Rounded as the two channels' own delays are (share 1 and 0 give exactly those).
        let delay_steps = (delay_s * self.physics_rate_hz).round().max(0.0) as usize;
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
            // The plan moves from where the hand is toward the target through a first-order
            // lag (a step when the time constant is 0).
            let plan = match (goal, self.ball.planned_goal) {
                (Some(g), Some(prev)) if p.reach_smoothing_s > 0.0 => {
                    let a = (obs.dt / p.reach_smoothing_s).min(1.0);
                    Some([
                        prev[0] + a * (g[0] - prev[0]),
                        prev[1] + a * (g[1] - prev[1]),
                    ])
                }
                (Some(g), None) if p.reach_smoothing_s > 0.0 => {
                    let a = (obs.dt / p.reach_smoothing_s).min(1.0);
                    Some([
                        here[0] + a * (g[0] - here[0]),
                        here[1] + a * (g[1] - here[1]),
                    ])
                }
                (g, _) => g,
            };
            self.ball.planned_goal = plan;
            return Self::reach_force(&p, here, vel, plan);
        }
        // Settle the ball: a phase-locked oscillator per axis drives the bowl with the ball's
        // predicted angular velocity, u = k h theta_dot, which drains the ball's energy
        // (dE/dt = -m h u cos(theta) theta_dot, SPEC §1's dynamics).
        let w0 = std::f64::consts::TAU * b.resonance_hz;
        let h = GRAVITY_M_PER_S2 / (w0 * w0);
        let k = p.ball_damping_per_cycle * b.resonance_hz;
        let cap = std::f64::consts::TAU * p.rhythm_cap_hz;
        let a3 = push_third_harmonic(&p, b.resonance_hz);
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
            // The oscillator's own rate sits `tempo_bias` below resonance; the lock pulls it
            // up, and phase noise makes it slip more often backwards than forwards.
            let rate = soft_cap(w0 * (1.0 - p.tempo_bias) + p.lock_gain_per_s * err, cap);
            self.ball.psi[axis] += rate * dt + (2.0 * diffusion * dt).sqrt() * self.rng.normal();
            let psi = self.ball.psi[axis];
            let u = if a3 == 0.0 {
                -k * h * w0 * amplitude * psi.sin()
            } else {
                -k * h * w0 * amplitude * (psi.sin() - a3 * (3.0 * psi).sin())
            };
            f[axis] = p.inertia_estimate_kg * u - p.hold_damping_n_s_per_m * vel[axis];
        }
        self.ball.stabilising = true;
        self.ball.committed_target = None;
        self.ball.planned_goal = None;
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
        // length behind the head and `hammer_follow_through_m` past it (a strike through the
        // nail, stopped by the rendered head), at the hammering rhythm.
        let dt = obs.dt;
        // The strokes are timed by touch: every strike is felt on the haptically rendered
        // head (thesis §3.3.1), so the rhythm diffuses with the haptic channel's noise, as
        // the open-loop test's does (v5 timed it by vision, 10x noisier).
        let rate = self.advance_rhythm(
            p.hammer_rhythm_hz,
            p.phase_diffusion_haptic * p.hammer_rhythm_hz,
            dt,
        );
        let follow = p.hammer_follow_through_m;
        let m = p.inertia_estimate_kg;
        let stroke = (2.0 * 0.8 * p.max_planar_force_n / (m * rate * rate)).min(0.04);
        let (u, nrm) = (nail.axis, [-nail.axis[1], nail.axis[0]]);
        let c = self.rhythm_phase.cos();
        let s = self.rhythm_phase.sin();
        let head_s = nail.head[0] * u[0] + nail.head[1] * u[1];
        let s_cmd = head_s + follow - stroke * (1.0 + c) / 2.0;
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
            "model": MODEL_VERSION,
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
    use crate::domain::{ArmRole, Group};

    fn arm() -> ArmParams {
        ArmParams::derive_with(
            &Profile {
                group: Group::AbleBodied,
                ue_fma: 66,
                arm_role: ArmRole::Unaffected,
                loading_fraction: 0.0,
                traits: PersonTraits::typical(),
            },
            &Population::default().params,
        )
    }

    #[test]
    fn the_haptic_share_fades_with_the_rhythm_around_the_bandwidth() {
        let p = arm();
        let (fc, n) = (p.haptic_bandwidth_hz, p.haptic_rolloff_order);
        // Half the benefit's precision at the corner, whatever the order.
        assert!((haptic_share(&p, fc, 1.0) - 0.5).abs() < 1e-12);
        // The roll-off against its closed form at the study's resonances.
        for f in [0.5, 1.0, 1.5, 2.0, 2.5] {
            let want = 1.0 / (1.0 + (f / fc).powf(2.0 * n));
            assert!((haptic_share(&p, f, 1.0) - want).abs() < 1e-12, "{f} Hz");
        }
        // Strictly falling with the rhythm; near full at the slow bowls, small at 2.5 Hz
        // for the default (corner 2 Hz, order 4: 0.9999, 0.996, 0.909, 0.144).
        let s: Vec<f64> = [0.5, 1.0, 1.5, 2.5]
            .iter()
            .map(|f| haptic_share(&p, *f, 1.0))
            .collect();
        assert!(s.windows(2).all(|w| w[1] < w[0]), "{s:?}");
        assert!(s[0] > 0.999 && s[1] > 0.99, "{s:?}");
        assert!((s[2] - 1.0 / (1.0 + 0.75f64.powi(8))).abs() < 1e-12);
        assert!((s[3] - 1.0 / (1.0 + 1.25f64.powi(8))).abs() < 1e-12);
    }

    #[test]
    fn the_push_harmonic_fades_with_the_rhythm_and_is_off_at_zero() {
        let mut p = arm();
        // The shipped default: a sinusoidal push (v6) at every rhythm.
        for f in [0.5, 1.0, 1.5, 2.5] {
            assert_eq!(push_third_harmonic(&p, f), 0.0);
        }
        p.push_harmonic = 0.8;
        p.push_harmonic_corner_hz = 0.75;
        // Against the closed form, half at the corner, falling with the rhythm.
        for f in [0.5, 1.0, 1.5, 2.5] {
            let want = 0.8 / (1.0 + (f / 0.75f64).powi(2));
            assert!((push_third_harmonic(&p, f) - want).abs() < 1e-12, "{f} Hz");
        }
        assert!((push_third_harmonic(&p, 0.75) - 0.4).abs() < 1e-12);
        assert!(push_third_harmonic(&p, 0.5) > push_third_harmonic(&p, 1.0));
        // The pulse drains no net energy: sin(3 psi) is orthogonal to the ball's velocity
        // sin(psi) over a cycle, so the mean of the push times sin(psi) is the sinusoid's 1/2.
        let a3 = push_third_harmonic(&p, 0.5);
        let n = 10_000;
        let work: f64 = (0..n)
            .map(|i| {
                let psi = std::f64::consts::TAU * (i as f64 + 0.5) / n as f64;
                (psi.sin() - a3 * (3.0 * psi).sin()) * psi.sin()
            })
            .sum::<f64>()
            / n as f64;
        assert!((work - 0.5).abs() < 1e-9, "{work}");
    }

    #[test]
    fn strength_varies_from_person_to_person_only_with_a_spread() {
        let profile = |seed| Profile {
            group: Group::Stroke,
            ue_fma: 40,
            arm_role: ArmRole::Paretic,
            loading_fraction: 0.0,
            traits: PersonTraits::drawn(seed),
        };
        let mut pop = Population::default().params;
        assert_eq!(pop.strength_spread, 0.0);
        for seed in 0..20 {
            let a = ArmParams::derive_with(&profile(seed), &pop);
            assert_eq!(a.ball_damping_per_cycle, pop.ball_damping_per_cycle);
        }
        pop.strength_spread = 0.3;
        let mut logs = Vec::new();
        for seed in 0..400 {
            let pr = profile(seed);
            let a = ArmParams::derive_with(&pr, &pop);
            let want = pop.ball_damping_per_cycle * (0.3 * pr.traits.strength_z).exp();
            assert!((a.ball_damping_per_cycle - want).abs() < 1e-15);
            logs.push((a.ball_damping_per_cycle / pop.ball_damping_per_cycle).ln());
        }
        // log-normal around the population's strength: log sd near the spread.
        let m = logs.iter().sum::<f64>() / logs.len() as f64;
        let sd = (logs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / logs.len() as f64).sqrt();
        assert!(
            m.abs() < 0.05 && (sd - 0.3).abs() < 0.04,
            "mean {m}, sd {sd}"
        );
        // The typical person has the population's strength whatever the spread.
        let typical = Profile {
            traits: PersonTraits::typical(),
            ..profile(0)
        };
        let a = ArmParams::derive_with(&typical, &pop);
        assert_eq!(a.ball_damping_per_cycle, pop.ball_damping_per_cycle);
    }

    #[test]
    fn the_haptic_share_grows_in_proportion_to_the_rendered_level() {
        let p = arm();
        let full = haptic_share(&p, 1.5, 1.0);
        assert_eq!(haptic_share(&p, 1.5, 0.0), 0.0);
        assert_eq!(haptic_share(&p, 1.5, -0.5), 0.0);
        assert_eq!(haptic_share(&p, 1.5, f64::NAN), 0.0);
        assert!((haptic_share(&p, 1.5, 0.5) - 0.5 * full).abs() < 1e-12);
        // Saturates at the lab's cue.
        assert_eq!(haptic_share(&p, 1.5, 2.0), full);
    }

    #[test]
    fn the_channels_combine_by_precision_between_vision_and_full_haptic_timing() {
        let mut p = arm();
        // Vision only: the visual noise and delay, exactly.
        let v = timing_channel(&p, 1.5, 0.0);
        assert_eq!(v.haptic_share, 0.0);
        assert_eq!(v.diffusion, p.phase_diffusion_visual);
        assert_eq!(v.delay_s, p.visual_delay_s);
        // Full haptic timing (a very slow ball, the corner far above it): the haptic values.
        p.haptic_bandwidth_hz = 1e6;
        let h = timing_channel(&p, 1.5, 1.0);
        assert!((h.diffusion - p.phase_diffusion_haptic).abs() < 1e-9);
        assert!((h.delay_s - p.haptic_delay_s).abs() < 1e-9);
        // In between, precisions add: 1/D = 1/Dv + share (1/Dh - 1/Dv).
        p.haptic_bandwidth_hz = 2.0;
        let m = timing_channel(&p, 2.5, 1.0);
        let want = 1.0
            / (1.0 / p.phase_diffusion_visual
                + m.haptic_share
                    * (1.0 / p.phase_diffusion_haptic - 1.0 / p.phase_diffusion_visual));
        assert!((m.diffusion - want).abs() < 1e-12);
        assert!(m.diffusion < p.phase_diffusion_visual && m.diffusion > p.phase_diffusion_haptic);
        assert!(m.delay_s < p.visual_delay_s && m.delay_s > p.haptic_delay_s);
    }
}
