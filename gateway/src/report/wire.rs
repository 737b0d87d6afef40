//! Replies sent as bytes already encoded: the hot reads' gRPC routes.
//!
//! A read of a session summary or of a finished session's report answers the same message
//! to many readers until the session changes. Cloning that message (80 trial rows, or 70 KB
//! of report) and encoding it again for every read was CPU spent per read; here the reply's
//! gRPC frame is built once per version of the message and shared ([`Encoded`]), and
//! [`Fast`] serves one method of a generated server from it, with the same request
//! decoding, message limits and status handling as tonic's generated route. Every other
//! method goes to the generated server unchanged. Each read is still checked and audited as
//! before it is answered: only the encoding is shared.
//!
//! gRPC's response compression: a caller whose `grpc-accept-encoding` lists `gzip` (what
//! grpcio and gRPC C-core clients send) gets the message gzip-compressed, with
//! `grpc-encoding: gzip` and the frame's compressed flag set. The compressed frame is also made
//! once per version of the message, at its first such read, never per read. Other callers get
//! the message uncompressed, as before.

use std::convert::Infallible;
use std::future::Future;
use std::io::Write as _;
use std::pin::Pin;
use std::sync::{Arc, OnceLock};
use std::task::{Context, Poll};

use http_body_util::{BodyExt as _, Full};
use prost::bytes::{BufMut as _, Bytes};
use tonic::codegen::{Service, http};
use tonic::server::NamedService;
use tonic::{Request, Response, Status};

/// A message's reply frame, sent as it is: gRPC's 5-byte prefix (compressed flag, length)
/// and the protobuf encoding, made once; and the same message gzip-compressed in a frame of
/// its own, made at the first read by a caller that accepts gzip. Cheap to clone (shared).
#[derive(Debug, Clone, Default)]
pub struct Encoded(Arc<Frames>);

#[derive(Debug, Default)]
struct Frames {
    plain: Bytes,
    gzip: OnceLock<Bytes>,
}

/// gRPC's message prefix: a compressed flag and the message's length, big-endian.
fn framed(compressed: bool, message: &[u8]) -> Bytes {
    let mut frame = Vec::with_capacity(PREFIX + message.len());
    frame.push(u8::from(compressed));
    // Larger messages than u32 lengths are refused before they are sent (`MAX_MESSAGE_BYTES`).
    frame.put_u32(u32::try_from(message.len()).unwrap_or(u32::MAX));
    frame.extend_from_slice(message);
    Bytes::from(frame)
}

const PREFIX: usize = 5;

impl Encoded {
    /// The encoding of `msg`.
    pub fn of(msg: &impl prost::Message) -> Encoded {
        Encoded(Arc::new(Frames {
            plain: framed(false, &msg.encode_to_vec()),
            gzip: OnceLock::new(),
        }))
    }

    /// The protobuf encoding's length.
    pub fn message_len(&self) -> usize {
        self.0.plain.len().saturating_sub(PREFIX)
    }

    /// The uncompressed frame.
    fn plain(&self) -> Bytes {
        self.0.plain.clone()
    }

    /// The gzip-compressed frame, compressed at the first call (once per message).
    fn gzip(&self) -> Bytes {
        self.0
            .gzip
            .get_or_init(|| {
                let message = &self.0.plain[PREFIX..];
                let mut z = flate2::write::GzEncoder::new(
                    Vec::with_capacity(message.len() / 4),
                    flate2::Compression::default(),
                );
                // Writing into a Vec cannot fail.
                let _ = z.write_all(message);
                framed(true, &z.finish().unwrap_or_default())
            })
            .clone()
    }
}

impl PartialEq for Encoded {
    fn eq(&self, other: &Self) -> bool {
        self.0.plain == other.0.plain
    }
}

impl Eq for Encoded {}

/// Whether a caller's `grpc-accept-encoding` lists gzip (grpcio and gRPC C-core clients send
/// `identity,deflate,gzip`).
fn accepts_gzip(headers: &http::HeaderMap) -> bool {
    headers
        .get_all("grpc-accept-encoding")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|e| e.trim().eq_ignore_ascii_case("gzip"))
}

/// The reply of one successful read: `frame` then the OK status in the trailers.
fn reply_body(frame: Bytes) -> tonic::body::Body {
    let mut trailers = http::HeaderMap::new();
    trailers.insert("grpc-status", http::HeaderValue::from_static("0"));
    tonic::body::Body::new(Full::new(frame).with_trailers(std::future::ready(Some(Ok(trailers)))))
}

/// A future boxed to be sent between threads, as the routes return them.
pub(crate) type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

/// One unary method answered with [`Encoded`] bytes.
pub trait FastMethod: Clone + Send + Sync + 'static {
    /// The method's request message.
    type Req: prost::Message + Default + Send + 'static;
    /// The gRPC service's full name (the route of the server it stands in front of).
    const SERVICE: &'static str;
    /// Its path: `/package.Service/Method`.
    const PATH: &'static str;
    /// The reply, as the generated method would give it, encoded.
    fn call(&self, req: Request<Self::Req>) -> BoxFuture<Result<Response<Encoded>, Status>>;
}

/// A generated server `S` with the method of `M` served by `M` from encoded bytes.
#[derive(Clone)]
pub struct Fast<S, M> {
    inner: S,
    method: M,
}

