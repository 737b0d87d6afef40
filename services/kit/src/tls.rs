//! TLS on every listener and every channel between services (rustls on ring), with mutual
//! TLS as an option. Nothing here is on unless configured: without `--tls-cert`/`--tls-key`
//! servers speak plaintext, and without `--tls-ca` clients do.
//!
//! Certificates and keys are PEM files named by flags or the environment ([`TlsArgs`]); a
//! key's contents are never a flag and never logged (errors name its file only).
//!
//! - A server with a certificate and key serves gRPC (every listener built by
//!   [`crate::server::serve`]) and the gateway's HTTP API (through [`TlsIncoming`]) over TLS.
//!   With `--tls-client-ca` its gRPC listener also requires a client certificate signed by
//!   that CA (mutual TLS); the HTTP API and page are for people's browsers and ask none (their
//!   bearer tokens guard them, as over plaintext).
//! - A client with `--tls-ca` calls https, verifying the server against that CA bundle, and
//!   presents `--tls-client-cert`/`--tls-client-key` when a server asks for a certificate;
//!   without those, it presents the process's own server pair (`--tls-cert`/`--tls-key`), so a
//!   service needs one certificate (with both the serverAuth and clientAuth usages) for both
//!   roles. The server's name checked is its address's IP unless `--tls-server-name` says
//!   otherwise (for certificates made for a name, in a container network where the addresses
//!   change).
//!
//! The channels between services take the process's client configuration, installed once
//! at start-up with [`install_client`] (`dyad serve`, `dyad up` and the in-process platform
//! do it): one process has one TLS identity, and every channel it opens
//! ([`crate::client::lazy_channel`], [`crate::client::balanced_channel`] and the typed
//! clients over them) uses it.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use tokio::net::{TcpListener, TcpStream};
use tokio_rustls::rustls;
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity, ServerTlsConfig};

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer, ServerName};

pub use tokio_rustls::TlsAcceptor;
/// A TLS connection accepted by [`TlsIncoming`].
pub type TlsStream = tokio_rustls::server::TlsStream<TcpStream>;

/// Longest a TLS handshake may take before its connection is dropped, so a peer that opens
/// connections and never finishes the handshake holds nothing for long.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// Most TLS handshakes of one HTTP listener in progress at once; further connections wait
/// in the kernel's accept queue.
pub const MAX_HANDSHAKES: usize = 256;

/// Where this process's certificates and keys are (PEM files). Every field is a path: the
/// files are read at start-up, and a key's contents never pass through a flag.
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct TlsArgs {
    /// TLS on this process's listeners: its certificate chain (PEM; the server's own
    /// certificate first). Needs --tls-key.
    #[arg(long, env = "DYAD_TLS_CERT", value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert (PEM: PKCS#8, PKCS#1 or SEC1), read from this file.
    #[arg(long, env = "DYAD_TLS_KEY", value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
    /// Mutual TLS: the CA bundle (PEM) that signs the client certificates the gRPC listeners
    /// require; a client without one, or with one from another CA, is refused. Needs
    /// --tls-cert.
    #[arg(long, env = "DYAD_TLS_CLIENT_CA", value_name = "FILE")]
    pub tls_client_ca: Option<PathBuf>,
    /// TLS on the calls this process makes: the CA bundle (PEM) that servers' certificates
    /// are checked against (calls go over https).
    #[arg(long, env = "DYAD_TLS_CA", value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// The client certificate (PEM) presented to servers that require one; default: the
    /// --tls-cert pair. Needs --tls-ca and --tls-client-key.
    #[arg(long, env = "DYAD_TLS_CLIENT_CERT", value_name = "FILE")]
    pub tls_client_cert: Option<PathBuf>,
    /// The private key of --tls-client-cert (PEM), read from this file.
    #[arg(long, env = "DYAD_TLS_CLIENT_KEY", value_name = "FILE")]
    pub tls_client_key: Option<PathBuf>,
    /// The name servers' certificates are checked against (a DNS name they all carry);
    /// default: the IP address called. Needs --tls-ca.
    #[arg(long, env = "DYAD_TLS_SERVER_NAME", value_name = "NAME")]
    pub tls_server_name: Option<String>,
}

/// A certificate chain and its private key, read from their files and checked to match.
#[derive(Clone)]
pub struct Pair {
    cert_file: PathBuf,
    cert_pem: Vec<u8>,
    key_pem: Vec<u8>,
}

