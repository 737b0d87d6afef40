//! Participants: whoever produces the force on the robot's handle.
//!
//! The task engine talks to a participant only through [`Participant`] (SPEC §1: "the task
//! engine must not care whether forces come from a simulated participant or from a real
//! device driver"), so a replay participant or a device-in-the-loop stream can drive the same
//! engine later.
//!
//! [`SimulatedParticipant`] is a first, simple human-operator model. It is deliberately
//! small and every parameter lives in [`ParticipantParams`]; calibration against the thesis's
//! cohort results (SPEC §1 last bullet) is later work.

use serde::Serialize;

use crate::ball_in_bowl::{GRAVITY_M_PER_S2, nearest};
use crate::rng::{Rng, Stream};
use crate::robot::{X, Y, Z};
use crate::trial::{ArmRole, Group};

/// What a participant can sense at one physics step: the screen (ball, targets, whether the
/// bowl is lifted and the ball green), proprioception (own hand position and velocity) and
/// the haptic and loading forces on the hand.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Time in s since the start of the trial.
    pub t: f64,
    /// Physics step in s (the participant is called once per step).
    pub dt: f64,
    /// End-effector position in m (x, y: the bowl on the table; z: height above the table).
    pub position: [f64; 3],
    /// End-effector velocity in m/s.
    pub velocity: [f64; 3],
    /// Whether the arm is lifted (the bowl turns blue on screen).
    pub lifted: bool,
    /// Ball tilt angles in rad on x and y.
    pub ball_theta: [f64; 2],
    /// Ball angular velocities in rad/s.
    pub ball_omega: [f64; 2],
    /// Whether the ball is green (safe).
    pub ball_green: bool,
    /// Visible targets, m.
    pub targets: &'a [[f64; 2]],
    /// Collection radius of a target, m.
    pub target_radius_m: f64,
    /// Haptic force the robot renders on the hand now, N.
    pub haptic_force: [f64; 2],
    /// Whether haptic rendering is on in this trial.
    pub haptics_on: bool,
    /// Downward loading force on the arm, N.
    pub loading_force_n: f64,
    /// The bowl's resonance in Hz (participants train on each bowl before the trials).
    pub resonance_hz: f64,
}

