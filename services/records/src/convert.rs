//! Proto <-> domain: the gRPC face ([`crate::server`]) decodes requests into [`crate::model`]
//! types and encodes replies from them; the digest ([`crate::digest`]) hashes the proto
//! encoding of a record, so it uses the domain-to-proto half too.
//!
//! Decoding refuses what the domain types cannot hold, with the same INVALID_ARGUMENT the
//! validation of the proto messages gave: an enum number that is no variant
//! ("conditions.side = 9: is not a known side"), a trial without conditions or series.
//! Everything else (ids, ranges, finiteness) is [`crate::validate`]'s, which the store runs on
//! the domain types.

use dyad_kit::{Error, Result};
use dyad_proto::common::v1 as common;
use dyad_proto::records::v1 as pb;

use crate::model;

/// The variant numbered `value`, or INVALID_ARGUMENT "FIELD = VALUE: is not a known WHAT".
fn known<E: TryFrom<i32>>(field: &str, value: i32, what: &str) -> Result<E> {
    E::try_from(value).map_err(|_| Error::invalid(field, value, &format!("is not a known {what}")))
}

/// `From` between two structs with the same fields, moved one by one: `A => B` one way,
/// `A, B` both ways.
macro_rules! same_fields {
    ($a:ty => $b:ty { $($field:ident),* $(,)? }) => {
        impl From<$a> for $b {
            fn from(x: $a) -> Self {
                Self { $($field: x.$field),* }
            }
        }
    };
    ($a:ty, $b:ty { $($field:ident),* $(,)? }) => {
        same_fields!($a => $b { $($field),* });
        same_fields!($b => $a { $($field),* });
    };
}

same_fields!(
    pb::ClinicalAssessment,
    model::Assessment {
        assessment_id,
        participant_id,
        assessed_on,
        ue_fma_total,
        ue_fma_arm,
        knee_to_nose_left_s,
        knee_to_nose_right_s,
    }
);
same_fields!(
    pb::Session,
    model::Session {
        session_id,
        participant_id,
        protocol,
        status,
        created_at,
    }
);
same_fields!(common::Channel, model::Channel { name, unit, values });
same_fields!(
    pb::Score,
    model::Score {
        score_id,
        trial_id,
        method,
        parameters_json,
        code_version,
        energy_at_resonance,
        valid_seconds,
        excluded,
        exclusion_reason,
        metrics_json,
        created_at,
    }
);
same_fields!(model::AuditEntry => pb::AuditEntry {
    id, at, actor, role, action, entity, entity_id, details_json,
});

impl TryFrom<pb::Calibration> for model::Calibration {
    type Error = Error;

    fn try_from(c: pb::Calibration) -> Result<Self> {
        let measured = c
            .measured
            .ok_or_else(|| Error::invalid("measured", "none", "required"))?;
        let workspace = measured
            .workspace
            .ok_or_else(|| Error::invalid("measured.workspace", "none", "required"))?;
        Ok(model::Calibration {
            arm_role: known("arm_role", c.arm_role, "arm role")?,
            calibration_id: c.calibration_id,
            participant_id: c.participant_id,
            session_id: c.session_id,
            arm_weight_n: measured.arm_weight_n,
            max_abduction_force_n: measured.max_abduction_force_n,
            abduction_tries_n: measured.abduction_tries_n,
            workspace,
            created_at: c.created_at,
        })
    }
}

impl From<model::Calibration> for pb::Calibration {
    fn from(c: model::Calibration) -> Self {
        pb::Calibration {
            calibration_id: c.calibration_id,
            participant_id: c.participant_id,
            session_id: c.session_id,
            arm_role: c.arm_role.into(),
            measured: Some(dyad_proto::device::v1::Calibration {
                arm_weight_n: c.arm_weight_n,
                max_abduction_force_n: c.max_abduction_force_n,
                abduction_tries_n: c.abduction_tries_n,
                workspace: Some(c.workspace),
            }),
            created_at: c.created_at,
        }
    }
}

impl From<model::Erasure> for pb::ErasureReport {
    fn from(e: model::Erasure) -> Self {
        pb::ErasureReport {
            participant_id: e.participant_id,
            rows_erased: e
                .rows_erased
                .into_iter()
                .map(|(table, n)| (table.to_string(), n))
                .collect(),
            erased_at: e.erased_at,
        }
    }
}

impl TryFrom<pb::Participant> for model::Participant {
    type Error = Error;