impl std::fmt::Debug for Pair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the key: only where the certificate came from.
        f.debug_struct("Pair")
            .field("cert_file", &self.cert_file)
            .finish_non_exhaustive()
    }
}

impl Pair {
    /// The chain (in order) and key of this pair.
    fn parsed(&self) -> anyhow::Result<(Vec<CertificateDer<'static>>, PrivateKeyDer<'static>)> {
        Ok((
            parse_certs("certificate", &self.cert_file, &self.cert_pem)?,
            parse_key(&self.key_pem)
                .ok_or_else(|| anyhow::anyhow!("no private key in the key file"))?,
        ))
    }

    fn identity(&self) -> Identity {
        Identity::from_pem(&self.cert_pem, &self.key_pem)
    }
}

/// What a TLS server serves with: its pair and, for mutual TLS, the CA of its clients.
#[derive(Clone)]
pub struct ServerTls {
    pair: Pair,
    client_ca: Option<(PathBuf, Vec<u8>)>,
}

impl std::fmt::Debug for ServerTls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServerTls")
            .field("cert_file", &self.pair.cert_file)
            .field("client_ca", &self.client_ca.as_ref().map(|(p, _)| p))
            .finish()
    }
}

impl ServerTls {
    /// Whether clients must present a certificate (mutual TLS).
    pub fn mutual(&self) -> bool {
        self.client_ca.is_some()
    }

    /// tonic's configuration of a gRPC listener: this pair, the client CA when mutual (a
    /// client certificate is then required, not optional), and the handshake bound.
    pub fn tonic_config(&self) -> ServerTlsConfig {
        let mut c = ServerTlsConfig::new()
            .identity(self.pair.identity())
            .timeout(HANDSHAKE_TIMEOUT);
        if let Some((_, ca)) = &self.client_ca {
            c = c.client_ca_root(Certificate::from_pem(ca));
        }
        c
    }

    /// An acceptor for an HTTP/1.1 listener over TLS with this pair (no client certificate
    /// asked: the HTTP API and page are for browsers, and tokens guard them).
    pub fn http_acceptor(&self) -> anyhow::Result<TlsAcceptor> {
        let (chain, key) = self.pair.parsed()?;
        let mut config = rustls::ServerConfig::builder_with_provider(provider())
            .with_safe_default_protocol_versions()?
            .with_no_client_auth()
            .with_single_cert(chain, key)
            .map_err(|e| anyhow::anyhow!("--tls-cert {}: {e}", self.pair.cert_file.display()))?;
        config.alpn_protocols = vec![b"http/1.1".to_vec()];
        Ok(TlsAcceptor::from(Arc::new(config)))
    }
}

/// What a TLS client calls with: the CA bundle servers are checked against, the pair it
/// presents when asked, and the server name to check, if not the address's IP.
#[derive(Clone)]
pub struct ClientTls {
    ca_file: PathBuf,
    ca_pem: Vec<u8>,
    identity: Option<Pair>,
    server_name: Option<String>,
}

impl std::fmt::Debug for ClientTls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClientTls")
            .field("ca_file", &self.ca_file)
            .field("identity", &self.identity)
            .field("server_name", &self.server_name)
            .finish()
    }
}

impl ClientTls {
    /// tonic's configuration of a channel: the CA, the client pair and the server name.
    pub fn tonic_config(&self) -> ClientTlsConfig {
        let mut c = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(&self.ca_pem));
        if let Some(p) = &self.identity {
            c = c.identity(p.identity());
        }
        if let Some(n) = &self.server_name {
            c = c.domain_name(n.clone());
        }
        c
    }

    /// Whether this client presents a certificate when asked.
    pub fn has_identity(&self) -> bool {
        self.identity.is_some()
    }

    /// The endpoint of the server at `addr` over https with this configuration.
    pub fn endpoint(&self, addr: SocketAddr) -> Result<Endpoint, tonic::transport::Error> {
        Endpoint::from_shared(format!("https://{addr}"))?.tls_config(self.tonic_config())
    }
}

/// The TLS configuration of one process, loaded from [`TlsArgs`]: `None` parts are off.
#[derive(Debug, Clone, Default)]
pub struct Tls {
    pub server: Option<Arc<ServerTls>>,
    pub client: Option<Arc<ClientTls>>,
}

