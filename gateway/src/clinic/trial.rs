//! One trial: recorded (on the device simulator's simulated participant or on an attached
//! device), stored in records with its raw samples, scored by assessment, its score stored.
//! Each phase is retried on its own, so a phase that succeeded is never repeated within a
//! run; a restarted runner picks up what records already holds (see [`Prior`]).

use super::*;

use super::live::Live;
use super::plan::trial_id;
use super::session::Stop;
use crate::protocol::plan::{Assist, Conditions};

/// Status records stores for a trial the device completed.
pub(super) const COMPLETED: &str = "completed";
/// The scoring method whose score makes a trial done.
pub(super) const STANDARD: &str = "standard";

/// The channels assessment scores: both forces and the two validity masks.
pub(super) fn scoring_series(series: &TimeSeries) -> TimeSeries {
    let pick = ["fx", "fy", "lifted", "green"];
    TimeSeries {
        sample_rate_hz: series.sample_rate_hz,
        start_time_s: 0.0,
        channels: series
            .channels
            .iter()
            .filter(|c| pick.contains(&c.name.as_str()))
            .cloned()
            .collect(),
    }
}

/// The key under which the gateway adds what it knows of a trial to the stored metrics.
pub const TRIAL_METRICS_KEY: &str = "trial";

/// A score's `metrics_json` as stored: every metric assessment returned, unchanged, and
/// beside them, under [`TRIAL_METRICS_KEY`], the task's own outcome (targets collected, time
/// lifted and green) and the spectrum's bin width.
pub(super) fn score_metrics(
    score: &apb::TrialScore,
    task_score: u32,
    lifted_s: f64,
    green_s: f64,
) -> Result<String, Error> {
    let mut metrics = if score.metrics_json.is_empty() {
        serde_json::Map::new()
    } else {
        match serde_json::from_str::<serde_json::Value>(&score.metrics_json) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => {
                return Err(Error::Internal(
                    "assessment returned metrics_json that is not a JSON object".into(),
                ));
            }
        }
    };
    if metrics.contains_key(TRIAL_METRICS_KEY) {
        return Err(Error::Internal(format!(
            "assessment's metrics already hold a {TRIAL_METRICS_KEY:?} key"
        )));
    }
    metrics.insert(
        TRIAL_METRICS_KEY.into(),
        serde_json::json!({
            "targets_collected": task_score,
            "lifted_s": lifted_s,
            "green_s": green_s,
            "spectrum_bin_width_hz": score.spectrum.as_ref().map(|s| s.bin_width_hz),
        }),
    );
    Ok(serde_json::Value::Object(metrics).to_string())
}

/// Appends a chunk's channels to the recording being assembled.
pub(super) fn append(into: &mut TimeSeries, chunk: TimeSeries) -> Result<(), Error> {
    if into.channels.is_empty() {
        *into = chunk;
        return Ok(());
    }
    if chunk.channels.len() != into.channels.len() {
        return Err(Error::internal(
            "device simulator changed channels mid-recording",
        ));
    }
    for (dst, src) in into.channels.iter_mut().zip(chunk.channels) {
        if dst.name != src.name {
            return Err(Error::internal(
                "device simulator reordered channels mid-recording",
            ));
        }
        dst.values.extend(src.values);
    }
    Ok(())
}

/// A whole recording, however it was made.
#[derive(Debug, Clone)]
pub(super) struct Recorded {
    pub(super) header: dpb::TrialHeader,
    pub(super) series: TimeSeries,
    pub(super) summary: dpb::TrialSummary,
}

/// A participant's model parameters for the simulator.
#[derive(Debug, Clone, Copy)]
pub(super) struct Who {
    pub(super) group: Group,
    pub(super) ue_fma: u32,
}

/// What records held of a session's trials when its runner started: trial id to the stored
/// trial (without samples) and its standard score, if scored.
pub(super) type Prior = HashMap<String, (rpb::Trial, Option<rpb::Score>)>;

