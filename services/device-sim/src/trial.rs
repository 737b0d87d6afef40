//! A trial: its specification (task, conditions, participant), validation, the run loop that
//! couples a participant to a task engine ([`TrialRun`]), and the recording it produces.
//!
//! [`TrialRun`] advances one recording period at a time (the physics substeps inside), so the
//! same loop serves `RunTrial` (a simulated or replay participant, as fast as possible) and
//! `Interact` (a device or person in the loop, in real time or lockstep).

use dyad_kit::Error;
use serde::Serialize;

use crate::SIMULATOR_VERSION;
use crate::ball_in_bowl::{BallInBowl, BallInBowlConfig, BallParams};
use crate::calibration::{Calibration, Workspace, calibrate_simulated};
use crate::human::{ArmParams, PersonTraits, Profile, SimulatedParticipant};
use crate::nail_and_hammer::{NailAndHammer, NailConfig, NailParams};
use crate::object_hit::{ObjectHit, ObjectHitConfig, ObjectHitParams};
use crate::open_loop::{OpenLoop, OpenLoopConfig, OpenLoopParams};
use crate::participant::{HandForces, Observation, Participant, Scene};
use crate::robot::{Robot, RobotParams, X, Y, Z};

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
/// Maximum abduction force assumed when no calibration is given, N (the typical person).
pub const DEFAULT_MAX_ABDUCTION_FORCE_N: f64 = 40.0;

/// Which task a trial runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    BallInBowl,
    NailAndHammer,
    ObjectHit,
    OpenLoop,
}

impl TaskKind {
    /// Recording rate, Hz (SPEC §1: 20, 50, 200; open loop: see `open_loop`).
    pub fn sample_rate_hz(self) -> f64 {
        match self {
            TaskKind::BallInBowl => BALL_IN_BOWL_SAMPLE_RATE_HZ,
            TaskKind::NailAndHammer => 50.0,
            TaskKind::ObjectHit => 200.0,
            TaskKind::OpenLoop => 100.0,
        }
    }

    /// Trial length when the request leaves it at 0, s (SPEC §1: 30 s, 20 s, about 2 min,
    /// three 10 s efforts).
    pub fn default_duration_s(self) -> f64 {
        match self {
            TaskKind::BallInBowl => DEFAULT_DURATION_S,
            TaskKind::NailAndHammer => 20.0,
            TaskKind::ObjectHit => 120.0,
            TaskKind::OpenLoop => 30.0,
        }
    }

    /// The task's name as the CLI and `config_json` spell it.
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::BallInBowl => "ball-in-bowl",
            TaskKind::NailAndHammer => "nail-and-hammer",
            TaskKind::ObjectHit => "object-hit",
            TaskKind::OpenLoop => "open-loop",
        }
    }

    /// Channels of this task's recordings, in order, with units.
    pub fn channels(self) -> &'static [(&'static str, &'static str)] {
        match self {
            TaskKind::BallInBowl => &CHANNELS,
            TaskKind::NailAndHammer => &NAIL_CHANNELS,
            TaskKind::ObjectHit => &OBJECT_HIT_CHANNELS,
            TaskKind::OpenLoop => &OPEN_LOOP_CHANNELS,
        }
    }
}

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

impl ArmRole {
    /// The role of the other arm of the same person.
    pub fn other(self) -> ArmRole {
        match self {
            ArmRole::Unaffected => ArmRole::Unaffected,
            ArmRole::Nonparetic => ArmRole::Paretic,
            ArmRole::Paretic => ArmRole::Nonparetic,
        }
    }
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

/// Conditions of a trial (mirrors `dyad.common.v1.TrialConditions`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Conditions {
    pub task: TaskKind,
    /// Resonance of the bowl in Hz, in (0, 4]; ball-in-bowl only (ignored elsewhere).
    pub resonance_hz: f64,
    /// Whether the task's haptics are rendered (ball-in-bowl: the ball force; object hit: the
    /// contact pulses). The nail is always rendered: it is the task (SPEC §1).
    pub haptics: bool,
    pub ball: BallMotion,
    /// The arm's side. The model is mirror-symmetric, so it changes the simulation only in
    /// the bimanual object-hit task (which hand is the tested one).
    pub side: Side,
    pub arm_role: ArmRole,
    /// Shoulder-abduction loading as a fraction of the maximum, in [0, 1) (the studies: 0, 0.35).
    pub loading_fraction: f64,
    /// Trial length in s; 0 means the task's default.
    pub duration_s: f64,
}

