//! The gRPC face of the store: role checks, decoding requests into the domain types and
//! encoding replies from them ([`crate::convert`]), and the server entry point.

use std::future::Future;
use std::path::Path;

use dyad_kit::auth::{Caller, Role};
use dyad_kit::server::Limits;
use dyad_kit::{Error, Result};
use dyad_proto::records::v1 as pb;
use dyad_proto::records::v1::records_server::{Records, RecordsServer};
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use crate::store::{CalibrationScope, ExportScope, ExportWhat, ScoreScope, Store};
use crate::{model, view};

/// Enrolment and clinical scores are clinical acts (records.proto).
const CLINICAL: &[Role] = &[Role::Clinician, Role::Admin];
/// Running sessions and storing their data is also research work.
const SESSION_WORK: &[Role] = &[Role::Clinician, Role::Researcher, Role::Admin];
/// The audit log says who touched which participant's data: administrators only.
const AUDIT_READERS: &[Role] = &[Role::Admin];
/// Erasing a participant is irreversible: administrators only.
const ERASERS: &[Role] = &[Role::Admin];

/// The Records gRPC service over a [`Store`].
#[derive(Debug, Clone)]
pub struct RecordsService {
    store: Store,
}

impl RecordsService {
    pub fn new(store: Store) -> Self {
        RecordsService { store }
    }

    /// The store this service writes to.
    pub fn store(&self) -> &Store {
        &self.store
    }
}

/// The caller of `req`, refused unless its role is in `allowed` (`None`: any role).
fn authorize<T>(req: &Request<T>, allowed: Option<&[Role]>, action: &str) -> Result<Caller> {
    let caller = Caller::from_metadata(req.metadata())?;
    if let Some(allowed) = allowed {
        caller.require(allowed, action)?;
    }
    Ok(caller)
}

/// Runs one RPC body and turns its domain error into a status.
fn reply<T>(r: Result<T>) -> std::result::Result<Response<T>, Status> {
    r.map(Response::new).map_err(Status::from)
}

/// Encodes a list of domain records as their proto messages.
fn encode_all<D, P: From<D>>(records: Vec<D>) -> Vec<P> {
    records.into_iter().map(P::from).collect()
}

#[tonic::async_trait]
impl Records for RecordsService {
    async fn create_participant(
        &self,
        req: Request<pb::Participant>,
    ) -> std::result::Result<Response<pb::Participant>, Status> {
        let caller = authorize(&req, Some(CLINICAL), "enrol participants")?;
        let p = model::Participant::try_from(req.into_inner())?;
        let stored = self.store.create_participant(&caller, &p).await;
        reply(stored.map(|s| s.record.into()))
    }

    async fn get_participant(
        &self,
        req: Request<pb::GetParticipantRequest>,
    ) -> std::result::Result<Response<pb::Participant>, Status> {
        let caller = authorize(&req, None, "read participants")?;
        let p = self
            .store
            .get_participant(&caller, &req.get_ref().participant_id)
            .await;
        reply(p.map(|p| view::participant(&caller, p).into()))
    }

    async fn record_assessment(
        &self,
        req: Request<pb::ClinicalAssessment>,
    ) -> std::result::Result<Response<pb::ClinicalAssessment>, Status> {
        let caller = authorize(&req, Some(CLINICAL), "record clinical assessments")?;
        let a = model::Assessment::from(req.into_inner());
        let stored = self.store.record_assessment(&caller, &a).await;
        reply(stored.map(|s| s.record.into()))
    }

    async fn list_assessments(
        &self,
        req: Request<pb::ListAssessmentsRequest>,
    ) -> std::result::Result<Response<pb::ListAssessmentsResponse>, Status> {
        let caller = authorize(&req, None, "read clinical assessments")?;
        let assessments = self
            .store
            .list_assessments(&caller, &req.get_ref().participant_id)
            .await;
        reply(assessments.map(|a| pb::ListAssessmentsResponse {
            assessments: encode_all(a),
        }))
    }

    async fn create_session(
        &self,
        req: Request<pb::Session>,
    ) -> std::result::Result<Response<pb::Session>, Status> {
        let caller = authorize(&req, Some(SESSION_WORK), "open sessions")?;
        let s = model::Session::from(req.into_inner());
        let stored = self.store.create_session(&caller, &s).await;
        reply(stored.map(|s| s.record.into()))
    }

    async fn get_session(
        &self,
        req: Request<pb::GetSessionRequest>,
    ) -> std::result::Result<Response<pb::Session>, Status> {
        let caller = authorize(&req, None, "read sessions")?;
        let s = self
            .store
            .get_session(&caller, &req.get_ref().session_id)
            .await;
        reply(s.map(Into::into))
    }

    async fn get_sessions(
        &self,
        req: Request<pb::GetSessionsRequest>,
    ) -> std::result::Result<Response<pb::GetSessionsResponse>, Status> {
        let caller = authorize(&req, None, "read sessions")?;
        let found = self
            .store
            .get_sessions(&caller, &req.get_ref().session_ids)
            .await;
        reply(found.map(|(sessions, not_found)| pb::GetSessionsResponse {
            sessions: encode_all(sessions),
            not_found,
        }))
    }

