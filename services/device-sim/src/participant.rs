//! Participants: whoever produces the force on the robot's handle.
//!
//! The task engines talk to a participant only through [`Participant`] (SPEC §1: "the task
//! engine must not care whether forces come from a simulated participant or from a real
//! device driver"). Three kinds exist: the simulated human operator
//! ([`crate::human::SimulatedParticipant`]), [`ReplayParticipant`] (recorded forces, one per
//! recording period), and the `Interact` stream, which holds each received force for its
//! period (see `crate::trial::TrialRun::advance`).

use crate::ball_in_bowl::BallView;
use crate::nail_and_hammer::NailView;
use crate::object_hit::ObjectHitView;
use crate::open_loop::OpenLoopView;

/// Forces from the participant's hands at one physics step, N: what the load cells measure.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HandForces {
    /// The arm under test (the trial's side): x, y, z.
    pub primary: [f64; 3],
    /// The other hand, x and y; only the bimanual object-hit task uses it (0 elsewhere).
    pub other: [f64; 2],
}

impl HandForces {
    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.primary
            .iter()
            .chain(&self.other)
            .all(|f| f.is_finite())
    }
}

/// What the task shows and renders, per task.
#[derive(Debug, Clone, Copy)]
pub enum Scene<'a> {
    BallInBowl(BallView<'a>),
    NailAndHammer(NailView),
    OpenLoop(OpenLoopView),
    ObjectHit(ObjectHitView<'a>),
}

/// What a participant can sense at one physics step: the screen (the scene), proprioception
/// (own hand position and velocity) and the haptic and loading forces on the hand.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Time in s since the start of the trial.
    pub t: f64,
    /// Physics step in s (the participant is called once per step).
    pub dt: f64,
    /// Index of the recording period this step belongs to.
    pub sample_index: usize,
    /// End-effector position in m (x, y on the table plane; z: height above the table).
    pub position: [f64; 3],
    /// End-effector velocity in m/s.
    pub velocity: [f64; 3],
    /// Whether the arm is lifted (z > 0.01 m).
    pub lifted: bool,
    /// Haptic force the robot renders on the hand now, N (x, y).
    pub haptic_force: [f64; 2],
    /// Whether the haptic cue is rendered now (haptics on in this trial and an assistance
    /// level above 0).
    pub haptics_on: bool,
    /// Strength of the rendered haptic cue relative to the task's full haptics: the
    /// assistance level in [0, 1] while `haptics_on` (1: the lab's 0.5 N cue), else 0.
    pub haptic_level: f64,
    /// Downward loading force on the arm, N.
    pub loading_force_n: f64,
    /// The other hand (object hit only; zeros elsewhere): position, velocity, haptic force.
    pub other_position: [f64; 2],
    pub other_velocity: [f64; 2],
    pub other_haptic_force: [f64; 2],
    pub scene: Scene<'a>,
}

/// A source of participant force: called once per physics step.
pub trait Participant {
    fn force(&mut self, obs: &Observation<'_>) -> HandForces;

    /// Every parameter of the participant model, for the recording's `config_json`.
    fn describe(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// Plays recorded forces: sample `k` is applied, unchanged, over every physics step of
/// recording period `k` (exactly what `Interact` in lockstep does with input frame `k`), so a
/// replayed trial is bit-identical to the same forces streamed in lockstep.
#[derive(Debug, Clone)]
pub struct ReplayParticipant {
    frames: Vec<HandForces>,
}

impl ReplayParticipant {
    /// A replay of `frames`, one per recording period. The caller checks the length.
    pub fn new(frames: Vec<HandForces>) -> Self {
        ReplayParticipant { frames }
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

impl Participant for ReplayParticipant {
    fn force(&mut self, obs: &Observation<'_>) -> HandForces {
        // Past the end the last force is held, as Interact holds a missing input.
        self.frames
            .get(obs.sample_index)
            .or(self.frames.last())
            .copied()
            .unwrap_or_default()
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({ "model": "replay", "frames": self.frames.len() })
    }
}