/// The simulated participant (mirrors `dyad.device.v1.SimulatedParticipant`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParticipantSpec {
    pub group: Group,
    /// UE-FMA total 0-66; used for a stroke survivor's paretic arm only.
    pub ue_fma: u32,
    /// Seed of the trial: the participant's noise and the task's targets, kicks and nails.
    pub seed: u64,
    /// Seed of the person's traits ([`PersonTraits::drawn`]); `None` is the typical person.
    pub person_seed: Option<u64>,
}

impl ParticipantSpec {
    pub fn traits(&self) -> PersonTraits {
        self.person_seed
            .map_or_else(PersonTraits::typical, PersonTraits::drawn)
    }
}

/// Everything that determines a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialSpec {
    pub conditions: Conditions,
    pub participant: ParticipantSpec,
    /// Physics integration rate in Hz: >= 1000 (SPEC §1), at most 20 000, and a whole
    /// multiple of the task's recording rate.
    pub physics_rate_hz: f64,
}

impl TrialSpec {
    /// A trial at the default physics rate.
    pub fn new(conditions: Conditions, participant: ParticipantSpec) -> Self {
        TrialSpec {
            conditions,
            participant,
            physics_rate_hz: DEFAULT_PHYSICS_RATE_HZ,
        }
    }

    /// Recording rate of the trial's task, Hz.
    pub fn sample_rate_hz(&self) -> f64 {
        self.conditions.task.sample_rate_hz()
    }

    /// Checks every field and returns a copy with defaults filled in (duration 0 -> the
    /// task's default). Errors name the field by its path in `RunTrialRequest`.
    pub fn validated(&self) -> Result<TrialSpec, Error> {
        let c = &self.conditions;
        let f0 = c.resonance_hz;
        if c.task == TaskKind::BallInBowl && !(f0.is_finite() && f0 > 0.0 && f0 <= MAX_RESONANCE_HZ)
        {
            return Err(Error::invalid(
                "conditions.resonance_hz",
                f0,
                "must be in (0, 4] Hz",
            ));
        }
        if !f0.is_finite() {
            return Err(Error::invalid(
                "conditions.resonance_hz",
                f0,
                "must be finite",
            ));
        }
        let d = c.duration_s;
        if !(d.is_finite() && (0.0..=MAX_DURATION_S).contains(&d)) {
            return Err(Error::invalid(
                "conditions.duration_s",
                d,
                "must be 0 (the task's default) or in (0, 600] s",
            ));
        }
        let fs = c.task.sample_rate_hz();
        let duration_s = if d == 0.0 {
            c.task.default_duration_s()
        } else {
            d
        };
        if (duration_s * fs).round() < 1.0 {
            return Err(Error::invalid(
                "conditions.duration_s",
                d,
                &format!("must give at least one {fs} Hz sample"),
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
        let steps_per_sample = r / fs;
        if !(r.is_finite()
            && (DEFAULT_PHYSICS_RATE_HZ..=MAX_PHYSICS_RATE_HZ).contains(&r)
            && (steps_per_sample - steps_per_sample.round()).abs() < 1e-9)
        {
            return Err(Error::invalid(
                "physics_rate_hz",
                r,
                &format!(
                    "must be in [1000, 20000] Hz and a whole multiple of the {fs} Hz recording rate"
                ),
            ));
        }
        let mut out = self.clone();
        out.conditions.duration_s = duration_s;
        Ok(out)
    }

    /// Number of samples the recording has (after validation).
    pub fn total_samples(&self) -> usize {
        let c = &self.conditions;
        let d = if c.duration_s == 0.0 {
            c.task.default_duration_s()
        } else {
            c.duration_s
        };
        (d * c.task.sample_rate_hz()).round().max(0.0) as usize
    }

    fn profile(&self, arm_role: ArmRole, loading_fraction: f64) -> Profile {
        Profile {
            group: self.participant.group,
            ue_fma: self.participant.ue_fma,
            arm_role,
            loading_fraction,
            traits: self.participant.traits(),
        }
    }

    /// Parameters of the simulated participant's tested arm for this trial.
    pub fn participant_params(&self) -> ArmParams {
        let c = &self.conditions;
        ArmParams::derive(&self.profile(c.arm_role, c.loading_fraction))
    }

    /// Parameters of the other arm (object hit; it is not loaded).
    pub fn other_arm_params(&self) -> ArmParams {
        ArmParams::derive(&self.profile(self.conditions.arm_role.other(), 0.0))
    }
}

pub(crate) fn role_name(r: ArmRole) -> &'static str {
    match r {
        ArmRole::Unaffected => "unaffected",
        ArmRole::Nonparetic => "nonparetic",
        ArmRole::Paretic => "paretic",
    }
}

/// What the robot knows from calibration when a trial starts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Setup {
    /// Downward load on z, N: loading fraction times the measured maximum abduction force.
    pub loading_force_n: f64,
    /// Where ball-in-bowl targets are placed.
    pub workspace: Workspace,
    /// The calibration the setup came from, if any.
    pub calibration: Option<Calibration>,
}

impl Setup {
    /// From a calibration (measured in the lab or simulated).
    pub fn from_calibration(spec: &TrialSpec, calibration: Calibration) -> Self {
        Setup {
            loading_force_n: spec.conditions.loading_fraction * calibration.max_abduction_force_n,
            workspace: calibration.workspace.clone(),
            calibration: Some(calibration),
        }
    }

