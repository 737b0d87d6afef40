//! A trial's specification: its conditions, the simulated participant, the physics rate,
//! validation with errors that name the request field, and the setup (what calibration
//! gave the robot) the trial starts from.

use dyad_kit::Error;
use dyad_proto::study::{MAX_RESONANCE_HZ, MAX_UE_FMA};
use serde::Serialize;

use crate::calibration::Calibration;
use crate::domain::{
    ArmRole, BallMotion, DEFAULT_PHYSICS_RATE_HZ, Group, MAX_DURATION_S, MAX_PHYSICS_RATE_HZ, Side,
    TaskKind,
};
use crate::human::{ArmParams, PersonTraits, Population, Profile};
use crate::workspace::Workspace;

/// Maximum abduction force assumed when no calibration is given, N (the typical person).
pub const DEFAULT_MAX_ABDUCTION_FORCE_N: f64 = 40.0;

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
    /// UE-FMA total 0-66 (`MAX_UE_FMA`); used for a stroke survivor's paretic arm only.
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
    /// The population the simulated participant is drawn from (the shipped default unless
    /// set); recorded in full, with its id, in `config_json`.
    #[serde(serialize_with = "population_with_id")]
    pub population: Population,
}

/// The population with its id beside its fields, for the recording's provenance.
fn population_with_id<S: serde::Serializer>(p: &Population, s: S) -> Result<S::Ok, S::Error> {
    serde::Serialize::serialize(
        &serde_json::json!({ "id": p.id(), "model": p.model, "name": p.name,
            "source": p.source, "params": p.params }),
        s,
    )
}

impl TrialSpec {
    /// A trial at the default physics rate.
    pub fn new(conditions: Conditions, participant: ParticipantSpec) -> Self {
        TrialSpec {
            conditions,
            participant,
            physics_rate_hz: DEFAULT_PHYSICS_RATE_HZ,
            population: Population::default(),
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
                &format!("must be in (0, {MAX_RESONANCE_HZ}] Hz"),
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
                &format!("must be 0-{MAX_UE_FMA}"),
            ));
        }
        match (p.group, c.arm_role) {
            (Group::AbleBodied, ArmRole::Paretic | ArmRole::Nonparetic) => {
                return Err(Error::invalid(
                    "conditions.arm_role",
                    c.arm_role.name(),
                    "an able-bodied participant's arm is unaffected",
                ));
            }
            (Group::Stroke, ArmRole::Unaffected) => {
                return Err(Error::invalid(
                    "conditions.arm_role",
                    c.arm_role.name(),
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
        ArmParams::derive_with(
            &self.profile(c.arm_role, c.loading_fraction),
            &self.population.params,
        )
    }

    /// Parameters of the other arm (object hit; it is not loaded).
    pub fn other_arm_params(&self) -> ArmParams {
        ArmParams::derive_with(
            &self.profile(self.conditions.arm_role.other(), 0.0),
            &self.population.params,
        )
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