    async fn list_sessions(
        &self,
        req: Request<pb::ListSessionsRequest>,
    ) -> std::result::Result<Response<pb::ListSessionsResponse>, Status> {
        let caller = authorize(&req, None, "read sessions")?;
        let pid = req.get_ref().participant_id.as_str();
        let sessions = self
            .store
            .list_sessions(&caller, (!pid.is_empty()).then_some(pid))
            .await;
        reply(sessions.map(|s| pb::ListSessionsResponse {
            sessions: encode_all(s),
        }))
    }

    async fn update_session_status(
        &self,
        req: Request<pb::UpdateSessionStatusRequest>,
    ) -> std::result::Result<Response<pb::Session>, Status> {
        let caller = authorize(&req, Some(SESSION_WORK), "change session status")?;
        let r = req.get_ref();
        let s = self
            .store
            .update_session_status(&caller, &r.session_id, &r.status)
            .await;
        reply(s.map(Into::into))
    }

    async fn store_trial(
        &self,
        req: Request<pb::Trial>,
    ) -> std::result::Result<Response<pb::TrialRef>, Status> {
        let caller = authorize(&req, Some(SESSION_WORK), "store trials")?;
        // Moves the series: the samples are not copied on the way in.
        let t = model::Trial::try_from(req.into_inner())?;
        reply(self.store.store_trial(&caller, &t).await.map(Into::into))
    }

    async fn get_trial(
        &self,
        req: Request<pb::GetTrialRequest>,
    ) -> std::result::Result<Response<pb::Trial>, Status> {
        let caller = authorize(&req, None, "read trials")?;
        let trial = self.store.get_trial(&caller, &req.get_ref().trial_id).await;
        reply(trial.map(|mut t| {
            t.header = view::trial(&caller, t.header);
            t.into()
        }))
    }

    async fn list_trials(
        &self,
        req: Request<pb::ListTrialsRequest>,
    ) -> std::result::Result<Response<pb::ListTrialsResponse>, Status> {
        let caller = authorize(&req, None, "read trials")?;
        let trials = self
            .store
            .list_trials(&caller, &req.get_ref().session_id)
            .await;
        reply(trials.map(|t| {
            pb::ListTrialsResponse {
                trials: t
                    .into_iter()
                    .map(|t| view::trial(&caller, t).into())
                    .collect(),
            }
        }))
    }

    async fn store_score(
        &self,
        req: Request<pb::Score>,
    ) -> std::result::Result<Response<pb::Score>, Status> {
        let caller = authorize(&req, Some(SESSION_WORK), "store scores")?;
        let s = model::Score::from(req.into_inner());
        let stored = self.store.store_score(&caller, &s).await;
        reply(stored.map(|s| s.record.into()))
    }

    async fn list_scores(
        &self,
        req: Request<pb::ListScoresRequest>,
    ) -> std::result::Result<Response<pb::ListScoresResponse>, Status> {
        let caller = authorize(&req, None, "read scores")?;
        let r = req.get_ref();
        let scope = match (r.trial_id.is_empty(), r.session_id.is_empty()) {
            (false, true) => ScoreScope::Trial(&r.trial_id),
            (true, false) => ScoreScope::Session(&r.session_id),
            _ => {
                return Err(Error::invalid(
                    "trial_id, session_id",
                    format!("{:?}, {:?}", r.trial_id, r.session_id),
                    "give exactly one of the two",
                )
                .into());
            }
        };
        let scores = self.store.list_scores(&caller, scope).await;
        reply(scores.map(|s| pb::ListScoresResponse {
            scores: encode_all(s),
        }))
    }

    async fn list_audit(
        &self,
        req: Request<pb::ListAuditRequest>,
    ) -> std::result::Result<Response<pb::ListAuditResponse>, Status> {
        let caller = authorize(&req, Some(AUDIT_READERS), "read the audit log")?;
        let entries = self.store.list_audit(&caller, req.get_ref().limit).await;
        reply(entries.map(|e| pb::ListAuditResponse {
            entries: encode_all(e),
        }))
    }

    async fn record_calibration(
        &self,
        req: Request<pb::Calibration>,
    ) -> std::result::Result<Response<pb::Calibration>, Status> {
        let caller = authorize(&req, Some(SESSION_WORK), "record calibrations")?;
        let c = model::Calibration::try_from(req.into_inner())?;
        let stored = self.store.record_calibration(&caller, &c).await;
        reply(stored.map(|s| s.record.into()))
    }

