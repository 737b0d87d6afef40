//! A trial: its specification (conditions and participant), validation, the run loop that
//! couples a participant to the task engine, and the recording it produces.

use dyad_kit::Error;
use serde::Serialize;

use crate::SIMULATOR_VERSION;
use crate::ball_in_bowl::{BallInBowl, BallInBowlConfig, BallParams};
use crate::participant::{Participant, ParticipantParams, Profile, SimulatedParticipant};
use crate::robot::{RobotParams, X, Y, Z};

/// Default ball-in-bowl trial length in s (thesis ch. 2, methods: 30-second attempts).
pub const DEFAULT_DURATION_S: f64 = 30.0;
/// Longest trial accepted, s: bounds the work and the size of one recording.
pub const MAX_DURATION_S: f64 = 600.0;
/// Ball-in-bowl recording rate in Hz (thesis ch. 3, methods: forces recorded at 20 Hz).
pub const BALL_IN_BOWL_SAMPLE_RATE_HZ: f64 = 20.0;
/// Default physics rate in Hz (SPEC §1: 1 kHz or finer).
pub const DEFAULT_PHYSICS_RATE_HZ: f64 = 1000.0;
/// Highest physics rate accepted, Hz: bounds the work of a 600 s trial to 12 M steps.
pub const MAX_PHYSICS_RATE_HZ: f64 = 20_000.0;
/// Highest resonance accepted, Hz: the assessment's spectra stop at 4 Hz (SPEC §3).
pub const MAX_RESONANCE_HZ: f64 = 4.0;
/// Highest UE-FMA total score.
pub const MAX_UE_FMA: u32 = 66;

/// Physical side of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

/// Role of the arm that performs the trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmRole {
    /// An able-bodied participant's arm.
    Unaffected,
    /// A stroke survivor's nonparetic arm.
    Nonparetic,
    /// A stroke survivor's paretic arm.
    Paretic,
}

/// Participant group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    AbleBodied,
    Stroke,
}

/// Whether the ball starts kicked or at rest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BallMotion {
    Moving,
    Still,
}

/// Conditions of a ball-in-bowl trial (mirrors `dyad.common.v1.TrialConditions`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Conditions {
    /// Resonance of the bowl in Hz, in (0, 4].
    pub resonance_hz: f64,
    /// Whether the haptic force is rendered.
    pub haptics: bool,
    pub ball: BallMotion,
    /// Recorded with the trial; the first-cut model is mirror-symmetric, so it does not change
    /// the simulation.
    pub side: Side,
    pub arm_role: ArmRole,
    /// Shoulder-abduction loading as a fraction of the maximum, in [0, 1) (the studies: 0, 0.35).
    pub loading_fraction: f64,
    /// Trial length in s; 0 means the default, 30 s.
    pub duration_s: f64,
}

/// The simulated participant (mirrors `dyad.device.v1.SimulatedParticipant`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParticipantSpec {
    pub group: Group,
    /// UE-FMA total 0-66; used for a stroke survivor's paretic arm only.
    pub ue_fma: u32,
    /// Seed of the participant's noise and of the task's targets and kicks.
    pub seed: u64,
}

/// Everything that determines a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialSpec {
    pub conditions: Conditions,
    pub participant: ParticipantSpec,
    /// Physics integration rate in Hz: >= 1000 (SPEC §1), at most 20 000, and a whole
    /// multiple of the 20 Hz recording rate.
    pub physics_rate_hz: f64,
}

impl TrialSpec {
    /// A ball-in-bowl trial at the default physics rate.
    pub fn new(conditions: Conditions, participant: ParticipantSpec) -> Self {
        TrialSpec {
            conditions,
            participant,
            physics_rate_hz: DEFAULT_PHYSICS_RATE_HZ,
        }
    }

