//! Protobuf messages onto the simulator's domain types and back. Errors name the request
//! field by its path; enum values are mapped through the domain enums' `from_proto` and
//! `From` impls (`crate::domain`), so each pairing is written once.

use dyad_kit::Error;
use dyad_proto::common::v1 as common;
use dyad_proto::device::v1 as pb;
use dyad_proto::names::Named;
use dyad_proto::study::MAX_UE_FMA;

use crate::calibration::{Calibration, Workspace};
use crate::domain::{ArmRole, BallMotion, Group, Side, TaskKind};
use crate::participant::{HandForces, ReplayParticipant};
use crate::trial::{
    Conditions, ParticipantSpec, Recording, Setup, Summary, TrialSpec, TrialStatus,
};

/// A required enum field: its domain value, or an error naming `field` with the proto name of
/// the unspecified value ("required") or the number of an unknown one (`unknown`).
fn required<P: TryFrom<i32>, D>(
    raw: i32,
    field: &str,
    unspecified: &str,
    unknown: &str,
    to_domain: fn(P) -> Option<D>,
) -> Result<D, Error> {
    match P::try_from(raw) {
        Ok(p) => to_domain(p).ok_or_else(|| Error::invalid(field, unspecified, "required")),
        Err(_) => Err(Error::invalid(field, raw, unknown)),
    }
}

/// Maps `TrialConditions` (at request field `field`) onto domain conditions. Errors name the
/// field path.
pub fn conditions_from_proto(
    c: Option<&common::TrialConditions>,
    field: &str,
) -> Result<Conditions, Error> {
    let c = c.ok_or_else(|| Error::invalid(field, "none", "required"))?;
    let f = |name: &str| format!("{field}.{name}");
    let task = required(
        c.task,
        &f("task"),
        common::Task::Unspecified.as_str_name(),
        "unknown task",
        TaskKind::from_proto,
    )?;
    let side = required(
        c.side,
        &f("side"),
        common::Side::Unspecified.as_str_name(),
        "unknown side",
        Side::from_proto,
    )?;
    let arm_role = required(
        c.arm_role,
        &f("arm_role"),
        common::ArmRole::Unspecified.as_str_name(),
        "unknown arm role",
        ArmRole::from_proto,
    )?;
    // An unspecified ball motion means "moving": the studies' main condition (thesis ch. 2).
    let ball = common::BallMotion::try_from(c.ball)
        .map(|b| BallMotion::from_proto(b).unwrap_or(BallMotion::Moving))
        .map_err(|_| Error::invalid(&f("ball"), c.ball, "unknown ball motion"))?;
    Ok(Conditions {
        task,
        resonance_hz: c.resonance_hz,
        haptics: c.haptics,
        ball,
        side,
        arm_role,
        loading_fraction: c.loading_fraction,
        duration_s: c.duration_s,
    })
}

/// A participant group from its proto value (at request field `field`).
pub fn group_from_proto(group: i32, field: &str) -> Result<Group, Error> {
    required(
        group,
        field,
        common::Group::Unspecified.as_str_name(),
        "unknown group",
        Group::from_proto,
    )
}

/// The arm role of a `CalibrateRequest`: any of the three, named in the error.
pub fn calibrate_arm_role(raw: i32) -> Result<ArmRole, Error> {
    common::ArmRole::try_from(raw)
        .ok()
        .and_then(ArmRole::from_proto)
        .ok_or_else(|| {
            let names: Vec<&str> = common::ArmRole::NAMES.iter().map(|(_, n)| *n).collect();
            let (last, rest) = names.split_last().map_or(("", &[][..]), |(l, r)| (*l, r));
            Error::invalid(
                "arm_role",
                raw,
                &format!("required: {} or {last}", rest.join(", ")),
            )
        })
}

/// The UE-FMA of a request's participant, checked against the scale's maximum.
pub fn check_ue_fma(ue_fma: u32, field: &str) -> Result<u32, Error> {
    if ue_fma > MAX_UE_FMA {
        return Err(Error::invalid(
            field,
            ue_fma,
            &format!("must be 0-{MAX_UE_FMA}"),
        ));
    }
    Ok(ue_fma)
}

/// Maps a `RunTrialRequest` onto a validated [`TrialSpec`] (defaults filled in). Errors name
/// the request's field path.
pub fn trial_spec_from_request(req: &pb::RunTrialRequest) -> Result<TrialSpec, Error> {
    let conditions = conditions_from_proto(req.conditions.as_ref(), "conditions")?;
    let p = req
        .participant
        .as_ref()
        .ok_or_else(|| Error::invalid("participant", "none", "required"))?;
    let group = group_from_proto(p.group, "participant.group")?;
    TrialSpec::new(
        conditions,
        ParticipantSpec {
            group,
            ue_fma: p.ue_fma,
            seed: p.seed,
            person_seed: None,
        },
    )
    .validated()
}

