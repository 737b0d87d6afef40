//! Reading a report's input from records (and each included trial's spectrum from
//! assessment), the `dyad.clinic.v1.Reports` gRPC service, and the report files.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dyad_kit::Error;
use dyad_kit::auth::{Caller, Role};
use dyad_kit::client::request as down;
use dyad_kit::records::Records;
use dyad_proto::assessment::v1 as apb;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::records::v1 as rpb;
use tonic::transport::Channel;
use tonic::{Request, Response, Status};

use super::html;
use super::model::{self, METHOD, Report, ReportInput, Scope, SessionInput, TrialInput};
use super::spectrum::Spectrum;

type AssessmentClient = apb::assessment_client::AssessmentClient<Channel>;
type RecordsClient = rpb::records_client::RecordsClient<Channel>;

/// Where reports come from: records (trials and scores) and assessment (the spectra of
/// included trials, recomputed from the stored samples: records keeps metrics, not spectra).
#[derive(Clone)]
pub struct Sources {
    records: Records,
    // Listing a participant's sessions: the kit's typed records client has no list_sessions.
    records_raw: RecordsClient,
    assessment: AssessmentClient,
}

impl Sources {
    /// Connects lazily to records and assessment at these addresses.
    pub fn connect(records: SocketAddr, assessment: SocketAddr) -> Self {
        // Scoring a whole session's trials again for their spectra is the slowest call.
        let timeout = Duration::from_secs(300);
        Sources {
            records: Records::connect(records),
            records_raw: dyad_kit::with_message_limits!(RecordsClient::new(
                dyad_kit::client::lazy_channel(records, dyad_kit::records::REQUEST_TIMEOUT)
            )),
            assessment: dyad_kit::with_message_limits!(AssessmentClient::new(
                dyad_kit::client::lazy_channel(assessment, timeout)
            )),
        }
    }