    /// Checks every field and returns a copy with defaults filled in (duration 0 -> 30 s).
    /// Errors name the field by its path in `RunTrialRequest`.
    pub fn validated(&self) -> Result<TrialSpec, Error> {
        let c = &self.conditions;
        let f0 = c.resonance_hz;
        if !(f0.is_finite() && f0 > 0.0 && f0 <= MAX_RESONANCE_HZ) {
            return Err(Error::invalid(
                "conditions.resonance_hz",
                f0,
                "must be in (0, 4] Hz",
            ));
        }
        let d = c.duration_s;
        if !(d.is_finite() && (0.0..=MAX_DURATION_S).contains(&d)) {
            return Err(Error::invalid(
                "conditions.duration_s",
                d,
                "must be 0 (the task's default, 30 s) or in (0, 600] s",
            ));
        }
        let duration_s = if d == 0.0 { DEFAULT_DURATION_S } else { d };
        if (duration_s * BALL_IN_BOWL_SAMPLE_RATE_HZ).round() < 1.0 {
            return Err(Error::invalid(
                "conditions.duration_s",
                d,
                "must give at least one 20 Hz sample (>= 0.025 s)",
            ));
        }
        let l = c.loading_fraction;
        if !(l.is_finite() && (0.0..1.0).contains(&l)) {
            return Err(Error::invalid(
                "conditions.loading_fraction",
                l,
                "must be in [0, 1)",
            ));
        }
        let p = &self.participant;
        if p.ue_fma > MAX_UE_FMA {
            return Err(Error::invalid(
                "participant.ue_fma",
                p.ue_fma,
                "must be 0-66",
            ));
        }
        match (p.group, c.arm_role) {
            (Group::AbleBodied, ArmRole::Paretic | ArmRole::Nonparetic) => {
                return Err(Error::invalid(
                    "conditions.arm_role",
                    role_name(c.arm_role),
                    "an able-bodied participant's arm is unaffected",
                ));
            }
            (Group::Stroke, ArmRole::Unaffected) => {
                return Err(Error::invalid(
                    "conditions.arm_role",
                    role_name(c.arm_role),
                    "a stroke survivor's arm is paretic or nonparetic",
                ));
            }
            _ => {}
        }
        let r = self.physics_rate_hz;
        let steps_per_sample = r / BALL_IN_BOWL_SAMPLE_RATE_HZ;
        if !(r.is_finite()
            && (DEFAULT_PHYSICS_RATE_HZ..=MAX_PHYSICS_RATE_HZ).contains(&r)
            && (steps_per_sample - steps_per_sample.round()).abs() < 1e-9)
        {
            return Err(Error::invalid(
                "physics_rate_hz",
                r,
                "must be in [1000, 20000] Hz and a whole multiple of the 20 Hz recording rate",
            ));
        }
        let mut out = self.clone();
        out.conditions.duration_s = duration_s;
        Ok(out)
    }

    /// Number of 20 Hz samples the recording has (after validation).
    pub fn total_samples(&self) -> usize {
        let d = if self.conditions.duration_s == 0.0 {
            DEFAULT_DURATION_S
        } else {
            self.conditions.duration_s
        };
        (d * BALL_IN_BOWL_SAMPLE_RATE_HZ).round().max(0.0) as usize
    }

    /// Parameters of the simulated participant for this trial.
    pub fn participant_params(&self) -> ParticipantParams {
        ParticipantParams::derive(&Profile {
            group: self.participant.group,
            ue_fma: self.participant.ue_fma,
            arm_role: self.conditions.arm_role,
            loading_fraction: self.conditions.loading_fraction,
        })
    }
}

fn role_name(r: ArmRole) -> &'static str {
    match r {
        ArmRole::Unaffected => "unaffected",
        ArmRole::Nonparetic => "nonparetic",
        ArmRole::Paretic => "paretic",
    }
}

/// Channels of a ball-in-bowl recording, in order, with their units (device.proto).
/// `fx`, `fy`, `fz` are the participant's forces, what the load cell measures; `target_x`,
/// `target_y` the visible target nearest the bowl; `score` cumulative; masks are 0 or 1.
pub const CHANNELS: [(&str, &str); 19] = [
    ("t", "s"),
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("haptic_fx", "N"),
    ("haptic_fy", "N"),
    ("ball_theta_x", "rad"),
    ("ball_theta_y", "rad"),
    ("ball_omega_x", "rad/s"),
    ("ball_omega_y", "rad/s"),
    ("ball_energy", "J"),
    ("target_x", "m"),
    ("target_y", "m"),
    ("score", "1"),
    ("lifted", "1"),
    ("green", "1"),
];

