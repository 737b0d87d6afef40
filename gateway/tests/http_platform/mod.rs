//! A platform in one test process for the gateway's HTTP and report tests: the device
//! simulator, records and assessment on loopback gRPC ports, the clinic and reports services
//! in process, and the HTTP router served on its own port; plus a minimal HTTP/1.1 client
//! (one request per connection) so the tests speak to the real server.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::PathBuf;

use dyad_gateway::clinic::{Clinic, Downstream};
use dyad_kit::auth::Auth;
use dyad_kit::server::Limits;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;

pub struct Platform {
    pub http: SocketAddr,
    pub down: Downstream,
    pub dir: tempfile::TempDir,
    stop: watch::Sender<bool>,
}

impl Platform {
    pub fn data_dir(&self) -> PathBuf {
        self.dir.path().to_path_buf()
    }
}

impl Drop for Platform {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
    }
}

async fn listener() -> TcpListener {
    TcpListener::bind("127.0.0.1:0").await.unwrap()
}

/// Starts the platform; the HTTP API checks tokens from the data directory's store when
/// `tokens` is set (create them with `dyad_kit::tokens::create(platform.dir.path(), ..)`),
/// else trusts `x-dyad-role` / `x-dyad-actor` as the in-process test harnesses do.
pub async fn start(tokens: bool) -> Platform {
    let dir = tempfile::tempdir().unwrap();
    let (stop, rx) = watch::channel(false);
    let until = |mut rx: watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let (ld, lr, la, lh) = (
        listener().await,
        listener().await,
        listener().await,
        listener().await,
    );
    let down = Downstream::new(
        ld.local_addr().unwrap(),
        lr.local_addr().unwrap(),
        dyad_kit::client::Replicas::one(la.local_addr().unwrap()),
    );
    let http = lh.local_addr().unwrap();
    let limits = Limits::default();
    {
        let (l, s) = (limits.clone(), until(rx.clone()));
        tokio::spawn(async move { dyad_device_sim::serve(ld, &l, s).await });
    }
    {
        let (l, s) = (limits.clone(), until(rx.clone()));
        let db = dir.path().join("records.db");
        tokio::spawn(async move { dyad_records::serve(lr, &db, &l, s).await });
    }
    {
        let (l, s) = (limits.clone(), until(rx.clone()));
        let cfg = dyad_assessment::Config {
            records_addr: Some(down.records),
        };
        tokio::spawn(async move { dyad_assessment::serve(la, &cfg, &l, s).await });
    }
    let auth = if tokens {
        // An empty store file, so the gate opens; tests add tokens to it.
        dyad_kit::tokens::create(dir.path(), dyad_kit::auth::Role::Admin, "setup").unwrap();
        Auth::tokens(dir.path()).unwrap()
    } else {
        Auth::TrustMetadata
    };
    let clinic = Clinic::open(down, &dir.path().join("gateway.db"))
        .await
        .unwrap();
    let reports = clinic.reports();
    let router = dyad_gateway::http::router(clinic, reports, auth);
    let s = until(rx.clone());
    tokio::spawn(async move { dyad_gateway::http::serve_http(lh, router, s).await });
    Platform {
        http,
        down,
        dir,
        stop,
    }
}

/// A reply: status, headers (lowercase names) and the body, de-chunked.
#[derive(Debug)]
pub struct Reply {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: String,
}

impl Reply {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.body))
    }
}

/// The identity headers of a trusted in-process caller.
pub fn staff(role: &str) -> Vec<(&'static str, String)> {
    vec![
        ("x-dyad-role", role.to_string()),
        ("x-dyad-actor", "staff-1".to_string()),
    ]
}

pub fn bearer(token: &str) -> Vec<(&'static str, String)> {
    vec![("authorization", format!("Bearer {token}"))]
}

/// Longest wait for one reply (an event stream lasts the whole session).
pub const REPLY_TIMEOUT_S: u64 = 240;

/// One HTTP/1.1 request on its own connection; reads the reply to its end (the server closes
/// the connection after it), so an event stream is read until the session's stream ends.
pub async fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, String)],
    body: Option<&str>,
) -> Reply {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nhost: {addr}\r\nconnection: close\r\n");
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    if let Some(b) = body {
        req.push_str(&format!(
            "content-type: application/json\r\ncontent-length: {}\r\n",
            b.len()
        ));
    }
    req.push_str("\r\n");
    if let Some(b) = body {
        req.push_str(b);
    }
    s.write_all(req.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    // A hung server fails the test naming the request, instead of holding the suite.
    tokio::time::timeout(
        std::time::Duration::from_secs(REPLY_TIMEOUT_S),
        s.read_to_end(&mut raw),
    )
    .await
    .unwrap_or_else(|_| {
        panic!(
            "{method} {path}: no complete reply in {REPLY_TIMEOUT_S} s (so far: {})",
            String::from_utf8_lossy(&raw)
        )
    })
    .unwrap();
    let text = String::from_utf8(raw).unwrap();
    let (head, rest) = text.split_once("\r\n\r\n").unwrap();
    let mut lines = head.split("\r\n");
    let status: u16 = lines
        .next()
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    let chunked = headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"));
    let body = if chunked {
        dechunk(rest)
    } else {
        rest.to_string()
    };
    Reply {
        status,
        headers,
        body,
    }
}

fn dechunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap();
        if n == 0 {
            break;
        }
        out.push_str(&rest[..n]);
        s = &rest[n + 2..];
    }
    out
}

/// The `data:` payloads of a server-sent event stream, with their event names.
pub fn sse(body: &str) -> Vec<(String, serde_json::Value)> {
    body.split("\n\n")
        .filter_map(|block| {
            let mut name = "message".to_string();
            let mut data = String::new();
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("event:") {
                    name = v.trim().to_string();
                } else if let Some(v) = line.strip_prefix("data:") {
                    data.push_str(v.strip_prefix(' ').unwrap_or(v));
                }
            }
            (!data.is_empty()).then(|| (name, serde_json::from_str(&data).unwrap()))
        })
        .collect()
}