/// A spec for a trial driven from outside (replay or Interact): the participant fields only
/// seed the task.
pub fn external_spec(
    conditions: Conditions,
    seed: u64,
    physics_rate_hz: f64,
) -> Result<TrialSpec, Error> {
    let group = conditions.arm_role.group();
    let mut spec = TrialSpec::new(
        conditions,
        ParticipantSpec {
            group,
            ue_fma: if group == Group::Stroke {
                0
            } else {
                MAX_UE_FMA
            },
            seed,
            person_seed: None,
        },
    );
    if physics_rate_hz != 0.0 {
        spec.physics_rate_hz = physics_rate_hz;
    }
    spec.validated()
}

/// A calibration from protobuf, checked (errors name `field`'s subfields).
pub fn calibration_from_proto(c: &pb::Calibration, field: &str) -> Result<Calibration, Error> {
    for (name, v) in [
        ("arm_weight_n", c.arm_weight_n),
        ("max_abduction_force_n", c.max_abduction_force_n),
    ] {
        if !(v.is_finite() && (0.0..=500.0).contains(&v)) {
            return Err(Error::invalid(
                &format!("{field}.{name}"),
                v,
                "must be in [0, 500] N",
            ));
        }
    }
    dyad_kit::validate::all_finite(&format!("{field}.abduction_tries_n"), &c.abduction_tries_n)?;
    let w = c
        .workspace
        .as_ref()
        .ok_or_else(|| Error::invalid(&format!("{field}.workspace"), "none", "required"))?;
    let workspace = Workspace::from_parts(
        &format!("{field}.workspace"),
        w.cell_m,
        [w.origin_x_m, w.origin_y_m],
        w.nx,
        w.ny,
        w.covered.clone(),
    )?;
    Ok(Calibration {
        arm_weight_n: c.arm_weight_n,
        max_abduction_force_n: c.max_abduction_force_n,
        abduction_tries_n: c.abduction_tries_n.clone(),
        workspace,
    })
}

/// A calibration as protobuf.
pub fn calibration_to_proto(c: &Calibration) -> pb::Calibration {
    pb::Calibration {
        arm_weight_n: c.arm_weight_n,
        max_abduction_force_n: c.max_abduction_force_n,
        abduction_tries_n: c.abduction_tries_n.clone(),
        workspace: Some(pb::Workspace {
            cell_m: c.workspace.cell_m,
            origin_x_m: c.workspace.origin_m[0],
            origin_y_m: c.workspace.origin_m[1],
            nx: c.workspace.nx,
            ny: c.workspace.ny,
            covered: c.workspace.covered.clone(),
        }),
    }
}

/// The setup of an externally driven trial: from the given calibration, or uncalibrated.
pub fn setup_from_proto(
    spec: &TrialSpec,
    c: Option<&pb::Calibration>,
    field: &str,
) -> Result<Setup, Error> {
    Ok(match c {
        Some(c) => Setup::from_calibration(spec, calibration_from_proto(c, field)?),
        None => Setup::uncalibrated(spec),
    })
}

/// Replay forces from protobuf: equal lengths, finite, at least `needed` samples.
pub fn replay_from_proto(
    f: Option<&pb::ReplayForces>,
    needed: usize,
) -> Result<ReplayParticipant, Error> {
    let f = f.ok_or_else(|| Error::invalid("forces", "none", "required"))?;
    let n = f.fx.len();
    for (name, v) in [
        ("forces.fx", &f.fx),
        ("forces.fy", &f.fy),
        ("forces.fz", &f.fz),
    ] {
        if v.len() != n {
            return Err(Error::invalid(
                name,
                format!("{} samples", v.len()),
                &format!("must have as many samples as forces.fx ({n})"),
            ));
        }
        dyad_kit::validate::all_finite(name, v)?;
    }
    for (name, v) in [
        ("forces.other_fx", &f.other_fx),
        ("forces.other_fy", &f.other_fy),
    ] {
        if !v.is_empty() && v.len() != n {
            return Err(Error::invalid(
                name,
                format!("{} samples", v.len()),
                &format!("must be empty or have {n} samples"),
            ));
        }
        dyad_kit::validate::all_finite(name, v)?;
    }
    if n < needed {
        return Err(Error::invalid(
            "forces.fx",
            format!("{n} samples"),
            &format!("the trial needs {needed}"),
        ));
    }
    let at = |v: &Vec<f64>, k: usize| v.get(k).copied().unwrap_or(0.0);
    Ok(ReplayParticipant::new(
        (0..n)
            .map(|k| HandForces {
                primary: [f.fx[k], f.fy[k], f.fz[k]],
                other: [at(&f.other_fx, k), at(&f.other_fy, k)],
            })
            .collect(),
    ))
}

