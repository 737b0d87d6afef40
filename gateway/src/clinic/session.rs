//! A session's runner: it works through the stored plan step by step, persists each done
//! step before it is reported, retries a failing service with backoff until the run's
//! deadline and then pauses with the reason, and picks up pause, resume and abort requests
//! between steps (a trial is never cut in half).

use super::*;

use super::live::{Control, Live};
use super::store::State;
use super::trial::{Prior, STANDARD};
use crate::protocol::plan::Step;

/// Why a step did not finish.
#[derive(Debug)]
pub(crate) enum Stop {
    /// A service kept failing past the deadline, or refused the call: the session pauses.
    Failed(String),
    /// A pause or abort request arrived while waiting; the runner handles it.
    Control,
}

/// First wait after a failure; it doubles up to [`MAX_BACKOFF`].
const FIRST_BACKOFF: Duration = Duration::from_millis(200);
const MAX_BACKOFF: Duration = Duration::from_secs(5);

/// The state a session is in while it runs this step.
fn state_of(step: &Step) -> State {
    match step {
        Step::Calibration { .. } => State::Calibrating,
        Step::Training { .. } => State::Training,
        Step::Trial { .. } => State::Running,
        Step::Break { .. } => State::OnBreak,
    }
}

fn step_kind(step: &Step) -> &'static str {
    match step {
        Step::Calibration { .. } => "calibration",
        Step::Training { .. } => "training",
        Step::Trial { .. } => "trial",
        Step::Break { .. } => "break",
    }
}

/// The identity a session's downstream calls carry: whoever started it.
pub(super) fn caller_of_session(live: &Live) -> Caller {
    Caller {
        actor: live.row.actor.clone(),
        role: Role::parse(&live.row.role).unwrap_or(Role::Clinician),
    }
}

impl Clinic {
    /// Runs `f` until it succeeds; retries only what is retryable (UNAVAILABLE and the like,
    /// and a call that ran out of its own bound), with backoff, while `deadline` (the
    /// session's) allows: each try is given what remains of it, and no try starts after it;
    /// wakes early for a pause or abort request.
    pub(super) async fn retrying<T, F, Fut>(
        &self,
        live: &Live,
        deadline: Instant,
        what: &str,
        mut f: F,
    ) -> Result<T, Stop>
    where
        F: FnMut() -> Fut,
        Fut: Future<Output = Result<T, Error>>,
    {
        let mut backoff = FIRST_BACKOFF;
        let mut tries = 0u32;
        loop {
            let e = match f().await {
                Ok(v) => return Ok(v),
                Err(e) => e,
            };
            tries += 1;
            let retryable = matches!(e, Error::Unavailable(_) | Error::DeadlineExceeded(_));
            if !retryable || Instant::now() + backoff >= deadline {
                let why = if retryable {
                    format!("{what} still failing after {tries} tries: {e}")
                } else {
                    format!("{what} refused: {e}")
                };
                return Err(Stop::Failed(why));
            }
            tracing::warn!(session_id = %live.row.session_id, service = what, tries, error = %e, "retrying");
            tokio::select! {
                () = tokio::time::sleep(backoff) => {}
                () = live.control_notify.notified() => {
                    let pending = live.lock().control.clone();
                    match pending {
                        Some(Control::Pause(_) | Control::Abort(_)) => return Err(Stop::Control),
                        // A resume only ends breaks; keep retrying.
                        Some(Control::Resume) | None => {
                            live.take_control();
                        }
                    }
                }
            }
            backoff = (backoff * 2).min(MAX_BACKOFF);
        }
    }

    /// Starts a runner for the session unless one owns it already.
    pub(super) fn spawn_runner(&self, live: Arc<Live>) {
        if !live.claim_runner() {
            return;
        }
        let this = self.clone();
        tokio::spawn(async move {
            let r = this.run(&live).await;
            live.release_runner();
            if let Err(e) = r {
                // The gateway's own store failed: nothing more can be recorded safely.
                tracing::error!(session_id = %live.row.session_id, error = %e, "session runner failed");
                live.set_state(State::Paused, &format!("gateway store: {e}"));
            }
        });
    }

    pub(super) async fn set_state(
        &self,
        live: &Live,
        state: State,
        reason: &str,
    ) -> Result<(), Error> {
        self.store
            .set_state(&live.row.session_id, state, reason)
            .await?;
        live.set_state(state, reason);
        tracing::info!(session_id = %live.row.session_id, state = state.as_str(), reason, "session state");
        Ok(())
    }

