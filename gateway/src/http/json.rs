//! The JSON the HTTP API speaks: request bodies (serde, unknown fields refused) and the
//! clinic's replies as JSON objects (field names as in clinic.proto, enums by their display
//! names from `dyad_proto::names`).

use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{ArmRole, BallMotion, Group, Side, Task, TrialConditions};
use dyad_proto::names::Named;
use serde::Deserialize;
use serde_json::{Value, json};

use super::ApiError;

/// The value of a display name (`"stroke"`, `"left"`), or 0 for an absent or empty one.
fn named<E: Named + Into<i32>>(field: &str, v: Option<&str>) -> Result<i32, ApiError> {
    match v {
        None | Some("") => Ok(0),
        Some(name) => E::from_name(name).map(Into::into).ok_or_else(|| {
            let names: Vec<&str> = E::NAMES.iter().map(|(_, n)| *n).collect();
            ApiError::bad_request(format!(
                "{field} = {name:?}: must be one of {}",
                names.join(", ")
            ))
        }),
    }
}

/// `POST /api/v1/participants`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Enrol {
    pub participant_id: String,
    pub code: String,
    pub group: String,
    #[serde(default)]
    pub age: u32,
    #[serde(default)]
    pub sex: String,
    pub dominant_hand: Option<String>,
    pub affected_side: Option<String>,
    #[serde(default)]
    pub years_since_stroke: f64,
    #[serde(default)]
    pub ue_fma_total: u32,
}

impl Enrol {
    pub fn into_request(self) -> Result<pb::EnrolParticipantRequest, ApiError> {
        Ok(pb::EnrolParticipantRequest {
            group: named::<Group>("group", Some(&self.group))?,
            dominant_hand: named::<Side>("dominant_hand", self.dominant_hand.as_deref())?,
            affected_side: named::<Side>("affected_side", self.affected_side.as_deref())?,
            participant_id: self.participant_id,
            code: self.code,
            age: self.age,
            sex: self.sex,
            years_since_stroke: self.years_since_stroke,
            ue_fma_total: self.ue_fma_total,
        })
    }
}

/// `POST /api/v1/sessions`: schedule or start a session.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Start {
    #[serde(default)]
    pub session_id: String,
    pub participant_id: String,
    #[serde(default)]
    pub protocol: String,
    #[serde(default)]
    pub protocol_toml: String,
    #[serde(default)]
    pub visit: u32,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub device_id: String,
    #[serde(default)]
    pub wait_breaks: bool,
    #[serde(default)]
    pub schedule_only: bool,
    #[serde(default)]
    pub deadline_s: f64,
    // The demo block's fields (no protocol).
    #[serde(default)]
    pub repetitions: u32,
    #[serde(default)]
    pub resonances_hz: Vec<f64>,
    #[serde(default)]
    pub window_hz: f64,
    #[serde(default)]
    pub haptics: bool,
}

impl Start {
    pub fn into_request(self) -> pb::RunSessionRequest {
        pb::RunSessionRequest {
            session_id: self.session_id,
            participant_id: self.participant_id,
            repetitions: self.repetitions,
            resonances_hz: self.resonances_hz,
            seed: self.seed,
            window_hz: self.window_hz,
            haptics: self.haptics,
            protocol: self.protocol,
            protocol_toml: self.protocol_toml,
            visit: self.visit,
            device_id: self.device_id,
            wait_breaks: self.wait_breaks,
            schedule_only: self.schedule_only,
            deadline_s: self.deadline_s,
        }
    }
}

/// `POST /api/v1/sessions/{id}/pause|resume|abort`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Control {
    #[serde(default)]
    pub reason: String,
}

/// A body as `T`: an empty body is `T::default()` when `T` allows it (`allow_empty`).
pub fn parse<T: for<'de> Deserialize<'de> + Default>(
    body: &[u8],
    allow_empty: bool,
) -> Result<T, ApiError> {
    if allow_empty && body.iter().all(u8::is_ascii_whitespace) {
        return Ok(T::default());
    }
    parse_required(body)
}

/// A body as `T`; a body that is not such a JSON object is 400 with serde's reason (which
/// names the field).
pub fn parse_required<T: for<'de> Deserialize<'de>>(body: &[u8]) -> Result<T, ApiError> {
    serde_json::from_slice(body).map_err(|e| ApiError::bad_request(format!("request body: {e}")))
}

fn conditions(c: &TrialConditions) -> Value {
    json!({
        "task": Task::name_of(c.task),
        "resonance_hz": c.resonance_hz,
        "haptics": c.haptics,
        "ball": BallMotion::name_of(c.ball),
        "side": Side::name_of(c.side),
        "arm_role": ArmRole::name_of(c.arm_role),
        "loading_fraction": c.loading_fraction,
        "duration_s": c.duration_s,
    })
}

pub fn trial_row(t: &pb::TrialRow) -> Value {
    json!({
        "trial_id": t.trial_id,
        "ordinal": t.ordinal,
        "task": Task::name_of(t.task),
        "side": Side::name_of(t.side),
        "arm_role": ArmRole::name_of(t.arm_role),
        "resonance_hz": t.resonance_hz,
        "ball": BallMotion::name_of(t.ball),
        "haptics": t.haptics,
        "loading_fraction": t.loading_fraction,
        "no_resonance": t.no_resonance,
        "energy_at_resonance": t.energy_at_resonance,
        "targets_collected": t.targets_collected,
        "excluded": t.excluded,
        "exclusion_reason": t.exclusion_reason,
    })
}

