//! TLS on every listener and mutual TLS between services (issue 14), over real sockets with
//! certificates made at test time (rcgen: a CA for the platform and another one it must not
//! trust).
//!
//! The services' channels take the process's client TLS configuration, so every platform
//! this binary starts is a TLS one (the other tests build their clients explicitly).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use dyad_cli::cli::healthcheck_tls;
use dyad_cli::platform;
use dyad_kit::auth::{Auth, Role};
use dyad_kit::server::Limits;
use dyad_kit::tls::{ClientTls, TlsArgs};
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{Group, Side};
use dyad_proto::device::v1 as dpb;
use dyad_tests::Harness;
use dyad_tests::pki::{SERVER_NAME, TestPki};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tonic::Code;

const HEALTH_TIMEOUT: Duration = Duration::from_secs(5);

/// A kit server (health and reflection only) on 127.0.0.1:0 with `limits`, until the
/// sender is dropped or sent to.
async fn server(
    limits: Limits,
) -> (
    SocketAddr,
    oneshot::Sender<()>,
    JoinHandle<anyhow::Result<()>>,
) {
    let l = dyad_kit::server::bind("127.0.0.1:0".parse().unwrap())
        .await
        .unwrap();
    let addr = l.local_addr().unwrap();
    let (tx, rx) = oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        dyad_kit::server::serve(
            l,
            "dyad.test.v1.Nothing",
            tonic::service::Routes::default(),
            &limits,
            async {
                let _ = rx.await;
            },
        )
        .await
    });
    (addr, tx, task)
}

fn client(args: TlsArgs) -> Arc<ClientTls> {
    args.load().unwrap().client.unwrap()
}

/// `dyad healthcheck`'s own check, with `tls` (or plaintext).
async fn health(addr: SocketAddr, tls: Option<&ClientTls>) -> anyhow::Result<()> {
    healthcheck_tls(addr, "", HEALTH_TIMEOUT, tls).await
}

#[tokio::test]
async fn a_tls_server_answers_clients_that_trust_its_ca_and_no_others() {
    let pki = TestPki::generate().unwrap();
    let limits = Limits {
        tls: TlsArgs {
            tls_cert: Some(pki.service.cert.clone()),
            tls_key: Some(pki.service.key.clone()),
            ..TlsArgs::default()
        },
        ..Limits::default()
    };
    let (addr, stop, task) = server(limits).await;
    let good = client(pki.client_args(&pki.ca, None));
    health(addr, Some(&good)).await.unwrap();
    // The certificate's name, checked when asked for.
    let named = client(TlsArgs {
        tls_server_name: Some(SERVER_NAME.into()),
        ..pki.client_args(&pki.ca, None)
    });
    health(addr, Some(&named)).await.unwrap();
    let misnamed = client(TlsArgs {
        tls_server_name: Some("records.elsewhere".into()),
        ..pki.client_args(&pki.ca, None)
    });
    let e = health(addr, Some(&misnamed)).await.unwrap_err();
    assert!(format!("{e:#}").contains("not valid for name"), "{e:#}");
    // A plaintext client, and one that trusts another CA, get nothing.
    let e = health(addr, None).await.unwrap_err();
    assert!(format!("{e:#}").contains("transport error"), "{e:#}");
    let other = client(pki.client_args(&pki.other_ca, None));
    let e = health(addr, Some(&other)).await.unwrap_err();
    assert!(format!("{e:?}").contains("UnknownIssuer"), "{e:?}");
    // The server still serves after the refusals.
    health(addr, Some(&good)).await.unwrap();
    stop.send(()).unwrap();
    task.await.unwrap().unwrap();
}

#[tokio::test]
async fn mutual_tls_refuses_clients_without_a_certificate_from_its_ca_and_still_checks_tokens() {
    let pki = TestPki::generate().unwrap();
    let tokens = tempfile::tempdir().unwrap();
    let (tok, _) = dyad_kit::tokens::create(tokens.path(), Role::Clinician, "c-1").unwrap();
    let limits = Limits {
        tls: pki.platform_args(true),
        auth: Auth::tokens(tokens.path()).unwrap(),
        ..Limits::default()
    };
    let (addr, stop, task) = server(limits).await;
    // Trusting the server is not enough: no certificate, or one from another CA, is refused.
    let anonymous = client(pki.client_args(&pki.ca, None));
    assert!(!anonymous.has_identity());
    let e = health(addr, Some(&anonymous)).await.unwrap_err();
    assert!(format!("{e:#}").contains("CertificateRequired"), "{e:#}");
    let stranger = client(pki.client_args(&pki.ca, Some(&pki.other)));
    let e = health(addr, Some(&stranger)).await.unwrap_err();
    assert!(format!("{e:#}").contains("UnknownCA"), "{e:#}");
    assert!(health(addr, None).await.is_err());
    // A certificate from the CA is served...
    let good = client(pki.client_args(&pki.ca, Some(&pki.service)));
    health(addr, Some(&good)).await.unwrap();
    // ...and tokens are still checked on top: none is UNAUTHENTICATED, a good one passes the
    // gate (this server has no device route: UNIMPLEMENTED).
    let ch = dyad_kit::client::connect(addr, HEALTH_TIMEOUT, Some(&good))
        .await
        .unwrap();
    let mut device = dpb::device_simulator_client::DeviceSimulatorClient::new(ch);
    let e = device
        .calibrate(dpb::CalibrateRequest::default())
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    let mut r = tonic::Request::new(dpb::CalibrateRequest::default());
    dyad_kit::auth::set_bearer(r.metadata_mut(), tok.expose()).unwrap();
    let e = device.calibrate(r).await.unwrap_err();
    assert_eq!(e.code(), Code::Unimplemented, "{e:?}");
    stop.send(()).unwrap();
    task.await.unwrap().unwrap();
}

