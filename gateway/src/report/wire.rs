//! Replies sent as bytes already encoded: the hot reads' gRPC routes.
//!
//! A read of a session summary or of a finished session's report answers the same message
//! to many readers until the session changes. Cloning that message (80 trial rows, or 70 KB
//! of report) and encoding it again for every read was CPU spent per read; here the
//! protobuf bytes are built once per version of the message and shared ([`Encoded`]), and
//! [`Fast`] serves one method of a generated server from them, with the same request
//! decoding, message limits and status handling as tonic's generated route. Every other
//! method goes to the generated server unchanged. Each read is still checked and audited as
//! before it is answered: only the encoding is shared.

use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};

use prost::bytes::{BufMut, Bytes};
use tonic::codegen::{Service, http};
use tonic::server::NamedService;
use tonic::{Request, Response, Status};

/// A message's protobuf encoding, sent as it is. Cheap to clone (the bytes are shared).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Encoded(Bytes);

impl Encoded {
    /// The encoding of `msg`.
    pub fn of(msg: &impl prost::Message) -> Encoded {
        Encoded(Bytes::from(msg.encode_to_vec()))
    }
}

impl prost::Message for Encoded {
    fn encode_raw(&self, buf: &mut impl BufMut) {
        buf.put_slice(&self.0);
    }

    // Only ever encoded: a reply, never a request. Decoding keeps nothing.
    fn merge_field(
        &mut self,
        tag: u32,
        wire_type: prost::encoding::WireType,
        buf: &mut impl prost::bytes::Buf,
        ctx: prost::encoding::DecodeContext,
    ) -> Result<(), prost::DecodeError> {
        prost::encoding::skip_field(wire_type, tag, buf, ctx)
    }

    fn encoded_len(&self) -> usize {
        self.0.len()
    }

    fn clear(&mut self) {
        self.0 = Bytes::new();
    }
}

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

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

/// The adapter tonic's unary handling calls.
struct Unary<M>(M);

impl<M: FastMethod> tonic::server::UnaryService<M::Req> for Unary<M> {
    type Response = Encoded;
    type Future = BoxFuture<Result<Response<Encoded>, Status>>;
    fn call(&mut self, req: Request<M::Req>) -> Self::Future {
        self.0.call(req)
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
        Box::pin(async move {
            let limit = Some(dyad_kit::server::MAX_MESSAGE_BYTES);
            let mut grpc =
                tonic::server::Grpc::new(tonic_prost::ProstCodec::<Encoded, M::Req>::default())
                    .apply_max_message_size_config(limit, limit);
            Ok(grpc.unary(Unary(method), req).await)
        })
    }
}
