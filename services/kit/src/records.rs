//! The one typed client of the records service that other services use (the gateway and
//! assessment): every call carries the caller's identity and what remains of the deadline,
//! and a refused call becomes a [`crate::Error`] that names records.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use dyad_proto::records::v1 as rpb;
use rpb::records_client::RecordsClient;
use tonic::transport::Channel;

use crate::Error;
use crate::auth::Caller;
use crate::client::request_within;

/// How long one call to records may take: storing a trial with its samples is the slowest.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(120);

/// A lazily connected client of records. Cloning is cheap (one shared channel).
#[derive(Debug, Clone)]
pub struct Records {
    inner: RecordsClient<Channel>,
}

/// One unary RPC of records as a method: `(caller, deadline, message) -> reply`.
macro_rules! unary {
    ($(#[$doc:meta])* $name:ident($req:ty) -> $resp:ty) => {
        $(#[$doc])*
        pub async fn $name(
            &self,
            caller: &Caller,
            deadline: Option<Instant>,
            msg: $req,
        ) -> Result<$resp, Error> {
            let mut client = self.inner.clone();
            let call = client.$name(request_within(caller, deadline, REQUEST_TIMEOUT, msg));
            crate::deadline::bounded("records", deadline, REQUEST_TIMEOUT, call)
                .await?
                .map(tonic::Response::into_inner)
                .map_err(|s| Error::from_status("records", &s))
        }
    };
}

impl Records {
    /// Connects lazily to records at `addr` (the first call connects).
    pub fn connect(addr: SocketAddr) -> Self {
        let ch = crate::client::lazy_channel(addr, REQUEST_TIMEOUT);
        Records {
            inner: crate::with_message_limits!(RecordsClient::new(ch)),
        }
    }

    unary!(
        /// Creates a participant, or confirms an identical one (idempotent).
        create_participant(rpb::Participant) -> rpb::Participant
    );
    unary!(
        /// A participant by id; NOT_FOUND names the id.
        get_participant(rpb::GetParticipantRequest) -> rpb::Participant
    );
    unary!(
        /// Records a clinical assessment (idempotent by its id).
        record_assessment(rpb::ClinicalAssessment) -> rpb::ClinicalAssessment
    );
    unary!(
        /// A participant's clinical assessments, oldest first.
        list_assessments(rpb::ListAssessmentsRequest) -> rpb::ListAssessmentsResponse
    );
    unary!(
        /// Creates a session, or confirms an identical one.
        create_session(rpb::Session) -> rpb::Session
    );
    unary!(
        /// A stored session (its participant, protocol and status).
        get_session(rpb::GetSessionRequest) -> rpb::Session
    );
    unary!(
        /// Sets a session's status.
        update_session_status(rpb::UpdateSessionStatusRequest) -> rpb::Session
    );
    unary!(
        /// Stores a trial with its samples (idempotent by its id).
        store_trial(rpb::Trial) -> rpb::TrialRef
    );
    unary!(
        /// A stored trial with its samples.
        get_trial(rpb::GetTrialRequest) -> rpb::Trial
    );
    unary!(
        /// A session's trials, without samples.
        list_trials(rpb::ListTrialsRequest) -> rpb::ListTrialsResponse
    );
    unary!(
        /// Stores a score (idempotent by its id).
        store_score(rpb::Score) -> rpb::Score
    );
    unary!(
        /// Stored scores of a trial or a session.
        list_scores(rpb::ListScoresRequest) -> rpb::ListScoresResponse
    );
    unary!(
        /// Stores a calibration of one arm in a session (idempotent by its id).
        record_calibration(rpb::Calibration) -> rpb::Calibration
    );
    unary!(
        /// A participant's or a session's calibrations, oldest first.
        list_calibrations(rpb::ListCalibrationsRequest) -> rpb::ListCalibrationsResponse
    );
    unary!(
        /// A participant's sessions (every session when the id is empty).
        list_sessions(rpb::ListSessionsRequest) -> rpb::ListSessionsResponse
    );
    unary!(
        /// Erases every record of one participant (admin only); the rows removed per table.
        erase_participant(rpb::EraseParticipantRequest) -> rpb::ErasureReport
    );
    unary!(
        /// The audit log, newest first (admin only).
        list_audit(rpb::ListAuditRequest) -> rpb::ListAuditResponse
    );

    /// The CSV export of a session's or a participant's trials or scores, gathered whole
    /// (header row first). A failure mid-stream is returned as the error, never a partial text.
    pub async fn export_csv(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        msg: rpb::ExportCsvRequest,
    ) -> Result<Vec<u8>, Error> {
        let named = |s: tonic::Status| Error::from_status("records", &s);
        let mut stream = self
            .inner
            .clone()
            .export_csv(request_within(caller, deadline, REQUEST_TIMEOUT, msg))
            .await
            .map_err(named)?
            .into_inner();
        let mut csv = Vec::new();
        while let Some(chunk) = stream.message().await.map_err(named)? {
            csv.extend_from_slice(&chunk.data);
        }
        Ok(csv)
    }

    /// A participant with their latest clinical assessment (the one that describes them
    /// today), if any was recorded.
    pub async fn participant_today(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<(rpb::Participant, Option<rpb::ClinicalAssessment>), Error> {
        let p = self
            .get_participant(
                caller,
                deadline,
                rpb::GetParticipantRequest {
                    participant_id: participant_id.into(),
                },
            )
            .await?;
        let latest = self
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
        Ok((p, latest))
    }

    /// A session's trials (without samples), in ordinal order, each with its stored scores.
    pub async fn session_scores(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<Vec<(rpb::Trial, Vec<rpb::Score>)>, Error> {
        let trials = self
            .list_trials(
                caller,
                deadline,
                rpb::ListTrialsRequest {
                    session_id: session_id.into(),
                },
            )
            .await?
            .trials;
        let scores = self
            .list_scores(
                caller,
                deadline,
                rpb::ListScoresRequest {
                    trial_id: String::new(),
                    session_id: session_id.into(),
                },
            )
            .await?
            .scores;
        Ok(pair_scores(trials, scores))
    }
}

/// Each trial with the scores that name it, in the trials' order (scores keep theirs).
fn pair_scores(
    trials: Vec<rpb::Trial>,
    scores: Vec<rpb::Score>,
) -> Vec<(rpb::Trial, Vec<rpb::Score>)> {
    let mut by_trial: std::collections::HashMap<String, Vec<rpb::Score>> =
        std::collections::HashMap::new();
    for s in scores {
        by_trial.entry(s.trial_id.clone()).or_default().push(s);
    }
    trials
        .into_iter()
        .map(|t| {
            let mine = by_trial.remove(&t.trial_id).unwrap_or_default();
            (t, mine)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(id: &str) -> rpb::Trial {
        rpb::Trial {
            trial_id: id.into(),
            ..Default::default()
        }
    }
    fn score(id: &str, trial: &str) -> rpb::Score {
        rpb::Score {
            score_id: id.into(),
            trial_id: trial.into(),
            ..Default::default()
        }
    }

    #[test]
    fn scores_pair_with_their_trials_in_order() {
        let p = pair_scores(
            vec![trial("a"), trial("b"), trial("c")],
            vec![
                score("s1", "b"),
                score("s2", "a"),
                score("s3", "b"),
                score("s4", "zz"),
            ],
        );
        let ids: Vec<(&str, Vec<&str>)> = p
            .iter()
            .map(|(t, s)| {
                (
                    t.trial_id.as_str(),
                    s.iter().map(|s| s.score_id.as_str()).collect(),
                )
            })
            .collect();
        assert_eq!(
            ids,
            vec![("a", vec!["s2"]), ("b", vec!["s1", "s3"]), ("c", vec![])]
        );
    }

    #[tokio::test]
    async fn an_unreachable_records_is_unavailable_and_named() {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        drop(l);
        let r = Records::connect(addr);
        let caller = Caller {
            actor: "tester".into(),
            role: crate::auth::Role::Researcher,
        };
        let msg = rpb::GetSessionRequest {
            session_id: "S1".into(),
        };
        let e = r.get_session(&caller, None, msg).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unavailable);
        assert!(e.to_string().contains("records"), "{e}");
    }
}