    async fn participant(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<(rpb::Participant, Option<rpb::ClinicalAssessment>), Error> {
        let p = self
            .records
            .get_participant(
                caller,
                deadline,
                rpb::GetParticipantRequest {
                    participant_id: participant_id.into(),
                },
            )
            .await?;
        let a = self
            .records
            .list_assessments(
                caller,
                deadline,
                rpb::ListAssessmentsRequest {
                    participant_id: participant_id.into(),
                },
            )
            .await?
            .assessments
            .pop();
        Ok((p, a))
    }

    async fn session(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session: rpb::Session,
    ) -> Result<SessionInput, Error> {
        let stored = self
            .records
            .session_scores(caller, deadline, &session.session_id)
            .await?;
        let mut trials: Vec<TrialInput> = stored
            .into_iter()
            .map(|(trial, scores)| TrialInput {
                // Scores are listed in the order they were stored: the last is the latest.
                score: scores.into_iter().rev().find(|s| s.method == METHOD),
                trial,
                spectrum: None,
            })
            .collect();
        trials.sort_by_key(|t| t.trial.ordinal);
        self.spectra(caller, deadline, &mut trials).await?;
        Ok(SessionInput { session, trials })
    }

    /// Fills the spectrum of every included trial: from the score's metrics when the gateway
    /// stored it there, else recomputed by assessment from the stored samples with the
    /// score's own window (one stream for the session).
    async fn spectra(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        trials: &mut [TrialInput],
    ) -> Result<(), Error> {
        let mut wanted = Vec::new();
        for (i, t) in trials.iter_mut().enumerate() {
            let Some(score) = t.score.as_ref() else {
                continue;
            };
            if t.trial.status != "completed" || t.trial.excluded || score.excluded {
                continue;
            }
            if let Some(s) = stored_spectrum(score) {
                t.spectrum = Some(s);
                continue;
            }
            let params: serde_json::Value =
                serde_json::from_str(&score.parameters_json).unwrap_or_default();
            wanted.push((
                i,
                apb::ScoreTrialRequest {
                    source: Some(apb::score_trial_request::Source::TrialId(
                        t.trial.trial_id.clone(),
                    )),
                    window_hz: params
                        .get("window_hz")
                        .and_then(serde_json::Value::as_f64)
                        .unwrap_or(0.0),
                    method: apb::Method::Standard as i32,
                    request_id: i.to_string(),
                    ..Default::default()
                },
            ));
        }
        if wanted.is_empty() {
            return Ok(());
        }
        let reqs: Vec<apb::ScoreTrialRequest> = wanted.into_iter().map(|(_, r)| r).collect();
        let mut replies = self
            .assessment
            .clone()
            .score_trials(down(caller, deadline, tokio_stream::iter(reqs)))
            .await
            .map_err(|s| Error::from_status("assessment", &s))?
            .into_inner();
        while let Some(r) = replies
            .message()
            .await
            .map_err(|s| Error::from_status("assessment", &s))?
        {
            let Ok(i) = r.request_id.parse::<usize>() else {
                continue;
            };
            let Some(t) = trials.get_mut(i) else { continue };
            match r.result {
                Some(apb::score_trials_response::Result::Score(s)) => {
                    t.spectrum = s
                        .spectrum
                        .filter(|s| !s.amplitude.is_empty())
                        .map(|s| Spectrum {
                            frequencies: s.frequencies,
                            amplitude: s.amplitude,
                            bin_width_hz: s.bin_width_hz,
                        });
                }
                Some(apb::score_trials_response::Result::Error(e)) => {
                    tracing::warn!(trial_id = %t.trial.trial_id, code = e.code, message = %e.message, "no spectrum for the report");
                }
                None => {}
            }
        }
        Ok(())
    }

    /// The input of one session's report.
    pub async fn session_input(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<ReportInput, Error> {
        let session = self
            .records
            .get_session(
                caller,
                deadline,
                rpb::GetSessionRequest {
                    session_id: session_id.into(),
                },
            )
            .await?;
        let (participant, assessment) = self
            .participant(caller, deadline, &session.participant_id)
            .await?;
        Ok(ReportInput {
            participant,
            assessment,
            sessions: vec![self.session(caller, deadline, session).await?],
        })
    }

    /// The input of a participant's report: every stored session, oldest first.
    pub async fn participant_input(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<ReportInput, Error> {
        let (participant, assessment) = self.participant(caller, deadline, participant_id).await?;
        let mut sessions = self
            .records_raw
            .clone()
            .list_sessions(down(
                caller,
                deadline,
                rpb::ListSessionsRequest {
                    participant_id: participant_id.into(),
                },
            ))
            .await
            .map_err(|s| Error::from_status("records", &s))?
            .into_inner()
            .sessions;
        sessions
            .sort_by(|a, b| (&a.created_at, &a.session_id).cmp(&(&b.created_at, &b.session_id)));
        let mut inputs = Vec::with_capacity(sessions.len());
        for s in sessions {
            inputs.push(self.session(caller, deadline, s).await?);
        }
        Ok(ReportInput {
            participant,
            assessment,
            sessions: inputs,
        })
    }
}

impl Sources {
    /// Stored sessions (of one participant, or all when `participant_id` is empty), newest
    /// first, each with its participant's code and group.
    pub async fn list_reports(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<Vec<pb::ReportEntry>, Error> {
        let mut sessions = self
            .records_raw
            .clone()
            .list_sessions(down(
                caller,
                deadline,
                rpb::ListSessionsRequest {
                    participant_id: participant_id.into(),
                },
            ))
            .await
            .map_err(|s| Error::from_status("records", &s))?
            .into_inner()
            .sessions;
        sessions
            .sort_by(|a, b| (&b.created_at, &b.session_id).cmp(&(&a.created_at, &a.session_id)));
        let mut people: std::collections::HashMap<String, rpb::Participant> =
            std::collections::HashMap::new();
        let mut out = Vec::with_capacity(sessions.len());
        for s in sessions {
            if !people.contains_key(&s.participant_id) {
                let p = self
                    .records
                    .get_participant(
                        caller,
                        deadline,
                        rpb::GetParticipantRequest {
                            participant_id: s.participant_id.clone(),
                        },
                    )
                    .await?;
                people.insert(s.participant_id.clone(), p);
            }
            let p = people.get(&s.participant_id);
            out.push(pb::ReportEntry {
                code: p.map(|p| p.code.clone()).unwrap_or_default(),
                group: p.map_or(0, |p| p.group),
                session_id: s.session_id,
                participant_id: s.participant_id,
                protocol: s.protocol,
                status: s.status,
                created_at: s.created_at,
            });
        }
        Ok(out)
    }
}

/// A spectrum the gateway stored with a score, under `metrics_json["trial"]["spectrum"]` as
/// `{frequencies, amplitude, bin_width_hz}` (optional: older scores have none).
fn stored_spectrum(score: &rpb::Score) -> Option<Spectrum> {
    let m: serde_json::Value = serde_json::from_str(&score.metrics_json).ok()?;
    let s = m.get("trial")?.get("spectrum")?;
    let nums = |k: &str| -> Option<Vec<f64>> {
        s.get(k)?
            .as_array()?
            .iter()
            .map(serde_json::Value::as_f64)
            .collect()
    };
    let sp = Spectrum {
        frequencies: nums("frequencies")?,
        amplitude: nums("amplitude")?,
        bin_width_hz: s.get("bin_width_hz")?.as_f64()?,
    };
    (sp.frequencies.len() == sp.amplitude.len()
        && !sp.amplitude.is_empty()
        && sp.bin_width_hz > 0.0)
        .then_some(sp)
}

/// Where a session's report is written: `DATA_DIR/reports/<session_id>.html` (the JSON
/// beside it with the `.json` extension).
pub fn report_path(data_dir: &Path, session_id: &str) -> PathBuf {
    data_dir.join("reports").join(format!("{session_id}.html"))
}

/// Builds the report of `session_id` and writes it to [`report_path`] (HTML) and the same
/// path with `.json`, each through a temporary file renamed into place, so a reader never
/// sees half a report. Returns the HTML path. Called by the clinic at a session's end.
pub async fn write_session_report(
    sources: &Sources,
    caller: &Caller,
    data_dir: &Path,
    session_id: &str,
) -> Result<PathBuf, Error> {
    dyad_kit::validate::client_id("session_id", session_id)?;
    let input = sources.session_input(caller, None, session_id).await?;
    let report = model::build(Scope::Session, &input);
    let html_path = report_path(data_dir, session_id);
    let json_path = html_path.with_extension("json");
    let json = to_json(&report)?;
    let page = html::render(&report);
    let dir = html_path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| data_dir.to_path_buf());
    tokio::task::spawn_blocking(move || -> Result<(), Error> {
        std::fs::create_dir_all(&dir)
            .map_err(|e| Error::internal(format!("cannot create {}: {e}", dir.display())))?;
        write_atomically(&json_path, json.as_bytes())?;
        write_atomically(&html_path, page.as_bytes())
    })
    .await
    .map_err(|e| Error::internal(format!("writing the report failed: {e}")))??;
    Ok(report_path(data_dir, session_id))
}

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| Error::internal(format!("cannot write {}: {e}", path.display())))
}

fn to_json(r: &Report) -> Result<String, Error> {
    serde_json::to_string_pretty(r).map_err(|e| Error::internal(format!("report JSON: {e}")))
}

/// The Reports service.
#[derive(Clone)]
pub struct Reports {
    sources: Sources,
}

impl Reports {
    pub fn new(sources: Sources) -> Self {
        Reports { sources }
    }

