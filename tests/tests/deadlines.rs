//! Deadlines propagate (issue 14): a client's `grpc-timeout` bounds the gateway's calls to
//! the services behind it, and a session's retries stay inside the session's deadline.
//!
//! The slow service is a stand-in gRPC server (any method of the service it names): it notes
//! the `grpc-timeout` each call carries (`dyad_kit::deadline::incoming_timeout`, what a real
//! service reads) and when the call arrived, waits, then answers UNAVAILABLE. Everything
//! else is the real platform, served in this process as `dyad serve` does.

use std::convert::Infallible;
use std::marker::PhantomData;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dyad_cli::platform::{Context, Service};
use dyad_gateway::clinic::Downstream;
use dyad_kit::client::Replicas;
use dyad_kit::server::Limits;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{Group, Side};
use dyad_tests::kill::{self, Running, listener};
use dyad_tests::{clinician, pg_database};
use tonic::codegen::{BoxFuture, http};
use tonic::transport::Channel;

/// A call the slow service received: when, the timeout it carried, and its method path.
#[derive(Debug, Clone)]
struct Seen {
    at: Instant,
    timeout: Option<Duration>,
    path: String,
}

trait Named {
    const NAME: &'static str;
}
struct RecordsName;
impl Named for RecordsName {
    const NAME: &'static str = "dyad.records.v1.Records";
}
struct DeviceName;
impl Named for DeviceName {
    const NAME: &'static str = "dyad.device.v1.DeviceSimulator";
}

/// Serves every method of service `N` by waiting `delay` and answering UNAVAILABLE.
struct Slow<N> {
    delay: Duration,
    seen: Arc<Mutex<Vec<Seen>>>,
    _name: PhantomData<fn() -> N>,
}

impl<N> Clone for Slow<N> {
    fn clone(&self) -> Self {
        Slow {
            delay: self.delay,
            seen: self.seen.clone(),
            _name: PhantomData,
        }
    }
}

impl<N: Named> tonic::server::NamedService for Slow<N> {
    const NAME: &'static str = N::NAME;
}

impl<N> tonic::codegen::Service<http::Request<tonic::body::Body>> for Slow<N> {
    type Response = http::Response<tonic::body::Body>;
    type Error = Infallible;
    type Future = BoxFuture<Self::Response, Infallible>;

    fn poll_ready(
        &mut self,
        _: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Result<(), Infallible>> {
        std::task::Poll::Ready(Ok(()))
    }

    fn call(&mut self, req: http::Request<tonic::body::Body>) -> Self::Future {
        let md = tonic::metadata::MetadataMap::from_headers(req.headers().clone());
        self.seen.lock().unwrap().push(Seen {
            at: Instant::now(),
            timeout: dyad_kit::deadline::incoming_timeout(&md),
            path: req.uri().path().to_string(),
        });
        let delay = self.delay;
        Box::pin(async move {
            tokio::time::sleep(delay).await;
            Ok(tonic::Status::unavailable("slow stand-in").into_http())
        })
    }
}

/// Starts a slow `N` on 127.0.0.1:0; returns its address and what it saw.
async fn slow<N: Named + 'static>(delay: Duration) -> (SocketAddr, Arc<Mutex<Vec<Seen>>>) {
    let l = listener().await;
    let addr = l.local_addr().unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let svc = Slow::<N> {
        delay,
        seen: seen.clone(),
        _name: PhantomData,
    };
    tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(svc)
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(l)),
    );
    (addr, seen)
}

/// Serves `service` on `listener` in this process with the default limits.
fn serve(service: Service, listener: tokio::net::TcpListener, ctx: &Context) -> Running {
    kill::serve(service, listener, ctx, &Limits::default())
}

async fn clinic(addr: SocketAddr) -> pb::clinic_client::ClinicClient<Channel> {
    pb::clinic_client::ClinicClient::new(
        Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
            .unwrap(),
    )
}

