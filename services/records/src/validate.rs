//! Request validation: every create and update is checked here, before anything is written.
//!
//! Each refusal is INVALID_ARGUMENT naming the field (with its path, e.g.
//! `series.channels[fx].values[3]`) and the bad value. The checks run on the domain types
//! ([`crate::model`]); an enum number that is no variant never gets this far (the gRPC face
//! refuses it while decoding, [`crate::convert`]).

use dyad_kit::validate::{all_finite, client_id, finite};
use dyad_kit::{Error, Result};
// UE-FMA total and arm maxima (SPEC.md section 2); ball-in-bowl resonances are in (0, 4] Hz
// because the spectra the scorer reads stop at 4 Hz.
use dyad_proto::study::{MAX_RESONANCE_HZ, MAX_UE_FMA, MAX_UE_FMA_ARM};

use crate::model::{self, Group, Task};

/// Highest age in years a participant can be recorded with.
pub const MAX_AGE: u32 = 120;
/// Highest sample rate accepted; the device records at 20-1000 Hz.
pub const MAX_SAMPLE_RATE_HZ: f64 = 100_000.0;
/// Most values (samples times channels) one trial may carry: 80 MB of f64, above the
/// 64 MiB message limit, so this only bites if that limit is raised.
pub const MAX_TRIAL_VALUES: usize = 10_000_000;
/// Longest channel name and unit, in bytes.
pub const MAX_CHANNEL_NAME: usize = 64;
pub const MAX_UNIT: usize = 32;
/// Longest free-text field (exclusion reasons, code versions), in bytes.
pub const MAX_TEXT: usize = 4096;
/// Longest JSON document (configuration, parameters, metrics), in bytes.
pub const MAX_JSON: usize = 1 << 20;

/// Statuses of a session.
pub const SESSION_STATUSES: [&str; 3] = ["open", "completed", "aborted"];
/// Statuses of a trial.
pub const TRIAL_STATUSES: [&str; 3] = ["completed", "aborted", "failed"];

/// A participant's pseudonymous study code: 1-32 characters of `[A-Za-z0-9._-]`.
pub fn code(field: &str, value: &str) -> Result<()> {
    // The alphabet of client ids, and at most half their length.
    if value.len() <= 32 && client_id(field, value).is_ok() {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("{value:?}"),
            "must be 1-32 characters of [A-Za-z0-9._-] (a pseudonymous code, never a name)",
        ))
    }
}

/// An enrolment.
pub fn participant(p: &model::Participant) -> Result<()> {
    client_id("participant_id", &p.participant_id)?;
    code("code", &p.code)?;
    if p.age > MAX_AGE {
        return Err(Error::invalid(
            "age",
            p.age,
            "must be 0-120 (0 = not recorded)",
        ));
    }
    if !matches!(p.sex.as_str(), "" | "female" | "male" | "other") {
        return Err(Error::invalid(
            "sex",
            format!("{:?}", p.sex),
            "must be \"female\", \"male\", \"other\" or \"\" (not recorded)",
        ));
    }
    non_negative("years_since_stroke", p.years_since_stroke)?;
    if p.group == Group::Unspecified {
        return Err(Error::invalid(
            "group",
            "GROUP_UNSPECIFIED",
            "a group is required",
        ));
    }
    Ok(())
}

/// A clinical assessment.
pub fn assessment(a: &model::Assessment) -> Result<()> {
    client_id("assessment_id", &a.assessment_id)?;
    client_id("participant_id", &a.participant_id)?;
    date("assessed_on", &a.assessed_on)?;
    if a.ue_fma_total > MAX_UE_FMA {
        return Err(Error::invalid(
            "ue_fma_total",
            a.ue_fma_total,
            &format!("must be 0-{MAX_UE_FMA}"),
        ));
    }
    if a.ue_fma_arm > MAX_UE_FMA_ARM {
        return Err(Error::invalid(
            "ue_fma_arm",
            a.ue_fma_arm,
            &format!("must be 0-{MAX_UE_FMA_ARM}"),
        ));
    }
    non_negative("knee_to_nose_left_s", a.knee_to_nose_left_s)?;
    non_negative("knee_to_nose_right_s", a.knee_to_nose_right_s)?;
    Ok(())
}

