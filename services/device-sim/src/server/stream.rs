//! A recording as a stream of `TrialChunk`s, and the boxed stream type the service returns.

use std::pin::Pin;

use dyad_proto::device::v1 as pb;
use futures_util::Stream;
use tonic::{Response, Status};

use crate::server::convert::chunk;
use crate::trial::Recording;

/// Samples per chunk when the request leaves `chunk_samples` at 0.
pub const DEFAULT_CHUNK_SAMPLES: usize = 2000;
/// Largest chunk sent, whatever the request asks: 100 000 rows of 19 channels is about
/// 15 MB, well inside `dyad_kit::server::MAX_MESSAGE_BYTES`.
pub const MAX_CHUNK_SAMPLES: usize = 100_000;

/// Number of chunks a recording of `total` samples is streamed in (at least one, so the
/// header and summary always arrive).
pub fn chunk_count(total: usize, chunk_samples: usize) -> usize {
    total.div_ceil(chunk_samples).max(1)
}

/// The boxed response stream of a server-streaming call.
pub type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

/// Samples per chunk for a request's `chunk_samples` (0 = default, capped).
pub fn chunk_size(n: u32) -> usize {
    match n {
        0 => DEFAULT_CHUNK_SAMPLES,
        n => usize::try_from(n)
            .unwrap_or(MAX_CHUNK_SAMPLES)
            .min(MAX_CHUNK_SAMPLES),
    }
}

/// A recording as a stream of chunks.
pub fn stream_recording(
    rec: Recording,
    chunk_samples: usize,
) -> Response<BoxStream<pb::TrialChunk>> {
    let n = chunk_count(rec.len(), chunk_samples);
    let chunks = (0..n).map(move |i| Ok(chunk(&rec, i, chunk_samples)));
    Response::new(Box::pin(futures_util::stream::iter(chunks)))
}
