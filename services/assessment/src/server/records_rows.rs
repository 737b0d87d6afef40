//! Study tables from stored scores: one row per completed, scored trial of the requested
//! sessions; the subject is the session's participant, the factors are trial conditions, the
//! value a chosen score field. Records is reached over gRPC on behalf of the caller.
//!
//! [`rows_from_session`] is the pure part (unit-tested); [`StatsRecords`] fetches the sessions
//! and their scores through [`RecordsLink`].

use std::net::SocketAddr;
use std::time::Instant;

use dyad_kit::Error;
use dyad_kit::auth::Caller;
use dyad_proto::common::v1 as cpb;
use dyad_proto::names::Named;
use dyad_proto::records::v1 as rpb;

use super::records_link::RecordsLink;
use crate::stats::table::{self, LongTable, Row};

/// Most sessions one request may read.
pub const MAX_SESSIONS: usize = 1000;

/// A trial condition used as a factor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConditionFactor {
    Resonance,
    Arm,
    Side,
    Haptics,
    Loading,
    Task,
    Ball,
}

impl ConditionFactor {
    /// The factor's name in tables and effect names (R-style short names).
    pub fn name(self) -> &'static str {
        match self {
            ConditionFactor::Resonance => "resonance",
            ConditionFactor::Arm => "arm",
            ConditionFactor::Side => "side",
            ConditionFactor::Haptics => "haptics",
            ConditionFactor::Loading => "loading",
            ConditionFactor::Task => "task",
            ConditionFactor::Ball => "ball",
        }
    }

    /// The level of a trial's conditions, as text. Numbers use Rust's shortest round-trip
    /// form ("1.5", "1", "0.35"), so levels compare exactly; enums their one display name
    /// (`dyad_proto::names`: "paretic", "ball-in-bowl", "unspecified" for 0).
    pub fn level(self, c: &cpb::TrialConditions) -> String {
        match self {
            ConditionFactor::Resonance => format!("{}", c.resonance_hz),
            ConditionFactor::Loading => format!("{}", c.loading_fraction),
            ConditionFactor::Haptics => (if c.haptics { "on" } else { "off" }).to_string(),
            ConditionFactor::Arm => cpb::ArmRole::name_of(c.arm_role).to_string(),
            ConditionFactor::Side => cpb::Side::name_of(c.side).to_string(),
            ConditionFactor::Task => cpb::Task::name_of(c.task).to_string(),
            ConditionFactor::Ball => cpb::BallMotion::name_of(c.ball).to_string(),
        }
    }
}

/// What to read from stored scores.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredQuery {
    pub session_ids: Vec<String>,
    /// "energy_at_resonance", "valid_seconds", "task_score", a metrics JSON key, or a JSON
    /// pointer into the metrics ("/energy_at_frequency/1.5").
    pub value: String,
    /// Scoring method; empty means "standard".
    pub method: String,
    pub factors: Vec<ConditionFactor>,
    pub filters: Vec<(ConditionFactor, String)>,
    pub include_excluded: bool,
}

/// Counts of what went into a table.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Summary {
    pub rows: usize,
    pub subjects: usize,
    pub skipped_incomplete: usize,
    pub skipped_excluded: usize,
    pub skipped_unscored: usize,
    pub skipped_filtered: usize,
}

/// The value of `field` for one trial's score.
fn score_value(trial: &rpb::Trial, score: &rpb::Score, field: &str) -> Result<f64, Error> {
    let v = match field {
        "energy_at_resonance" => score.energy_at_resonance,
        "valid_seconds" => score.valid_seconds,
        "task_score" => f64::from(trial.task_score),
        key => {
            let metrics: serde_json::Value =
                serde_json::from_str(if score.metrics_json.is_empty() {
                    "{}"
                } else {
                    &score.metrics_json
                })
                .map_err(|_| {
                    Error::invalid(
                        "stored.value",
                        format!("{key:?}"),
                        &format!("score {:?} has metrics that are not JSON", score.score_id),
                    )
                })?;
            let found = if key.starts_with('/') {
                metrics.pointer(key)
            } else {
                metrics.get(key)
            };
            found.and_then(serde_json::Value::as_f64).ok_or_else(|| {
                Error::invalid(
                    "stored.value",
                    format!("{key:?}"),
                    &format!(
                        "score {:?} of trial {:?} has no numeric metric of that name (use energy_at_resonance, valid_seconds, task_score, a metrics key or a /json/pointer)",
                        score.score_id, trial.trial_id
                    ),
                )
            })?
        }
    };
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::invalid(
            "stored.value",
            v,
            &format!("trial {:?} has a non-finite value", trial.trial_id),
        ))
    }
}