fn enrol(id: &str) -> pb::EnrolParticipantRequest {
    pb::EnrolParticipantRequest {
        participant_id: id.into(),
        code: format!("C-{id}"),
        group: Group::AbleBodied as i32,
        age: 40,
        sex: String::new(),
        dominant_hand: Side::Right as i32,
        affected_side: 0,
        years_since_stroke: 0.0,
        ue_fma_total: 0,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_client_deadline_bounds_the_gateway_call_to_records() {
    dyad_kit::telemetry::init();
    let dir = tempfile::tempdir().unwrap();
    // Records that take 10 s to answer; a device simulator and assessment that are never
    // called here.
    let (records, seen) = slow::<RecordsName>(Duration::from_secs(10)).await;
    let lg = listener().await;
    let gateway = lg.local_addr().unwrap();
    let ctx = Context {
        data_dir: dir.path().to_path_buf(),
        down: Downstream::new(records, records, Replicas::one(records)),
        records_database_url_file: None,
        records_database_url: None,
    };
    let g = serve(Service::Gateway, lg, &ctx);
    let mut c = clinic(gateway).await;

    // A first call (answered by the gateway alone) sets the connection up, so the deadline
    // below is not spent on the handshake: propagation cannot give back time lost in transit
    // beyond the gateway's reply margin.
    c.list_protocols(clinician().request(pb::ListProtocolsRequest::default()))
        .await
        .unwrap();
    let budget = Duration::from_millis(400);
    let mut req = clinician().request(enrol("D01"));
    req.set_timeout(budget);
    let t = Instant::now();
    let e = c.enrol_participant(req).await.unwrap_err();
    let took = t.elapsed();
    let calls = seen.lock().unwrap().clone();
    assert_eq!(
        e.code(),
        tonic::Code::DeadlineExceeded,
        "{e:?} after {took:?}; records saw {calls:?}, {:?} after the call",
        calls.first().map(|c| c.at - t)
    );
    assert!(e.message().contains("records"), "{e:?}");
    // Within about the deadline: not before the downstream's share ran out, not long after.
    assert!(took >= Duration::from_millis(300), "{took:?}");
    assert!(took < budget + Duration::from_millis(300), "{took:?}");

    // Records saw the remaining budget, less the gateway's reply margin.
    assert_eq!(calls.len(), 1, "{calls:?}");
    assert!(calls[0].path.starts_with("/dyad.records.v1.Records/"));
    let got = calls[0].timeout.expect("records saw a grpc-timeout");
    assert!(got <= budget - Duration::from_millis(40), "{got:?}");
    assert!(got > Duration::from_millis(250), "{got:?}");

    // Without a client deadline, records still sees a bound: its own default, no longer.
    let (quick, seen_quick) = slow::<RecordsName>(Duration::ZERO).await;
    let lg = listener().await;
    let gateway2 = lg.local_addr().unwrap();
    let ctx2 = Context {
        down: Downstream::new(quick, quick, Replicas::one(quick)),
        ..ctx.clone()
    };
    let dir2 = tempfile::tempdir().unwrap();
    let ctx2 = Context {
        data_dir: dir2.path().to_path_buf(),
        ..ctx2
    };
    let g2 = serve(Service::Gateway, lg, &ctx2);
    let mut c2 = clinic(gateway2).await;
    let e = c2
        .enrol_participant(clinician().request(enrol("D02")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unavailable, "{e:?}");
    let calls = seen_quick.lock().unwrap().clone();
    assert_eq!(calls.len(), 1, "{calls:?}");
    assert_eq!(calls[0].timeout, Some(dyad_kit::records::REQUEST_TIMEOUT));

    for r in [g, g2] {
        r.stop().await;
    }
}

/// Starts a session on a platform whose device simulator is a slow stand-in answering after
/// `delay`, with the session deadline `deadline_s`; returns when it paused, how long that took,
/// the reason, and the calls the stand-in saw.
async fn session_against_slow_device(
    delay: Duration,
    deadline_s: f64,
) -> (Duration, String, Vec<Seen>, Instant) {
    let dir = tempfile::tempdir().unwrap();
    let pg = pg_database().await.unwrap();
    let (device, seen) = slow::<DeviceName>(delay).await;
    let (lr, la, lg) = (listener().await, listener().await, listener().await);
    let records = lr.local_addr().unwrap();
    let gateway = lg.local_addr().unwrap();
    let ctx = Context {
        data_dir: dir.path().to_path_buf(),
        down: Downstream::new(device, records, Replicas::one(la.local_addr().unwrap())),
        records_database_url_file: None,
        records_database_url: pg.as_ref().map(|d| d.url.clone()),
    };
    let services = vec![
        serve(Service::Records, lr, &ctx),
        serve(Service::Assessment, la, &ctx),
        serve(Service::Gateway, lg, &ctx),
    ];
    let mut c = clinic(gateway).await;
    c.enrol_participant(clinician().request(enrol("D03")))
        .await
        .unwrap();
    let s = c
        .start_session(clinician().request(pb::RunSessionRequest {
            session_id: "S-DEADLINE".into(),
            participant_id: "D03".into(),
            seed: 5,
            deadline_s,
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert!(s.planned > 0);
    // The runner's deadline starts when the session starts, before this returns: measured
    // from here, `started + deadline` is no earlier than the session's deadline.
    let started = Instant::now();
    let paused = loop {
        let s = c
            .get_session_summary(clinician().request(pb::GetSessionSummaryRequest {
                session_id: "S-DEADLINE".into(),
                include_plan: false,
            }))
            .await
            .unwrap()
            .into_inner();
        if s.state == "paused" {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs_f64(deadline_s) + Duration::from_secs(10),
            "the session did not pause: {} {}",
            s.state,
            s.reason
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    let took = started.elapsed();
    let calls = seen.lock().unwrap().clone();
    for s in services {
        s.stop().await;
    }
    if let Some(db) = pg {
        db.drop_now().await.unwrap();
    }
    (took, paused.reason, calls, started)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_step_retries_inside_the_session_deadline() {
    dyad_kit::telemetry::init();
    let deadline = Duration::from_secs(2);
    // The device simulator answers UNAVAILABLE after 300 ms: the step retries with backoff.
    let (took, reason, calls, started) =
        session_against_slow_device(Duration::from_millis(300), deadline.as_secs_f64()).await;
    assert!(reason.contains("device"), "{reason}");
    assert!(reason.contains("still failing"), "{reason}");
    assert!(calls.len() >= 2, "the step was retried: {calls:?}");
    let end = started + deadline;
    let mut last = None;
    for c in &calls {
        assert!(
            c.path.starts_with("/dyad.device.v1.DeviceSimulator/"),
            "{c:?}"
        );
        assert!(
            c.at < end,
            "a try started after the session's deadline: {c:?}"
        );
        // Each try carries what remains of the session's deadline (read on arrival, so it
        // can only be shorter than the remainder then, plus the header's rounding).
        let got = c.timeout.expect("the device simulator saw a grpc-timeout");
        let left = end.saturating_duration_since(c.at);
        assert!(got <= left + Duration::from_millis(5), "{got:?} > {left:?}");
        if let Some(prev) = last {
            assert!(got < prev, "budgets shrink from try to try: {calls:?}");
        }
        last = Some(got);
    }
    // The session paused inside its deadline (the next backoff would have passed it).
    assert!(took < deadline + Duration::from_millis(500), "{took:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hung_device_call_ends_at_the_session_deadline() {
    dyad_kit::telemetry::init();
    let deadline = Duration::from_millis(1500);
    // The device simulator never answers in time: the one try gets the whole budget and is
    // cut at the deadline, and the session pauses saying so.
    let (took, reason, calls, _) =
        session_against_slow_device(Duration::from_secs(30), deadline.as_secs_f64()).await;
    assert_eq!(calls.len(), 1, "{calls:?}");
    let got = calls[0]
        .timeout
        .expect("the device simulator saw a grpc-timeout");
    assert!(
        got <= deadline && got > deadline - Duration::from_millis(500),
        "{got:?}"
    );
    assert!(reason.contains("device"), "{reason}");
    assert!(took >= deadline - Duration::from_millis(100), "{took:?}");
    assert!(took < deadline + Duration::from_millis(700), "{took:?}");
}