    /// Handles a pending control request; true when the runner must stop.
    async fn obey(&self, live: &Live, deadline: Instant) -> Result<bool, Error> {
        match live.take_control() {
            Some(Control::Pause(why)) => {
                self.set_state(live, State::Paused, &why).await?;
                Ok(true)
            }
            Some(Control::Abort(why)) => {
                self.set_state(live, State::Aborted, &why).await?;
                self.records_status(live, deadline, State::Aborted).await;
                Ok(true)
            }
            Some(Control::Resume) | None => Ok(false),
        }
    }

    /// Tells records the session's status; a failure is logged (the gateway's own store
    /// already holds the truth, and a resume or summary repeats it).
    async fn records_status(&self, live: &Live, deadline: Instant, state: State) {
        let caller = caller_of_session(live);
        let r = self
            .retrying(live, deadline, "records", || {
                self.records.update_session_status(
                    &caller,
                    Some(deadline),
                    rpb::UpdateSessionStatusRequest {
                        session_id: live.row.session_id.clone(),
                        status: state.records_status().into(),
                    },
                )
            })
            .await;
        if let Err(Stop::Failed(why)) = r {
            tracing::warn!(session_id = %live.row.session_id, why, "records status not updated");
        }
    }

    /// What records holds of the session (trials and their standard scores).
    async fn prior(&self, live: &Live, caller: &Caller, deadline: Instant) -> Result<Prior, Stop> {
        let stored = self
            .retrying(live, deadline, "records", || {
                self.records
                    .session_scores(caller, Some(deadline), &live.row.session_id)
            })
            .await?;
        Ok(stored
            .into_iter()
            .map(|(t, scores)| {
                let s = scores.into_iter().rev().find(|s| s.method == STANDARD);
                (t.trial_id.clone(), (t, s))
            })
            .collect())
    }

    /// The runner: from the first step not done to the end, or until it pauses.
    async fn run(&self, live: &Live) -> Result<(), Error> {
        let caller = caller_of_session(live);
        let deadline = Instant::now() + Duration::from_secs_f64(live.row.deadline_s);
        let row = &live.row;
        tracing::info!(session_id = %row.session_id, protocol = %row.protocol, visit = row.visit, "session runs");
        let opened = self
            .retrying(live, deadline, "records", || {
                self.records.create_session(
                    &caller,
                    Some(deadline),
                    rpb::Session {
                        session_id: row.session_id.clone(),
                        participant_id: row.participant_id.clone(),
                        protocol: records_protocol(&row.protocol, row.visit),
                        status: String::new(),
                        created_at: String::new(),
                    },
                )
            })
            .await;
        let prior = match opened {
            Ok(_) => self.prior(live, &caller, deadline).await,
            Err(stop) => Err(stop),
        };
        let prior = match prior {
            Ok(p) => p,
            Err(stop) => return self.stopped(live, deadline, stop).await,
        };
        while let Some((index, step)) = live.next_step() {
            if self.obey(live, deadline).await? {
                return Ok(());
            }
            let state = state_of(&step);
            if live.state() != state {
                self.set_state(live, state, "").await?;
            }
            let done = match &step {
                Step::Trial {
                    ordinal,
                    conditions,
                    no_resonance,
                    assist,
                } => self
                    .trial_step(
                        live,
                        &caller,
                        deadline,
                        &prior,
                        *ordinal,
                        conditions,
                        *no_resonance,
                        *assist,
                    )
                    .await
                    .map(|row| (String::from("{}"), Some(row))),
                Step::Training { conditions, .. } => {
                    let seed =
                        dyad_kit::rng::derive_seed(row.seed, TRAINING_STREAM + u64::from(index));
                    self.retrying(live, deadline, "device", || {
                        self.record(live, &caller, Some(deadline), conditions, seed, "", None)
                    })
                    .await
                    .map(|rec| {
                        let result = serde_json::json!({
                            "task_score": rec.summary.task_score,
                            "lifted_s": rec.summary.lifted_s,
                        });
                        (result.to_string(), None)
                    })
                }
                Step::Calibration { side, arm_role, .. } => self
                    .calibrate(live, &caller, deadline, *side, *arm_role)
                    .await
                    .map(|json| (json, None)),
                Step::Break { minutes, .. } => self
                    .take_break(live, *minutes)
                    .await
                    .map(|()| (serde_json::json!({ "minutes": minutes }).to_string(), None)),
            };
            match done {
                Ok((result, row)) => {
                    self.store
                        .step_done(
                            &live.row.session_id,
                            index,
                            step_kind(&step),
                            row.as_ref(),
                            &result,
                        )
                        .await?;
                    live.step_done(index, &result, row);
                }
                Err(stop) => return self.stopped(live, deadline, stop).await,
            }
        }
        self.records_status(live, deadline, State::Finished).await;
        self.store
            .set_state(&live.row.session_id, State::Finished, "")
            .await?;
        // The report is written before the final event, so a client that sees the session
        // finish finds it; a failure is logged (the report can be built again from records).
        match self
            .reports
            .write_session_report(&caller, &live.row.session_id)
            .await
        {
            Ok(path) => {
                tracing::info!(session_id = %live.row.session_id, path = %path.display(), "report written")
            }
            Err(e) => {
                tracing::warn!(session_id = %live.row.session_id, error = %e, "report not written")
            }
        }
        live.finished();
        tracing::info!(session_id = %live.row.session_id, trials = live.planned, "session finished");
        Ok(())
    }