    /// Without a calibration: the typical maximum abduction force and the first cut's
    /// +-0.15 m target square.
    pub fn uncalibrated(spec: &TrialSpec) -> Self {
        Setup {
            loading_force_n: spec.conditions.loading_fraction * DEFAULT_MAX_ABDUCTION_FORCE_N,
            workspace: Workspace::rectangle([-0.15, 0.15], [-0.15, 0.15]),
            calibration: None,
        }
    }
}

/// Channels of a ball-in-bowl recording, in order, with their units (device.proto).
/// `fx`, `fy`, `fz` are the participant's forces, what the load cell measures; `target_x`,
/// `target_y` the visible target nearest the bowl; `score` cumulative; masks are 0 or 1;
/// `green` is 1 while a moving ball is green (always 0 with a still ball, which is not in
/// play: the standard method then keeps every lifted sample).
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

/// Nail-and-hammer channels: the common ones, the active nail (angle, head position, hits
/// on it, nails completed), then score (total hits), lifted, and green (always 0: no ball).
pub const NAIL_CHANNELS: [(&str, &str); 17] = [
    ("t", "s"),
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("haptic_fx", "N"),
    ("haptic_fy", "N"),
    ("nail_angle_deg", "deg"),
    ("nail_head_x", "m"),
    ("nail_head_y", "m"),
    ("nail_hits", "1"),
    ("nails_done", "1"),
    ("score", "1"),
    ("lifted", "1"),
    ("green", "1"),
];

/// Open-loop channels: the common ones, the effort number (1-3), score (0), lifted, green (0).
pub const OPEN_LOOP_CHANNELS: [(&str, &str); 13] = [
    ("t", "s"),
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("haptic_fx", "N"),
    ("haptic_fy", "N"),
    ("effort", "1"),
    ("score", "1"),
    ("lifted", "1"),
    ("green", "1"),
];

/// Object-hit channels: the tested hand's common ones, the other hand's position, force and
/// pulse, the balls on screen and released so far, hits by each hand and misses, then score
/// (all hits), lifted, green (0).
pub const OBJECT_HIT_CHANNELS: [(&str, &str); 23] = [
    ("t", "s"),
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("fx", "N"),
    ("fy", "N"),
    ("fz", "N"),
    ("haptic_fx", "N"),
    ("haptic_fy", "N"),
    ("other_x", "m"),
    ("other_y", "m"),
    ("other_fx", "N"),
    ("other_fy", "N"),
    ("other_haptic_fx", "N"),
    ("other_haptic_fy", "N"),
    ("balls_on_screen", "1"),
    ("balls_released", "1"),
    ("hits", "1"),
    ("other_hits", "1"),
    ("misses", "1"),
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

/// Whether a recording ran to its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialStatus {
    /// Every sample was recorded.
    Complete,
    /// The trial stopped early (the client left, or sent something invalid); the recording
    /// holds the samples up to then and must not be stored as a complete trial.
    Aborted,
}

/// Outcome of a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The task's score: targets collected, nail hits, objects hit.
    pub score: u32,
    /// Seconds with the arm lifted, counted over the recorded samples (so it agrees with the
    /// `lifted` channel the assessment masks with).
    pub lifted_s: f64,
    /// Seconds with the ball green, counted over the recorded samples.
    pub green_s: f64,
    pub status: TrialStatus,
    /// Samples recorded and samples the trial was to have.
    pub samples: usize,
    pub total_samples: usize,
    /// Real-time Interact: periods that ran on the held force because no input had arrived,
    /// and inputs that arrived after their period had passed (applied to the next one).
    pub missed_inputs: u64,
    pub late_inputs: u64,
    /// Why the trial was aborted, if it was.
    pub abort_reason: Option<String>,
}