/// A session opening. Its status is output only: empty or "open".
pub fn session(s: &model::Session) -> Result<()> {
    client_id("session_id", &s.session_id)?;
    client_id("participant_id", &s.participant_id)?;
    // Protocol names are identifiers such as "demo-block" or "stroke".
    client_id("protocol", &s.protocol)?;
    if !matches!(s.status.as_str(), "" | "open") {
        return Err(Error::invalid(
            "status",
            format!("{:?}", s.status),
            "a session is created \"open\"; change it with UpdateSessionStatus",
        ));
    }
    Ok(())
}

/// A session status change.
pub fn session_status(session_id: &str, status: &str) -> Result<()> {
    client_id("session_id", session_id)?;
    if !SESSION_STATUSES.contains(&status) {
        return Err(Error::invalid(
            "status",
            format!("{status:?}"),
            "must be \"open\", \"completed\" or \"aborted\"",
        ));
    }
    Ok(())
}

/// A trial with its series. Returns the number of samples per channel.
pub fn trial(trial: &model::Trial) -> Result<usize> {
    let t = &trial.header;
    client_id("trial_id", &t.trial_id)?;
    client_id("session_id", &t.session_id)?;
    conditions(&t.conditions)?;
    if !TRIAL_STATUSES.contains(&t.status.as_str()) {
        return Err(Error::invalid(
            "status",
            format!("{:?}", t.status),
            "must be \"completed\", \"aborted\" or \"failed\"",
        ));
    }
    text("exclusion_reason", &t.exclusion_reason, MAX_TEXT)?;
    json("config_json", &t.config_json)?;
    series(&trial.series)
}

fn conditions(c: &model::Conditions) -> Result<()> {
    if c.task == Task::Unspecified {
        return Err(Error::invalid(
            "conditions.task",
            "TASK_UNSPECIFIED",
            "the task is required",
        ));
    }
    finite("conditions.resonance_hz", c.resonance_hz)?;
    if c.task == Task::BallInBowl && !(c.resonance_hz > 0.0 && c.resonance_hz <= MAX_RESONANCE_HZ) {
        return Err(Error::invalid(
            "conditions.resonance_hz",
            c.resonance_hz,
            &format!("ball-in-bowl resonance must be in (0, {MAX_RESONANCE_HZ}] Hz"),
        ));
    }
    let loading = finite("conditions.loading_fraction", c.loading_fraction)?;
    if !(0.0..1.0).contains(&loading) {
        return Err(Error::invalid(
            "conditions.loading_fraction",
            loading,
            "must be in [0, 1) (a fraction of the measured maximum)",
        ));
    }
    non_negative("conditions.duration_s", c.duration_s)?;
    Ok(())
}

fn series(s: &model::Series) -> Result<usize> {
    let rate = finite("series.sample_rate_hz", s.sample_rate_hz)?;
    if !(rate > 0.0 && rate <= MAX_SAMPLE_RATE_HZ) {
        return Err(Error::invalid(
            "series.sample_rate_hz",
            rate,
            "must be in (0, 100000] Hz",
        ));
    }
    finite("series.start_time_s", s.start_time_s)?;
    let Some(first) = s.channels.first() else {
        return Err(Error::invalid(
            "series.channels",
            "[]",
            "a recording needs at least one channel",
        ));
    };
    // Names first, so every later message can name its channel.
    let mut names = std::collections::HashSet::with_capacity(s.channels.len());
    for (i, ch) in s.channels.iter().enumerate() {
        if ch.name.is_empty() || ch.name.len() > MAX_CHANNEL_NAME {
            return Err(Error::invalid(
                &format!("series.channels[{i}].name"),
                format!("{:?}", ch.name),
                "must be 1-64 bytes",
            ));
        }
        if !names.insert(ch.name.as_str()) {
            return Err(Error::invalid(
                &format!("series.channels[{i}].name"),
                format!("{:?}", ch.name),
                "channel names must be unique within a series",
            ));
        }
        text(
            &format!("series.channels[{}].unit", ch.name),
            &ch.unit,
            MAX_UNIT,
        )?;
    }
    let n = first.values.len();
    if n == 0 {
        return Err(Error::invalid(
            &format!("series.channels[{}].values", first.name),
            "[]",
            "a recording needs at least one sample",
        ));
    }
    // Checked before any value is scanned, so an oversized request costs no more than its size.
    let total = n.saturating_mul(s.channels.len());
    if total > MAX_TRIAL_VALUES {
        return Err(Error::invalid(
            "series.channels",
            format!("{} channels of {n} samples", s.channels.len()),
            "at most 10000000 values per trial",
        ));
    }
    for ch in &s.channels {
        let field = format!("series.channels[{}].values", ch.name);
        if ch.values.len() != n {
            return Err(Error::invalid(
                &field,
                format!("{} samples", ch.values.len()),
                &format!("every channel must have as many samples as the first ({n})"),
            ));
        }
        all_finite(&field, &ch.values)?;
    }
    Ok(n)
}