/// One named channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub name: &'static str,
    pub unit: &'static str,
    pub values: Vec<f64>,
}

/// Outcome of a trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    /// Targets collected.
    pub score: u32,
    /// Seconds with the arm lifted, counted over the recorded samples (so it agrees with the
    /// `lifted` channel the assessment masks with).
    pub lifted_s: f64,
    /// Seconds with the ball green, counted over the recorded samples.
    pub green_s: f64,
}

/// A whole recording of one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The trial as run (validated, defaults filled in).
    pub spec: TrialSpec,
    pub sample_rate_hz: f64,
    pub physics_rate_hz: f64,
    /// In the order of [`CHANNELS`], all of the same length.
    pub channels: Vec<Channel>,
    pub summary: Summary,
    /// The full configuration (version, seed, conditions, every model parameter) as JSON.
    pub config_json: String,
}

impl Recording {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.channels.first().map_or(0, |c| c.values.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values of channel `name`, if present.
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        self.channels
            .iter()
            .find(|c| c.name == name)
            .map(|c| c.values.as_slice())
    }
}

/// Runs a ball-in-bowl trial with the simulated participant the spec describes.
pub fn run_trial(spec: &TrialSpec) -> Result<Recording, Error> {
    let spec = spec.validated()?;
    let params = spec.participant_params();
    // As if calibrated: the loading is a fraction of the participant's own maximum (SPEC §1).
    let loading_force_n = spec.conditions.loading_fraction * params.max_abduction_force_n;
    let mut participant =
        SimulatedParticipant::new(params, spec.participant.seed, spec.physics_rate_hz);
    run_ball_in_bowl(&spec, &mut participant, loading_force_n)
}

/// Runs a ball-in-bowl trial driven by any participant (simulated, replayed, ...), with the
/// robot rendering `loading_force_n` N downward on z (loading fraction times the calibrated
/// maximum abduction force; 0 for full gravity support).
pub fn run_ball_in_bowl(
    spec: &TrialSpec,
    participant: &mut dyn Participant,
    loading_force_n: f64,
) -> Result<Recording, Error> {
    let spec = spec.validated()?;
    if !(loading_force_n.is_finite() && loading_force_n >= 0.0) {
        return Err(Error::invalid(
            "loading_force_n",
            loading_force_n,
            "must be finite and >= 0",
        ));
    }
    let c = &spec.conditions;
    let cfg = BallInBowlConfig {
        ball: BallParams::for_resonance(c.resonance_hz),
        robot: RobotParams::default(),
        haptics: c.haptics,
        kick_at_start: c.ball == BallMotion::Moving,
        loading_force_n,
        physics_rate_hz: spec.physics_rate_hz,
    };
    let config_json = serde_json::to_string(&serde_json::json!({
        "simulator_version": SIMULATOR_VERSION,
        "task": "ball_in_bowl",
        "seed": spec.participant.seed,
        "spec": spec,
        "sample_rate_hz": BALL_IN_BOWL_SAMPLE_RATE_HZ,
        "task_config": cfg,
        "participant_model": participant.describe(),
    }))
    .map_err(Error::internal)?;

    let n = spec.total_samples();
    let steps_per_sample = (spec.physics_rate_hz / BALL_IN_BOWL_SAMPLE_RATE_HZ).round() as usize;
    let mut columns: Vec<Vec<f64>> = CHANNELS.iter().map(|_| Vec::with_capacity(n)).collect();
    let mut task = BallInBowl::new(cfg, spec.participant.seed);
    for k in 0..n {
        for s in 0..steps_per_sample {
            let obs = task.observation();
            let force = participant.force(&obs);
            if force.iter().any(|f| !f.is_finite()) {
                return Err(Error::invalid(
                    "participant force",
                    format!("{force:?}"),
                    "must be finite",
                ));
            }
            if s == 0 {
                // A sample holds the state at its time and the forces applied from then on.
                let row = sample_row(&task, k as f64 / BALL_IN_BOWL_SAMPLE_RATE_HZ, force);
                for (col, v) in columns.iter_mut().zip(row) {
                    col.push(v);
                }
            }
            task.step(force);
        }
    }
    if let Some(i) = columns
        .iter()
        .position(|c| c.iter().any(|v| !v.is_finite()))
    {
        return Err(Error::internal(format!(
            "non-finite value in channel {}",
            CHANNELS[i].0
        )));
    }
    let count = |name: &str| {
        let i = CHANNELS.iter().position(|(n, _)| *n == name).unwrap_or(0);
        columns[i].iter().filter(|v| **v > 0.5).count() as f64 / BALL_IN_BOWL_SAMPLE_RATE_HZ
    };
    let summary = Summary {
        score: task.score(),
        lifted_s: count("lifted"),
        green_s: count("green"),
    };
    let channels = CHANNELS
        .iter()
        .zip(columns)
        .map(|(&(name, unit), values)| Channel { name, unit, values })
        .collect();
    Ok(Recording {
        physics_rate_hz: spec.physics_rate_hz,
        spec,
        sample_rate_hz: BALL_IN_BOWL_SAMPLE_RATE_HZ,
        channels,
        summary,
        config_json,
    })
}