/// A whole recording of one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The trial as run (validated, defaults filled in).
    pub spec: TrialSpec,
    pub sample_rate_hz: f64,
    pub physics_rate_hz: f64,
    /// In the order of the task's channel list, all of the same length.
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

    /// The forces of every sample, as a replay participant plays them back.
    pub fn forces(&self) -> Vec<HandForces> {
        let col = |n: &str| {
            self.channel(n)
                .map(<[f64]>::to_vec)
                .unwrap_or_else(|| vec![0.0; self.len()])
        };
        let (fx, fy, fz, ox, oy) = (
            col("fx"),
            col("fy"),
            col("fz"),
            col("other_fx"),
            col("other_fy"),
        );
        (0..self.len())
            .map(|k| HandForces {
                primary: [fx[k], fy[k], fz[k]],
                other: [ox[k], oy[k]],
            })
            .collect()
    }
}

/// The task engine of a trial.
#[derive(Debug, Clone)]
enum Engine {
    Ball(Box<BallInBowl>),
    Nail(NailAndHammer),
    Open(OpenLoop),
    Hit(Box<ObjectHit>),
}

impl Engine {
    fn robot(&self) -> &Robot {
        match self {
            Engine::Ball(e) => e.robot(),
            Engine::Nail(e) => e.robot(),
            Engine::Open(e) => e.robot(),
            Engine::Hit(e) => e.robot(),
        }
    }

    fn robot_mut(&mut self) -> &mut Robot {
        match self {
            Engine::Ball(e) => e.robot_mut(),
            Engine::Nail(e) => e.robot_mut(),
            Engine::Open(e) => e.robot_mut(),
            Engine::Hit(e) => e.robot_mut(),
        }
    }

    fn haptic_force(&self) -> [f64; 2] {
        match self {
            Engine::Ball(e) => e.haptic_force(),
            Engine::Nail(e) => e.haptic_force(),
            Engine::Open(_) => [0.0; 2],
            Engine::Hit(e) => e.haptic_forces().0,
        }
    }

    fn score(&self) -> u32 {
        match self {
            Engine::Ball(e) => e.score(),
            Engine::Nail(e) => e.hits(),
            Engine::Open(_) => 0,
            Engine::Hit(e) => {
                let (a, b) = e.hits();
                a + b
            }
        }
    }

    fn green(&self) -> bool {
        match self {
            Engine::Ball(e) => e.config().ball_moving && e.green(),
            _ => false,
        }
    }

    fn step(&mut self, f: &HandForces) {
        match self {
            Engine::Ball(e) => {
                e.step(f.primary);
            }
            Engine::Nail(e) => e.step(f.primary),
            Engine::Open(e) => e.step(f.primary),
            Engine::Hit(e) => e.step(f.primary, f.other),
        }
    }