/// A score of a trial.
pub fn score(s: &model::Score) -> Result<()> {
    client_id("score_id", &s.score_id)?;
    client_id("trial_id", &s.trial_id)?;
    if s.method.is_empty() {
        return Err(Error::invalid(
            "method",
            "\"\"",
            "the scoring method is required",
        ));
    }
    text("method", &s.method, 64)?;
    json("parameters_json", &s.parameters_json)?;
    text("code_version", &s.code_version, 128)?;
    finite("energy_at_resonance", s.energy_at_resonance)?;
    finite("valid_seconds", s.valid_seconds)?;
    text("exclusion_reason", &s.exclusion_reason, MAX_TEXT)?;
    json("metrics_json", &s.metrics_json)?;
    Ok(())
}

/// Largest arm weight, abduction force or abduction try, N (the device simulator's bound).
pub const MAX_CALIBRATION_FORCE_N: f64 = 500.0;
/// Most cells per side of a workspace grid (the device simulator's bound).
pub const MAX_WORKSPACE_CELLS_PER_SIDE: u32 = 100;

/// A force of a calibration: finite, in [0, 500] N.
fn calibration_force(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..=MAX_CALIBRATION_FORCE_N).contains(&v) {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "must be finite and in [0, 500] N"))
    }
}

/// A calibration of one arm: known ids, forces in range with no try above the maximum, and a
/// workspace the device simulator would accept (a duplicated covered cell is refused rather
/// than silently merged, so what is stored is what was sent).
pub fn calibration(c: &model::Calibration) -> Result<()> {
    client_id("calibration_id", &c.calibration_id)?;
    client_id("participant_id", &c.participant_id)?;
    client_id("session_id", &c.session_id)?;
    if c.arm_role == model::ArmRole::Unspecified {
        return Err(Error::invalid(
            "arm_role",
            "ARM_ROLE_UNSPECIFIED",
            "say which arm was calibrated",
        ));
    }
    calibration_force("measured.arm_weight_n", c.arm_weight_n)?;
    calibration_force("measured.max_abduction_force_n", c.max_abduction_force_n)?;
    if c.abduction_tries_n.len() > 1000 {
        return Err(Error::invalid(
            "measured.abduction_tries_n",
            c.abduction_tries_n.len(),
            "at most 1000 tries",
        ));
    }
    for (i, &t) in c.abduction_tries_n.iter().enumerate() {
        let field = format!("measured.abduction_tries_n[{i}]");
        calibration_force(&field, t)?;
        if t > c.max_abduction_force_n {
            return Err(Error::invalid(
                &field,
                t,
                &format!(
                    "exceeds max_abduction_force_n = {} (the maximum is the highest try)",
                    c.max_abduction_force_n
                ),
            ));
        }
    }
    let w = &c.workspace;
    if !(w.cell_m.is_finite() && (0.001..=0.1).contains(&w.cell_m)) {
        return Err(Error::invalid(
            "measured.workspace.cell_m",
            w.cell_m,
            "must be in [0.001, 0.1] m",
        ));
    }
    for (name, v) in [("origin_x_m", w.origin_x_m), ("origin_y_m", w.origin_y_m)] {
        if !(v.is_finite() && v.abs() <= 1.0) {
            return Err(Error::invalid(
                &format!("measured.workspace.{name}"),
                v,
                "must be finite and within 1 m of home",
            ));
        }
    }
    for (name, n) in [("nx", w.nx), ("ny", w.ny)] {
        if n == 0 || n > MAX_WORKSPACE_CELLS_PER_SIDE {
            return Err(Error::invalid(
                &format!("measured.workspace.{name}"),
                n,
                "must be 1-100",
            ));
        }
    }
    if w.covered.is_empty() {
        return Err(Error::invalid(
            "measured.workspace.covered",
            "[]",
            "at least one cell must be covered",
        ));
    }
    let cells = w.nx * w.ny;
    let mut seen = vec![false; cells as usize];
    for (i, &cell) in w.covered.iter().enumerate() {
        let field = format!("measured.workspace.covered[{i}]");
        let slot = seen.get_mut(cell as usize).ok_or_else(|| {
            Error::invalid(
                &field,
                cell,
                &format!("outside the {} x {} grid", w.nx, w.ny),
            )
        })?;
        if *slot {
            return Err(Error::invalid(&field, cell, "is listed twice"));
        }
        *slot = true;
    }
    Ok(())
}