/// A source of participant force: called once per physics step, returns the force on the
/// handle in N (x, y, z) that the load cell measures.
pub trait Participant {
    fn force(&mut self, obs: &Observation<'_>) -> [f64; 3];

    /// Every parameter of the participant model, for the recording's `config_json`.
    fn describe(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// Parameters of the simulated participant, derived from who they are and the conditions by
/// [`ParticipantParams::derive`]. Recorded in full in every recording's `config_json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParticipantParams {
    /// Impairment of the arm used, 0 (none) to 1: `1 - UE-FMA / 66` for a paretic arm, 0 for
    /// unaffected and nonparetic arms (the nonparetic side's small deficits are left out).
    pub impairment: f64,
    /// Delay of visual feedback in s (SPEC §1: about 0.2 s).
    pub visual_delay_s: f64,
    /// Delay of haptic feedback in s, shorter than the visual one (SPEC §1); with haptics on
    /// the participant tracks the ball's phase with this delay instead of the visual one.
    pub haptic_delay_s: f64,
    /// How far ahead in s the participant's internal model of the ball (learned in training)
    /// predicts the delayed ball state. Shorter than the visual delay: vision-only control is
    /// left with a residual lag that costs most at high resonance, which haptics remove.
    pub prediction_horizon_s: f64,
    /// First-order low-pass cutoff of the motor output in Hz (the arm's bandwidth): 3.5 Hz
    /// unaffected (open-loop ceiling 3-5 Hz, thesis Fig. 2.4), lower with impairment and loading.
    pub motor_cutoff_hz: f64,
    /// Largest planar force the arm produces, N (thesis ch. 2, methods: forces rarely exceed 10 N).
    pub max_planar_force_n: f64,
    /// Maximum shoulder abduction force, N: what calibration would measure; the loading
    /// condition is a fraction of it (SPEC §1).
    pub max_abduction_force_n: f64,
    /// How long, in ball periods, the ball must have looked green before the participant
    /// turns to the targets. The lab's energy formula is not invariant when both axes swing,
    /// so near the threshold the ball flickers green at twice the ball frequency; waiting
    /// longer than half a period keeps stabilising through the flicker instead of reaching
    /// (whose large forces would pump the ball) at every green flash.
    pub settle_dwell_cycles: f64,
    /// Gain of the involuntary following of the felt haptic force (with the haptic delay):
    /// the hand adds this multiple of the felt push. It is in phase with the ball's tilt, so it
    /// moves the hand at resonance, and being late it feeds energy to the ball, a first model
    /// of why haptics raise energy@resonance (thesis ch. 2, results).
    pub haptic_following_gain: f64,
    /// Fraction of the ball's energy the stabilising control removes per ball cycle (in the
    /// linear limit the energy decays as `exp(-this * f0 * t)`): the participant corrects once
    /// per swing, so the time to settle scales with the ball's period.
    pub ball_damping_per_cycle: f64,
    /// The participant's estimate of the robot's inertia, kg, used to turn a desired bowl
    /// acceleration into a force.
    pub inertia_estimate_kg: f64,
    /// Arm viscosity while stabilising the ball, N s/m: keeps the bowl from drifting.
    pub hold_damping_n_s_per_m: f64,
    /// Natural frequency in Hz of the reaching PD (with the robot's inertia): 0.6 Hz for an
    /// unaffected arm. SPEC §1 asks for a target-reaching rhythm near 1 Hz; a 1 Hz PD arrived
    /// at targets so fast that its braking after the collection kick (which falls in the
    /// valid, not-green samples) dominated the force spectrum. The rhythm of the whole
    /// settle-and-reach cycle is not calibrated yet.
    pub reach_frequency_hz: f64,
    /// Damping ratio of target reaching.
    pub reach_damping_ratio: f64,
    /// Height above the table the participant keeps the arm at, m.
    pub lift_height_m: f64,
    /// Stiffness of holding that height, N/m.
    pub lift_stiffness_n_per_m: f64,
    /// Damping of holding that height, N s/m.
    pub lift_damping_n_s_per_m: f64,
    /// Standard deviation of the motor noise floor after the motor low-pass, N per axis.
    pub noise_floor_n: f64,
    /// Signal-dependent motor noise (Harris & Wolpert 1998): standard deviation as a fraction
    /// of the commanded force on that axis, after the motor low-pass.
    pub noise_signal_fraction: f64,
}

/// Who the simulated participant is and the conditions that shape their arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    pub group: Group,
    /// UE-FMA total 0-66; used for the paretic arm only.
    pub ue_fma: u32,
    pub arm_role: ArmRole,
    pub loading_fraction: f64,
}

impl ParticipantParams {
    /// Unaffected arm's motor bandwidth, Hz.
    const BASE_CUTOFF_HZ: f64 = 3.5;

