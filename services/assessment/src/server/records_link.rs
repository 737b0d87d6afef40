//! The assessment service's link to records: fetching stored trials (to score them by id) and
//! a session's stored scores (for study statistics), through the kit's one typed records
//! client, on behalf of the caller whose request is being served.

use std::net::SocketAddr;
use std::time::Instant;

use dyad_kit::Error;
use dyad_kit::auth::Caller;
use dyad_kit::records::Records;
use dyad_proto::records::v1 as rpb;

/// A client of records, or none when the assessment service runs stand-alone.
#[derive(Debug, Clone, Default)]
pub struct RecordsLink {
    client: Option<Records>,
}

impl RecordsLink {
    /// Connects lazily to records at `addr`; `None` makes every call FAILED_PRECONDITION.
    pub fn new(addr: Option<SocketAddr>) -> Result<Self, Error> {
        Ok(RecordsLink {
            client: addr.map(Records::connect),
        })
    }

    fn client(&self) -> Result<&Records, Error> {
        self.client.as_ref().ok_or_else(|| {
            Error::FailedPrecondition(
                "this assessment service has no records address (--records-addr); send the samples or the table inline".into(),
            )
        })
    }

    /// A stored trial with its samples.
    pub async fn get_trial(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        trial_id: &str,
    ) -> Result<rpb::Trial, Error> {
        let msg = rpb::GetTrialRequest {
            trial_id: trial_id.into(),
        };
        self.client()?.get_trial(caller, deadline, msg).await
    }

    /// A stored session (its participant, protocol and status).
    pub async fn get_session(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<rpb::Session, Error> {
        let msg = rpb::GetSessionRequest {
            session_id: session_id.into(),
        };
        self.client()?.get_session(caller, deadline, msg).await
    }

    /// A session's trials (without samples), each with its stored scores.
    pub async fn session_scores(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<Vec<(rpb::Trial, Vec<rpb::Score>)>, Error> {
        self.client()?
            .session_scores(caller, deadline, session_id)
            .await
    }
}