/// A date written YYYY-MM-DD that exists in the calendar (1900 or later).
pub fn date(field: &str, value: &str) -> Result<()> {
    let bad = || Error::invalid(field, format!("{value:?}"), "must be a date YYYY-MM-DD");
    let b = value.as_bytes();
    if b.len() != 10 || b[4] != b'-' || b[7] != b'-' {
        return Err(bad());
    }
    let number = |s: &str| -> Result<u32> {
        if s.bytes().all(|c| c.is_ascii_digit()) {
            s.parse().map_err(|_| bad())
        } else {
            Err(bad())
        }
    };
    let year = number(value.get(0..4).ok_or_else(bad)?)?;
    let month = number(value.get(5..7).ok_or_else(bad)?)?;
    let day = number(value.get(8..10).ok_or_else(bad)?)?;
    let leap = (year % 4 == 0 && year % 100 != 0) || year % 400 == 0;
    let days_in_month = match month {
        1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
        4 | 6 | 9 | 11 => 30,
        2 if leap => 29,
        2 => 28,
        _ => return Err(bad()),
    };
    if year < 1900 || day == 0 || day > days_in_month {
        return Err(bad());
    }
    Ok(())
}

fn non_negative(field: &str, value: f64) -> Result<()> {
    if finite(field, value)? < 0.0 {
        return Err(Error::invalid(field, value, "must be >= 0"));
    }
    Ok(())
}

fn text(field: &str, value: &str, max: usize) -> Result<()> {
    if value.len() > max {
        return Err(Error::invalid(
            field,
            format!("{} bytes", value.len()),
            &format!("at most {max} bytes"),
        ));
    }
    Ok(())
}

/// Empty, or one well-formed JSON document.
fn json(field: &str, value: &str) -> Result<()> {
    if value.is_empty() {
        return Ok(());
    }
    text(field, value, MAX_JSON)?;
    serde_json::from_str::<serde::de::IgnoredAny>(value)
        .map(|_| ())
        .map_err(|e| {
            Error::invalid(
                field,
                format!("{} bytes", value.len()),
                &format!("is not valid JSON: {e}"),
            )
        })
}

#[cfg(test)]
mod tests {
    use dyad_proto::common::v1 as common;
    use dyad_proto::records::v1 as pb;

    use super::*;

    /// A trial request as the gRPC face checks it: decoded into the domain type, then
    /// validated.
    fn trial(t: &pb::Trial) -> Result<usize> {
        model::Trial::try_from(t.clone()).and_then(|t| super::trial(&t))
    }

    /// A score request as the gRPC face checks it.
    fn score(s: &pb::Score) -> Result<()> {
        super::score(&model::Score::from(s.clone()))
    }

    fn channel(name: &str, values: Vec<f64>) -> common::Channel {
        common::Channel {
            name: name.into(),
            unit: "N".into(),
            values,
        }
    }

    fn trial_with(series: common::TimeSeries) -> pb::Trial {
        pb::Trial {
            trial_id: "t1".into(),
            session_id: "s1".into(),
            conditions: Some(common::TrialConditions {
                task: common::Task::BallInBowl as i32,
                resonance_hz: 1.0,
                ..Default::default()
            }),
            status: "completed".into(),
            series: Some(series),
            ..Default::default()
        }
    }

