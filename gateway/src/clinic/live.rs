//! What the gateway knows of each session right now, in memory, kept current by the session's
//! runner: the summary served to readers (no store or records round trip), the event log
//! every watcher replays and follows, and the control requests (pause, resume, abort) the
//! runner picks up between steps.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex, MutexGuard};

use dyad_proto::clinic::v1 as pb;
use tokio::sync::{Notify, watch};

use super::store::{SessionRow, State, StepRow};
use crate::protocol::plan::{Step, trial_count};
use crate::report::wire::Encoded;

/// A request to a session's runner.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Control {
    Pause(String),
    Abort(String),
    /// Ends a break early.
    Resume,
}

#[derive(Debug)]
pub(super) struct LiveState {
    pub(super) state: State,
    pub(super) reason: String,
    /// Per plan step: done, and what it produced.
    pub(super) done: Vec<Option<String>>,
    /// Stored, scored trials by ordinal.
    pub(super) rows: BTreeMap<u32, pb::TrialRow>,
    /// Everything that happened since the gateway started (replayed to each new watcher).
    pub(super) events: Vec<pb::SessionEvent>,
    pub(super) control: Option<Control>,
    /// A runner task owns the session.
    pub(super) running: bool,
    summary: Arc<pb::SessionSummary>,
    /// `summary`'s protobuf encoding, made at the first read that sends it and dropped with
    /// it (every change of the summary builds a new one).
    summary_bytes: Option<Encoded>,
}

/// One session, shared by its runner, its watchers and its readers.
#[derive(Debug)]
pub(super) struct Live {
    pub(super) row: SessionRow,
    pub(super) planned: u32,
    inner: Mutex<LiveState>,
    /// Bumped on every new event: watchers wait on it.
    changed: watch::Sender<usize>,
    /// Wakes a runner that sleeps (a backoff, a break) when a control request arrives.
    pub(super) control_notify: Notify,
}

