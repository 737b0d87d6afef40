//! One trial: run on the device simulator, scored by assessment, stored with its score.

use super::*;

use super::plan::{Block, PlannedTrial, trial_id};

/// Status records stores for a trial the device simulator completed.
pub(super) const COMPLETED: &str = "completed";

/// The stored status of a recording, from the simulator's own summary.
pub(super) fn trial_status(summary: &dpb::TrialSummary) -> Result<&'static str, Error> {
    match dpb::TrialStatus::try_from(summary.status) {
        Ok(dpb::TrialStatus::Complete) => Ok(COMPLETED),
        Ok(dpb::TrialStatus::Aborted) => Ok("aborted"),
        _ => Err(Error::Unavailable(format!(
            "device simulator sent a trial summary with status {}",
            summary.status
        ))),
    }
}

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
/// beside them, under [`TRIAL_METRICS_KEY`], the task's own outcome from the simulator
/// (targets collected, time lifted and green) and the spectrum's bin width.
pub(super) fn score_metrics(
    score: &apb::TrialScore,
    summary: &dpb::TrialSummary,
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
            "targets_collected": summary.task_score,
            "lifted_s": summary.lifted_s,
            "green_s": summary.green_s,
            "spectrum_bin_width_hz": score.spectrum.as_ref().map(|s| s.bin_width_hz),
        }),
    );
    Ok(serde_json::Value::Object(metrics).to_string())
}

/// The trial as records stores it, with its raw samples.
pub(super) fn stored_trial(
    block: &Block,
    t: &PlannedTrial,
    id: &str,
    seed: u64,
    status: &str,
    rec: Recorded,
) -> rpb::Trial {
    rpb::Trial {
        trial_id: id.into(),
        session_id: block.session_id.clone(),
        ordinal: t.ordinal,
        conditions: rec.header.conditions,
        status: status.into(),
        excluded: false,
        exclusion_reason: String::new(),
        series: Some(rec.series),
        config_json: rec.header.config_json,
        seed,
        created_at: String::new(),
        task_score: rec.summary.task_score,
    }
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

/// What the simulator returned for one trial.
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
impl Clinic {
    pub(super) async fn run_on_device(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        block: &Block,
        t: &PlannedTrial,
        who: Who,
        seed: u64,
    ) -> Result<Recorded, Error> {
        let req = dpb::RunTrialRequest {
            conditions: Some(cpb::TrialConditions {
                task: Task::BallInBowl as i32,
                resonance_hz: t.resonance_hz,
                haptics: block.haptics,
                ball: BallMotion::Moving as i32,
                side: t.side as i32,
                arm_role: t.role as i32,
                loading_fraction: 0.0,
                duration_s: 0.0,
            }),
            participant: Some(dpb::SimulatedParticipant {
                group: who.group as i32,
                ue_fma: who.ue_fma,
                seed,
            }),
            chunk_samples: 0,
        };
        let mut stream = self
            .device
            .clone()
            .run_trial(down(caller, deadline, req))
            .await
            .map_err(from_status("device simulator"))?
            .into_inner();
        let (mut header, mut summary, mut series) = (None, None, TimeSeries::default());
        while let Some(chunk) = stream
            .message()
            .await
            .map_err(from_status("device simulator"))?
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

    /// Runs, stores and scores one trial; returns its table row.
    pub(super) async fn run_one(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        block: &Block,
        t: &PlannedTrial,
        who: Who,
    ) -> Result<pb::TrialRow, Error> {
        let id = trial_id(&block.session_id, t.ordinal);
        let seed = dyad_kit::rng::derive_seed(block.seed, u64::from(t.ordinal));
        let rec = self
            .run_on_device(caller, deadline, block, t, who, seed)
            .await?;

        // The trial is stored before it is scored, whatever its status: an aborted recording
        // is kept as what it is and never scored; a completed one whose scoring fails is
        // scored when the session resumes (storing it again is an idempotent repeat).
        let status = trial_status(&rec.summary)?;
        let summary = rec.summary.clone();
        let series = scoring_series(&rec.series);
        self.records
            .store_trial(
                caller,
                deadline,
                stored_trial(block, t, &id, seed, status, rec),
            )
            .await?;
        if status != COMPLETED {
            return Err(Error::Unavailable(format!(
                "trial {id} was aborted by the device simulator: {}",
                summary.abort_reason
            )));
        }
        let score = self
            .assessment
            .clone()
            .score_trial(down(
                caller,
                deadline,
                apb::ScoreTrialRequest {
                    source: Some(apb::score_trial_request::Source::Series(series)),
                    task_frequency_hz: t.resonance_hz,
                    window_hz: block.window_hz,
                    method: apb::Method::Standard as i32,
                    ..Default::default()
                },
            ))
            .await
            .map_err(from_status("assessment"))?
            .into_inner();
        let metrics_json = score_metrics(&score, &summary)?;
        let targets_collected = summary.task_score;
        // The exclusion is the scoring method's decision, so it lives on the score alone; a
        // trial's own `excluded` is left for a person's decision about the recording.
        self.records
            .store_score(
                caller,
                deadline,
                rpb::Score {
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
                },
            )
            .await?;
        tracing::info!(trial_id = %id, resonance_hz = t.resonance_hz, excluded = score.excluded, "trial stored and scored");
        Ok(pb::TrialRow {
            trial_id: id,
            ordinal: t.ordinal,
            side: t.side as i32,
            arm_role: t.role as i32,
            resonance_hz: t.resonance_hz,
            energy_at_resonance: score.energy_at_resonance,
            targets_collected,
            excluded: score.excluded,
            exclusion_reason: score.exclusion_reason,
        })
    }
}