    async fn list_calibrations(
        &self,
        req: Request<pb::ListCalibrationsRequest>,
    ) -> std::result::Result<Response<pb::ListCalibrationsResponse>, Status> {
        let caller = authorize(&req, None, "read calibrations")?;
        let r = req.get_ref();
        let scope = match (r.participant_id.is_empty(), r.session_id.is_empty()) {
            (false, true) => CalibrationScope::Participant(&r.participant_id),
            (true, false) => CalibrationScope::Session(&r.session_id),
            _ => {
                return Err(Error::invalid(
                    "participant_id, session_id",
                    format!("{:?}, {:?}", r.participant_id, r.session_id),
                    "give exactly one of the two",
                )
                .into());
            }
        };
        let calibrations = self.store.list_calibrations(&caller, scope).await;
        reply(calibrations.map(|c| pb::ListCalibrationsResponse {
            calibrations: encode_all(c),
        }))
    }

    type ExportCsvStream = ReceiverStream<std::result::Result<pb::CsvChunk, Status>>;

    async fn export_csv(
        &self,
        req: Request<pb::ExportCsvRequest>,
    ) -> std::result::Result<Response<Self::ExportCsvStream>, Status> {
        let caller = authorize(&req, None, "export records")?;
        let r = req.get_ref();
        let what = ExportWhat::parse("what", &r.what)?;
        let scope = match (r.session_id.is_empty(), r.participant_id.is_empty()) {
            (false, true) => ExportScope::Session(&r.session_id),
            (true, false) => ExportScope::Participant(&r.participant_id),
            _ => {
                return Err(Error::invalid(
                    "session_id, participant_id",
                    format!("{:?}, {:?}", r.session_id, r.participant_id),
                    "give exactly one of the two",
                )
                .into());
            }
        };
        let mut chunks = self
            .store
            .export_csv(&caller, scope, what, view::pseudonymous(&caller))
            .await?;
        let (tx, rx) = mpsc::channel(1);
        tokio::spawn(async move {
            while let Some(chunk) = chunks.recv().await {
                let msg = chunk
                    .map(|data| pb::CsvChunk { data })
                    .map_err(Status::from);
                if tx.send(msg).await.is_err() {
                    break;
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn erase_participant(
        &self,
        req: Request<pb::EraseParticipantRequest>,
    ) -> std::result::Result<Response<pb::ErasureReport>, Status> {
        let caller = authorize(&req, Some(ERASERS), "erase participants")?;
        let erased = self
            .store
            .erase_participant(&caller, &req.get_ref().participant_id)
            .await;
        reply(erased.map(Into::into))
    }
}

/// The environment variable that names the records database when `dyad serve records` is
/// given no `--database-url-file` (a URL can hold a password, so it is never a flag).
pub const DATABASE_URL_ENV: &str = "DYAD_RECORDS_DATABASE_URL";

/// The records database to open: the URL in `url_file` (its first line; a password stays out
/// of the process list), else `DYAD_RECORDS_DATABASE_URL`, else the SQLite file
/// `default_path` (the data directory's `records.db`). An unreadable or empty file is an
/// error naming the file, never its contents.
pub fn database_url(url_file: Option<&Path>, default_path: &Path) -> anyhow::Result<String> {
    dyad_kit::db_url::choose(url_file, DATABASE_URL_ENV, default_path, "records")
}

/// [`serve`] on the database `url` names ([`Store::connect`]: a SQLite path or
/// `sqlite://PATH`, or `postgres://...`).
pub async fn serve_url(
    listener: TcpListener,
    url: &str,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let store = Store::connect(url).await?;
    serve_store(listener, store, limits, shutdown).await
}

/// Opens (or creates) the records database at `db_path` and serves the Records service on
/// `listener`, with health and reflection, until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    db_path: &Path,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let store = Store::open(db_path).await?;
    serve_store(listener, store, limits, shutdown).await
}

async fn serve_store(
    listener: TcpListener,
    store: Store,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let served = dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::RECORDS,
        RecordsServer::new(RecordsService::new(store.clone())),
        limits,
        shutdown
    )
    .await;
    // Checkpoints the WAL and closes the file cleanly once the last request is done.
    store.close().await;
    served
}

#[cfg(test)]
mod url_tests {
    use super::*;

    #[test]
    fn the_url_file_wins_and_a_bad_one_is_named_not_shown() {
        let dir = tempfile::tempdir().unwrap();
        let default = dir.path().join("records.db");
        let file = dir.path().join("url");
        std::fs::write(&file, "postgres://dyad:s3cret@db/records\nignored\n").unwrap();
        assert_eq!(
            database_url(Some(&file), &default).unwrap(),
            "postgres://dyad:s3cret@db/records"
        );
        std::fs::write(&file, "  \n").unwrap();
        let e = database_url(Some(&file), &default).unwrap_err().to_string();
        assert!(
            e.contains("is empty") && e.contains(&file.display().to_string()),
            "{e}"
        );
        let missing = dir.path().join("missing");
        let e = database_url(Some(&missing), &default)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read"), "{e}");
        // Without a file: DYAD_RECORDS_DATABASE_URL if set (not touched here: tests share the
        // process environment), else the data directory's SQLite file.
        if std::env::var_os(DATABASE_URL_ENV).is_none() {
            assert_eq!(
                database_url(None, &default).unwrap(),
                default.to_str().unwrap()
            );
        }
    }
}