fn lock(m: &Mutex<LiveState>) -> MutexGuard<'_, LiveState> {
    // A panic while holding the lock leaves plain data behind; keep serving it.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Live {
    pub(super) fn new(row: SessionRow, steps: &[StepRow]) -> Live {
        let mut done = vec![None; row.plan.len()];
        let mut rows = BTreeMap::new();
        for s in steps {
            if let Some(d) = done.get_mut(s.step as usize) {
                *d = Some(s.result_json.clone());
            }
            if let Some(r) = &s.trial_row {
                rows.insert(r.ordinal, r.clone());
            }
        }
        let planned = trial_count(&row.plan);
        let state = LiveState {
            state: row.state,
            reason: row.reason.clone(),
            done,
            rows,
            events: Vec::new(),
            control: None,
            running: false,
            summary: Arc::new(pb::SessionSummary::default()),
            summary_bytes: None,
        };
        let live = Live {
            row,
            planned,
            inner: Mutex::new(state),
            changed: watch::channel(0).0,
            control_notify: Notify::new(),
        };
        {
            let mut g = lock(&live.inner);
            live.refresh_summary(&mut g);
        }
        live
    }

    pub(super) fn lock(&self) -> MutexGuard<'_, LiveState> {
        lock(&self.inner)
    }

    fn build_summary(&self, g: &LiveState) -> pb::SessionSummary {
        let r = &self.row;
        pb::SessionSummary {
            session_id: r.session_id.clone(),
            participant_id: r.participant_id.clone(),
            status: g.state.records_status().into(),
            trials: g.rows.values().cloned().collect(),
            state: g.state.as_str().into(),
            reason: g.reason.clone(),
            protocol: r.protocol.clone(),
            visit: r.visit,
            seed: r.seed,
            device_id: r.device_id.clone(),
            planned: self.planned,
            stored: g.rows.len() as u32,
            steps_done: g.done.iter().filter(|d| d.is_some()).count() as u32,
            steps_total: r.plan.len() as u32,
            plan: Vec::new(),
        }
    }

    /// Rebuilds the summary after a change (its encoding is made again when read).
    fn refresh_summary(&self, g: &mut LiveState) {
        g.summary = Arc::new(self.build_summary(g));
        g.summary_bytes = None;
    }

    /// The current summary's protobuf encoding, made once per version of the summary.
    pub(super) fn summary_encoded(&self) -> Encoded {
        let mut g = self.lock();
        if let Some(b) = &g.summary_bytes {
            return b.clone();
        }
        let b = Encoded::of(&*g.summary);
        g.summary_bytes = Some(b.clone());
        b
    }

    /// The current summary (shared; readers clone what they send).
    pub(super) fn summary(&self) -> Arc<pb::SessionSummary> {
        self.lock().summary.clone()
    }

    /// The summary, how many events there are so far and the state, read together (under
    /// one lock, so a watcher neither misses nor repeats an event).
    pub(super) fn snapshot(&self) -> (Arc<pb::SessionSummary>, usize, State) {
        let g = self.lock();
        (g.summary.clone(), g.events.len(), g.state)
    }

    /// The summary with its plan, step by step.
    pub(super) fn summary_with_plan(&self) -> pb::SessionSummary {
        let g = self.lock();
        let mut s = (*g.summary).clone();
        s.plan = self
            .row
            .plan
            .iter()
            .enumerate()
            .map(|(i, step)| plan_step(i as u32, step, g.done[i].as_deref()))
            .collect();
        s
    }

    pub(super) fn state(&self) -> State {
        self.lock().state
    }

    /// Appends an event (after `apply` changed the state under the same lock), refreshes the
    /// summary and wakes the watchers.
    fn publish(
        &self,
        apply: impl FnOnce(&mut LiveState),
        event: impl FnOnce(&LiveState) -> pb::SessionEvent,
    ) {
        let len = {
            let mut g = self.lock();
            apply(&mut g);
            self.refresh_summary(&mut g);
            let ev = event(&g);
            g.events.push(ev);
            g.events.len()
        };
        self.changed.send_replace(len);
    }

    fn progress(&self, g: &LiveState, event: pb::session_event::Event) -> pb::SessionEvent {
        pb::SessionEvent {
            event: Some(event),
            done: g.rows.len() as u32,
            total: self.planned,
        }
    }

    pub(super) fn set_state(&self, state: State, reason: &str) {
        self.publish(
            |g| {
                g.state = state;
                g.reason = reason.to_string();
            },
            |g| {
                self.progress(
                    g,
                    pb::session_event::Event::StateChanged(pb::StateChanged {
                        state: state.as_str().into(),
                        reason: reason.to_string(),
                    }),
                )
            },
        );
    }

    pub(super) fn step_done(&self, index: u32, result_json: &str, row: Option<pb::TrialRow>) {
        let step = self.row.plan.get(index as usize).cloned();
        self.publish(
            |g| {
                if let Some(d) = g.done.get_mut(index as usize) {
                    *d = Some(result_json.to_string());
                }
                if let Some(r) = &row {
                    g.rows.insert(r.ordinal, r.clone());
                }
            },
            |g| {
                let ev = match (&row, &step) {
                    (Some(r), _) => pb::session_event::Event::TrialStored(r.clone()),
                    (None, Some(s)) => pb::session_event::Event::StepDone(pb::StepDone {
                        step: Some(plan_step(index, s, Some(result_json))),
                    }),
                    (None, None) => pb::session_event::Event::StepDone(pb::StepDone::default()),
                };
                self.progress(g, ev)
            },
        );
    }

    /// The session finished: the final summary event.
    pub(super) fn finished(&self) {
        self.publish(
            |g| {
                g.state = State::Finished;
                g.reason.clear();
            },
            |g| {
                let summary = (*g.summary).clone();
                self.progress(g, pb::session_event::Event::Summary(summary))
            },
        );
    }

    /// The first step not done yet.
    pub(super) fn next_step(&self) -> Option<(u32, Step)> {
        let g = self.lock();
        g.done
            .iter()
            .position(Option::is_none)
            .map(|i| (i as u32, self.row.plan[i].clone()))
    }

    pub(super) fn request(&self, c: Control) {
        self.lock().control = Some(c);
        self.control_notify.notify_one();
    }

    pub(super) fn take_control(&self) -> Option<Control> {
        self.lock().control.take()
    }

    /// Claims the session for a runner; false when one already owns it.
    pub(super) fn claim_runner(&self) -> bool {
        let mut g = self.lock();
        !std::mem::replace(&mut g.running, true)
    }

    pub(super) fn release_runner(&self) {
        self.lock().running = false;
    }

    /// Events from index `from` on, and whether the session can still change.
    pub(super) fn events_from(&self, from: usize) -> (Vec<pb::SessionEvent>, State) {
        let g = self.lock();
        (g.events.get(from..).unwrap_or_default().to_vec(), g.state)
    }

    pub(super) fn subscribe(&self) -> watch::Receiver<usize> {
        self.changed.subscribe()
    }
}

