//! Report reads coalesced into records' `GetSessions`.
//!
//! Every report read asks records for its session first: records audits the read, checks
//! the caller's role, and answers NOT_FOUND once the session is erased. One records call per
//! report read made that call the read's cost under load. Here the reads of one caller
//! (actor and role) that arrive while a records call is under way wait and go together in
//! the next `GetSessions` call, one id per read, so records still writes one audit row per
//! read and a read still sees an erasure at once. An idle caller's queue ends by itself.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dyad_kit::Error;
use dyad_kit::auth::Caller;
use dyad_kit::client::request_within;
use dyad_kit::records::REQUEST_TIMEOUT;
use dyad_proto::records::v1 as rpb;
use rpb::records_client::RecordsClient;
use tokio::sync::{mpsc, oneshot};
use tonic::transport::Channel;

/// Most reads sent in one `GetSessions` call (records takes up to 1024).
const MAX_BATCH: usize = 256;

/// Reads waiting per caller before a new read waits for room.
const QUEUE: usize = 4096;

/// How long a caller's queue lives without a read.
const IDLE: Duration = Duration::from_secs(30);

type Key = (String, &'static str);

/// One read waiting for its session.
struct Read {
    session_id: String,
    deadline: Option<Instant>,
    reply: oneshot::Sender<Result<rpb::Session, Error>>,
}

/// The queues of report reads per caller. Cheap to clone.
#[derive(Clone)]
pub(super) struct SessionReads {
    records: RecordsClient<Channel>,
    queues: Arc<Mutex<HashMap<Key, mpsc::Sender<Read>>>>,
}

impl SessionReads {
    /// Reads sessions from records at `addr` (connected lazily).
    pub(super) fn connect(addr: SocketAddr) -> Self {
        let ch = dyad_kit::client::lazy_channel(addr, REQUEST_TIMEOUT);
        SessionReads {
            records: dyad_kit::with_message_limits!(RecordsClient::new(ch)),
            queues: Arc::default(),
        }
    }

    /// The session `session_id` as records has it for `caller`: one audited read.
    pub(super) async fn get(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<rpb::Session, Error> {
        let (reply, answer) = oneshot::channel();
        let mut read = Read {
            session_id: session_id.to_string(),
            deadline,
            reply,
        };
        // A queue that ended (idle) between lookup and send gives the read back: the second
        // lookup starts a new one.
        for _ in 0..2 {
            let queue = self.queue(caller);
            match queue.send(read).await {
                Ok(()) => return self.answer(answer, deadline).await,
                Err(mpsc::error::SendError(back)) => {
                    self.forget(caller, &queue);
                    read = back;
                }
            }
        }
        Err(Error::Unavailable(
            "could not queue this report read; retry".into(),
        ))
    }

    async fn answer(
        &self,
        answer: oneshot::Receiver<Result<rpb::Session, Error>>,
        deadline: Option<Instant>,
    ) -> Result<rpb::Session, Error> {
        let gone = || Error::Unavailable("the records read of this report was lost; retry".into());
        match deadline {
            Some(at) => match tokio::time::timeout_at(at.into(), answer).await {
                Ok(r) => r.unwrap_or_else(|_| Err(gone())),
                Err(_) => Err(Error::DeadlineExceeded(
                    "the deadline passed before records answered".into(),
                )),
            },
            None => answer.await.unwrap_or_else(|_| Err(gone())),
        }
    }

    fn queue(&self, caller: &Caller) -> mpsc::Sender<Read> {
        let key = (caller.actor.clone(), caller.role.as_str());
        let mut queues = self.queues.lock().unwrap_or_else(|p| p.into_inner());
        queues
            .entry(key)
            .or_insert_with(|| {
                let (tx, rx) = mpsc::channel(QUEUE);
                tokio::spawn(run(self.clone(), caller.clone(), rx));
                tx
            })
            .clone()
    }

    /// Drops `caller`'s queue if it is still `queue`.
    fn forget(&self, caller: &Caller, queue: &mpsc::Sender<Read>) {
        let key = (caller.actor.clone(), caller.role.as_str());
        let mut queues = self.queues.lock().unwrap_or_else(|p| p.into_inner());
        if queues.get(&key).is_some_and(|q| q.same_channel(queue)) {
            queues.remove(&key);
        }
    }

    /// One `GetSessions` call for `batch`, each read answered with its own session.
    async fn serve(&self, caller: &Caller, batch: &mut Vec<Read>) {
        // The latest deadline of the batch: no read fails for another's shorter one (each
        // waiter keeps its own).
        let deadline = if batch.iter().all(|r| r.deadline.is_some()) {
            batch.iter().filter_map(|r| r.deadline).max()
        } else {
            None
        };
        let ids = batch.iter().map(|r| r.session_id.clone()).collect();
        let reply = self
            .records
            .clone()
            .get_sessions(request_within(
                caller,
                deadline,
                REQUEST_TIMEOUT,
                rpb::GetSessionsRequest { session_ids: ids },
            ))
            .await;
        match reply {
            Ok(r) => {
                let found: HashMap<String, rpb::Session> = r
                    .into_inner()
                    .sessions
                    .into_iter()
                    .map(|s| (s.session_id.clone(), s))
                    .collect();
                for read in batch.drain(..) {
                    let answer = found.get(&read.session_id).cloned().ok_or_else(|| {
                        Error::NotFound(format!("records: session {:?} not found", read.session_id))
                    });
                    let _ = read.reply.send(answer);
                }
            }
            Err(s) => {
                let e = Error::from_status("records", &s);
                for read in batch.drain(..) {
                    let _ = read.reply.send(Err(e.clone()));
                }
            }
        }
    }
}

/// A caller's queue: waits for a read, takes every read already waiting, reads them in one
/// call, answers each; ends after [`IDLE`] without a read (what is still queued then is
/// served first).
async fn run(reads: SessionReads, caller: Caller, mut rx: mpsc::Receiver<Read>) {
    let mut batch = Vec::with_capacity(MAX_BATCH);
    loop {
        match tokio::time::timeout(IDLE, rx.recv_many(&mut batch, MAX_BATCH)).await {
            Ok(0) => return,
            Ok(_) => reads.serve(&caller, &mut batch).await,
            Err(_) => {
                {
                    let key = (caller.actor.clone(), caller.role.as_str());
                    let mut queues = reads.queues.lock().unwrap_or_else(|p| p.into_inner());
                    queues.remove(&key);
                }
                // Senders still held give their reads back on send; those queued are served.
                rx.close();
                while rx.recv_many(&mut batch, MAX_BATCH).await > 0 {
                    reads.serve(&caller, &mut batch).await;
                }
                return;
            }
        }
    }
}
