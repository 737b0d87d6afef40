//! The assessment service's gRPC client of records: fetching stored trials (to score them by
//! id) and a session's stored scores (for study statistics). Records is reached only over
//! gRPC, on behalf of the caller whose request is being served.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use dyad_kit::Error;
use dyad_kit::auth::Caller;
use dyad_proto::records::v1 as rpb;
use rpb::records_client::RecordsClient;
use tonic::transport::Channel;

/// A client of records, or none when the assessment service runs stand-alone.
#[derive(Debug, Clone, Default)]
pub struct RecordsLink {
    client: Option<RecordsClient<Channel>>,
}

impl RecordsLink {
    /// Connects lazily to records at `addr`; `None` makes every call FAILED_PRECONDITION.
    pub fn new(addr: Option<SocketAddr>) -> Result<Self, Error> {
        let client = match addr {
            None => None,
            Some(a) => {
                let ch = dyad_kit::client::lazy_channel(a, Duration::from_secs(120));
                Some(
                    RecordsClient::new(ch)
                        .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES)
                        .max_encoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES),
                )
            }
        };
        Ok(RecordsLink { client })
    }

    fn client(&self) -> Result<RecordsClient<Channel>, Error> {
        self.client.clone().ok_or_else(|| {
            Error::FailedPrecondition(
                "this assessment service has no records address (--records-addr); send the samples or the table inline".into(),
            )
        })
    }

    fn request<T>(caller: &Caller, deadline: Option<Instant>, msg: T) -> tonic::Request<T> {
        let mut r = caller.request(msg);
        dyad_kit::deadline::apply(&mut r, deadline);
        r
    }

    /// A stored trial with its samples.
    pub async fn get_trial(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        trial_id: &str,
    ) -> Result<rpb::Trial, Error> {
        self.client()?
            .get_trial(Self::request(
                caller,
                deadline,
                rpb::GetTrialRequest {
                    trial_id: trial_id.into(),
                },
            ))
            .await
            .map(|r| r.into_inner())
            .map_err(|s| Error::from_status("records", &s))
    }

    /// A stored session (its participant, protocol and status).
    pub async fn get_session(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<rpb::Session, Error> {
        self.client()?
            .get_session(Self::request(
                caller,
                deadline,
                rpb::GetSessionRequest {
                    session_id: session_id.into(),
                },
            ))
            .await
            .map(|r| r.into_inner())
            .map_err(|s| Error::from_status("records", &s))
    }

    /// A session's trials (without samples), each with its stored scores.
    pub async fn session_scores(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<Vec<(rpb::Trial, Vec<rpb::Score>)>, Error> {
        let mut c = self.client()?;
        let trials = c
            .list_trials(Self::request(
                caller,
                deadline,
                rpb::ListTrialsRequest {
                    session_id: session_id.into(),
                },
            ))
            .await
            .map_err(|s| Error::from_status("records", &s))?
            .into_inner()
            .trials;
        let mut scores = c
            .list_scores(Self::request(
                caller,
                deadline,
                rpb::ListScoresRequest {
                    trial_id: String::new(),
                    session_id: session_id.into(),
                },
            ))
            .await
            .map_err(|s| Error::from_status("records", &s))?
            .into_inner()
            .scores;
        Ok(trials
            .into_iter()
            .map(|t| {
                let (mine, rest): (Vec<_>, Vec<_>) =
                    scores.drain(..).partition(|s| s.trial_id == t.trial_id);
                scores = rest;
                (t, mine)
            })
            .collect())
    }
}
