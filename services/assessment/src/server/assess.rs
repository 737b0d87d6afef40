//! The `dyad.assessment.v1.Assessment` service: ScoreTrial, the ScoreTrials stream (batches
//! scored on blocking threads, replies in order), RenderSpectrum and ScoreStream (streaming
//! QADR, [`super::stream`]). Scoring itself is pure
//! ([`super::trial`], [`crate::score`]); records is reached over gRPC.

use std::pin::Pin;

use dyad_kit::Error;
use dyad_kit::auth::Caller;
use dyad_proto::assessment::v1 as pb;
use futures_util::FutureExt;
use futures_util::stream::{FuturesOrdered, Stream, StreamExt};
use tokio::sync::mpsc;
use tonic::{Request, Response, Status, Streaming};

use super::records_link::RecordsLink;
use super::render::{MAX_PLOT_CURVES, render};
use super::trial::{Resolved, resolve};

/// The assessment gRPC service. Scoring itself is pure; records is reached over gRPC.
#[derive(Debug, Default, Clone)]
pub struct Service {
    pub records: RecordsLink,
}

/// Most trials scored together in one blocking task of ScoreTrials: large enough to amortize
/// the hand-off, small enough to keep replies flowing.
const STREAM_BATCH: usize = 256;
/// Batches of one stream being scored at once: one per core of the target machine.
const STREAM_PARALLEL_BATCHES: usize = 2;
/// Replies buffered per stream before scoring waits for the client to read.
const STREAM_REPLY_QUEUE: usize = 1024;

impl Service {
    async fn resolve(
        &self,
        req: pb::ScoreTrialRequest,
        caller: Option<&Caller>,
        deadline: Option<std::time::Instant>,
    ) -> Result<Resolved, Error> {
        resolve(&self.records, req, caller, deadline).await
    }
}

/// Scores a batch on a blocking thread.
async fn score_batch(
    batch: Vec<(u64, String, Result<Resolved, Error>)>,
) -> Vec<pb::ScoreTrialsResponse> {
    let n = batch.len();
    let work = move || {
        batch
            .into_iter()
            .map(|(index, request_id, r)| {
                let result = match r.and_then(|r| r.score()) {
                    Ok(s) => pb::score_trials_response::Result::Score(s),
                    Err(e) => pb::score_trials_response::Result::Error(item_error(e)),
                };
                pb::ScoreTrialsResponse {
                    index,
                    request_id,
                    result: Some(result),
                }
            })
            .collect::<Vec<_>>()
    };
    match tokio::task::spawn_blocking(work).await {
        Ok(v) => v,
        Err(e) => {
            tracing::error!(error = %e, trials = n, "scoring batch panicked");
            Vec::new()
        }
    }
}

/// A per-trial error of a stream, with the code ScoreTrial would return.
fn item_error(e: Error) -> pb::ItemError {
    let code = e.code() as i32;
    let message = match e {
        Error::Internal(detail) => {
            tracing::error!(%detail, "internal error scoring a streamed trial");
            "internal error".into()
        }
        other => other.to_string(),
    };
    pb::ItemError { code, message }
}

type ReplyStream = Pin<Box<dyn Stream<Item = Result<pb::ScoreTrialsResponse, Status>> + Send>>;

#[tonic::async_trait]
impl pb::assessment_server::Assessment for Service {
    async fn score_trial(
        &self,
        req: Request<pb::ScoreTrialRequest>,
    ) -> Result<Response<pb::TrialScore>, Status> {
        let caller = Caller::from_metadata(req.metadata()).ok();
        let deadline = dyad_kit::deadline::from_metadata(req.metadata());
        let resolved = self
            .resolve(req.into_inner(), caller.as_ref(), deadline)
            .await?;
        // Scoring is CPU work: keep it off the async workers.
        let out = tokio::task::spawn_blocking(move || resolved.score())
            .await
            .map_err(Error::internal)??;
        if out.excluded {
            tracing::info!(trial_id = %out.trial_id, reason = %out.exclusion_reason, "trial excluded");
        }
        Ok(Response::new(out))
    }