    fn observation(
        &self,
        sample_index: usize,
        dt: f64,
        t: f64,
        haptics_on: bool,
        load: f64,
    ) -> Observation<'_> {
        let s = self.robot().state();
        let (other_position, other_velocity, other_haptic_force) = match self {
            Engine::Hit(e) => {
                let (p, v) = e.other_state();
                (p, v, e.haptic_forces().1)
            }
            _ => ([0.0; 2], [0.0; 2], [0.0; 2]),
        };
        let scene = match self {
            Engine::Ball(e) => Scene::BallInBowl(e.view()),
            Engine::Nail(e) => Scene::NailAndHammer(e.view()),
            Engine::Open(e) => Scene::OpenLoop(e.view()),
            Engine::Hit(e) => Scene::ObjectHit(e.view()),
        };
        Observation {
            t,
            dt,
            sample_index,
            position: s.position,
            velocity: s.velocity,
            lifted: self.robot().lifted(),
            haptic_force: self.haptic_force(),
            haptics_on,
            loading_force_n: load,
            other_position,
            other_velocity,
            other_haptic_force,
            scene,
        }
    }

    /// One row in the order of the task's channels: the state at time `t` and the forces
    /// applied from then on.
    fn row(&self, t: f64, f: &HandForces, out: &mut Vec<f64>) {
        out.clear();
        let s = self.robot().state();
        let haptic = self.haptic_force();
        let mask = |b: bool| if b { 1.0 } else { 0.0 };
        out.extend_from_slice(&[
            t,
            s.position[X],
            s.position[Y],
            s.position[Z],
            f.primary[X],
            f.primary[Y],
            f.primary[Z],
            haptic[0],
            haptic[1],
        ]);
        match self {
            Engine::Ball(e) => {
                let ball = e.ball();
                let target = e.nearest_target();
                out.extend_from_slice(&[
                    ball.theta[0],
                    ball.theta[1],
                    ball.omega[0],
                    ball.omega[1],
                    e.energy(),
                    target[0],
                    target[1],
                ]);
            }
            Engine::Nail(e) => {
                let v = e.view();
                out.extend_from_slice(&[
                    v.angle_rad.to_degrees(),
                    v.head[0],
                    v.head[1],
                    f64::from(v.hits_on_nail),
                    f64::from(e.nails_done()),
                ]);
            }
            Engine::Open(e) => out.push(f64::from(e.view().effort)),
            Engine::Hit(e) => {
                let (p, _) = e.other_state();
                let (_, ho) = e.haptic_forces();
                let (hp, hother) = e.hits();
                out.extend_from_slice(&[
                    p[0],
                    p[1],
                    f.other[0],
                    f.other[1],
                    ho[0],
                    ho[1],
                    e.on_screen() as f64,
                    e.released() as f64,
                    f64::from(hp),
                    f64::from(hother),
                    f64::from(e.misses()),
                ]);
            }
        }
        out.extend_from_slice(&[
            f64::from(self.score()),
            mask(self.robot().lifted()),
            mask(self.green()),
        ]);
    }
}

/// A trial being run, one recording period at a time.
#[derive(Debug, Clone)]
pub struct TrialRun {
    spec: TrialSpec,
    setup: Setup,
    engine: Engine,
    steps_per_sample: usize,
    dt: f64,
    total: usize,
    /// Recording periods done so far.
    k: usize,
    step_index: u64,
    channels: &'static [(&'static str, &'static str)],
    columns: Vec<Vec<f64>>,
    row: Vec<f64>,
    config_json: String,
    missed_inputs: u64,
    late_inputs: u64,
}

