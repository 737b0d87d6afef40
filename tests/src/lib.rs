//! `dyad-tests`: a harness that starts every Dyad service on 127.0.0.1:0, in this process,
//! each on its own port and speaking real gRPC, over a real SQLite file in a temporary
//! directory. Nothing of ours is mocked.
//!
//! With `DYAD_TEST_PG_URL` set (`scripts/pg-test.sh cargo test -p dyad-tests`), records, the
//! task library and gait run on PostgreSQL instead: every harness creates fresh databases on
//! that server, one per store (`CREATE DATABASE t_<pid>_<n>` over an admin connection), and
//! drops them when stopped or dropped, so tests stay independent.
//!
//! With TLS ([`Harness::start_tls`], certificates from [`pki::TestPki`]), every listener serves
//! TLS, the services call each other over https, and the harness's clients trust the test CA.

use dyad_cli::platform::{self, Platform};
use dyad_kit::auth::{Caller, Role};
use dyad_proto::{assessment, clinic, device, records};
use tonic::transport::Channel;

pub use dyad_cli::platform::SERVICES;

/// What the kill tests share: in-process services, killable child processes, polling.
pub mod kill;

/// A running platform and clients for it.
pub struct Harness {
    pub platform: Platform,
    /// Holds the records database; removed when the harness is dropped.
    pub dir: tempfile::TempDir,
    /// The harness's own PostgreSQL database, when records run there; dropped with it.
    pub pg: Option<PgDatabase>,
    /// The task library's and gait's databases beside it (same server); dropped with it.
    pub pg_stores: Vec<PgDatabase>,
}

/// The server that `DYAD_TEST_PG_URL` names, when set and not empty.
pub const PG_URL_VAR: &str = "DYAD_TEST_PG_URL";

/// The PostgreSQL server URL of this run, if the suite runs on PostgreSQL.
pub fn pg_server() -> Option<String> {
    std::env::var(PG_URL_VAR).ok().filter(|u| !u.is_empty())
}

/// A database of its own on the test server, dropped (with `WITH (FORCE)`, since pooled
/// connections may still be open) by [`PgDatabase::drop_now`] or, failing that, on drop.
pub struct PgDatabase {
    server: String,
    name: String,
    /// The database's URL.
    pub url: String,
    dropped: bool,
}

/// `url` with its database replaced by `db` (any `?options` kept).
fn with_database(url: &str, db: &str) -> anyhow::Result<String> {
    let (base, query) = url
        .split_once('?')
        .map_or((url, None), |(b, q)| (b, Some(q)));
    let (scheme, rest) = base
        .split_once("://")
        .ok_or_else(|| anyhow::anyhow!("{PG_URL_VAR} is not a URL"))?;
    let authority = rest.split('/').next().unwrap_or_default();
    Ok(match query {
        Some(q) => format!("{scheme}://{authority}/{db}?{q}"),
        None => format!("{scheme}://{authority}/{db}"),
    })
}

/// A fresh database on the PostgreSQL server `DYAD_TEST_PG_URL` names, or `None` when it
/// is unset (the harness then runs records on SQLite).
pub async fn pg_database() -> anyhow::Result<Option<PgDatabase>> {
    Ok(match pg_server() {
        Some(server) => Some(PgDatabase::create(&server).await?),
        None => None,
    })
}

impl PgDatabase {
    /// Creates a fresh, empty database on `server`.
    pub async fn create(server: &str) -> anyhow::Result<PgDatabase> {
        use sqlx::Connection as _;
        static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let name = format!(
            "t_{}_{}_{}",
            std::process::id(),
            NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            rand_suffix()
        );
        let mut admin = sqlx::PgConnection::connect(server)
            .await
            .map_err(|e| anyhow::anyhow!("connect to the test PostgreSQL server: {e}"))?;
        sqlx::query(&format!("CREATE DATABASE {name}"))
            .execute(&mut admin)
            .await
            .map_err(|e| anyhow::anyhow!("create test database {name}: {e}"))?;
        admin.close().await.ok();
        Ok(PgDatabase {
            url: with_database(server, &name)?,
            server: server.to_string(),
            name,
            dropped: false,
        })
    }

    /// Drops the database.
    pub async fn drop_now(mut self) -> anyhow::Result<()> {
        self.dropped = true;
        drop_database(&self.server, &self.name).await
    }
}

/// Some bits of the clock, so names differ between runs on one server as well.
fn rand_suffix() -> u32 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos() % 1_000_000)
}

async fn drop_database(server: &str, name: &str) -> anyhow::Result<()> {
    use sqlx::Connection as _;
    let mut admin = sqlx::PgConnection::connect(server).await?;
    sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
        .execute(&mut admin)
        .await?;
    admin.close().await.ok();
    Ok(())
}

impl Drop for PgDatabase {
    fn drop(&mut self) {
        if self.dropped {
            return;
        }
        // Dropped without drop_now (a failed test): drop it from a thread of its own, since
        // this may run inside the test's runtime.
        let (server, name) = (self.server.clone(), self.name.clone());
        let _ = std::thread::spawn(move || {
            if let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                let _ = rt.block_on(drop_database(&server, &name));
            }
        })
        .join();
    }
}