/// A session's table row for a stored, scored trial.
pub(super) fn trial_row(
    id: &str,
    ordinal: u32,
    c: &Conditions,
    no_resonance: bool,
    task_score: u32,
    s: &rpb::Score,
) -> pb::TrialRow {
    pb::TrialRow {
        trial_id: id.into(),
        ordinal,
        side: c.side,
        arm_role: c.arm_role,
        resonance_hz: c.resonance_hz,
        energy_at_resonance: s.energy_at_resonance,
        targets_collected: task_score,
        excluded: s.excluded,
        exclusion_reason: s.exclusion_reason.clone(),
        task: c.task,
        ball: c.ball,
        haptics: c.haptics,
        loading_fraction: c.loading_fraction,
        no_resonance,
    }
}

/// Maps a failed idempotent call (see [`dyad_kit::client::idempotent_error`]): RunTrial on the
/// simulator is deterministic given its seed and stores nothing, ScoreTrial a pure
/// computation, so a call cut by a dying replica is run again.
fn idempotent(service: &str) -> impl Fn(Status) -> Error + '_ {
    move |s| dyad_kit::client::idempotent_error(service, &s)
}

impl Clinic {
    /// Records a trial on the simulated participant. A recording cut mid-stream (its replica
    /// died) is UNAVAILABLE, and the whole recording is made again from its seed; the part
    /// received is dropped, so nothing of it is stored.
    pub(super) async fn record_simulated(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        c: &Conditions,
        who: Who,
        seed: u64,
        assist: Option<Assist>,
    ) -> Result<Recorded, Error> {
        let req = dpb::RunTrialRequest {
            conditions: Some(c.to_proto()),
            participant: Some(dpb::SimulatedParticipant {
                group: who.group as i32,
                ue_fma: who.ue_fma,
                seed,
            }),
            chunk_samples: 0,
            assist: assist.map(Assist::to_proto),
        };
        let mut stream = self
            .device
            .clone()
            .run_trial(down(caller, deadline, req))
            .await
            .map_err(idempotent("device simulator"))?
            .into_inner();
        let (mut header, mut summary, mut series) = (None, None, TimeSeries::default());
        while let Some(chunk) = stream
            .message()
            .await
            .map_err(idempotent("device simulator"))?
        {
            if let Some(h) = chunk.header {
                header = Some(h);
            }
            if let Some(s) = chunk.samples {
                append(&mut series, s)?;
            }
            if let Some(s) = chunk.summary {
                summary = Some(s);
            }
        }
        match (header, summary) {
            (Some(header), Some(summary)) => {
                series.start_time_s = 0.0;
                Ok(Recorded {
                    header,
                    series,
                    summary,
                })
            }
            _ => Err(Error::Unavailable(
                "device simulator ended the recording without header or summary".into(),
            )),
        }
    }

    /// Records a trial on the session's device: the simulated participant, or the attached
    /// device playing it through the simulator's Interact. Only complete recordings return.
    #[allow(clippy::too_many_arguments)]
    pub(super) async fn record(
        &self,
        live: &Live,
        caller: &Caller,
        deadline: Option<Instant>,
        c: &Conditions,
        seed: u64,
        trial_id: &str,
        assist: Option<Assist>,
    ) -> Result<Recorded, Error> {
        let rec = if live.row.device_id.is_empty() {
            let who = Who {
                group: Group::try_from(live.row.group).unwrap_or(Group::AbleBodied),
                ue_fma: live.row.ue_fma,
            };
            self.record_simulated(caller, deadline, c, who, seed, assist)
                .await?
        } else {
            self.devices
                .record(
                    &live.row.device_id,
                    &live.row.session_id,
                    trial_id,
                    c,
                    seed,
                    assist,
                    caller,
                    deadline,
                )
                .await?
        };
        match dpb::TrialStatus::try_from(rec.summary.status) {
            Ok(dpb::TrialStatus::Complete) => Ok(rec),
            // An incomplete recording is never stored as a trial; the attempt is run again.
            _ => Err(Error::Unavailable(format!(
                "the device did not complete trial {trial_id}: {}",
                rec.summary.abort_reason
            ))),
        }
    }