fn enrol(id: &str) -> pb::EnrolParticipantRequest {
    pb::EnrolParticipantRequest {
        participant_id: id.into(),
        code: format!("C{id}"),
        group: Group::AbleBodied as i32,
        age: 58,
        sex: "male".into(),
        dominant_hand: Side::Right as i32,
        ..Default::default()
    }
}

fn bearer<T>(token: &dyad_kit::tokens::Secret, msg: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    dyad_kit::auth::set_bearer(r.metadata_mut(), token.expose()).unwrap();
    r
}

/// A GET over https (hyper on tokio-rustls, trusting `ca`), with a bearer token: the status
/// and the body.
async fn https_get(
    addr: SocketAddr,
    ca: &std::path::Path,
    path: &str,
    token: &str,
) -> anyhow::Result<(u16, String)> {
    use tokio_rustls::rustls;
    use tokio_rustls::rustls::pki_types::{CertificateDer, ServerName, pem::PemObject};
    let mut roots = rustls::RootCertStore::empty();
    for c in CertificateDer::pem_file_iter(ca)? {
        roots.add(c?)?;
    }
    #[allow(deprecated)] // the ring provider (see dyad_kit::tls)
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()?
        .with_root_certificates(roots)
        .with_no_client_auth();
    let tcp = tokio::net::TcpStream::connect(addr).await?;
    let tls = tokio_rustls::TlsConnector::from(Arc::new(config))
        .connect(ServerName::IpAddress(addr.ip().into()), tcp)
        .await?;
    http_get(hyper_util::rt::TokioIo::new(tls), addr, path, token).await
}

async fn http_get<S>(
    io: hyper_util::rt::TokioIo<S>,
    addr: SocketAddr,
    path: &str,
    token: &str,
) -> anyhow::Result<(u16, String)>
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    use http_body_util::BodyExt as _;
    let (mut send, conn) = hyper::client::conn::http1::handshake(io).await?;
    tokio::spawn(conn);
    let req = hyper::Request::get(path)
        .header("host", addr.to_string())
        .header("authorization", format!("Bearer {token}"))
        .body(String::new())?;
    let resp = tokio::time::timeout(Duration::from_secs(10), send.send_request(req)).await??;
    let status = resp.status().as_u16();
    let body = resp.into_body().collect().await?.to_bytes();
    Ok((status, String::from_utf8_lossy(&body).into_owned()))
}