/// A plan step as the API shows it.
pub(super) fn plan_step(index: u32, step: &Step, result: Option<&str>) -> pb::PlanStep {
    let mut p = pb::PlanStep {
        index,
        done: result.is_some(),
        result_json: result.unwrap_or_default().to_string(),
        ..Default::default()
    };
    match step {
        Step::Calibration { side, arm_role, .. } => {
            p.kind = "calibration".into();
            p.conditions = Some(dyad_proto::common::v1::TrialConditions {
                side: *side,
                arm_role: *arm_role,
                ..Default::default()
            });
        }
        Step::Training {
            attempt,
            conditions,
        } => {
            p.kind = "training".into();
            p.ordinal = *attempt;
            p.conditions = Some(conditions.to_proto());
        }
        Step::Trial {
            ordinal,
            conditions,
            no_resonance,
            assist,
        } => {
            p.kind = "trial".into();
            p.ordinal = *ordinal;
            p.conditions = Some(conditions.to_proto());
            p.no_resonance = *no_resonance;
            p.assist = assist.map(|a| a.to_proto());
        }
        Step::Break {
            after_trials,
            minutes,
        } => {
            p.kind = "break".into();
            p.after_trials = *after_trials;
            p.break_minutes = *minutes;
        }
    }
    p
}

/// Every session the gateway knows, by id.
#[derive(Debug, Default)]
pub(super) struct Registry {
    sessions: Mutex<HashMap<String, Arc<Live>>>,
}

impl Registry {
    pub(super) fn get(&self, id: &str) -> Option<Arc<Live>> {
        self.sessions
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(id)
            .cloned()
    }

    pub(super) fn all(&self) -> Vec<Arc<Live>> {
        self.sessions
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .values()
            .cloned()
            .collect()
    }

    pub(super) fn remove(&self, id: &str) {
        self.sessions
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(id);
    }

    /// Adds a session unless one with its id is there; returns the one kept.
    pub(super) fn insert(&self, live: Arc<Live>) -> Arc<Live> {
        self.sessions
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .entry(live.row.session_id.clone())
            .or_insert(live)
            .clone()
    }

    /// The active session on `device_id` other than `except`, if any.
    pub(super) fn busy_device(&self, device_id: &str, except: &str) -> Option<String> {
        if device_id.is_empty() {
            return None;
        }
        self.all()
            .into_iter()
            .find(|l| {
                l.row.device_id == device_id
                    && l.row.session_id != except
                    && (l.state().is_active() || l.lock().running)
            })
            .map(|l| l.row.session_id.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> SessionRow {
        SessionRow {
            session_id: "S-1".into(),
            participant_id: "P-1".into(),
            protocol: "stroke-assessment".into(),
            protocol_toml: String::new(),
            visit: 1,
            seed: 7,
            device_id: String::new(),
            wait_breaks: false,
            window_hz: 0.0,
            deadline_s: 0.0,
            actor: "staff-1".into(),
            role: "clinician".into(),
            group: 0,
            ue_fma: 20,
            plan: Vec::new(),
            state: State::Scheduled,
            reason: String::new(),
        }
    }

    #[test]
    fn the_shared_encoding_follows_every_change_of_the_summary() {
        let live = Live::new(row(), &[]);
        let first = live.summary_encoded();
        assert_eq!(first, Encoded::of(&*live.summary()));
        assert_eq!(live.summary().state, "scheduled");
        live.set_state(State::Paused, "device unplugged");
        let after = live.summary_encoded();
        assert_ne!(
            after, first,
            "a changed summary is never answered with old bytes"
        );
        assert_eq!(after, Encoded::of(&*live.summary()));
        assert_eq!(live.summary().reason, "device unplugged");
        // Read again without a change: the same bytes.
        assert_eq!(live.summary_encoded(), after);
    }
}