    async fn score(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        series: TimeSeries,
        c: &Conditions,
        no_resonance: bool,
        window_hz: f64,
    ) -> Result<apb::TrialScore, Error> {
        self.assessment
            .clone()
            .score_trial(down(
                caller,
                deadline,
                apb::ScoreTrialRequest {
                    source: Some(apb::score_trial_request::Source::Series(series)),
                    task_frequency_hz: if no_resonance { 0.0 } else { c.resonance_hz },
                    no_resonance,
                    window_hz,
                    method: apb::Method::Standard as i32,
                    omit_spectrum: true,
                    ..Default::default()
                },
            ))
            .await
            .map_err(idempotent("assessment"))
            .map(Response::into_inner)
    }

    /// Runs, stores and scores one trial of a session (or finishes what a previous run of the
    /// session left: a stored trial is scored, a scored one only read back).
    #[allow(clippy::too_many_arguments)]
    pub(super) async fn trial_step(
        &self,
        live: &Live,
        caller: &Caller,
        deadline: Instant,
        prior: &Prior,
        ordinal: u32,
        c: &Conditions,
        no_resonance: bool,
        assist: Option<Assist>,
    ) -> Result<pb::TrialRow, Stop> {
        let row = &live.row;
        let id = trial_id(&row.session_id, ordinal);
        let seed = dyad_kit::rng::derive_seed(row.seed, u64::from(ordinal));
        let dl = Some(deadline);
        if let Some((t, Some(s))) = prior.get(&id) {
            return Ok(trial_row(&id, ordinal, c, no_resonance, t.task_score, s));
        }
        // (scoring series, task score, lifted, green) of the stored recording.
        let (series, task_score, lifted_s, green_s) = match prior.get(&id) {
            Some((t, None)) if t.status == COMPLETED => {
                let stored = self
                    .retrying(live, deadline, "records", || {
                        self.records.get_trial(
                            caller,
                            dl,
                            rpb::GetTrialRequest {
                                trial_id: id.clone(),
                            },
                        )
                    })
                    .await?;
                let series = scoring_series(&stored.series.unwrap_or_default());
                (series, stored.task_score, f64::NAN, f64::NAN)
            }
            _ => {
                let rec = self
                    .retrying(live, deadline, "device", || {
                        self.record(live, caller, dl, c, seed, &id, assist)
                    })
                    .await?;
                let series = scoring_series(&rec.series);
                let summary = rec.summary.clone();
                let trial = rpb::Trial {
                    trial_id: id.clone(),
                    session_id: row.session_id.clone(),
                    ordinal,
                    conditions: rec.header.conditions,
                    status: COMPLETED.into(),
                    excluded: false,
                    exclusion_reason: String::new(),
                    series: Some(rec.series),
                    config_json: rec.header.config_json,
                    seed,
                    created_at: String::new(),
                    task_score: summary.task_score,
                };
                self.retrying(live, deadline, "records", || {
                    self.records.store_trial(caller, dl, trial.clone())
                })
                .await?;
                (
                    series,
                    summary.task_score,
                    summary.lifted_s,
                    summary.green_s,
                )
            }
        };
        let score = self
            .retrying(live, deadline, "assessment", || {
                self.score(caller, dl, series.clone(), c, no_resonance, row.window_hz)
            })
            .await?;
        let metrics_json = score_metrics(&score, task_score, lifted_s, green_s)
            .map_err(|e| Stop::Failed(e.to_string()))?;
        // The exclusion is the scoring method's decision, so it lives on the score alone; a
        // trial's own `excluded` is left for a person's decision about the recording.
        let stored = rpb::Score {
            score_id: format!("{id}-{}", score.method),
            trial_id: id.clone(),
            method: score.method.clone(),
            parameters_json: score.parameters_json.clone(),
            code_version: score.code_version.clone(),
            energy_at_resonance: score.energy_at_resonance,
            valid_seconds: score.valid_seconds,
            excluded: score.excluded,
            exclusion_reason: score.exclusion_reason.clone(),
            metrics_json,
            created_at: String::new(),
        };
        self.retrying(live, deadline, "records", || {
            self.records.store_score(caller, dl, stored.clone())
        })
        .await?;
        tracing::info!(trial_id = %id, resonance_hz = c.resonance_hz, excluded = score.excluded, "trial stored and scored");
        Ok(trial_row(
            &id,
            ordinal,
            c,
            no_resonance,
            task_score,
            &stored,
        ))
    }
}