/// The platform with TLS on every hop and mutual TLS between the services, with tokens: a
/// block of trials runs through the gateway (which calls device-sim, records and assessment,
/// and assessment calls records, each over mutual TLS); every gRPC listener refuses plaintext
/// and certificate-less clients; the HTTP API answers over https.
#[tokio::test]
async fn the_platform_runs_a_block_with_tls_on_every_hop() {
    let pki = TestPki::generate().unwrap();
    let h = Harness::start_tls(&pki, true, |cfg| {
        platform::require_tokens(&mut cfg.limits, &cfg.data_dir).unwrap();
    })
    .await
    .unwrap();
    let (clin, _) = dyad_kit::tokens::create(h.dir.path(), Role::Clinician, "c-1").unwrap();
    let (res, _) = dyad_kit::tokens::create(h.dir.path(), Role::Researcher, "r-1").unwrap();
    let good = client(pki.client_args(&pki.ca, Some(&pki.service)));
    let anonymous = client(pki.client_args(&pki.ca, None));
    for service in ["gateway", "device-sim", "records", "assessment"] {
        let addr = h.platform.addr(service);
        health(addr, Some(&good))
            .await
            .unwrap_or_else(|e| panic!("{service} over mutual TLS: {e:#}"));
        assert!(
            health(addr, None).await.is_err(),
            "{service} answered plaintext"
        );
        assert!(
            health(addr, Some(&anonymous)).await.is_err(),
            "{service} answered a client without a certificate"
        );
    }
    let mut clinic = h.clinic().await.unwrap();
    // Tokens and roles on top of mutual TLS.
    let e = clinic
        .enrol_participant(tonic::Request::new(enrol("P01")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    let e = clinic
        .enrol_participant(bearer(&res, enrol("P01")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    clinic
        .enrol_participant(bearer(&clin, enrol("P01")))
        .await
        .unwrap();
    let mut stream = clinic
        .run_session(bearer(
            &clin,
            pb::RunSessionRequest {
                session_id: "S01".into(),
                participant_id: "P01".into(),
                repetitions: 1,
                seed: 5,
                haptics: true,
                ..Default::default()
            },
        ))
        .await
        .unwrap()
        .into_inner();
    let mut summary = None;
    while let Some(ev) = stream.message().await.unwrap() {
        if let Some(pb::session_event::Event::Summary(s)) = ev.event {
            summary = Some(s);
            break;
        }
    }
    let summary = summary.expect("a summary");
    assert_eq!(summary.status, "completed");
    assert_eq!(summary.trials.len(), 8, "4 resonances x 2 arms");
    assert!(
        summary
            .trials
            .iter()
            .all(|t| t.no_resonance || t.energy_at_resonance > 0.0),
        "every trial scored: {:?}",
        summary.trials
    );

    // The HTTP API over https, with the right CA; not over plaintext; not trusting another CA.
    let http = h.platform.addr(platform::GATEWAY_HTTP);
    assert!(h.platform.page_url().starts_with("https://"));
    let (status, body) = https_get(http, &pki.ca, "/api/v1/sessions/S01", clin.expose())
        .await
        .unwrap();
    assert_eq!(status, 200, "{body}");
    let json: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(json["session_id"], "S01", "{json}");
    assert_eq!(json["status"], "completed", "{json}");
    let tcp = tokio::net::TcpStream::connect(http).await.unwrap();
    let plain = http_get(
        hyper_util::rt::TokioIo::new(tcp),
        http,
        "/api/v1/sessions/S01",
        clin.expose(),
    )
    .await;
    assert!(plain.is_err(), "plaintext HTTP answered: {plain:?}");
    let e = https_get(http, &pki.other_ca, "/healthz", clin.expose())
        .await
        .unwrap_err();
    assert!(format!("{e:?}").contains("UnknownIssuer"), "{e:?}");
    h.stop().await.unwrap();
}

/// Bad TLS settings stop the platform before it listens, with a message that names the
/// setting and file (and never a key's contents).
#[tokio::test]
async fn bad_tls_settings_are_refused_at_start_up() {
    let pki = TestPki::generate().unwrap();
    let good = pki.platform_args(false);
    let missing = pki.dir.path().join("missing.pem");
    let cases = [
        (
            TlsArgs {
                tls_cert: Some(missing.clone()),
                ..good.clone()
            },
            vec!["--tls-cert (DYAD_TLS_CERT)", "missing.pem", "cannot read"],
        ),
        (
            TlsArgs {
                tls_key: Some(pki.other.key.clone()),
                ..good.clone()
            },
            vec![
                "--tls-key (DYAD_TLS_KEY)",
                "other.key",
                "does not go with",
                "service.pem",
            ],
        ),
        (
            TlsArgs {
                tls_key: None,
                ..good.clone()
            },
            vec![
                "--tls-cert (DYAD_TLS_CERT) is given without --tls-key",
                "both or neither",
            ],
        ),
        (
            TlsArgs {
                tls_ca: Some(pki.service.key.clone()),
                ..good.clone()
            },
            vec!["--tls-ca (DYAD_TLS_CA)", "no PEM certificate"],
        ),
        (
            TlsArgs {
                tls_ca: None,
                ..good.clone()
            },
            vec!["--tls-ca", "or neither"],
        ),
    ];
    let key_pem = std::fs::read_to_string(&pki.service.key).unwrap();
    let key_line = key_pem.lines().nth(1).unwrap().to_string();
    for (args, want) in cases {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = platform::Config::loopback(dir.path());
        cfg.limits.tls = args.clone();
        let e = match platform::start(cfg).await {
            Ok(_) => panic!("started with {args:?}"),
            Err(e) => format!("{e:#}"),
        };
        for w in want {
            assert!(e.contains(w), "{e:?} lacks {w:?}");
        }
        assert!(!e.contains(&key_line), "the key's contents in {e:?}");
        // A single service refuses them too, before serving.
        if args.tls_ca.is_some() {
            let l = dyad_kit::server::bind("127.0.0.1:0".parse().unwrap())
                .await
                .unwrap();
            let limits = Limits {
                tls: args,
                ..Limits::default()
            };
            let r = dyad_kit::server::serve(
                l,
                "dyad.test.v1.Nothing",
                tonic::service::Routes::default(),
                &limits,
                std::future::pending(),
            )
            .await;
            assert!(r.is_err());
        }
    }
}