    async fn stopped(&self, live: &Live, deadline: Instant, stop: Stop) -> Result<(), Error> {
        match stop {
            Stop::Failed(why) => {
                tracing::warn!(session_id = %live.row.session_id, why, "session paused");
                self.set_state(live, State::Paused, &why).await
            }
            Stop::Control => self.obey(live, deadline).await.map(drop),
        }
    }

    /// A break: recorded at once for simulated sessions; otherwise its minutes, or until a
    /// resume (ends it early), pause or abort request.
    async fn take_break(&self, live: &Live, minutes: f64) -> Result<(), Stop> {
        if !live.row.wait_breaks {
            return Ok(());
        }
        let until = tokio::time::Instant::now() + Duration::from_secs_f64(minutes * 60.0);
        loop {
            tokio::select! {
                () = tokio::time::sleep_until(until) => return Ok(()),
                () = live.control_notify.notified() => {
                    let pending = live.lock().control.clone();
                    match pending {
                        Some(Control::Resume) => {
                            live.take_control();
                            return Ok(());
                        }
                        Some(_) => return Err(Stop::Control),
                        None => {}
                    }
                }
            }
        }
    }

    /// Calibrates one arm: the simulated participant's procedures, or the lab's calibration
    /// the attached device sent. Returns the measurements as JSON.
    async fn calibrate(
        &self,
        live: &Live,
        caller: &Caller,
        deadline: Instant,
        side: i32,
        arm_role: i32,
    ) -> Result<String, Stop> {
        let row = &live.row;
        let cal = if row.device_id.is_empty() {
            self.retrying(live, deadline, "device", || {
                let mut device = self.device.clone();
                let req = dpb::CalibrateRequest {
                    participant: Some(dpb::SimulatedParticipant {
                        group: row.group,
                        ue_fma: row.ue_fma,
                        seed: row.seed,
                    }),
                    arm_role,
                    person_seed: row.seed,
                };
                async move {
                    device
                        .calibrate(down(caller, Some(deadline), req))
                        .await
                        .map(Response::into_inner)
                        // Calibration is deterministic given the person's seed and stores
                        // nothing: a call cut by a dying replica is run again.
                        .map_err(|s| dyad_kit::client::idempotent_error("device simulator", &s))
                }
            })
            .await?
        } else {
            self.devices
                .calibration(&row.device_id, side)
                .ok_or_else(|| {
                    Stop::Failed(format!(
                        "device {} sent no calibration of the {} arm",
                        row.device_id,
                        Side::name_of(side)
                    ))
                })?
        };
        let workspace_cells = cal.workspace.as_ref().map_or(0, |w| w.covered.len());
        Ok(serde_json::json!({
            "side": Side::name_of(side),
            "arm_role": ArmRole::name_of(arm_role),
            "arm_weight_n": cal.arm_weight_n,
            "max_abduction_force_n": cal.max_abduction_force_n,
            "abduction_tries_n": cal.abduction_tries_n,
            "workspace_cells": workspace_cells,
            "workspace_cell_m": cal.workspace.as_ref().map(|w| w.cell_m),
        })
        .to_string())
    }
}

/// Seed stream of training attempts (far from the trials' ordinals).
const TRAINING_STREAM: u64 = 1 << 32;

/// The protocol as records stores it with the session: its name and the visit,
/// `NAME.visit-N` (records takes 1-64 characters of `[A-Za-z0-9._-]`; a name too long for the
/// suffix is cut to fit, the gateway's store keeps it whole).
pub(super) fn records_protocol(name: &str, visit: u32) -> String {
    if name == PROTOCOL {
        return name.to_string();
    }
    let suffix = format!(".visit-{visit}");
    let keep = 64usize.saturating_sub(suffix.len()).min(name.len());
    format!("{}{suffix}", &name[..keep])
}