    fn message(e: Error) -> String {
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");
        e.to_string()
    }

    #[test]
    fn dates() {
        assert!(date("d", "2024-02-29").is_ok());
        assert!(date("d", "2023-12-31").is_ok());
        for bad in [
            "2023-02-29",
            "2023-13-01",
            "2023-00-10",
            "2023-1-01",
            "23-01-01",
            "2023/01/01",
            "+023-01-01",
            "1899-12-31",
            "",
        ] {
            let m = message(date("assessed_on", bad).unwrap_err());
            assert!(m.starts_with("assessed_on = "), "{m}");
        }
    }

    #[test]
    fn codes() {
        assert!(code("code", "S07").is_ok());
        assert!(code("code", &"x".repeat(33)).is_err());
        assert!(code("code", "Jane Doe").is_err());
        assert!(code("code", "").is_err());
    }

    #[test]
    fn unequal_channels_are_named() {
        let t = trial_with(common::TimeSeries {
            sample_rate_hz: 20.0,
            start_time_s: 0.0,
            channels: vec![channel("fx", vec![1.0, 2.0]), channel("fy", vec![1.0])],
        });
        let m = message(trial(&t).unwrap_err());
        assert!(
            m.starts_with("series.channels[fy].values = 1 samples"),
            "{m}"
        );
    }

    #[test]
    fn duplicate_and_empty_channel_names_are_refused() {
        let dup = trial_with(common::TimeSeries {
            sample_rate_hz: 20.0,
            start_time_s: 0.0,
            channels: vec![channel("fx", vec![1.0]), channel("fx", vec![2.0])],
        });
        assert!(message(trial(&dup).unwrap_err()).starts_with("series.channels[1].name = \"fx\""));
        let empty = trial_with(common::TimeSeries {
            sample_rate_hz: 20.0,
            start_time_s: 0.0,
            channels: vec![channel("", vec![1.0])],
        });
        assert!(message(trial(&empty).unwrap_err()).starts_with("series.channels[0].name"));
    }

    #[test]
    fn too_many_values_are_refused_before_scanning() {
        let t = trial_with(common::TimeSeries {
            sample_rate_hz: 20.0,
            start_time_s: 0.0,
            channels: (0..11)
                .map(|i| channel(&format!("c{i}"), vec![0.0; 1_000_000]))
                .collect(),
        });
        assert!(message(trial(&t).unwrap_err()).starts_with("series.channels = 11 channels"));
    }

    #[test]
    fn conditions_are_checked() {
        let mut t = trial_with(common::TimeSeries {
            sample_rate_hz: 20.0,
            start_time_s: 0.0,
            channels: vec![channel("fx", vec![1.0])],
        });
        assert_eq!(trial(&t), Ok(1));
        if let Some(c) = t.conditions.as_mut() {
            c.loading_fraction = 1.0;
        }
        assert!(message(trial(&t).unwrap_err()).starts_with("conditions.loading_fraction = 1"));
        if let Some(c) = t.conditions.as_mut() {
            c.loading_fraction = 0.35;
            c.side = 9;
        }
        assert!(message(trial(&t).unwrap_err()).starts_with("conditions.side = 9"));
        if let Some(c) = t.conditions.as_mut() {
            c.side = 0;
            c.task = common::Task::NailAndHammer as i32;
            c.resonance_hz = 0.0;
        }
        assert_eq!(trial(&t), Ok(1), "other tasks ignore the resonance");
    }

    #[test]
    fn score_json_must_parse() {
        let s = pb::Score {
            score_id: "sc".into(),
            trial_id: "t".into(),
            method: "standard".into(),
            parameters_json: "{\"w_f\": 0.4}".into(),
            ..Default::default()
        };
        assert!(score(&s).is_ok());
        let bad = pb::Score {
            metrics_json: "{not json".into(),
            ..s.clone()
        };
        assert!(
            message(score(&bad).unwrap_err())
                .starts_with("metrics_json = 9 bytes: is not valid JSON")
        );
        let nan = pb::Score {
            valid_seconds: f64::NAN,
            ..s
        };
        assert!(message(score(&nan).unwrap_err()).starts_with("valid_seconds = NaN"));
    }
}