/// A clinician, the role that runs sessions.
/// A protocol of one visit with `4 * per_set` ball-in-bowl trials of one arm (30 s each, the
/// four resonances, the ball moving, haptics on), named `name`, with an optional title.
pub fn ball_in_bowl_block(name: &str, title: Option<&str>, per_set: u32) -> String {
    let title = title
        .map(|t| format!("title = \"{t}\"\n"))
        .unwrap_or_default();
    format!(
        r#"name = "{name}"
{title}window_hz = 0.4
[[visit]]
max_minutes = 30
arms = "one-random"
[[visit.step]]
kind = "trials"
task = "ball-in-bowl"
duration_s = 30
resonances_hz = [0.5, 1.0, 1.5, 2.5]
sets = 1
per_set = {per_set}
conditions = [ {{ ball = "moving", haptics = true }} ]
"#
    )
}

pub fn clinician() -> Caller {
    Caller {
        actor: "test-clinician".into(),
        role: Role::Clinician,
    }
}

/// An admin, the role that reads the audit log.
pub fn admin() -> Caller {
    Caller {
        actor: "test-admin".into(),
        role: Role::Admin,
    }
}

impl Harness {
    /// Starts every service on 127.0.0.1:0.
    pub async fn start() -> anyhow::Result<Harness> {
        Harness::start_with(|_| {}).await
    }

    /// Starts every service on 127.0.0.1:0 with the configuration `f` adjusts (records on
    /// the run's PostgreSQL server when `DYAD_TEST_PG_URL` is set, as for [`Harness::start`]).
    pub async fn start_with(f: impl FnOnce(&mut platform::Config)) -> anyhow::Result<Harness> {
        dyad_kit::telemetry::init();
        let dir = tempfile::tempdir()?;
        let mut cfg = platform::Config::loopback(dir.path());
        let (pg, pg_stores) = match pg_server() {
            Some(server) => {
                let records = PgDatabase::create(&server).await?;
                let tasks = PgDatabase::create(&server).await?;
                let gait = PgDatabase::create(&server).await?;
                cfg.tasks_database_url = Some(tasks.url.clone());
                cfg.gait_database_url = Some(gait.url.clone());
                (Some(records), vec![tasks, gait])
            }
            None => (None, Vec::new()),
        };
        cfg.records_database_url = pg.as_ref().map(|d| d.url.clone());
        f(&mut cfg);
        let platform = platform::start(cfg).await?;
        Ok(Harness {
            platform,
            dir,
            pg,
            pg_stores,
        })
    }

    /// Whether records run on PostgreSQL.
    pub fn on_postgres(&self) -> bool {
        self.pg.is_some()
    }

    /// Starts every service with TLS on every listener and every call between them, from
    /// `pki`'s certificates; with `mutual`, every gRPC listener also requires a client
    /// certificate from the test CA (the harness's clients present one). `f` adjusts the
    /// configuration further, as for [`Harness::start_with`].
    ///
    /// The services' channels take the process's client TLS configuration (see
    /// [`dyad_kit::tls`]): TLS and plaintext harnesses do not run side by side in one test
    /// binary.
    pub async fn start_tls(
        pki: &pki::TestPki,
        mutual: bool,
        f: impl FnOnce(&mut platform::Config),
    ) -> anyhow::Result<Harness> {
        let tls = pki.platform_args(mutual);
        Harness::start_with(move |cfg| {
            cfg.limits.tls = tls;
            f(cfg);
        })
        .await
    }

    /// A channel to `service`, connected now: https trusting the platform's CA (and with its
    /// client certificate) when it serves TLS.
    pub async fn channel(&self, service: &str) -> anyhow::Result<Channel> {
        match self.platform.tls.client.as_deref() {
            None => Ok(Channel::from_shared(self.platform.url(service))?
                .connect()
                .await?),
            Some(tls) => Ok(tls.endpoint(self.platform.addr(service))?.connect().await?),
        }
    }

    pub async fn clinic(&self) -> anyhow::Result<clinic::v1::clinic_client::ClinicClient<Channel>> {
        Ok(clinic::v1::clinic_client::ClinicClient::new(
            self.channel("gateway").await?,
        ))
    }

    pub async fn records(
        &self,
    ) -> anyhow::Result<records::v1::records_client::RecordsClient<Channel>> {
        Ok(
            records::v1::records_client::RecordsClient::new(self.channel("records").await?)
                .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES),
        )
    }

    pub async fn assessment(
        &self,
    ) -> anyhow::Result<assessment::v1::assessment_client::AssessmentClient<Channel>> {
        Ok(assessment::v1::assessment_client::AssessmentClient::new(
            self.channel("assessment").await?,
        ))
    }

    pub async fn device(
        &self,
    ) -> anyhow::Result<device::v1::device_simulator_client::DeviceSimulatorClient<Channel>> {
        Ok(
            device::v1::device_simulator_client::DeviceSimulatorClient::new(
                self.channel("device-sim").await?,
            ),
        )
    }

    /// Stops every service and reports the first failure.
    pub async fn stop(self) -> anyhow::Result<()> {
        let r = self.platform.stop().await;
        if let Some(db) = self.pg {
            db.drop_now().await?;
        }
        for db in self.pg_stores {
            db.drop_now().await?;
        }
        r
    }
}

