//! The records' own types: what the store reads and writes, apart from the wire format.
//!
//! They mirror the messages of `records.proto` field for field (so a conversion loses
//! nothing), with two differences the store relies on: enums are typed (an unknown number is
//! refused at the gRPC face, [`crate::convert`], never stored), and what every trial must have
//! (its conditions and its series) is a field, not an `Option`. The shared enums themselves
//! (`Task`, `Side`, ...) are the ones of `dyad.common.v1`, which every service uses.
//!
//! Fields marked "output only" are set by the store; a create ignores what the caller put
//! there (it is not part of the idempotency digest either).

pub use dyad_proto::common::v1::{ArmRole, BallMotion, Group, Side, Task};
/// The reachable workspace as the device simulator measures it (a grid of covered cells).
pub use dyad_proto::device::v1::Workspace;

/// A record a create call returns, and whether this call stored it.
#[derive(Debug, Clone, PartialEq)]
pub struct Stored<T> {
    pub record: T,
    /// False for an idempotent repeat: the record was already stored with this content.
    pub created: bool,
}

/// An enrolled participant, known by a pseudonymous code only.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Participant {
    pub participant_id: String,
    /// Pseudonymous study code, unique among participants.
    pub code: String,
    /// Years; 0 = not recorded.
    pub age: u32,
    /// "female", "male", "other" or "" (not recorded).
    pub sex: String,
    pub dominant_hand: Side,
    pub affected_side: Side,
    pub years_since_stroke: f64,
    pub group: Group,
    /// Output only: when the participant was enrolled (RFC 3339 UTC).
    pub created_at: String,
}

/// A clinical assessment of a participant on one day.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Assessment {
    pub assessment_id: String,
    pub participant_id: String,
    /// YYYY-MM-DD.
    pub assessed_on: String,
    /// Upper-extremity Fugl-Meyer total motor score (0-66) and its arm part (0-42).
    pub ue_fma_total: u32,
    pub ue_fma_arm: u32,
    /// Knee-to-nose test times in seconds; 0 = not done.
    pub knee_to_nose_left_s: f64,
    pub knee_to_nose_right_s: f64,
}

/// A session of trials with one participant.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Session {
    pub session_id: String,
    pub participant_id: String,
    /// Protocol identifier, e.g. "demo-block".
    pub protocol: String,
    /// "open" (output only at creation), "completed" or "aborted".
    pub status: String,
    /// Output only.
    pub created_at: String,
}

/// The conditions a trial ran under (`dyad.common.v1.TrialConditions`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Conditions {
    pub task: Task,
    /// Ball-in-bowl resonance in Hz; other tasks ignore it.
    pub resonance_hz: f64,
    pub haptics: bool,
    pub ball: BallMotion,
    pub side: Side,
    pub arm_role: ArmRole,
    /// Arm-weight loading as a fraction of the measured maximum, in [0, 1).
    pub loading_fraction: f64,
    pub duration_s: f64,
}

/// A trial's description without its recording: what listing a session's trials returns.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrialHeader {
    pub trial_id: String,
    pub session_id: String,
    /// Position in the session, unique within it.
    pub ordinal: u32,
    pub conditions: Conditions,
    /// "completed", "aborted" or "failed".
    pub status: String,
    pub excluded: bool,
    pub exclusion_reason: String,
    pub config_json: String,
    pub seed: u64,
    /// The task's own score: targets collected, nails driven, balls hit.
    pub task_score: u32,
    /// Output only.
    pub created_at: String,
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Channel {
    pub name: String,
    pub unit: String,
    pub values: Vec<f64>,
}

/// A trial's recording: equally long channels sampled at one rate.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    pub sample_rate_hz: f64,
    pub start_time_s: f64,
    pub channels: Vec<Channel>,
}

/// A trial with its recording.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trial {
    pub header: TrialHeader,
    pub series: Series,
}

/// What storing a trial answers: the id and the number of samples per channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrialRef {
    pub trial_id: String,
    pub samples: u64,
}

/// A score of one trial by one method.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Score {
    pub score_id: String,
    pub trial_id: String,
    pub method: String,
    pub parameters_json: String,
    pub code_version: String,
    pub energy_at_resonance: f64,
    pub valid_seconds: f64,
    pub excluded: bool,
    pub exclusion_reason: String,
    pub metrics_json: String,
    /// Output only.
    pub created_at: String,
}

/// What calibration measured for one arm of a participant in one session
/// (`dyad.device.v1.Calibration`, with the workspace required).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Calibration {
    pub calibration_id: String,
    pub participant_id: String,
    pub session_id: String,
    pub arm_role: ArmRole,
    /// Weight of the relaxed arm on the robot, N.
    pub arm_weight_n: f64,
    /// Highest shoulder abduction (z) force of the tries, N; loading is a fraction of it.
    pub max_abduction_force_n: f64,
    /// The peak z force of each try, N.
    pub abduction_tries_n: Vec<f64>,
    pub workspace: Workspace,
    /// Output only.
    pub created_at: String,
}

/// One row of the audit log: who wrote or read which record, by pseudonymous ids only.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AuditEntry {
    pub id: i64,
    pub at: String,
    pub actor: String,
    pub role: String,
    /// What was done: a write ("store_trial"), a read ("read_trial", "list_trials"), an
    /// export or an erasure.
    pub action: String,
    pub entity: String,
    pub entity_id: String,
    /// Extra facts as JSON (an erasure's rows per table), or "".
    pub details_json: String,
}

/// What erasing a participant removed: rows per table, and when.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Erasure {
    pub participant_id: String,
    /// (table, rows), in the order the tables were emptied.
    pub rows_erased: Vec<(&'static str, u64)>,
    pub erased_at: String,
}