    /// Connects lazily to records and assessment.
    pub fn connect(records: SocketAddr, assessment: SocketAddr) -> Self {
        Reports::new(Sources::connect(records, assessment))
    }
}

fn caller_of<T>(req: &Request<T>) -> Result<(Caller, Option<Instant>), Status> {
    let caller = Caller::from_metadata(req.metadata())?;
    caller.require(
        &[Role::Clinician, Role::Researcher, Role::Admin],
        "read reports",
    )?;
    Ok((caller, dyad_kit::deadline::from_metadata(req.metadata())))
}

fn reply(report: &Report, format: i32) -> Result<pb::Report, Status> {
    let format = pb::ReportFormat::try_from(format).map_err(|_| {
        Status::from(Error::invalid(
            "format",
            format,
            "must be REPORT_FORMAT_UNSPECIFIED (both), _JSON or _HTML",
        ))
    })?;
    let json = matches!(
        format,
        pb::ReportFormat::Unspecified | pb::ReportFormat::Json
    );
    let page = matches!(
        format,
        pb::ReportFormat::Unspecified | pb::ReportFormat::Html
    );
    Ok(pb::Report {
        json: if json {
            to_json(report)?
        } else {
            String::new()
        },
        html: if page {
            html::render(report)
        } else {
            String::new()
        },
        trials: report.counts.trials as u32,
        included: report.counts.included as u32,
    })
}

#[tonic::async_trait]
impl pb::reports_server::Reports for Reports {
    async fn get_session_report(
        &self,
        req: Request<pb::GetSessionReportRequest>,
    ) -> Result<Response<pb::Report>, Status> {
        let (caller, deadline) = caller_of(&req)?;
        let r = req.into_inner();
        dyad_kit::validate::client_id("session_id", &r.session_id)?;
        // Refuse a bad format before reading anything.
        pb::ReportFormat::try_from(r.format).map_err(|_| {
            Status::from(Error::invalid("format", r.format, "unknown report format"))
        })?;
        let input = self
            .sources
            .session_input(&caller, deadline, &r.session_id)
            .await?;
        Ok(Response::new(reply(
            &model::build(Scope::Session, &input),
            r.format,
        )?))
    }

    async fn get_participant_report(
        &self,
        req: Request<pb::GetParticipantReportRequest>,
    ) -> Result<Response<pb::Report>, Status> {
        let (caller, deadline) = caller_of(&req)?;
        let r = req.into_inner();
        dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
        pb::ReportFormat::try_from(r.format).map_err(|_| {
            Status::from(Error::invalid("format", r.format, "unknown report format"))
        })?;
        let input = self
            .sources
            .participant_input(&caller, deadline, &r.participant_id)
            .await?;
        Ok(Response::new(reply(
            &model::build(Scope::Participant, &input),
            r.format,
        )?))
    }

    async fn list_reports(
        &self,
        req: Request<pb::ListReportsRequest>,
    ) -> Result<Response<pb::ListReportsResponse>, Status> {
        let (caller, deadline) = caller_of(&req)?;
        let r = req.into_inner();
        if !r.participant_id.is_empty() {
            dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
        }
        let entries = self
            .sources
            .list_reports(&caller, deadline, &r.participant_id)
            .await?;
        Ok(Response::new(pb::ListReportsResponse { entries }))
    }
}