    type ScoreTrialsStream = ReplyStream;

    async fn score_trials(
        &self,
        req: Request<Streaming<pb::ScoreTrialRequest>>,
    ) -> Result<Response<Self::ScoreTrialsStream>, Status> {
        let caller = Caller::from_metadata(req.metadata()).ok();
        let deadline = dyad_kit::deadline::from_metadata(req.metadata());
        let mut inbound = req.into_inner();
        let (tx, rx) = mpsc::channel::<Result<pb::ScoreTrialsResponse, Status>>(STREAM_REPLY_QUEUE);
        let svc = self.clone();
        tokio::spawn(async move {
            let mut index = 0u64;
            let mut in_flight = FuturesOrdered::new();
            let mut open = true;
            while open || !in_flight.is_empty() {
                // Take what the client has sent: wait for one request, then whatever else is
                // already decoded, up to a batch.
                let mut batch = Vec::new();
                if open && in_flight.len() < STREAM_PARALLEL_BATCHES {
                    let first = if in_flight.is_empty() {
                        inbound.next().await
                    } else {
                        // Don't wait for the client while finished work could be sent.
                        match inbound.next().now_or_never() {
                            Some(x) => x,
                            None => {
                                if let Some(done) = in_flight.next().await
                                    && !send_all(&tx, done).await
                                {
                                    return;
                                }
                                continue;
                            }
                        }
                    };
                    let mut item = first;
                    loop {
                        match item {
                            None => {
                                open = false;
                                break;
                            }
                            Some(Err(status)) => {
                                // The stream itself broke: report it after what was scored.
                                while let Some(done) = in_flight.next().await {
                                    if !send_all(&tx, done).await {
                                        return;
                                    }
                                }
                                let _ = tx.send(Err(status)).await;
                                return;
                            }
                            Some(Ok(r)) => {
                                let request_id = r.request_id.clone();
                                let resolved = svc.resolve(r, caller.as_ref(), deadline).await;
                                batch.push((index, request_id, resolved));
                                index += 1;
                            }
                        }
                        if batch.len() >= STREAM_BATCH {
                            break;
                        }
                        match inbound.next().now_or_never() {
                            Some(x) => item = x,
                            None => break,
                        }
                    }
                    if !batch.is_empty() {
                        in_flight.push_back(score_batch(batch));
                    }
                } else if let Some(done) = in_flight.next().await
                    && !send_all(&tx, done).await
                {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    type ScoreStreamStream = super::stream::UpdateStream;

    async fn score_stream(
        &self,
        req: Request<Streaming<pb::ScoreStreamRequest>>,
    ) -> Result<Response<Self::ScoreStreamStream>, Status> {
        Ok(Response::new(super::stream::score_stream(req.into_inner())))
    }

    async fn render_spectrum(
        &self,
        req: Request<pb::RenderSpectrumRequest>,
    ) -> Result<Response<pb::RenderSpectrumResponse>, Status> {
        let caller = Caller::from_metadata(req.metadata()).ok();
        let deadline = dyad_kit::deadline::from_metadata(req.metadata());
        let mut req = req.into_inner();
        if req.spectra.len() + req.trials.len() > MAX_PLOT_CURVES {
            return Err(Error::invalid(
                "spectra",
                format!("{} curves", req.spectra.len() + req.trials.len()),
                "at most 12 curves per plot",
            )
            .into());
        }
        let mut resolved = Vec::new();
        for t in std::mem::take(&mut req.trials) {
            resolved.push(self.resolve(t, caller.as_ref(), deadline).await?);
        }
        let out = tokio::task::spawn_blocking(move || render(&req, &resolved))
            .await
            .map_err(Error::internal)??;
        Ok(Response::new(out))
    }
}

/// Sends a batch's replies in order; false when the client has gone.
async fn send_all(
    tx: &mpsc::Sender<Result<pb::ScoreTrialsResponse, Status>>,
    replies: Vec<pb::ScoreTrialsResponse>,
) -> bool {
    for r in replies {
        if tx.send(Ok(r)).await.is_err() {
            return false;
        }
    }
    true
}