/// `--flag (ENV)`, as errors name a setting.
fn setting(flag: &str) -> String {
    let env = format!("DYAD_{}", flag.trim_start_matches('-').replace('-', "_")).to_uppercase();
    format!("{flag} ({env})")
}

fn read(flag: &str, path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path)
        .map_err(|e| anyhow::anyhow!("{} {}: cannot read: {e}", setting(flag), path.display()))
}

fn parse_certs(
    what: &str,
    path: &Path,
    pem: &[u8],
) -> anyhow::Result<Vec<CertificateDer<'static>>> {
    let certs = CertificateDer::pem_slice_iter(pem)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow::anyhow!("{}: not a PEM {what} file: {e}", path.display()))?;
    if certs.is_empty() {
        anyhow::bail!("{}: no PEM certificate in it", path.display());
    }
    Ok(certs)
}

/// The first private key in `pem`; `None` when there is none or it is not PEM (the error
/// never quotes the file: it is a secret).
fn parse_key(pem: &[u8]) -> Option<PrivateKeyDer<'static>> {
    PrivateKeyDer::from_pem_slice(pem).ok()
}

/// rustls's ring provider, the one tonic's `tls-ring` uses (aws-lc, rustls's default, needs
/// cmake to build). Deprecated in rustls 0.23.48 for its lack of post-quantum key exchange,
/// which only aws-lc provides.
#[allow(deprecated)]
fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// Reads a certificate chain and its key, refusing a file that is missing or not PEM, a key
/// file without a key, and a key that does not belong to the chain's first certificate.
fn load_pair(cert_flag: &str, cert: &Path, key_flag: &str, key: &Path) -> anyhow::Result<Pair> {
    let cert_pem = read(cert_flag, cert)?;
    let key_pem = read(key_flag, key)?;
    let chain = parse_certs("certificate", cert, &cert_pem)
        .map_err(|e| anyhow::anyhow!("{}: {e}", setting(cert_flag)))?;
    let der = parse_key(&key_pem).ok_or_else(|| {
        anyhow::anyhow!(
            "{} {}: no PEM private key in it",
            setting(key_flag),
            key.display()
        )
    })?;
    rustls::sign::CertifiedKey::from_der(chain, der, &provider()).map_err(|e| {
        anyhow::anyhow!(
            "{} {} does not go with {} {}: {e}",
            setting(key_flag),
            key.display(),
            setting(cert_flag),
            cert.display()
        )
    })?;
    Ok(Pair {
        cert_file: cert.to_path_buf(),
        cert_pem,
        key_pem,
    })
}

/// A CA bundle: at least one PEM certificate, each a valid trust anchor.
fn load_ca(flag: &str, path: &Path) -> anyhow::Result<Vec<u8>> {
    let pem = read(flag, path)?;
    let certs = parse_certs("CA certificate", path, &pem)
        .map_err(|e| anyhow::anyhow!("{}: {e}", setting(flag)))?;
    let mut roots = rustls::RootCertStore::empty();
    for c in certs {
        roots.add(c).map_err(|e| {
            anyhow::anyhow!(
                "{} {}: not a CA certificate: {e}",
                setting(flag),
                path.display()
            )
        })?;
    }
    Ok(pem)
}

/// Both or neither of a pair of settings.
fn both<'a>(
    a_flag: &str,
    a: Option<&'a PathBuf>,
    b_flag: &str,
    b: Option<&'a PathBuf>,
) -> anyhow::Result<Option<(&'a Path, &'a Path)>> {
    match (a, b) {
        (Some(a), Some(b)) => Ok(Some((a, b))),
        (None, None) => Ok(None),
        (Some(_), None) => anyhow::bail!(
            "{} is given without {} (both or neither)",
            setting(a_flag),
            setting(b_flag)
        ),
        (None, Some(_)) => anyhow::bail!(
            "{} is given without {} (both or neither)",
            setting(b_flag),
            setting(a_flag)
        ),
    }
}

impl TlsArgs {
    /// Whether any TLS setting is given.
    pub fn any(&self) -> bool {
        *self != TlsArgs::default()
    }