pub fn plan_step(s: &pb::PlanStep) -> Value {
    json!({
        "index": s.index,
        "kind": s.kind,
        "ordinal": s.ordinal,
        "conditions": s.conditions.as_ref().map(conditions),
        "no_resonance": s.no_resonance,
        "after_trials": s.after_trials,
        "break_minutes": s.break_minutes,
        "done": s.done,
        "result": serde_json::from_str::<Value>(&s.result_json).unwrap_or(Value::Null),
    })
}

pub fn erasure(r: &pb::EraseParticipantResponse) -> Value {
    let records = r.records.as_ref();
    json!({
        "participant_id": records.map_or("", |x| x.participant_id.as_str()),
        "erased_at": records.map_or("", |x| x.erased_at.as_str()),
        "records_rows_erased": records.map(|x| x.rows_erased.clone()).unwrap_or_default(),
        "gateway_sessions": r.gateway_sessions,
        "gateway_steps": r.gateway_steps,
        "report_files": r.report_files,
    })
}

pub fn summary(s: &pb::SessionSummary) -> Value {
    json!({
        "session_id": s.session_id,
        "participant_id": s.participant_id,
        "status": s.status,
        "state": s.state,
        "reason": s.reason,
        "protocol": s.protocol,
        "visit": s.visit,
        "seed": s.seed,
        "device_id": s.device_id,
        "planned": s.planned,
        "stored": s.stored,
        "steps_done": s.steps_done,
        "steps_total": s.steps_total,
        "trials": s.trials.iter().map(trial_row).collect::<Vec<_>>(),
        "plan": s.plan.iter().map(plan_step).collect::<Vec<_>>(),
    })
}

/// One progress event: `{"kind": ..., "done", "total", and the kind's payload}`.
pub fn event(e: &pb::SessionEvent) -> Value {
    use pb::session_event::Event;
    let (kind, payload) = match &e.event {
        Some(Event::TrialStored(t)) => ("trial_stored", json!({ "trial": trial_row(t) })),
        Some(Event::Summary(s)) => ("summary", json!({ "summary": summary(s) })),
        Some(Event::StepDone(s)) => (
            "step_done",
            json!({ "step": s.step.as_ref().map(plan_step) }),
        ),
        Some(Event::StateChanged(s)) => (
            "state_changed",
            json!({ "state": s.state, "reason": s.reason }),
        ),
        None => ("progress", json!({})),
    };
    let mut v = payload;
    if let Some(o) = v.as_object_mut() {
        o.insert("kind".into(), json!(kind));
        o.insert("done".into(), json!(e.done));
        o.insert("total".into(), json!(e.total));
    }
    v
}

pub fn protocol(p: &pb::ProtocolInfo) -> Value {
    json!({
        "name": p.name,
        "title": p.title,
        "group": Group::name_of(p.group),
        "trials_per_visit": p.trials_per_visit,
    })
}

pub fn report_entry(e: &pb::ReportEntry) -> Value {
    json!({
        "session_id": e.session_id,
        "participant_id": e.participant_id,
        "code": e.code,
        "group": Group::name_of(e.group),
        "protocol": e.protocol,
        "status": e.status,
        "created_at": e.created_at,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enrolment_names_map_to_enums_and_bad_ones_name_the_field() {
        let e: Enrol = parse_required(
            br#"{"participant_id":"P1","code":"S01","group":"stroke","affected_side":"left","ue_fma_total":30}"#,
        )
        .unwrap();
        let r = e.into_request().unwrap();
        assert_eq!(r.group, Group::Stroke as i32);
        assert_eq!(r.affected_side, Side::Left as i32);
        assert_eq!(r.dominant_hand, 0);
        let e: Enrol =
            parse_required(br#"{"participant_id":"P1","code":"S01","group":"healthy"}"#).unwrap();
        let err = e.into_request().unwrap_err();
        assert_eq!(err.status, axum::http::StatusCode::BAD_REQUEST);
        assert!(
            err.message.contains("group = \"healthy\""),
            "{}",
            err.message
        );
        assert!(err.message.contains("able-bodied"), "{}", err.message);
    }

    #[test]
    fn unknown_fields_and_bad_json_are_refused() {
        let e = parse_required::<Start>(br#"{"participant_id":"P1","protocl":"x"}"#).unwrap_err();
        assert!(e.message.contains("protocl"), "{}", e.message);
        let e = parse_required::<Start>(b"{").unwrap_err();
        assert_eq!(e.status, axum::http::StatusCode::BAD_REQUEST);
        let c: Control = parse(b"", true).unwrap();
        assert_eq!(c.reason, "");
    }

    #[test]
    fn events_carry_their_kind_and_progress() {
        let e = pb::SessionEvent {
            event: Some(pb::session_event::Event::StateChanged(pb::StateChanged {
                state: "on_break".into(),
                reason: "after 27 trials".into(),
            })),
            done: 27,
            total: 78,
        };
        let v = event(&e);
        assert_eq!(v["kind"], "state_changed");
        assert_eq!(v["state"], "on_break");
        assert_eq!(
            (v["done"].as_u64(), v["total"].as_u64()),
            (Some(27), Some(78))
        );
    }
}