    /// The parameters of a participant with `profile`.
    ///
    /// First cut (to be calibrated against thesis ch. 3): a paretic arm loses up to 60 % of
    /// its bandwidth, strength and reaching rhythm with impairment (UE-FMA 0 loses all 60 %),
    /// and shoulder loading lowers bandwidth by `loading (0.1 + 0.5 impairment)`, i.e. by
    /// 3.5 % for an unaffected arm and up to 21 % for the most impaired at 35 % loading
    /// (SPEC §1: "loading lowers it further").
    pub fn derive(profile: &Profile) -> Self {
        let impairment = match (profile.group, profile.arm_role) {
            (Group::Stroke, ArmRole::Paretic) => 1.0 - f64::from(profile.ue_fma.min(66)) / 66.0,
            _ => 0.0,
        };
        let capacity = 1.0 - 0.6 * impairment;
        let loading_penalty = 1.0 - profile.loading_fraction * (0.1 + 0.5 * impairment);
        let motor_cutoff_hz = Self::BASE_CUTOFF_HZ * capacity * loading_penalty;
        ParticipantParams {
            impairment,
            visual_delay_s: 0.2,
            haptic_delay_s: 0.12,
            prediction_horizon_s: 0.15,
            motor_cutoff_hz,
            max_planar_force_n: 10.0 * capacity,
            max_abduction_force_n: 40.0 * capacity,
            settle_dwell_cycles: 0.6,
            haptic_following_gain: 1.0,
            ball_damping_per_cycle: 0.15,
            inertia_estimate_kg: 4.0,
            hold_damping_n_s_per_m: 15.0,
            reach_frequency_hz: 0.6 * motor_cutoff_hz / Self::BASE_CUTOFF_HZ,
            reach_damping_ratio: 0.9,
            lift_height_m: 0.05,
            lift_stiffness_n_per_m: 300.0,
            lift_damping_n_s_per_m: 50.0,
            noise_floor_n: 0.1,
            noise_signal_fraction: 0.05 * (1.0 + impairment),
        }
    }
}

/// What the participant saw at one step, kept for the feedback delay.
#[derive(Debug, Clone, Copy, Default)]
struct Percept {
    theta: [f64; 2],
    omega: [f64; 2],
    green: bool,
    haptic_force: [f64; 2],
}

/// A fixed-capacity ring buffer of percepts: `delayed(n)` is what was pushed n steps ago
/// (or the oldest percept, before n steps have passed: the scene is taken as unchanged
/// before the trial started).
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
        let back = steps.min(self.len.saturating_sub(1));
        let n = self.buf.len();
        self.buf[(self.head + n - back % n) % n]
    }
}

/// The first-cut simulated human operator (see the module docs and [`ParticipantParams`]).
///
/// Per step: until the (delayed) ball has looked green for `settle_dwell_cycles` periods it
/// stabilises the ball, moving the bowl with the ball's predicted angular velocity,
/// `u = k h theta_dot` with `k` set per ball cycle, which drains energy since
/// `dE/dt = -m h u cos(theta) theta_dot` (SPEC §1); once settled it reaches for the nearest
/// visible target with a PD on hand position. z holds the
/// arm at `lift_height_m` and carries the loading. The command passes signal-dependent noise
/// and a first-order motor low-pass, and is what the load cell measures.
#[derive(Debug, Clone)]
pub struct SimulatedParticipant {
    params: ParticipantParams,
    seed: u64,
    rng: Rng,
    physics_rate_hz: f64,
    visual_delay_steps: usize,
    haptic_delay_steps: usize,
    /// Per-step smoothing factor of the motor low-pass, `1 - exp(-2 pi fc dt)`.
    alpha: f64,
    /// Scale from the desired output noise standard deviation to the per-step input noise,
    /// so the noise after the low-pass has the documented size at any physics rate.
    noise_gain: f64,
    percepts: DelayLine,
    output: [f64; 3],
    committed_target: Option<[f64; 2]>,
    /// Time at which the delayed ball last turned green, if it looks green now.
    green_since: Option<f64>,
    /// Whether the participant has turned to the targets (see `settle_dwell_cycles`).
    settled: bool,
}

impl SimulatedParticipant {
    /// A participant with `params`, noise seeded by `seed`, called at `physics_rate_hz`.
    pub fn new(params: ParticipantParams, seed: u64, physics_rate_hz: f64) -> Self {
        let dt = 1.0 / physics_rate_hz;
        let steps = |s: f64| (s * physics_rate_hz).round().max(0.0) as usize;
        let visual_delay_steps = steps(params.visual_delay_s);
        let haptic_delay_steps = steps(params.haptic_delay_s);
        let alpha = 1.0 - (-std::f64::consts::TAU * params.motor_cutoff_hz * dt).exp();
        // A first-order filter y += alpha (x - y) fed white noise of variance s^2 has
        // stationary variance s^2 alpha / (2 - alpha).
        let noise_gain = ((2.0 - alpha) / alpha).sqrt();
        SimulatedParticipant {
            percepts: DelayLine::new(visual_delay_steps.max(haptic_delay_steps)),
            params,
            seed,
            rng: Rng::new(seed, Stream::Participant),
            physics_rate_hz,
            visual_delay_steps,
            haptic_delay_steps,
            alpha,
            noise_gain,
            output: [0.0; 3],
            committed_target: None,
            green_since: None,
            settled: false,
        }
    }