    /// Reads and checks every file named; refuses settings that do not make sense together
    /// (one of a pair without the other, mutual TLS without a server certificate, a client
    /// certificate or server name without a CA to check servers against).
    pub fn load(&self) -> anyhow::Result<Tls> {
        let server_pair = both(
            "--tls-cert",
            self.tls_cert.as_ref(),
            "--tls-key",
            self.tls_key.as_ref(),
        )?
        .map(|(c, k)| load_pair("--tls-cert", c, "--tls-key", k))
        .transpose()?;
        let client_pair = both(
            "--tls-client-cert",
            self.tls_client_cert.as_ref(),
            "--tls-client-key",
            self.tls_client_key.as_ref(),
        )?
        .map(|(c, k)| load_pair("--tls-client-cert", c, "--tls-client-key", k))
        .transpose()?;
        let server = match (&server_pair, &self.tls_client_ca) {
            (None, Some(_)) => anyhow::bail!(
                "{} needs {} and {}: mutual TLS is on top of TLS",
                setting("--tls-client-ca"),
                setting("--tls-cert"),
                setting("--tls-key")
            ),
            (None, None) => None,
            (Some(pair), ca) => Some(Arc::new(ServerTls {
                pair: pair.clone(),
                client_ca: ca
                    .as_ref()
                    .map(|p| Ok::<_, anyhow::Error>((p.clone(), load_ca("--tls-client-ca", p)?)))
                    .transpose()?,
            })),
        };
        let client = match &self.tls_ca {
            None => {
                if client_pair.is_some() {
                    anyhow::bail!(
                        "{} needs {}: a client certificate is for TLS calls",
                        setting("--tls-client-cert"),
                        setting("--tls-ca")
                    );
                }
                if self.tls_server_name.is_some() {
                    anyhow::bail!(
                        "{} needs {}",
                        setting("--tls-server-name"),
                        setting("--tls-ca")
                    );
                }
                None
            }
            Some(ca) => {
                if let Some(n) = &self.tls_server_name {
                    ServerName::try_from(n.as_str()).map_err(|e| {
                        anyhow::anyhow!("{} {n:?}: {e}", setting("--tls-server-name"))
                    })?;
                }
                let c = ClientTls {
                    ca_file: ca.clone(),
                    ca_pem: load_ca("--tls-ca", ca)?,
                    identity: client_pair.or(server_pair),
                    server_name: self.tls_server_name.clone(),
                };
                // What tonic checks when a channel is built, checked once here, so that
                // building one later cannot fail.
                Endpoint::from_static("https://127.0.0.1:1")
                    .tls_config(c.tonic_config())
                    .map_err(|e| {
                        anyhow::anyhow!("{} {}: {e}", setting("--tls-ca"), ca.display())
                    })?;
                Some(Arc::new(c))
            }
        };
        Ok(Tls { server, client })
    }
}

static CLIENT: RwLock<Option<Arc<ClientTls>>> = RwLock::new(None);

/// Sets the TLS configuration of every channel this process opens from now on (`None`:
/// plaintext). Call once at start-up, before any channel is built.
pub fn install_client(tls: Option<Arc<ClientTls>>) {
    let mut c = CLIENT
        .write()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    *c = tls;
}

/// The process's client TLS configuration ([`install_client`]), if any.
pub fn client() -> Option<Arc<ClientTls>> {
    CLIENT
        .read()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .clone()
}

/// The TLS connections of a TCP listener, each handshake in a task of its own (bounded by
/// [`HANDSHAKE_TIMEOUT`], at most [`MAX_HANDSHAKES`] at once), so that a slow or failing
/// handshake holds no other connection back. Failed handshakes are dropped (logged at debug
/// level: a plaintext client, say). The accepting task ends when this is dropped.
pub struct TlsIncoming {
    rx: tokio::sync::mpsc::Receiver<(TlsStream, SocketAddr)>,
    local: SocketAddr,
    task: tokio::task::JoinHandle<()>,
}

