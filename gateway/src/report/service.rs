//! Reading a report's input from records (and each included trial's spectrum from
//! assessment), the `dyad.clinic.v1.Reports` gRPC service, and the report files.

use std::collections::{HashMap, VecDeque};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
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
use super::reads::SessionReads;
use super::spectrum::Spectrum;
use super::wire::{BoxFuture, Encoded, FastMethod};

type AssessmentClient = apb::assessment_client::AssessmentClient<Channel>;

/// How long one call to assessment may take: scoring a whole session's trials again for
/// their spectra is the slowest call a report makes.
pub const ASSESSMENT_TIMEOUT: Duration = Duration::from_secs(300);

/// Where reports come from: records (trials and scores) and assessment (the spectra of
/// included trials, recomputed from the stored samples: records keeps metrics, not spectra).
#[derive(Clone)]
pub struct Sources {
    records: Records,
    /// Session reads, coalesced per caller into records' GetSessions.
    reads: SessionReads,
    assessment: AssessmentClient,
}

impl Sources {
    /// Connects lazily to records and assessment at these addresses.
    pub fn connect(records: SocketAddr, assessment: SocketAddr) -> Self {
        Sources::over(
            records,
            dyad_kit::client::lazy_channel(assessment, ASSESSMENT_TIMEOUT),
        )
    }