impl TrialRun {
    /// A trial at t = 0 for `spec` (validated here) with `setup`; `participant_model` goes
    /// into `config_json` (the participant's `describe()`).
    pub fn new(
        spec: &TrialSpec,
        setup: Setup,
        participant_model: serde_json::Value,
    ) -> Result<Self, Error> {
        let spec = spec.validated()?;
        if !(setup.loading_force_n.is_finite() && setup.loading_force_n >= 0.0) {
            return Err(Error::invalid(
                "loading_force_n",
                setup.loading_force_n,
                "must be finite and >= 0",
            ));
        }
        let c = &spec.conditions;
        let seed = spec.participant.seed;
        let robot = RobotParams::default();
        let load = setup.loading_force_n;
        let rate = spec.physics_rate_hz;
        let (engine, task_config) = match c.task {
            TaskKind::BallInBowl => {
                let cfg = BallInBowlConfig {
                    ball: BallParams::for_resonance(c.resonance_hz),
                    robot,
                    haptics: c.haptics,
                    ball_moving: c.ball == BallMotion::Moving,
                    workspace: setup.workspace.clone(),
                    loading_force_n: load,
                    physics_rate_hz: rate,
                };
                let json = serde_json::to_value(&cfg).map_err(Error::internal)?;
                (Engine::Ball(Box::new(BallInBowl::new(cfg, seed))), json)
            }
            TaskKind::NailAndHammer => {
                let cfg = NailConfig {
                    nail: NailParams::default(),
                    robot,
                    loading_force_n: load,
                    physics_rate_hz: rate,
                };
                let json = serde_json::to_value(&cfg).map_err(Error::internal)?;
                (Engine::Nail(NailAndHammer::new(cfg, seed)), json)
            }
            TaskKind::OpenLoop => {
                let mut test = OpenLoopParams::default();
                // A shorter or longer trial keeps three equal efforts.
                test.effort_s = c.duration_s / f64::from(test.efforts);
                let cfg = OpenLoopConfig {
                    test,
                    robot,
                    loading_force_n: load,
                    physics_rate_hz: rate,
                };
                let json = serde_json::to_value(&cfg).map_err(Error::internal)?;
                (Engine::Open(OpenLoop::new(cfg)), json)
            }
            TaskKind::ObjectHit => {
                let cfg = ObjectHitConfig {
                    task: ObjectHitParams::default(),
                    robot,
                    primary_is_right: c.side == Side::Right,
                    haptics: c.haptics,
                    loading_force_n: load,
                    physics_rate_hz: rate,
                };
                let json = serde_json::to_value(&cfg).map_err(Error::internal)?;
                (Engine::Hit(Box::new(ObjectHit::new(cfg, seed))), json)
            }
        };
        let fs = c.task.sample_rate_hz();
        let config_json = serde_json::to_string(&serde_json::json!({
            "simulator_version": SIMULATOR_VERSION,
            "task": c.task,
            "seed": seed,
            "spec": spec,
            "sample_rate_hz": fs,
            "setup": setup,
            "task_config": task_config,
            "participant_model": participant_model,
        }))
        .map_err(Error::internal)?;
        let total = spec.total_samples();
        let channels = c.task.channels();
        Ok(TrialRun {
            steps_per_sample: (rate / fs).round() as usize,
            dt: 1.0 / rate,
            total,
            k: 0,
            step_index: 0,
            columns: channels.iter().map(|_| Vec::with_capacity(total)).collect(),
            row: Vec::with_capacity(channels.len()),
            channels,
            config_json,
            engine,
            setup,
            spec,
            missed_inputs: 0,
            late_inputs: 0,
        })
    }

    pub fn spec(&self) -> &TrialSpec {
        &self.spec
    }

    pub fn setup(&self) -> &Setup {
        &self.setup
    }

    pub fn config_json(&self) -> &str {
        &self.config_json
    }