/// A summary as protobuf.
pub fn summary_to_proto(s: &Summary) -> pb::TrialSummary {
    pb::TrialSummary {
        task_score: s.score,
        lifted_s: s.lifted_s,
        green_s: s.green_s,
        status: match s.status {
            TrialStatus::Complete => pb::TrialStatus::Complete,
            TrialStatus::Aborted => pb::TrialStatus::Aborted,
        } as i32,
        samples: s.samples as u64,
        total_samples: s.total_samples as u64,
        missed_inputs: s.missed_inputs,
        late_inputs: s.late_inputs,
        abort_reason: s.abort_reason.clone().unwrap_or_default(),
        period_jitter_p99_s: 0.0,
        period_jitter_max_s: 0.0,
        mean_assistance: s.mean_assistance,
        assist_json: s
            .assist
            .as_ref()
            .and_then(|a| serde_json::to_string(a).ok())
            .unwrap_or_default(),
    }
}

/// The assist-as-needed settings of a request, defaults filled in (checked by the
/// controller, which names the `assist.` field of a bad value).
pub fn assist_from_proto(a: &pb::AssistConfig) -> crate::assist::AssistConfig {
    let d = crate::assist::AssistConfig::default();
    let or = |v: f64, default: f64| if v == 0.0 { default } else { v };
    crate::assist::AssistConfig {
        target: a.target,
        window_s: or(a.window_s, d.window_s),
        hop_samples: if a.hop_samples == 0 {
            d.hop_samples
        } else {
            a.hop_samples as usize
        },
        window_hz: or(a.window_hz, d.window_hz),
        gain_per_s: or(a.gain_per_s, d.gain_per_s),
        proportional_gain: a.proportional_gain,
        feedforward: a.feedforward.as_ref().map(|m| crate::assist::StaticMap {
            metric_at_min: m.metric_at_min,
            metric_at_max: m.metric_at_max,
        }),
        gain_per_map_range: a.gain_per_map_range,
        max_rate_per_s: or(a.max_rate_per_s, d.max_rate_per_s),
        min_level: a.min_level.unwrap_or(d.min_level),
        max_level: a.max_level.unwrap_or(d.max_level),
        initial_level: a.initial_level.unwrap_or(d.initial_level),
        deadband: a.deadband,
        // Not on the wire yet (docs/assist-results.md, session 11): the committed controller.
        online_slope: None,
    }
}

/// A header as protobuf.
pub fn header_to_proto(spec: &TrialSpec, total: usize, config_json: &str) -> pb::TrialHeader {
    pb::TrialHeader {
        conditions: Some(conditions_to_proto(&spec.conditions)),
        sample_rate_hz: spec.sample_rate_hz(),
        physics_rate_hz: spec.physics_rate_hz,
        total_samples: total as u64,
        config_json: config_json.to_string(),
        simulator_version: crate::SIMULATOR_VERSION.to_string(),
    }
}

/// The conditions a spec runs, as protobuf (for the header's echo).
pub fn conditions_to_proto(c: &Conditions) -> common::TrialConditions {
    common::TrialConditions {
        task: common::Task::from(c.task) as i32,
        resonance_hz: c.resonance_hz,
        haptics: c.haptics,
        ball: common::BallMotion::from(c.ball) as i32,
        side: common::Side::from(c.side) as i32,
        arm_role: common::ArmRole::from(c.arm_role) as i32,
        loading_fraction: c.loading_fraction,
        duration_s: c.duration_s,
    }
}

/// Chunk `index` of `rec` cut into slices of `chunk_samples` rows: the first carries the
/// header, the last the summary (one chunk may carry both).
pub fn chunk(rec: &Recording, index: usize, chunk_samples: usize) -> pb::TrialChunk {
    let total = rec.len();
    let start = index * chunk_samples;
    let end = (start + chunk_samples).min(total);
    let header = (index == 0).then(|| header_to_proto(&rec.spec, total, &rec.config_json));
    let summary = (end >= total).then(|| summary_to_proto(&rec.summary));
    let samples = common::TimeSeries {
        sample_rate_hz: rec.sample_rate_hz,
        start_time_s: start as f64 / rec.sample_rate_hz,
        channels: rec
            .channels
            .iter()
            .map(|c| common::Channel {
                name: c.name.to_string(),
                unit: c.unit.to_string(),
                values: c.values.get(start..end).unwrap_or_default().to_vec(),
            })
            .collect(),
    };
    pb::TrialChunk {
        header,
        samples: Some(samples),
        summary,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assist_settings_reach_the_controller() {
        let off = assist_from_proto(&pb::AssistConfig {
            target: 0.4,
            ..Default::default()
        });
        assert!(!off.gain_per_map_range);
        assert_eq!(
            off.gain_per_s,
            crate::assist::AssistConfig::default().gain_per_s
        );
        let on = assist_from_proto(&pb::AssistConfig {
            target: 0.4,
            gain_per_s: 0.2,
            gain_per_map_range: true,
            feedforward: Some(pb::AssistStaticMap {
                metric_at_min: 0.2,
                metric_at_max: 0.6,
            }),
            ..Default::default()
        });
        assert!(on.gain_per_map_range);
        assert_eq!(on.gain_per_s, 0.2);
        let map = on.feedforward.expect("the map is passed on");
        assert_eq!((map.metric_at_min, map.metric_at_max), (0.2, 0.6));
    }
}
