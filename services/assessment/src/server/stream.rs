//! `ScoreStream`: streaming QADR over gRPC ([`crate::stream`]). The first message configures
//! the stream, later ones carry samples; updates go out in order as windows complete.

use std::pin::Pin;

use dyad_kit::Error;
use dyad_proto::assessment::v1 as pb;
use futures_util::stream::{Stream, StreamExt};
use tokio::sync::mpsc;
use tonic::{Status, Streaming};

use crate::input::Params;
use crate::stream::{Chunk, Session, StreamConfig, Update};

/// Updates buffered for a slow client before reading the next chunk waits (gRPC flow
/// control then slows the sender).
const UPDATE_QUEUE: usize = 1024;

/// Chunks up to this many samples are fed on the async task (a few hundred microseconds at
/// most); longer ones go to a blocking thread.
const INLINE_CHUNK_SAMPLES: usize = 4096;

pub type UpdateStream = Pin<Box<dyn Stream<Item = Result<pb::ScoreStreamUpdate, Status>> + Send>>;

/// The estimator's configuration from the request's, with the platform's defaults (window
/// w_f 0.4 Hz, 20 updates per second).
pub fn config_from_proto(c: &pb::StreamConfig) -> Result<StreamConfig, Error> {
    let window_hz = if c.window_hz == 0.0 {
        crate::DEFAULT_WINDOW_HZ
    } else {
        c.window_hz
    };
    let f0 = c.task_frequency_hz;
    let task_frequency_hz = if c.no_resonance {
        if f0 != 0.0 {
            return Err(Error::invalid(
                "config.task_frequency_hz",
                f0,
                "must be 0 when no_resonance is set",
            ));
        }
        None
    } else {
        Some(f0)
    };
    let fs = c.sample_rate_hz;
    let hop = if c.hop_samples == 0 && fs.is_finite() && fs > 0.0 {
        ((fs / 20.0).round() as usize).max(1)
    } else {
        c.hop_samples as usize
    };
    let cfg = StreamConfig {
        sample_rate_hz: fs,
        window_samples: c.window_samples as usize,
        hop_samples: hop,
        params: Params {
            task_frequency_hz,
            window_hz,
        },
    };
    cfg.validate().map_err(|e| prefix_field(e, "config."))?;
    Ok(cfg)
}

/// Names a field of the request's `config` or `samples` message.
fn prefix_field(e: Error, prefix: &str) -> Error {
    match e {
        Error::InvalidArgument(m) => Error::InvalidArgument(format!("{prefix}{m}")),
        other => other,
    }
}

/// An update as the wire carries it.
pub fn update_to_proto(u: &Update, sample_rate_hz: f64) -> pb::ScoreStreamUpdate {
    pb::ScoreStreamUpdate {
        index: u.index,
        first_sample: u.first_sample,
        last_sample: u.last_sample,
        end_time_s: (u.last_sample + 1) as f64 / sample_rate_hz,
        valid_samples: u.valid_samples as u64,
        valid_seconds: u.valid_seconds,
        excluded: u.excluded.is_some(),
        exclusion_reason: u.excluded.clone().unwrap_or_default(),
        energy_at_resonance: u.energy_at_resonance.unwrap_or(0.0),
        has_energy_at_resonance: u.energy_at_resonance.is_some(),
        energy_at_frequency: u
            .energy_at_frequency
            .iter()
            .map(|(f, e)| pb::FrequencyEnergy {
                frequency_hz: *f,
                energy: *e,
            })
            .collect(),
        median_frequency_hz: u.median_frequency_hz,
    }
}

/// Feeds one chunk (on a blocking thread when it is long), returning the session back.
async fn feed(
    mut session: Session,
    samples: pb::StreamSamples,
) -> Result<(Session, Vec<Update>), Error> {
    let inline = samples_len(&samples) <= INLINE_CHUNK_SAMPLES;
    let run = move || {
        let mut out = Vec::new();
        session
            .feed(
                &Chunk {
                    fx: &samples.fx,
                    fy: &samples.fy,
                    lifted: &samples.lifted,
                    green: &samples.green,
                },
                &mut out,
            )
            .map(|()| (session, out))
    };
    if inline {
        run()
    } else {
        tokio::task::spawn_blocking(run)
            .await
            .map_err(Error::internal)?
    }
}

fn samples_len(s: &pb::StreamSamples) -> usize {
    s.fx.len().max(s.fy.len())
}

/// Runs one ScoreStream call.
pub fn score_stream(mut inbound: Streaming<pb::ScoreStreamRequest>) -> UpdateStream {
    let (tx, rx) = mpsc::channel::<Result<pb::ScoreStreamUpdate, Status>>(UPDATE_QUEUE);
    tokio::spawn(async move {
        let fail = |e: Error| Err(Status::from(e));
        let first = match inbound.next().await {
            None => return,
            Some(Err(status)) => {
                let _ = tx.send(Err(status)).await;
                return;
            }
            Some(Ok(m)) => m,
        };
        let cfg = match first.kind {
            Some(pb::score_stream_request::Kind::Config(c)) => config_from_proto(&c),
            _ => Err(Error::invalid(
                "config",
                "absent",
                "the first message must configure the stream",
            )),
        };
        let mut session = match cfg.and_then(Session::new) {
            Ok(s) => s,
            Err(e) => {
                let _ = tx.send(fail(e)).await;
                return;
            }
        };
        let fs = session.estimator().config().sample_rate_hz;
        while let Some(msg) = inbound.next().await {
            let samples = match msg {
                Err(status) => {
                    let _ = tx.send(Err(status)).await;
                    return;
                }
                Ok(pb::ScoreStreamRequest {
                    kind: Some(pb::score_stream_request::Kind::Samples(s)),
                }) => s,
                Ok(_) => {
                    let e = Error::invalid(
                        "config",
                        "present",
                        "only the first message configures the stream; later ones carry samples",
                    );
                    let _ = tx.send(fail(e)).await;
                    return;
                }
            };
            let updates = match feed(session, samples).await {
                Ok((s, updates)) => {
                    session = s;
                    updates
                }
                Err(e) => {
                    let _ = tx.send(fail(e)).await;
                    return;
                }
            };
            for u in &updates {
                if tx.send(Ok(update_to_proto(u, fs))).await.is_err() {
                    return;
                }
            }
        }
    });
    Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))
}