    pub fn channels(&self) -> &'static [(&'static str, &'static str)] {
        self.channels
    }

    /// Samples recorded so far, and in all.
    pub fn samples(&self) -> usize {
        self.k
    }

    pub fn total_samples(&self) -> usize {
        self.total
    }

    pub fn is_done(&self) -> bool {
        self.k >= self.total
    }

    /// Time of the current state, s (from the step count, so it does not drift).
    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.dt
    }

    /// The robot's state now.
    pub fn robot(&self) -> &Robot {
        self.engine.robot()
    }

    /// The haptic force the task renders now (x, y), N.
    pub fn haptic_force(&self) -> [f64; 2] {
        self.engine.haptic_force()
    }

    /// The last recorded row, in channel order (empty before the first period).
    pub fn last_row(&self) -> &[f64] {
        &self.row
    }

    /// Counts a real-time period that ran on the held force, or an input that came late.
    pub fn count_missed_input(&mut self) {
        self.missed_inputs += 1;
    }

    pub fn count_late_input(&mut self) {
        self.late_inputs += 1;
    }

    /// What the participant senses now.
    pub fn observation(&self) -> Observation<'_> {
        self.engine.observation(
            self.k,
            self.dt,
            self.time(),
            self.spec.conditions.haptics,
            self.setup.loading_force_n,
        )
    }

    /// Advances one recording period: the participant is asked for a force at every physics
    /// step; the sample records the state at the period's start and the first step's force.
    /// `z`, when given, overrides the robot's height at every step (a device reporting its
    /// own measured height). Non-finite forces are refused before anything changes.
    pub fn advance(
        &mut self,
        participant: &mut dyn Participant,
        z: Option<f64>,
    ) -> Result<(), Error> {
        if self.is_done() {
            return Err(Error::FailedPrecondition(format!(
                "the trial is complete ({} samples); no more input is taken",
                self.total
            )));
        }
        if let Some(z) = z
            && !(z.is_finite() && z.abs() <= 1.0)
        {
            return Err(Error::invalid(
                "z",
                z,
                "must be finite, within 1 m of the table",
            ));
        }
        let t0 = self.k as f64 / self.spec.sample_rate_hz();
        for s in 0..self.steps_per_sample {
            if let Some(z) = z {
                self.engine.robot_mut().set_z(z);
            }
            let obs = self.observation();
            let force = participant.force(&obs);
            if !force.is_finite() {
                return Err(Error::invalid(
                    "force",
                    format!("{:?} {:?}", force.primary, force.other),
                    "must be finite",
                ));
            }
            if s == 0 {
                let mut row = std::mem::take(&mut self.row);
                self.engine.row(t0, &force, &mut row);
                self.row = row;
            }
            self.engine.step(&force);
            self.step_index += 1;
        }
        for (col, v) in self.columns.iter_mut().zip(&self.row) {
            col.push(*v);
        }
        self.k += 1;
        Ok(())
    }

    /// The recording so far: complete when every sample was recorded, aborted otherwise
    /// (with `reason`).
    pub fn finish(self, reason: Option<String>) -> Result<Recording, Error> {
        if let Some(i) = self
            .columns
            .iter()
            .position(|c| c.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::internal(format!(
                "non-finite value in channel {}",
                self.channels.get(i).map_or("?", |c| c.0)
            )));
        }
        let fs = self.spec.sample_rate_hz();
        let count = |name: &str| {
            self.channels
                .iter()
                .position(|(n, _)| *n == name)
                .map_or(0.0, |i| {
                    self.columns[i].iter().filter(|v| **v > 0.5).count() as f64 / fs
                })
        };
        let status = if self.k >= self.total && reason.is_none() {
            TrialStatus::Complete
        } else {
            TrialStatus::Aborted
        };
        let abort_reason = match status {
            TrialStatus::Complete => None,
            TrialStatus::Aborted => Some(reason.unwrap_or_else(|| "stopped early".to_string())),
        };
        let summary = Summary {
            score: self.engine.score(),
            lifted_s: count("lifted"),
            green_s: count("green"),
            status,
            samples: self.k,
            total_samples: self.total,
            missed_inputs: self.missed_inputs,
            late_inputs: self.late_inputs,
            abort_reason,
        };
        let channels = self
            .channels
            .iter()
            .zip(self.columns)
            .map(|(&(name, unit), values)| Channel { name, unit, values })
            .collect();
        Ok(Recording {
            physics_rate_hz: self.spec.physics_rate_hz,
            sample_rate_hz: fs,
            spec: self.spec,
            channels,
            summary,
            config_json: self.config_json,
        })
    }
}

/// The simulated participant of `spec` and the setup its own (simulated) calibration gives.
pub fn simulated_setup(spec: &TrialSpec) -> Result<(SimulatedParticipant, Setup), Error> {
    let spec = spec.validated()?;
    let params = spec.participant_params();
    let other = spec.other_arm_params();
    // As if calibrated: the procedures run on the unloaded arm, and the loading is a fraction
    // of the participant's own measured maximum (SPEC §1).
    let mut unloaded = spec.clone();
    unloaded.conditions.loading_fraction = 0.0;
    let calibration = calibrate_simulated(&unloaded.participant_params(), spec.participant.seed);
    let setup = Setup::from_calibration(&spec, calibration);
    let participant =
        SimulatedParticipant::new(params, other, spec.participant.seed, spec.physics_rate_hz);
    Ok((participant, setup))
}