impl TlsIncoming {
    /// Accepts on `listener` with `acceptor`.
    pub fn new(listener: TcpListener, acceptor: TlsAcceptor) -> std::io::Result<Self> {
        let local = listener.local_addr()?;
        let (tx, rx) = tokio::sync::mpsc::channel(MAX_HANDSHAKES);
        let slots = Arc::new(tokio::sync::Semaphore::new(MAX_HANDSHAKES));
        let task = tokio::spawn(async move {
            loop {
                let Ok(slot) = slots.clone().acquire_owned().await else {
                    return;
                };
                let (tcp, peer) = match listener.accept().await {
                    Ok(c) => c,
                    Err(e) => {
                        // Out of descriptors, say: wait a little rather than spin.
                        tracing::debug!(error = %e, "accept failed");
                        tokio::time::sleep(Duration::from_millis(20)).await;
                        continue;
                    }
                };
                if tx.is_closed() {
                    return;
                }
                let _ = tcp.set_nodelay(true);
                let (acceptor, tx) = (acceptor.clone(), tx.clone());
                tokio::spawn(async move {
                    let _slot = slot;
                    match tokio::time::timeout(HANDSHAKE_TIMEOUT, acceptor.accept(tcp)).await {
                        Ok(Ok(tls)) => {
                            let _ = tx.send((tls, peer)).await;
                        }
                        Ok(Err(e)) => tracing::debug!(error = %e, "TLS handshake failed"),
                        Err(_) => tracing::debug!("TLS handshake timed out"),
                    }
                });
            }
        });
        Ok(TlsIncoming { rx, local, task })
    }

    /// The next connection whose handshake completed (pending forever once the listener
    /// has stopped).
    pub async fn accept(&mut self) -> (TlsStream, SocketAddr) {
        match self.rx.recv().await {
            Some(c) => c,
            None => std::future::pending().await,
        }
    }

    /// The listener's address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }
}

impl Drop for TlsIncoming {
    fn drop(&mut self) {
        self.task.abort();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> TlsArgs {
        TlsArgs::default()
    }

    #[test]
    fn nothing_configured_is_plaintext() {
        let t = args().load().unwrap();
        assert!(t.server.is_none() && t.client.is_none());
        assert!(!args().any());
    }

    #[test]
    fn one_of_a_pair_is_refused_naming_both() {
        let a = TlsArgs {
            tls_cert: Some("c.pem".into()),
            ..args()
        };
        let e = a.load().unwrap_err().to_string();
        assert!(
            e.contains("--tls-cert (DYAD_TLS_CERT) is given without --tls-key (DYAD_TLS_KEY)"),
            "{e}"
        );
        let a = TlsArgs {
            tls_key: Some("k.pem".into()),
            ..args()
        };
        let e = a.load().unwrap_err().to_string();
        assert!(
            e.contains("--tls-key (DYAD_TLS_KEY) is given without --tls-cert"),
            "{e}"
        );
        let a = TlsArgs {
            tls_ca: Some("ca.pem".into()),
            tls_client_key: Some("k.pem".into()),
            ..args()
        };
        let e = a.load().unwrap_err().to_string();
        assert!(e.contains("--tls-client-key"), "{e}");
        assert!(e.contains("without --tls-client-cert"), "{e}");
    }

    #[test]
    fn settings_that_need_another_are_refused() {
        let e = TlsArgs {
            tls_client_ca: Some("ca.pem".into()),
            ..args()
        }
        .load()
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("--tls-client-ca") && e.contains("--tls-cert"),
            "{e}"
        );
        let e = TlsArgs {
            tls_server_name: Some("dyad.internal".into()),
            ..args()
        }
        .load()
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("--tls-server-name") && e.contains("--tls-ca"),
            "{e}"
        );
    }

    #[test]
    fn a_missing_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.pem");
        let e = TlsArgs {
            tls_ca: Some(missing.clone()),
            ..args()
        }
        .load()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--tls-ca (DYAD_TLS_CA)"), "{e}");
        assert!(e.contains(&missing.display().to_string()), "{e}");
        assert!(e.contains("cannot read"), "{e}");
    }

    #[test]
    fn a_file_without_pem_is_refused_without_quoting_it() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("key.pem");
        std::fs::write(&f, "secret-looking words, not PEM").unwrap();
        for a in [
            TlsArgs {
                tls_cert: Some(f.clone()),
                tls_key: Some(f.clone()),
                ..args()
            },
            TlsArgs {
                tls_ca: Some(f.clone()),
                ..args()
            },
        ] {
            let e = a.load().unwrap_err().to_string();
            assert!(e.contains("no PEM certificate"), "{e}");
            assert!(!e.contains("secret-looking"), "{e}");
        }
    }

    #[test]
    fn setting_names_flag_and_variable() {
        assert_eq!(
            setting("--tls-client-cert"),
            "--tls-client-cert (DYAD_TLS_CLIENT_CERT)"
        );
    }
}