/// Rows of one session (pure): completed trials that pass the filters, are not excluded
/// (unless asked), and have a score of the method; the latest such score is used.
pub fn rows_from_session(
    participant: &str,
    trials: &[(rpb::Trial, Vec<rpb::Score>)],
    q: &StoredQuery,
    summary: &mut Summary,
) -> Result<Vec<Row>, Error> {
    let method = if q.method.is_empty() {
        "standard"
    } else {
        q.method.as_str()
    };
    let default_conditions = cpb::TrialConditions::default();
    let mut rows = Vec::new();
    for (trial, scores) in trials {
        let cond = trial.conditions.as_ref().unwrap_or(&default_conditions);
        if trial.status != "completed" {
            summary.skipped_incomplete += 1;
            continue;
        }
        if !q.filters.iter().all(|(f, level)| f.level(cond) == *level) {
            summary.skipped_filtered += 1;
            continue;
        }
        // Latest stored score of the method (RFC 3339 times of one server sort as text).
        let score = scores.iter().filter(|s| s.method == method).max_by(|a, b| {
            a.created_at
                .cmp(&b.created_at)
                .then_with(|| a.score_id.cmp(&b.score_id))
        });
        let Some(score) = score else {
            summary.skipped_unscored += 1;
            continue;
        };
        if !q.include_excluded && (trial.excluded || score.excluded) {
            summary.skipped_excluded += 1;
            continue;
        }
        rows.push(Row {
            subject: participant.to_string(),
            levels: q.factors.iter().map(|f| f.level(cond)).collect(),
            value: score_value(trial, score, &q.value)?,
        });
    }
    Ok(rows)
}

/// Validates a query before any call to records.
pub fn check_query(q: &StoredQuery) -> Result<(), Error> {
    if q.session_ids.is_empty() || q.session_ids.len() > MAX_SESSIONS {
        return Err(Error::invalid(
            "stored.session_ids",
            q.session_ids.len(),
            &format!("name 1 to {MAX_SESSIONS} sessions"),
        ));
    }
    for (i, s) in q.session_ids.iter().enumerate() {
        dyad_kit::validate::client_id(&format!("stored.session_ids[{i}]"), s)?;
    }
    if q.value.is_empty() {
        return Err(Error::invalid(
            "stored.value",
            "\"\"",
            "name the score field to analyse, e.g. energy_at_resonance",
        ));
    }
    for (k, f) in q.factors.iter().enumerate() {
        if q.factors[..k].contains(f) {
            return Err(Error::invalid(
                "stored.factors",
                f.name(),
                "a factor is named twice",
            ));
        }
    }
    Ok(())
}

/// Reads stored scores from records.
#[derive(Debug, Clone, Default)]
pub struct StatsRecords {
    link: RecordsLink,
}

impl StatsRecords {
    /// Connects lazily to records at `addr`; `None` makes stored-score requests
    /// FAILED_PRECONDITION (inline tables still work).
    pub fn new(addr: Option<SocketAddr>) -> Result<Self, Error> {
        Ok(StatsRecords {
            link: RecordsLink::new(addr)?,
        })
    }