/// One row in the order of [`CHANNELS`].
fn sample_row(task: &BallInBowl, t: f64, force: [f64; 3]) -> [f64; 19] {
    let s = task.robot().state();
    let ball = task.ball();
    let haptic = task.haptic_force();
    let target = task.nearest_target();
    let mask = |b: bool| if b { 1.0 } else { 0.0 };
    [
        t,
        s.position[X],
        s.position[Y],
        s.position[Z],
        force[X],
        force[Y],
        force[Z],
        haptic[0],
        haptic[1],
        ball.theta[0],
        ball.theta[1],
        ball.omega[0],
        ball.omega[1],
        task.energy(),
        target[0],
        target[1],
        f64::from(task.score()),
        mask(task.lifted()),
        mask(task.green()),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    const STUDY_RESONANCES_HZ: [f64; 4] = [0.5, 1.0, 1.5, 2.5];

    fn able_bodied(resonance_hz: f64, haptics: bool, seed: u64) -> TrialSpec {
        TrialSpec::new(
            Conditions {
                resonance_hz,
                haptics,
                ball: BallMotion::Moving,
                side: Side::Right,
                arm_role: ArmRole::Unaffected,
                loading_fraction: 0.0,
                duration_s: 0.0,
            },
            ParticipantSpec {
                group: Group::AbleBodied,
                ue_fma: 0,
                seed,
            },
        )
    }

    fn paretic(resonance_hz: f64, ue_fma: u32, loading_fraction: f64, seed: u64) -> TrialSpec {
        let mut spec = able_bodied(resonance_hz, true, seed);
        spec.participant.group = Group::Stroke;
        spec.participant.ue_fma = ue_fma;
        spec.conditions.arm_role = ArmRole::Paretic;
        spec.conditions.side = Side::Left;
        spec.conditions.loading_fraction = loading_fraction;
        spec
    }

    fn channel<'a>(rec: &'a Recording, name: &str) -> &'a [f64] {
        rec.channel(name)
            .unwrap_or_else(|| panic!("no channel {name}"))
    }

    /// Valid seconds (arm lifted, ball not green) and the energy@frequency of the combined x/y
    /// force spectrum at each of `centres` (window +-0.3 Hz), by SPEC §3's standard method:
    /// mean of the valid samples removed, masked samples zeroed, DC excluded, 0 < f <= 4 Hz,
    /// each axis normalised to unit energy, amplitudes combined and renormalised. A direct
    /// DFT: 600 samples make it cheap, and the assessment crate is not a dependency.
    fn valid_time_and_energy_at(rec: &Recording, centres: &[f64]) -> (f64, Vec<f64>) {
        let lifted = channel(rec, "lifted");
        let green = channel(rec, "green");
        let valid: Vec<bool> = lifted
            .iter()
            .zip(green)
            .map(|(l, g)| *l > 0.5 && *g < 0.5)
            .collect();
        let n_valid = valid.iter().filter(|v| **v).count();
        let fs = rec.sample_rate_hz;
        let n = valid.len();
        let df = fs / n as f64;
        let bins: Vec<usize> = (1..=n / 2).filter(|k| *k as f64 * df <= 4.0).collect();
        let mut combined = vec![0.0; bins.len()];
        for name in ["fx", "fy"] {
            let f = channel(rec, name);
            let mean = f
                .iter()
                .zip(&valid)
                .filter(|(_, v)| **v)
                .map(|(x, _)| x)
                .sum::<f64>()
                / n_valid.max(1) as f64;
            let x: Vec<f64> = f
                .iter()
                .zip(&valid)
                .map(|(x, v)| if *v { x - mean } else { 0.0 })
                .collect();
            let power: Vec<f64> = bins
                .iter()
                .map(|&k| {
                    let (mut re, mut im) = (0.0, 0.0);
                    for (j, v) in x.iter().enumerate() {
                        let ph = std::f64::consts::TAU * (k * j) as f64 / n as f64;
                        re += v * ph.cos();
                        im -= v * ph.sin();
                    }
                    re * re + im * im
                })
                .collect();
            let energy: f64 = power.iter().sum::<f64>() * df;
            for (c, p) in combined.iter_mut().zip(&power) {
                *c += (p / energy).sqrt();
            }
        }
        let total: f64 = combined.iter().map(|a| a * a).sum::<f64>() * df;
        let at = centres
            .iter()
            .map(|c| {
                bins.iter()
                    .zip(&combined)
                    .filter(|(k, _)| (**k as f64 * df - c).abs() <= 0.3 + 1e-9)
                    .map(|(_, a)| a * a * df)
                    .sum::<f64>()
                    / total
            })
            .collect();
        (n_valid as f64 / fs, at)
    }

    #[test]
    fn recording_has_the_documented_shape() {
        let rec = run_trial(&able_bodied(1.0, true, 1)).unwrap();
        assert_eq!(rec.sample_rate_hz, 20.0);
        assert_eq!(rec.physics_rate_hz, 1000.0);
        assert_eq!(rec.spec.conditions.duration_s, 30.0, "default filled in");
        assert_eq!(rec.len(), 600);
        let names: Vec<&str> = rec.channels.iter().map(|c| c.name).collect();
        let expected: Vec<&str> = CHANNELS.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, expected);
        for c in &rec.channels {
            assert_eq!(c.values.len(), 600, "{}", c.name);
            assert!(c.values.iter().all(|v| v.is_finite()), "{}", c.name);
        }
        for mask in ["lifted", "green"] {
            assert!(
                channel(&rec, mask).iter().all(|v| *v == 0.0 || *v == 1.0),
                "{mask}"
            );
        }
        for (k, t) in channel(&rec, "t").iter().enumerate() {
            assert_eq!(*t, k as f64 / 20.0);
        }
        let score = channel(&rec, "score");
        assert!(score.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1.0));
        assert_eq!(score.last().copied(), Some(f64::from(rec.summary.score)));
        let lifted_s = channel(&rec, "lifted").iter().sum::<f64>() / 20.0;
        assert_eq!(rec.summary.lifted_s, lifted_s);
        // Haptics on: 0.5 N whenever the ball is off the bottom.
        let (hx, hy) = (channel(&rec, "haptic_fx"), channel(&rec, "haptic_fy"));
        assert!(
            hx.iter()
                .zip(hy)
                .all(|(x, y)| (x.hypot(*y) - 0.5).abs() < 1e-9)
        );
        // The energy channel is the ball's energy from the recorded angles (SPEC §1).
        let h = crate::ball_in_bowl::length_for_resonance(1.0);
        let (tx, ty) = (channel(&rec, "ball_theta_x"), channel(&rec, "ball_theta_y"));
        let (wx, wy) = (channel(&rec, "ball_omega_x"), channel(&rec, "ball_omega_y"));
        for i in (0..600).step_by(37) {
            let e = 9.81 * h * (1.0 - tx[i].cos() * ty[i].cos())
                + 0.5 * h * h * (wx[i].powi(2) + wy[i].powi(2));
            assert!((channel(&rec, "ball_energy")[i] - e).abs() < 1e-12);
            assert_eq!(
                channel(&rec, "green")[i],
                if e < 0.3 * 9.81 * h { 1.0 } else { 0.0 }
            );
        }
    }

    #[test]
    fn durations_and_physics_rates_set_the_length() {
        let mut spec = able_bodied(1.5, false, 2);
        spec.conditions.duration_s = 2.5;
        spec.physics_rate_hz = 2000.0;
        let rec = run_trial(&spec).unwrap();
        assert_eq!(rec.len(), 50);
        assert_eq!(rec.physics_rate_hz, 2000.0);
        // Haptics off: nothing rendered.
        assert!(channel(&rec, "haptic_fx").iter().all(|v| *v == 0.0));
    }

    #[test]
    fn same_seed_same_recording_other_seed_differs() {
        let a = run_trial(&able_bodied(1.0, true, 7)).unwrap();
        let b = run_trial(&able_bodied(1.0, true, 7)).unwrap();
        let c = run_trial(&able_bodied(1.0, true, 8)).unwrap();
        assert_eq!(a, b);
        assert_ne!(channel(&a, "fx"), channel(&c, "fx"));
        assert_ne!(channel(&a, "target_x"), channel(&c, "target_x"));
        assert_ne!(
            a.config_json, c.config_json,
            "the seed is in the configuration"
        );
    }

    #[test]
    fn config_json_records_seed_and_every_model_parameter() {
        let rec = run_trial(&paretic(1.5, 30, 0.35, 99)).unwrap();
        let v: serde_json::Value = serde_json::from_str(&rec.config_json).unwrap();
        assert_eq!(v["seed"], 99);
        assert_eq!(v["simulator_version"], crate::SIMULATOR_VERSION);
        assert_eq!(v["spec"]["conditions"]["arm_role"], "paretic");
        assert_eq!(v["task_config"]["robot"]["mass_kg"], 4.0);
        assert_eq!(v["task_config"]["ball"]["resonance_hz"], 1.5);
        let params = &v["participant_model"]["params"];
        let expected = serde_json::to_value(rec.spec.participant_params()).unwrap();
        assert_eq!(params, &expected);
        assert!(params["motor_cutoff_hz"].as_f64().is_some_and(|f| f < 3.5));
        // Loading: 35 % of the participant's own maximum abduction force.
        let max_abd = params["max_abduction_force_n"].as_f64().unwrap();
        let load = v["task_config"]["loading_force_n"].as_f64().unwrap();
        assert!((load - 0.35 * max_abd).abs() < 1e-12);
    }

    #[test]
    fn still_ball_starts_at_rest_and_moving_ball_starts_kicked() {
        let mut spec = able_bodied(1.0, false, 3);
        spec.conditions.ball = BallMotion::Still;
        let still = run_trial(&spec).unwrap();
        assert_eq!(channel(&still, "ball_energy")[0], 0.0);
        assert_eq!(channel(&still, "green")[0], 1.0);
        assert!(
            still.summary.score >= 1,
            "targets collected with a still ball"
        );
        // Each collection kicks the ball, even in the still condition.
        assert!(channel(&still, "green").contains(&0.0));
        let moving = run_trial(&able_bodied(1.0, false, 3)).unwrap();
        assert_eq!(channel(&moving, "green")[0], 0.0);
        assert!(
            (channel(&moving, "ball_theta_x")[0].hypot(channel(&moving, "ball_theta_y")[0])
                - std::f64::consts::PI / 3.5)
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn simulated_participant_plays_the_task_at_every_resonance() {
        // SPEC §1 first-cut goals: the arm stays lifted, targets are collected at 0.5-1.5 Hz,
        // there is enough valid time to score (SPEC §3: 1.25 s), and the force spectrum
        // peaks at the task's resonance (thesis H1).
        for haptics in [true, false] {
            for (i, f0) in STUDY_RESONANCES_HZ.into_iter().enumerate() {
                let rec = run_trial(&able_bodied(f0, haptics, 21)).unwrap();
                let what = format!("f0 {f0} haptics {haptics}: {:?}", rec.summary);
                let (valid_s, energy) = valid_time_and_energy_at(&rec, &STUDY_RESONANCES_HZ);
                assert!(valid_s > 1.25, "{what}: valid {valid_s} s");
                assert!(rec.summary.lifted_s > 0.8 * 30.0, "{what}");
                if haptics && f0 <= 1.5 {
                    assert!(rec.summary.score >= 1, "{what}");
                }
                assert!(energy[i] > 0.3, "{what}: energy@resonance {energy:?}");
                for (j, e) in energy.iter().enumerate() {
                    if j != i {
                        assert!(energy[i] > *e, "{what}: energy@frequency {energy:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn paretic_arm_under_loading_still_plays() {
        for f0 in [1.0, 2.5] {
            let rec = run_trial(&paretic(f0, 25, 0.35, 5)).unwrap();
            let what = format!("f0 {f0}: {:?}", rec.summary);
            assert!(rec.summary.lifted_s > 0.8 * 30.0, "{what}");
            assert!(rec.summary.score >= 1, "{what}");
            let (valid_s, _) = valid_time_and_energy_at(&rec, &[f0]);
            assert!(valid_s > 1.25, "{what}");
            // The participant carries the load: mean fz while lifted is about the load.
            let load = 0.35 * rec.spec.participant_params().max_abduction_force_n;
            let fz = channel(&rec, "fz");
            let lifted = channel(&rec, "lifted");
            let (sum, n) = fz
                .iter()
                .zip(lifted)
                .filter(|(_, l)| **l == 1.0)
                .fold((0.0, 0.0), |(s, n), (f, _)| (s + f, n + 1.0));
            assert!(
                (sum / n - load).abs() < 1.0,
                "{what}: mean fz {} vs load {load}",
                sum / n
            );
        }
    }

    fn assert_invalid(spec: &TrialSpec, field: &str) {
        match run_trial(spec) {
            Err(Error::InvalidArgument(msg)) => {
                assert!(msg.starts_with(&format!("{field} = ")), "{msg}");
            }
            other => panic!("{field}: expected InvalidArgument, got {other:?}"),
        }
    }

    #[test]
    fn validation_errors_name_the_field() {
        let ok = able_bodied(1.0, false, 0);
        for f0 in [0.0, -1.0, 5.0, f64::NAN, f64::INFINITY] {
            let mut s = ok.clone();
            s.conditions.resonance_hz = f0;
            assert_invalid(&s, "conditions.resonance_hz");
        }
        let mut s = ok.clone();
        s.conditions.resonance_hz = 5.0;
        assert_eq!(
            run_trial(&s).err().map(|e| e.to_string()),
            Some("conditions.resonance_hz = 5: must be in (0, 4] Hz".to_string())
        );
        for d in [-1.0, 600.5, f64::NAN, 0.01] {
            let mut s = ok.clone();
            s.conditions.duration_s = d;
            assert_invalid(&s, "conditions.duration_s");
        }
        for l in [-0.1, 1.0, 2.0, f64::NAN] {
            let mut s = ok.clone();
            s.conditions.loading_fraction = l;
            assert_invalid(&s, "conditions.loading_fraction");
        }
        let mut s = paretic(1.0, 67, 0.0, 0);
        assert_invalid(&s, "participant.ue_fma");
        s.participant.ue_fma = 66;
        assert!(run_trial(&s).is_ok(), "66 is the maximum");
        let mut s = ok.clone();
        s.conditions.arm_role = ArmRole::Paretic;
        assert_invalid(&s, "conditions.arm_role");
        let mut s = paretic(1.0, 30, 0.0, 0);
        s.conditions.arm_role = ArmRole::Unaffected;
        assert_invalid(&s, "conditions.arm_role");
        for r in [999.0, 1010.0, 1e9, f64::NAN] {
            let mut s = ok.clone();
            s.physics_rate_hz = r;
            assert_invalid(&s, "physics_rate_hz");
        }
        // Edges that are accepted.
        let mut s = ok.clone();
        s.conditions.resonance_hz = 4.0;
        s.conditions.duration_s = 1.0;
        s.conditions.loading_fraction = 0.35;
        assert!(run_trial(&s).is_ok());
    }
}