/// A test public key infrastructure made at test time with rcgen: a CA, a certificate for
/// the services signed by it, and a second CA with a certificate of its own (what a client or
/// server the platform must not trust holds), as PEM files in a temporary directory.
pub mod pki {
    use std::path::PathBuf;

    use dyad_kit::tls::TlsArgs;
    use rcgen::{
        BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose,
        IsCa, KeyPair, KeyUsagePurpose,
    };

    /// DER as PEM with `label` (64 base64 characters a line).
    fn pem(label: &str, der: &[u8]) -> String {
        use base64::Engine as _;
        let b64 = base64::engine::general_purpose::STANDARD.encode(der);
        let mut out = format!("-----BEGIN {label}-----\n");
        for line in b64.as_bytes().chunks(64) {
            out.push_str(&String::from_utf8_lossy(line));
            out.push('\n');
        }
        out.push_str(&format!("-----END {label}-----\n"));
        out
    }

    /// The names every test certificate carries (besides 127.0.0.1 and ::1).
    pub const SERVER_NAME: &str = "dyad.test";

    /// A certificate and its key, as files.
    #[derive(Debug, Clone)]
    pub struct Files {
        pub cert: PathBuf,
        pub key: PathBuf,
    }

    /// Two CAs and a certificate from each, in `dir`.
    pub struct TestPki {
        pub dir: tempfile::TempDir,
        /// The platform's CA.
        pub ca: PathBuf,
        /// The services' certificate (server and client use), signed by `ca`.
        pub service: Files,
        /// Another CA, trusted by nothing of the platform's.
        pub other_ca: PathBuf,
        /// A certificate signed by `other_ca` (server and client use).
        pub other: Files,
    }

    fn ca(name: &str) -> anyhow::Result<CertifiedIssuer<'static, KeyPair>> {
        let mut p = CertificateParams::new(Vec::<String>::new())?;
        p.distinguished_name.push(DnType::CommonName, name);
        p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        p.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::CrlSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        Ok(CertifiedIssuer::self_signed(p, KeyPair::generate()?)?)
    }

    fn leaf(
        issuer: &CertifiedIssuer<'static, KeyPair>,
        name: &str,
    ) -> anyhow::Result<(String, String)> {
        let mut p = CertificateParams::new(vec![
            "127.0.0.1".to_string(),
            "::1".to_string(),
            "localhost".to_string(),
            SERVER_NAME.to_string(),
        ])?;
        p.distinguished_name.push(DnType::CommonName, name);
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        let key = KeyPair::generate()?;
        let cert = p.signed_by(&key, issuer)?;
        Ok((
            pem("CERTIFICATE", cert.der()),
            pem("PRIVATE KEY", &key.serialize_der()),
        ))
    }

    impl TestPki {
        /// Makes both CAs and their certificates.
        pub fn generate() -> anyhow::Result<TestPki> {
            let dir = tempfile::tempdir()?;
            let write = |name: &str, pem: &str| -> anyhow::Result<PathBuf> {
                let p = dir.path().join(name);
                std::fs::write(&p, pem)?;
                Ok(p)
            };
            let ca1 = ca("Dyad test CA")?;
            let ca2 = ca("Another CA")?;
            let (c1, k1) = leaf(&ca1, "dyad services")?;
            let (c2, k2) = leaf(&ca2, "someone else")?;
            Ok(TestPki {
                ca: write("ca.pem", &pem("CERTIFICATE", ca1.der()))?,
                service: Files {
                    cert: write("service.pem", &c1)?,
                    key: write("service.key", &k1)?,
                },
                other_ca: write("other-ca.pem", &pem("CERTIFICATE", ca2.der()))?,
                other: Files {
                    cert: write("other.pem", &c2)?,
                    key: write("other.key", &k2)?,
                },
                dir,
            })
        }

        /// What the platform runs with: the service pair served and presented, the CA
        /// trusted; with `mutual`, client certificates from the CA required.
        pub fn platform_args(&self, mutual: bool) -> TlsArgs {
            TlsArgs {
                tls_cert: Some(self.service.cert.clone()),
                tls_key: Some(self.service.key.clone()),
                tls_client_ca: mutual.then(|| self.ca.clone()),
                tls_ca: Some(self.ca.clone()),
                ..TlsArgs::default()
            }
        }

        /// A client trusting `ca`, presenting `cert` when given.
        pub fn client_args(&self, ca: &std::path::Path, cert: Option<&Files>) -> TlsArgs {
            TlsArgs {
                tls_ca: Some(ca.to_path_buf()),
                tls_client_cert: cert.map(|f| f.cert.clone()),
                tls_client_key: cert.map(|f| f.key.clone()),
                ..TlsArgs::default()
            }
        }
    }
}