    fn try_from(p: pb::Participant) -> Result<Self> {
        Ok(model::Participant {
            dominant_hand: known("dominant_hand", p.dominant_hand, "side")?,
            affected_side: known("affected_side", p.affected_side, "side")?,
            group: known("group", p.group, "group")?,
            participant_id: p.participant_id,
            code: p.code,
            age: p.age,
            sex: p.sex,
            years_since_stroke: p.years_since_stroke,
            created_at: p.created_at,
        })
    }
}

impl From<model::Participant> for pb::Participant {
    fn from(p: model::Participant) -> Self {
        pb::Participant {
            participant_id: p.participant_id,
            code: p.code,
            age: p.age,
            sex: p.sex,
            dominant_hand: p.dominant_hand.into(),
            affected_side: p.affected_side.into(),
            years_since_stroke: p.years_since_stroke,
            group: p.group.into(),
            created_at: p.created_at,
        }
    }
}

impl TryFrom<common::TrialConditions> for model::Conditions {
    type Error = Error;

    fn try_from(c: common::TrialConditions) -> Result<Self> {
        Ok(model::Conditions {
            task: known("conditions.task", c.task, "task")?,
            resonance_hz: c.resonance_hz,
            haptics: c.haptics,
            ball: known("conditions.ball", c.ball, "ball motion")?,
            side: known("conditions.side", c.side, "side")?,
            arm_role: known("conditions.arm_role", c.arm_role, "arm role")?,
            loading_fraction: c.loading_fraction,
            duration_s: c.duration_s,
        })
    }
}

impl From<model::Conditions> for common::TrialConditions {
    fn from(c: model::Conditions) -> Self {
        common::TrialConditions {
            task: c.task.into(),
            resonance_hz: c.resonance_hz,
            haptics: c.haptics,
            ball: c.ball.into(),
            side: c.side.into(),
            arm_role: c.arm_role.into(),
            loading_fraction: c.loading_fraction,
            duration_s: c.duration_s,
        }
    }
}

impl From<common::TimeSeries> for model::Series {
    fn from(s: common::TimeSeries) -> Self {
        model::Series {
            sample_rate_hz: s.sample_rate_hz,
            start_time_s: s.start_time_s,
            channels: s.channels.into_iter().map(Into::into).collect(),
        }
    }
}

impl From<model::Series> for common::TimeSeries {
    fn from(s: model::Series) -> Self {
        common::TimeSeries {
            sample_rate_hz: s.sample_rate_hz,
            start_time_s: s.start_time_s,
            channels: s.channels.into_iter().map(Into::into).collect(),
        }
    }
}

impl TryFrom<pb::Trial> for model::Trial {
    type Error = Error;

    /// Moves the series (no copy of the samples).
    fn try_from(t: pb::Trial) -> Result<Self> {
        let conditions = t
            .conditions
            .ok_or_else(|| {
                Error::invalid("conditions", "unset", "every trial needs its conditions")
            })?
            .try_into()?;
        let series = t
            .series
            .ok_or_else(|| Error::invalid("series", "unset", "every trial needs its recording"))?
            .into();
        Ok(model::Trial {
            header: model::TrialHeader {
                trial_id: t.trial_id,
                session_id: t.session_id,
                ordinal: t.ordinal,
                conditions,
                status: t.status,
                excluded: t.excluded,
                exclusion_reason: t.exclusion_reason,
                config_json: t.config_json,
                seed: t.seed,
                task_score: t.task_score,
                created_at: t.created_at,
            },
            series,
        })
    }
}

/// A listed trial: the proto message with `series` unset.
impl From<model::TrialHeader> for pb::Trial {
    fn from(h: model::TrialHeader) -> Self {
        pb::Trial {
            trial_id: h.trial_id,
            session_id: h.session_id,
            ordinal: h.ordinal,
            conditions: Some(h.conditions.into()),
            status: h.status,
            excluded: h.excluded,
            exclusion_reason: h.exclusion_reason,
            series: None,
            config_json: h.config_json,
            seed: h.seed,
            created_at: h.created_at,
            task_score: h.task_score,
        }
    }
}

impl From<model::Trial> for pb::Trial {
    /// Moves the series (no copy of the samples).
    fn from(t: model::Trial) -> Self {
        pb::Trial {
            series: Some(t.series.into()),
            ..t.header.into()
        }
    }
}

impl From<model::Stored<model::TrialRef>> for pb::TrialRef {
    fn from(s: model::Stored<model::TrialRef>) -> Self {
        pb::TrialRef {
            trial_id: s.record.trial_id,
            samples: s.record.samples,
            created: s.created,
        }
    }
}