    pub fn params(&self) -> &ParticipantParams {
        &self.params
    }

    /// Desired planar force to stabilise the ball from the delayed percept.
    fn stabilise(&self, seen: &Percept, obs: &Observation<'_>) -> [f64; 2] {
        let p = &self.params;
        let w0 = std::f64::consts::TAU * obs.resonance_hz;
        let h = GRAVITY_M_PER_S2 / (w0 * w0);
        let k = p.ball_damping_per_cycle * obs.resonance_hz;
        let (c, s) = (
            (w0 * p.prediction_horizon_s).cos(),
            (w0 * p.prediction_horizon_s).sin(),
        );
        let mut f = [0.0; 2];
        for (axis, f_axis) in f.iter_mut().enumerate() {
            // Linear free-pendulum prediction over the horizon (the internal model).
            let omega_pred = -seen.theta[axis] * w0 * s + seen.omega[axis] * c;
            let u = k * h * omega_pred;
            *f_axis = p.inertia_estimate_kg * u - p.hold_damping_n_s_per_m * obs.velocity[axis];
        }
        f
    }

    /// Desired planar force to reach the committed target. The target is chosen (the nearest
    /// visible one) when the participant turns to the targets; once it is collected the
    /// participant brakes instead of choosing the next one, since they see the collection and
    /// the new target only after the visual delay, by when the kicked ball calls them back
    /// to stabilising.
    fn reach(&mut self, obs: &Observation<'_>, just_settled: bool) -> [f64; 2] {
        let here = [obs.position[X], obs.position[Y]];
        if just_settled || self.committed_target.is_none() {
            self.committed_target = nearest(obs.targets, here).map(|(_, t)| t);
        }
        let p = &self.params;
        let wn = std::f64::consts::TAU * p.reach_frequency_hz;
        let kp = p.inertia_estimate_kg * wn * wn;
        let kd = 2.0 * p.reach_damping_ratio * wn * p.inertia_estimate_kg;
        match self.committed_target {
            Some(goal) if obs.targets.contains(&goal) => [
                kp * (goal[0] - here[0]) - kd * obs.velocity[X],
                kp * (goal[1] - here[1]) - kd * obs.velocity[Y],
            ],
            _ => [-kd * obs.velocity[X], -kd * obs.velocity[Y]],
        }
    }
}