impl<S, M> Fast<S, M> {
    pub fn new(inner: S, method: M) -> Self {
        Fast { inner, method }
    }
}

impl<S, M: FastMethod> NamedService for Fast<S, M> {
    const NAME: &'static str = M::SERVICE;
}

/// The adapter tonic's unary handling calls: the reply's frame goes back in the response's
/// extensions, its message stays empty, and [`Fast`] sends the frame as the body.
struct Unary<M>(M);

impl<M: FastMethod> tonic::server::UnaryService<M::Req> for Unary<M> {
    type Response = ();
    type Future = InExtensions;
    fn call(&mut self, req: Request<M::Req>) -> Self::Future {
        InExtensions(self.0.call(req))
    }
}

/// A method's reply with its [`Encoded`] moved into the response's extensions.
struct InExtensions(BoxFuture<Result<Response<Encoded>, Status>>);

impl Future for InExtensions {
    type Output = Result<Response<()>, Status>;

    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let reply = std::task::ready!(self.0.as_mut().poll(cx));
        Poll::Ready(reply.and_then(|r| {
            let (metadata, encoded, mut extensions) = r.into_parts();
            let limit = dyad_kit::server::MAX_MESSAGE_BYTES;
            if encoded.message_len() > limit {
                // What tonic's encoder says of a message over its limit.
                return Err(Status::out_of_range(format!(
                    "Error, encoded message length too large: found {} bytes, the limit is: {limit} bytes",
                    encoded.message_len()
                )));
            }
            extensions.insert(encoded);
            Ok(Response::from_parts(metadata, (), extensions))
        }))
    }
}

impl<S, M> Service<http::Request<tonic::body::Body>> for Fast<S, M>
where
    S: Service<
            http::Request<tonic::body::Body>,
            Response = http::Response<tonic::body::Body>,
            Error = Infallible,
        > + Clone
        + Send
        + 'static,
    S::Future: Send + 'static,
    M: FastMethod,
{
    type Response = http::Response<tonic::body::Body>;
    type Error = Infallible;
    type Future = BoxFuture<Result<Self::Response, Infallible>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<tonic::body::Body>) -> Self::Future {
        if req.uri().path() != M::PATH {
            return Box::pin(self.inner.call(req));
        }
        let method = self.method.clone();
        let gzip = accepts_gzip(req.headers());
        Box::pin(async move {
            let limit = Some(dyad_kit::server::MAX_MESSAGE_BYTES);
            let mut grpc =
                tonic::server::Grpc::new(tonic_prost::ProstCodec::<(), M::Req>::default())
                    .apply_max_message_size_config(limit, limit);
            let (mut parts, body) = grpc.unary(Unary(method), req).await.into_parts();
            // A refused read is tonic's own (trailers-only) response; an answered one sends its
            // shared frame, not tonic's encoding of the empty message.
            let Some(encoded) = parts.extensions.remove::<Encoded>() else {
                return Ok(http::Response::from_parts(parts, body));
            };
            let frame = if gzip {
                parts
                    .headers
                    .insert("grpc-encoding", http::HeaderValue::from_static("gzip"));
                encoded.gzip()
            } else {
                encoded.plain()
            };
            Ok(http::Response::from_parts(parts, reply_body(frame)))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read as _;

    fn header(values: &[&'static str]) -> http::HeaderMap {
        let mut h = http::HeaderMap::new();
        for v in values {
            h.append("grpc-accept-encoding", http::HeaderValue::from_static(v));
        }
        h
    }

    #[test]
    fn gzip_is_sent_only_to_callers_that_list_it() {
        assert!(accepts_gzip(&header(&["identity,deflate,gzip"])));
        assert!(accepts_gzip(&header(&["identity, GZip "])));
        assert!(accepts_gzip(&header(&["identity", "gzip"])));
        assert!(!accepts_gzip(&header(&["identity,deflate"])));
        assert!(!accepts_gzip(&header(&["gzipped"])));
        assert!(!accepts_gzip(&http::HeaderMap::new()));
    }

    #[test]
    fn both_frames_carry_the_message_with_its_prefix() {
        let msg = dyad_proto::clinic::v1::Report {
            json: "{\"spectra\": [1, 2, 3]}".repeat(500),
            html: "<p>report</p>".repeat(500),
            trials: 80,
            included: 78,
        };
        let encoded = Encoded::of(&msg);
        let raw = prost::Message::encode_to_vec(&msg);
        assert_eq!(encoded.message_len(), raw.len());
        let plain = encoded.plain();
        assert_eq!(plain[0], 0, "not compressed");
        assert_eq!(plain[1..5], (raw.len() as u32).to_be_bytes());
        assert_eq!(plain[5..], raw[..]);

        let zipped = encoded.gzip();
        assert_eq!(zipped[0], 1, "compressed");
        assert_eq!(zipped[1..5], ((zipped.len() - 5) as u32).to_be_bytes());
        assert!(zipped.len() < plain.len() / 4, "{} bytes", zipped.len());
        let mut back = Vec::new();
        flate2::read::GzDecoder::new(&zipped[5..])
            .read_to_end(&mut back)
            .unwrap();
        assert_eq!(back, raw);
        // Made once: the same bytes again, and clones share them.
        assert_eq!(encoded.clone().gzip().as_ptr(), zipped.as_ptr());
    }
}