/// Runs a trial with the simulated participant the spec describes.
pub fn run_trial(spec: &TrialSpec) -> Result<Recording, Error> {
    let (mut participant, setup) = simulated_setup(spec)?;
    run_with(spec, setup, &mut participant)
}

/// Runs a whole trial driven by any participant (simulated, replayed, ...).
pub fn run_with(
    spec: &TrialSpec,
    setup: Setup,
    participant: &mut dyn Participant,
) -> Result<Recording, Error> {
    let mut run = TrialRun::new(spec, setup, participant.describe())?;
    while !run.is_done() {
        run.advance(participant, None)?;
    }
    run.finish(None)
}

/// Runs a ball-in-bowl trial driven by any participant with the robot rendering
/// `loading_force_n` N downward on z and targets in the uncalibrated square (kept for
/// callers of the first cut).
pub fn run_ball_in_bowl(
    spec: &TrialSpec,
    participant: &mut dyn Participant,
    loading_force_n: f64,
) -> Result<Recording, Error> {
    let mut setup = Setup::uncalibrated(spec);
    setup.loading_force_n = loading_force_n;
    run_with(spec, setup, participant)
}

#[cfg(test)]
mod tests {
    use super::*;

    const STUDY_RESONANCES_HZ: [f64; 4] = [0.5, 1.0, 1.5, 2.5];

    fn able_bodied(resonance_hz: f64, haptics: bool, seed: u64) -> TrialSpec {
        TrialSpec::new(
            Conditions {
                task: TaskKind::BallInBowl,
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
                person_seed: None,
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
        // serde_json's default float parsing may differ in the last bit: compare closely.
        let (got, want) = (params.as_object().unwrap(), expected.as_object().unwrap());
        assert_eq!(got.len(), want.len());
        for (k, w) in want {
            match (got[k].as_f64(), w.as_f64()) {
                (Some(g), Some(w)) => assert!((g - w).abs() <= 1e-12 * w.abs().max(1.0), "{k}"),
                _ => assert_eq!(&got[k].to_string(), &w.to_string(), "{k}"),
            }
        }
        assert!(params["rhythm_cap_hz"].as_f64().is_some_and(|f| f < 4.0));
        // Loading: 35 % of the participant's own measured maximum abduction force.
        let max_abd = v["setup"]["calibration"]["max_abduction_force_n"]
            .as_f64()
            .unwrap();
        let load = v["task_config"]["loading_force_n"].as_f64().unwrap();
        assert!((load - 0.35 * max_abd).abs() < 1e-12);
        assert_eq!(v["setup"]["loading_force_n"].as_f64(), Some(load));
    }

    #[test]
    fn still_ball_starts_at_rest_and_moving_ball_starts_kicked() {
        let mut spec = able_bodied(1.0, false, 3);
        spec.conditions.ball = BallMotion::Still;
        let still = run_trial(&spec).unwrap();
        assert!(
            still.summary.score >= 5,
            "targets collected with a still ball: {:?}",
            still.summary
        );
        // The still ball rests for the whole trial (thesis §2.2) and is never in play, so
        // the green mask is 0 throughout and the standard method keeps every lifted sample.
        assert!(channel(&still, "ball_energy").iter().all(|e| *e == 0.0));
        assert!(channel(&still, "green").iter().all(|g| *g == 0.0));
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
                let _ = i;
                assert!(valid_s > 1.25, "{what}: valid {valid_s} s");
                assert!(rec.summary.lifted_s > 0.8 * 30.0, "{what}");
                if haptics && f0 <= 1.5 {
                    assert!(rec.summary.score >= 1, "{what}");
                }
                // The spectral trends are checked through the assessment library by
                // tests/calibration.rs; here only that the resonance stands out at all.
                assert!(energy[i] > 0.1, "{what}: energy@resonance {energy:?}");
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