    /// The table of a query, with what was skipped.
    pub async fn load(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        q: &StoredQuery,
    ) -> Result<(LongTable, Summary), Error> {
        check_query(q)?;
        let mut summary = Summary::default();
        let mut rows = Vec::new();
        // Sessions are read one after another: a study has tens of them, and this keeps the
        // load on records bounded.
        for sid in &q.session_ids {
            let participant = self
                .link
                .get_session(caller, deadline, sid)
                .await?
                .participant_id;
            let trials = self.link.session_scores(caller, deadline, sid).await?;
            rows.extend(rows_from_session(&participant, &trials, q, &mut summary)?);
            if rows.len() > table::MAX_ROWS {
                return Err(Error::invalid(
                    "stored.session_ids",
                    q.session_ids.len(),
                    "too many trials for one request",
                ));
            }
        }
        let factors = q.factors.iter().map(|f| f.name().to_string()).collect();
        let table = LongTable::new(factors, rows)?;
        summary.rows = table.rows().len();
        summary.subjects = table.subjects().len();
        if summary.rows == 0 {
            return Err(Error::FailedPrecondition(format!(
                "no usable trials in the sessions (incomplete {}, excluded {}, unscored {}, filtered {})",
                summary.skipped_incomplete,
                summary.skipped_excluded,
                summary.skipped_unscored,
                summary.skipped_filtered
            )));
        }
        Ok((table, summary))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(id: &str, res: f64, arm: cpb::ArmRole, status: &str) -> rpb::Trial {
        rpb::Trial {
            trial_id: id.into(),
            status: status.into(),
            conditions: Some(cpb::TrialConditions {
                resonance_hz: res,
                arm_role: arm as i32,
                ..Default::default()
            }),
            ..Default::default()
        }
    }

    fn score(trial: &str, e: f64, at: &str, metrics: &str) -> rpb::Score {
        rpb::Score {
            score_id: format!("{trial}-{at}"),
            trial_id: trial.into(),
            method: "standard".into(),
            energy_at_resonance: e,
            created_at: at.into(),
            metrics_json: metrics.into(),
            ..Default::default()
        }
    }

    fn query(value: &str) -> StoredQuery {
        StoredQuery {
            session_ids: vec!["s1".into()],
            value: value.into(),
            method: String::new(),
            factors: vec![ConditionFactor::Arm, ConditionFactor::Resonance],
            filters: vec![],
            include_excluded: false,
        }
    }

    #[test]
    fn builds_rows_and_counts_skips() {
        let mut excluded = trial("t3", 1.0, cpb::ArmRole::Paretic, "completed");
        excluded.excluded = true;
        let trials = vec![
            (
                trial("t1", 1.5, cpb::ArmRole::Paretic, "completed"),
                vec![
                    score("t1", 0.2, "2024-01-01T00:00:00Z", ""),
                    score(
                        "t1",
                        0.3,
                        "2024-01-02T00:00:00Z",
                        r#"{"energy_at_frequency":{"1.5":0.7}}"#,
                    ),
                ],
            ),
            (
                trial("t2", 1.0, cpb::ArmRole::Nonparetic, "aborted"),
                vec![],
            ),
            (excluded, vec![score("t3", 0.5, "2024-01-01T00:00:00Z", "")]),
            (
                trial("t4", 2.5, cpb::ArmRole::Nonparetic, "completed"),
                vec![],
            ),
        ];
        let mut sum = Summary::default();
        let rows =
            rows_from_session("p1", &trials, &query("energy_at_resonance"), &mut sum).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].subject, "p1");
        assert_eq!(rows[0].levels, vec!["paretic", "1.5"]);
        assert_eq!(rows[0].value, 0.3, "latest score wins");
        assert_eq!(
            (
                sum.skipped_incomplete,
                sum.skipped_excluded,
                sum.skipped_unscored
            ),
            (1, 1, 1)
        );

        let mut sum = Summary::default();
        let rows = rows_from_session(
            "p1",
            &trials[..1],
            &query("/energy_at_frequency/1.5"),
            &mut sum,
        )
        .unwrap();
        assert_eq!(rows[0].value, 0.7);
        let e = rows_from_session("p1", &trials[..1], &query("median_frequency"), &mut sum)
            .unwrap_err();
        assert!(e.to_string().contains("median_frequency"), "{e}");

        let mut q = query("energy_at_resonance");
        q.filters = vec![(ConditionFactor::Resonance, "2.5".into())];
        let mut sum = Summary::default();
        let rows = rows_from_session("p1", &trials, &q, &mut sum).unwrap();
        assert!(rows.is_empty());
        assert_eq!(sum.skipped_filtered, 2);
    }

    #[test]
    fn enum_levels_use_the_shared_display_names() {
        let c = cpb::TrialConditions {
            task: cpb::Task::BallInBowl as i32,
            arm_role: cpb::ArmRole::Nonparetic as i32,
            side: cpb::Side::Left as i32,
            ball: cpb::BallMotion::Still as i32,
            haptics: true,
            resonance_hz: 2.5,
            ..Default::default()
        };
        let levels = [
            ConditionFactor::Task,
            ConditionFactor::Arm,
            ConditionFactor::Side,
            ConditionFactor::Ball,
            ConditionFactor::Haptics,
            ConditionFactor::Resonance,
        ]
        .map(|f| f.level(&c));
        assert_eq!(
            levels,
            ["ball-in-bowl", "nonparetic", "left", "still", "on", "2.5"]
        );
        let unset = cpb::TrialConditions {
            task: 999,
            ..Default::default()
        };
        assert_eq!(ConditionFactor::Task.level(&unset), "unspecified");
        assert_eq!(ConditionFactor::Arm.level(&unset), "unspecified");
    }

    #[test]
    fn query_is_checked() {
        let mut q = query("energy_at_resonance");
        q.session_ids.clear();
        assert!(
            check_query(&q)
                .unwrap_err()
                .to_string()
                .contains("session_ids")
        );
        let mut q = query("");
        assert!(
            check_query(&q)
                .unwrap_err()
                .to_string()
                .contains("stored.value")
        );
        q.value = "energy_at_resonance".into();
        q.factors = vec![ConditionFactor::Arm, ConditionFactor::Arm];
        assert!(check_query(&q).is_err());
    }
}