    /// Records at this address, assessment over `assessment` (e.g. a channel balanced over
    /// its replicas, with [`ASSESSMENT_TIMEOUT`] per request).
    pub fn over(records: SocketAddr, assessment: Channel) -> Self {
        Sources {
            records: Records::connect(records),
            reads: SessionReads::connect(records),
            assessment: dyad_kit::with_message_limits!(AssessmentClient::new(assessment)),
        }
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

    /// A session as records has it (an audited read: records checks the caller's role and
    /// answers NOT_FOUND for an unknown or erased session). Concurrent reads of one caller
    /// share a records call ([`SessionReads`]), still one audit row each.
    async fn get_session(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<rpb::Session, Error> {
        self.reads.get(caller, deadline, session_id).await
    }

    /// The input of one session's report.
    pub async fn session_input(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<ReportInput, Error> {
        let session = self.get_session(caller, deadline, session_id).await?;
        self.input_of(caller, deadline, session).await
    }

    /// The input of the report of `session`, already read from records.
    async fn input_of(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session: rpb::Session,
    ) -> Result<ReportInput, Error> {
        let (participant, assessment) = self
            .records
            .participant_today(caller, deadline, &session.participant_id)
            .await?;
        Ok(ReportInput {
            participant,
            assessment,
            sessions: vec![self.session(caller, deadline, session).await?],
        })
    }

    /// A participant's sessions as records lists them (every session for an empty id).
    async fn sessions_of(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<Vec<rpb::Session>, Error> {
        let r = rpb::ListSessionsRequest {
            participant_id: participant_id.into(),
        };
        Ok(self
            .records
            .list_sessions(caller, deadline, r)
            .await?
            .sessions)
    }

    /// The input of a participant's report: every stored session, oldest first.
    pub async fn participant_input(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<ReportInput, Error> {
        let (participant, assessment) = self
            .records
            .participant_today(caller, deadline, participant_id)
            .await?;
        let mut sessions = self.sessions_of(caller, deadline, participant_id).await?;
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
        let mut sessions = self.sessions_of(caller, deadline, participant_id).await?;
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

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| Error::internal(format!("cannot write {}: {e}", path.display())))
}

/// A report as compact JSON (pretty-printing made it half as large again; `jq .` shows it).
fn to_json(r: &Report) -> Result<String, Error> {
    serde_json::to_string(r).map_err(|e| Error::internal(format!("report JSON: {e}")))
}

/// A report rendered in both formats, with the counts a reply carries.
struct Rendered {
    json: String,
    html: String,
    trials: u32,
    included: u32,
    /// The reply's encoding per format (both, JSON, HTML), made at the first read of each.
    encoded: [OnceLock<Encoded>; 3],
}

impl Rendered {
    fn of(report: &Report) -> Result<Self, Error> {
        Ok(Rendered {
            json: to_json(report)?,
            html: html::render(report),
            trials: report.counts.trials as u32,
            included: report.counts.included as u32,
            encoded: Default::default(),
        })
    }

    /// A stored report: the HTML at `html_path` and the JSON beside it. `None` when either
    /// file is missing or the JSON lacks its counts (a report from before they existed).
    fn load(html_path: &Path) -> Option<Self> {
        let html = std::fs::read_to_string(html_path).ok()?;
        let json = std::fs::read_to_string(html_path.with_extension("json")).ok()?;
        let v: serde_json::Value = serde_json::from_str(&json).ok()?;
        let count = |k: &str| v.get("counts")?.get(k)?.as_u64().map(|n| n as u32);
        Some(Rendered {
            trials: count("trials")?,
            included: count("included")?,
            json,
            html,
            encoded: Default::default(),
        })
    }

    fn bytes(&self) -> usize {
        self.json.len() + self.html.len()
    }

    /// [`Rendered::reply`] encoded, made once per format.
    fn encoded(&self, format: pb::ReportFormat) -> Encoded {
        let slot = match parts(format) {
            (true, true) => 0,
            (true, false) => 1,
            _ => 2,
        };
        self.encoded[slot]
            .get_or_init(|| Encoded::of(&self.reply(format)))
            .clone()
    }

    fn reply(&self, format: pb::ReportFormat) -> pb::Report {
        let (json, page) = parts(format);
        pb::Report {
            json: if json {
                self.json.clone()
            } else {
                String::new()
            },
            html: if page {
                self.html.clone()
            } else {
                String::new()
            },
            trials: self.trials,
            included: self.included,
        }
    }
}

/// Which parts a reply in `format` carries: (JSON, HTML).
fn parts(format: pb::ReportFormat) -> (bool, bool) {
    (
        matches!(
            format,
            pb::ReportFormat::Unspecified | pb::ReportFormat::Json
        ),
        matches!(
            format,
            pb::ReportFormat::Unspecified | pb::ReportFormat::Html
        ),
    )
}

/// Whether `role` reads the full report. It mirrors records' rule (researchers get the
/// pseudonymous view: no study code, age bands, no free-text exclusion reasons), so a
/// report built for one view is never served to the other.
fn full_view(role: Role) -> bool {
    role != Role::Researcher
}

/// Rendered reports of finished sessions, by session and view, oldest evicted first once
/// they hold more than [`CACHE_BYTES`].
#[derive(Default)]
struct Cache {
    entries: HashMap<(String, bool), Arc<Rendered>>,
    order: VecDeque<(String, bool)>,
    bytes: usize,
}

/// Most bytes of rendered reports kept in memory (an 80-trial session's is about 0.2 MB).
const CACHE_BYTES: usize = 64 << 20;

impl Cache {
    fn get(&self, key: &(String, bool)) -> Option<Arc<Rendered>> {
        self.entries.get(key).cloned()
    }

    fn put(&mut self, key: (String, bool), r: Arc<Rendered>) {
        self.remove(&key);
        self.bytes += r.bytes();
        self.entries.insert(key.clone(), r);
        self.order.push_back(key);
        while self.bytes > CACHE_BYTES && self.order.len() > 1 {
            if let Some(old) = self.order.front().cloned() {
                self.remove(&old);
            }
        }
    }

    fn remove(&mut self, key: &(String, bool)) {
        if let Some(old) = self.entries.remove(key) {
            self.bytes -= old.bytes();
            self.order.retain(|k| k != key);
        }
    }

    /// Forgets both views of a session.
    fn forget(&mut self, session_id: &str) {
        for full in [true, false] {
            self.remove(&(session_id.to_string(), full));
        }
    }
}

/// The Reports service, and the writer of finished sessions' reports.
///
/// A finished session's report is built once: when the session ends it is written to
/// [`report_path`] (HTML, with the JSON beside it), and reads serve that file, or the copy
/// in memory. Every read still asks records for the session first, so the read is audited
/// and role-checked there, and a session that was erased (or never existed) is NOT_FOUND
/// and its stored report is deleted. `rebuild` in the request builds it again from records.
#[derive(Clone)]
pub struct Reports {
    sources: Sources,
    /// Where reports are stored; `None` keeps them in memory only.
    dir: Option<PathBuf>,
    cache: Arc<Mutex<Cache>>,
}

impl Reports {
    pub fn new(sources: Sources, dir: Option<PathBuf>) -> Self {
        Reports {
            sources,
            dir,
            cache: Arc::default(),
        }
    }

    /// Connects lazily to records and assessment; reports are stored under `data_dir`.
    pub fn connect(records: SocketAddr, assessment: SocketAddr, data_dir: Option<PathBuf>) -> Self {
        Reports::new(Sources::connect(records, assessment), data_dir)
    }

    pub fn sources(&self) -> &Sources {
        &self.sources
    }

    fn stored_path(&self, session_id: &str) -> Option<PathBuf> {
        self.dir.as_deref().map(|d| report_path(d, session_id))
    }

    /// Builds the report of `session_id` and writes it to [`report_path`] (HTML) and the
    /// same path with `.json`, each through a temporary file renamed into place, so a
    /// reader never sees half a report. Returns the HTML path. Called by the clinic at a
    /// session's end, with the caller who ran it.
    pub async fn write_session_report(
        &self,
        caller: &Caller,
        session_id: &str,
    ) -> Result<PathBuf, Error> {
        dyad_kit::validate::client_id("session_id", session_id)?;
        let session = self.sources.get_session(caller, None, session_id).await?;
        let rendered = self.build(caller, None, session).await?;
        let path = self
            .store(session_id, &rendered)
            .await?
            .ok_or_else(|| Error::internal("this gateway has no report directory"))?;
        self.remember(session_id, full_view(caller.role), rendered);
        Ok(path)
    }

    async fn build(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session: rpb::Session,
    ) -> Result<Arc<Rendered>, Error> {
        let input = self.sources.input_of(caller, deadline, session).await?;
        Ok(Arc::new(Rendered::of(&model::build(
            Scope::Session,
            &input,
        ))?))
    }

    /// Writes a full-view report to its files; `None` without a report directory.
    async fn store(&self, session_id: &str, r: &Arc<Rendered>) -> Result<Option<PathBuf>, Error> {
        let Some(html_path) = self.stored_path(session_id) else {
            return Ok(None);
        };
        let r = Arc::clone(r);
        let path = html_path.clone();
        tokio::task::spawn_blocking(move || -> Result<(), Error> {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).map_err(|e| {
                    Error::internal(format!("cannot create {}: {e}", dir.display()))
                })?;
            }
            write_atomically(&path.with_extension("json"), r.json.as_bytes())?;
            write_atomically(&path, r.html.as_bytes())
        })
        .await
        .map_err(|e| Error::internal(format!("writing the report failed: {e}")))??;
        Ok(Some(html_path))
    }

    fn remember(&self, session_id: &str, full: bool, r: Arc<Rendered>) {
        self.lock().put((session_id.to_string(), full), r);
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Cache> {
        // A panic while holding the lock leaves nothing half-done worth refusing reads for.
        self.cache.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Deletes what is kept of a session records no longer has (its copies in memory and
    /// its stored files); returns how many files were deleted.
    pub(crate) async fn forget(&self, session_id: &str) -> u32 {
        self.lock().forget(session_id);
        let Some(path) = self.stored_path(session_id) else {
            return 0;
        };
        tokio::task::spawn_blocking(move || {
            let mut deleted = 0;
            for p in [path.with_extension("json"), path] {
                match std::fs::remove_file(&p) {
                    Ok(()) => deleted += 1,
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e) => {
                        tracing::warn!(path = %p.display(), error = %e, "cannot delete stored report")
                    }
                }
            }
            deleted
        })
        .await
        .unwrap_or(0)
    }

    /// One audited read of a session in records (coalesced with the caller's other reads),
    /// for the clinic API's reads served from memory.
    pub(crate) async fn read_session(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<rpb::Session, Error> {
        self.sources.get_session(caller, deadline, session_id).await
    }

    /// The report of one session as `caller` may read it.
    async fn session_report(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
        rebuild: bool,
    ) -> Result<Arc<Rendered>, Error> {
        let session = match self.sources.get_session(caller, deadline, session_id).await {
            Err(Error::NotFound(what)) => {
                self.forget(session_id).await;
                return Err(Error::NotFound(what));
            }
            other => other?,
        };
        let finished = matches!(session.status.as_str(), "completed" | "aborted");
        if !finished {
            return self.build(caller, deadline, session).await;
        }
        let full = full_view(caller.role);
        let key = (session_id.to_string(), full);
        if !rebuild {
            if let Some(hit) = self.lock().get(&key) {
                return Ok(hit);
            }
            if full && let Some(path) = self.stored_path(session_id) {
                let loaded = tokio::task::spawn_blocking(move || Rendered::load(&path))
                    .await
                    .ok()
                    .flatten();
                if let Some(r) = loaded {
                    let r = Arc::new(r);
                    self.remember(session_id, full, Arc::clone(&r));
                    return Ok(r);
                }
            }
        }
        let r = self.build(caller, deadline, session).await?;
        if full {
            self.store(session_id, &r).await?;
        }
        self.remember(session_id, full, Arc::clone(&r));
        Ok(r)
    }
}

impl Reports {
    /// What a GetSessionReport call answers, once its read is audited, and in which format.
    async fn report_for(
        &self,
        req: Request<pb::GetSessionReportRequest>,
    ) -> Result<(Arc<Rendered>, pb::ReportFormat), Status> {
        let (caller, deadline) = caller_of(&req)?;
        let r = req.into_inner();
        dyad_kit::validate::client_id("session_id", &r.session_id)?;
        // Refuse a bad format before reading anything.
        let format = report_format(r.format)?;
        let rendered = self
            .session_report(&caller, deadline, &r.session_id, r.rebuild)
            .await?;
        Ok((rendered, format))
    }
}

/// GetSessionReport on the gRPC listener, answered from the rendered report's shared
/// encoding ([`super::wire`]); the same checks and audited read as the generated method.
#[derive(Clone)]
pub(crate) struct ReportRoute(pub(crate) Reports);

impl FastMethod for ReportRoute {
    type Req = pb::GetSessionReportRequest;
    const SERVICE: &'static str = dyad_proto::service_names::REPORTS;
    const PATH: &'static str = "/dyad.clinic.v1.Reports/GetSessionReport";

    fn call(&self, req: Request<Self::Req>) -> BoxFuture<Result<Response<Encoded>, Status>> {
        let reports = self.0.clone();
        Box::pin(async move {
            let (rendered, format) = reports.report_for(req).await?;
            Ok(Response::new(rendered.encoded(format)))
        })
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

fn report_format(format: i32) -> Result<pb::ReportFormat, Status> {
    pb::ReportFormat::try_from(format).map_err(|_| {
        Status::from(Error::invalid(
            "format",
            format,
            "must be REPORT_FORMAT_UNSPECIFIED (both), _JSON or _HTML",
        ))
    })
}

fn reply(report: &Report, format: pb::ReportFormat) -> Result<pb::Report, Status> {
    let (json, page) = parts(format);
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
        let (rendered, format) = self.report_for(req).await?;
        Ok(Response::new(rendered.reply(format)))
    }

    async fn get_participant_report(
        &self,
        req: Request<pb::GetParticipantReportRequest>,
    ) -> Result<Response<pb::Report>, Status> {
        let (caller, deadline) = caller_of(&req)?;
        let r = req.into_inner();
        dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
        let format = report_format(r.format)?;
        let input = self
            .sources
            .participant_input(&caller, deadline, &r.participant_id)
            .await?;
        Ok(Response::new(reply(
            &model::build(Scope::Participant, &input),
            format,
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