impl Participant for SimulatedParticipant {
    fn force(&mut self, obs: &Observation<'_>) -> [f64; 3] {
        self.percepts.push(Percept {
            theta: obs.ball_theta,
            omega: obs.ball_omega,
            green: obs.ball_green,
            haptic_force: obs.haptic_force,
        });
        let delay = if obs.haptics_on {
            self.haptic_delay_steps
        } else {
            self.visual_delay_steps
        };
        let seen = self.percepts.delayed(delay);
        self.green_since = match (seen.green, self.green_since) {
            (true, Some(since)) => Some(since),
            (true, None) => Some(obs.t),
            (false, _) => None,
        };
        let dwell_s = self.params.settle_dwell_cycles / obs.resonance_hz;
        let settled = self
            .green_since
            .is_some_and(|since| obs.t - since >= dwell_s);
        let just_settled = settled && !self.settled;
        self.settled = settled;
        let mut planar = if settled {
            self.reach(obs, just_settled)
        } else {
            self.stabilise(&seen, obs)
        };
        if obs.haptics_on {
            // Involuntary following of the felt push (haptic delay): in phase with the
            // ball's tilt, so it adds motion at resonance and, being late, feeds the ball.
            let felt = self.percepts.delayed(self.haptic_delay_steps).haptic_force;
            planar[0] += self.params.haptic_following_gain * felt[0];
            planar[1] += self.params.haptic_following_gain * felt[1];
        }

        let p = &self.params;
        let mut command = [
            planar[0],
            planar[1],
            obs.loading_force_n + p.lift_stiffness_n_per_m * (p.lift_height_m - obs.position[Z])
                - p.lift_damping_n_s_per_m * obs.velocity[Z],
        ];
        // Strength limits: the planar force as a vector, z up to the abduction maximum.
        let planar_norm = command[X].hypot(command[Y]);
        if planar_norm > p.max_planar_force_n {
            let scale = p.max_planar_force_n / planar_norm;
            command[X] *= scale;
            command[Y] *= scale;
        }
        command[Z] = command[Z].clamp(-p.max_abduction_force_n, p.max_abduction_force_n);

        for (axis, c) in command.iter().enumerate() {
            let sd = p.noise_floor_n + p.noise_signal_fraction * c.abs();
            let noisy = c + sd * self.noise_gain * self.rng.normal();
            self.output[axis] += self.alpha * (noisy - self.output[axis]);
        }
        self.output
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "model": "simulated_participant_v1",
            "seed": self.seed,
            "physics_rate_hz": self.physics_rate_hz,
            "params": self.params,
        })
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
        }
    }

    #[test]
    fn paretic_arm_is_slower_and_weaker_with_severity_and_loading() {
        let able =
            ParticipantParams::derive(&profile(Group::AbleBodied, 0, ArmRole::Unaffected, 0.0));
        let nonparetic =
            ParticipantParams::derive(&profile(Group::Stroke, 20, ArmRole::Nonparetic, 0.0));
        let mild = ParticipantParams::derive(&profile(Group::Stroke, 60, ArmRole::Paretic, 0.0));
        let severe = ParticipantParams::derive(&profile(Group::Stroke, 20, ArmRole::Paretic, 0.0));
        let severe_loaded =
            ParticipantParams::derive(&profile(Group::Stroke, 20, ArmRole::Paretic, 0.35));
        assert_eq!(able.motor_cutoff_hz, 3.5);
        assert_eq!(
            nonparetic, able,
            "the nonparetic arm is modelled as unaffected"
        );
        assert!(mild.motor_cutoff_hz > 3.0, "mild stroke nearly unaffected");
        assert!(severe.motor_cutoff_hz < mild.motor_cutoff_hz);
        assert!(severe_loaded.motor_cutoff_hz < severe.motor_cutoff_hz);
        assert!(severe.max_planar_force_n < able.max_planar_force_n);
        // UE-FMA is ignored for able-bodied participants.
        let able_fma =
            ParticipantParams::derive(&profile(Group::AbleBodied, 10, ArmRole::Unaffected, 0.0));
        assert_eq!(able_fma, able);
    }

    #[test]
    fn delay_line_returns_what_was_seen_n_steps_ago() {
        let mut d = DelayLine::new(3);
        let percept = |v: f64| Percept {
            theta: [v, 0.0],
            omega: [0.0; 2],
            green: false,
            haptic_force: [0.0; 2],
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

    #[test]
    fn motor_noise_after_the_low_pass_has_the_documented_size() {
        let mut params =
            ParticipantParams::derive(&profile(Group::AbleBodied, 0, ArmRole::Unaffected, 0.0));
        params.noise_signal_fraction = 0.0;
        let mut sim = SimulatedParticipant::new(params.clone(), 5, 1000.0);
        // Hold the hand exactly at the lift height with a green ball and no targets: the
        // command is zero on x, so the x output is pure filtered noise.
        let obs = Observation {
            t: 0.0,
            dt: 1e-3,
            position: [0.0, 0.0, params.lift_height_m],
            velocity: [0.0; 3],
            lifted: true,
            ball_theta: [0.0; 2],
            ball_omega: [0.0; 2],
            ball_green: true,
            targets: &[],
            target_radius_m: 0.02,
            haptic_force: [0.0; 2],
            haptics_on: false,
            loading_force_n: 0.0,
            resonance_hz: 1.0,
        };
        let n = 200_000;
        let mut sum2 = 0.0;
        for _ in 0..n {
            sum2 += sim.force(&obs)[X].powi(2);
        }
        let sd = (sum2 / f64::from(n)).sqrt();
        assert!(
            (sd - params.noise_floor_n).abs() / params.noise_floor_n < 0.05,
            "sd {sd}"
        );
    }
}
