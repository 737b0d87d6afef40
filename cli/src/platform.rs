//! The whole platform in one process: every service on its own loopback port, speaking real
//! gRPC to each other. Used by `dyad up`, `dyad demo` and the end-to-end tests.

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;

use dyad_kit::server::Limits;
use tokio::sync::watch;
use tokio::task::JoinHandle;

use dyad_gateway::clinic::Downstream;
use std::future::Future;
use tokio::net::TcpListener;

/// The services of the platform, in port order: with a base port P (default 50051 for
/// `dyad serve`), service i listens on P + i. This is the one dispatch table: `dyad serve`,
/// `dyad up`, the demo and the end-to-end tests all start services through [`Service::serve`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Service {
    Gateway,
    DeviceSim,
    Records,
    Assessment,
    CommsTrainer,
    TaskLibrary,
    Gait,
}

impl Service {
    /// Every service, in port order.
    pub const ALL: [Service; 7] = [
        Service::Gateway,
        Service::DeviceSim,
        Service::Records,
        Service::Assessment,
        Service::CommsTrainer,
        Service::TaskLibrary,
        Service::Gait,
    ];

    /// The name `dyad serve` takes and `dyad up` prints.
    pub const fn name(self) -> &'static str {
        match self {
            Service::Gateway => "gateway",
            Service::DeviceSim => "device-sim",
            Service::Records => "records",
            Service::Assessment => "assessment",
            Service::CommsTrainer => "comms-trainer",
            Service::TaskLibrary => "task-library",
            Service::Gait => "gait",
        }
    }

    /// The service called `name`.
    pub fn from_name(name: &str) -> Option<Service> {
        Service::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The conventional port: 50051 + the service's place in [`Service::ALL`].
    pub const fn default_port(self) -> u16 {
        50051 + self as u16
    }

    /// Serves this service on `listener` until `shutdown` resolves. Services that keep data
    /// keep it in `ctx.data_dir` (created if missing); the gateway and assessment reach the
    /// services they call at `ctx.down`.
    pub async fn serve(
        self,
        listener: TcpListener,
        ctx: &Context,
        limits: &Limits,
        shutdown: impl Future<Output = ()> + Send,
    ) -> anyhow::Result<()> {
        self.serve_with_http(listener, None, ctx, limits, shutdown)
            .await
    }

    /// Like [`Service::serve`]; the gateway also serves the clinic HTTP API and web page on
    /// `http` when given (other services take none).
    pub async fn serve_with_http(
        self,
        listener: TcpListener,
        http: Option<TcpListener>,
        ctx: &Context,
        limits: &Limits,
        shutdown: impl Future<Output = ()> + Send,
    ) -> anyhow::Result<()> {
        if http.is_some() && self != Service::Gateway {
            anyhow::bail!("only the gateway serves HTTP (not {})", self.name());
        }
        let dir = ctx.data_dir.as_path();
        if matches!(
            self,
            Service::Records | Service::TaskLibrary | Service::Gait
        ) {
            std::fs::create_dir_all(dir)
                .map_err(|e| anyhow::anyhow!("cannot create data dir {}: {e}", dir.display()))?;
        }
        // A store on PostgreSQL waits for its server first (bounded): started together, as
        // compose's postgres profile starts them, the database may not accept connections
        // yet. The services then open (and migrate) it as usual.
        let url_file = ctx.records_database_url_file.as_deref();
        let store_url = match self {
            Service::TaskLibrary => Some((
                "task library",
                dyad_task_library::store::database_url(url_file, &dir.join("tasks.db"))?,
            )),
            Service::Gait => Some((
                "gait",
                dyad_gait::store::database_url(url_file, &dir.join("gait.db"))?,
            )),
            Service::CommsTrainer => Some((
                "comms trainer",
                dyad_comms_trainer::store::database_url(url_file, &dir.join("comms.db"))?,
            )),
            _ => None,
        };
        if let Some((what, url)) = &store_url {
            wait_for_database(what, url, database_wait()).await?;
            prepare_store(what, || async {
                match self {
                    Service::TaskLibrary => {
                        dyad_task_library::store::Store::connect(url)
                            .await?
                            .close()
                            .await
                    }
                    Service::Gait => dyad_gait::store::Store::connect(url).await?.close().await,
                    _ => {
                        dyad_comms_trainer::store::Store::connect(url)
                            .await?
                            .close()
                            .await
                    }
                }
                Ok(())
            })
            .await?;
        }
        match self {
            Service::DeviceSim => dyad_device_sim::serve(listener, limits, shutdown).await,
            Service::Records => {
                // SQLite in the data dir unless a URL file or DYAD_RECORDS_DATABASE_URL names
                // another database (PostgreSQL, issue 14).
                let url = match &ctx.records_database_url {
                    Some(url) => url.clone(),
                    None => dyad_records::database_url(
                        ctx.records_database_url_file.as_deref(),
                        &dir.join(RECORDS_DB),
                    )?,
                };
                wait_for_database("records", &url, database_wait()).await?;
                prepare_store("records", || async {
                    dyad_records::Store::connect(&url).await?.close().await;
                    Ok(())
                })
                .await?;
                dyad_records::serve_url(listener, &url, limits, shutdown).await
            }
            Service::Assessment => {
                let cfg = dyad_assessment::Config {
                    records_addr: Some(ctx.down.records),
                };
                dyad_assessment::serve(listener, &cfg, limits, shutdown).await
            }
            Service::CommsTrainer => {
                // The job store: SQLite in the data dir unless the URL file (the same
                // `--database-url-file` flag, naming the served service's database) or
                // DYAD_COMMS_DATABASE_URL names another (PostgreSQL, for workers on several
                // machines).
                let url_file = ctx.records_database_url_file.as_deref();
                dyad_comms_trainer::serve_url(listener, dir, url_file, limits, shutdown).await
            }
            Service::TaskLibrary => {
                // SQLite in the data dir unless the URL file or DYAD_TASKS_DATABASE_URL names
                // another database.
                let url_file = ctx.records_database_url_file.as_deref();
                dyad_task_library::serve_url(listener, dir, url_file, limits, shutdown).await
            }
            Service::Gait => {
                // SQLite in the data dir unless the URL file or DYAD_GAIT_DATABASE_URL names
                // another database.
                let url_file = ctx.records_database_url_file.as_deref();
                dyad_gait::serve_url(listener, dir, url_file, limits, shutdown).await
            }
            Service::Gateway => {
                // The gateway's own store of sessions (created with its directory if missing);
                // gRPC (clinic and reports) on `listener`, the clinic page and HTTP API on
                // `http`, over one clinic.
                let db = dir.join(dyad_gateway::clinic::store::DB_FILE);
                dyad_gateway::http::serve_gateway(listener, http, ctx.down, &db, limits, shutdown)
                    .await
            }
        }
    }
}

/// The environment variable bounding how long a store waits for its PostgreSQL server at
/// start-up, in seconds (default [`DEFAULT_DATABASE_WAIT`]; 0: try once).
pub const DATABASE_WAIT_VAR: &str = "DYAD_DATABASE_WAIT_S";

/// How long a store waits for its PostgreSQL server by default.
pub const DEFAULT_DATABASE_WAIT: std::time::Duration = std::time::Duration::from_secs(120);

fn database_wait() -> std::time::Duration {
    std::env::var(DATABASE_WAIT_VAR)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .map_or(DEFAULT_DATABASE_WAIT, std::time::Duration::from_secs)
}

/// Whether a failed first connection to PostgreSQL may succeed later: the server is not up
/// yet (refused, unreachable, its name not resolvable yet, a timeout) or says it is starting
/// or shutting down (SQLSTATE class 57) or is full (53300). A wrong password, a database
/// that does not exist or a bad URL fail at once.
fn may_come_up(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(_) | sqlx::Error::PoolTimedOut => true,
        sqlx::Error::Database(d) => d
            .code()
            .is_some_and(|c| c.starts_with("57") || c == "53300"),
        _ => false,
    }
}

/// Waits until the PostgreSQL server of `url` accepts a connection, trying again (0.5 s,
/// doubling to 5 s) while it may still come up, for at most `within`; a log line per try
/// names the store and the server (the URL without its password). Nothing to wait for on
/// SQLite.
pub async fn wait_for_database(
    what: &str,
    url: &str,
    within: std::time::Duration,
) -> anyhow::Result<()> {
    use sqlx::Connection as _;
    if !matches!(
        dyad_kit::db_url::parse(url, what)?,
        dyad_kit::db_url::Target::Postgres(_)
    ) {
        return Ok(());
    }
    let shown = dyad_kit::db_url::redacted(url);
    let until = std::time::Instant::now() + within;
    let mut pause = std::time::Duration::from_millis(500);
    let mut tries = 0u32;
    loop {
        tries += 1;
        let e = match sqlx::postgres::PgConnection::connect(url).await {
            Ok(c) => {
                let _ = c.close().await;
                if tries > 1 {
                    tracing::info!(store = what, server = %shown, tries, "database reachable");
                }
                return Ok(());
            }
            Err(e) => e,
        };
        let now = std::time::Instant::now();
        if !may_come_up(&e) || now + pause > until {
            anyhow::bail!(
                "cannot connect to the {what} database {shown} after {tries} tries \
                 (waited up to {} s, {DATABASE_WAIT_VAR}): {e}",
                within.as_secs()
            );
        }
        tracing::warn!(store = what, server = %shown, tries, error = %e, "waiting for the database");
        tokio::time::sleep(pause).await;
        pause = (pause * 2).min(std::time::Duration::from_secs(5));
    }
}

/// How many times a store is opened before its service gives up (see [`prepare_store`]).
pub const STORE_OPEN_TRIES: u32 = 5;

/// Opens (creating and migrating) a store once before its service serves it, trying again
/// up to [`STORE_OPEN_TRIES`] times (100 ms doubling): replicas that start together on one
/// new SQLite file race to create its tables, since SQLite migrations take no lock, and the
/// loser's migration fails (rolled back whole); its next try finds the tables made. The
/// service's own open then has nothing to migrate.
pub async fn prepare_store<F, Fut>(what: &str, mut open: F) -> anyhow::Result<()>
where
    F: FnMut() -> Fut,
    Fut: Future<Output = anyhow::Result<()>>,
{
    let mut pause = std::time::Duration::from_millis(100);
    let mut tries = 0;
    loop {
        tries += 1;
        match open().await {
            Ok(()) => return Ok(()),
            Err(e) if tries < STORE_OPEN_TRIES => {
                tracing::warn!(store = what, tries, error = %format!("{e:#}"), "cannot open the store yet; trying again");
                tokio::time::sleep(pause).await;
                pause *= 2;
            }
            Err(e) => return Err(e.context(format!("the {what} store, after {tries} tries"))),
        }
    }
}

impl clap::ValueEnum for Service {
    fn value_variants<'a>() -> &'a [Self] {
        &Service::ALL
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.name()))
    }
}

/// The names of every service, in port order (as [`Service::ALL`]).
pub const SERVICES: [&str; 7] = {
    let mut names = [""; 7];
    let mut i = 0;
    while i < names.len() {
        names[i] = Service::ALL[i].name();
        i += 1;
    }
    names
};

/// Key of the gateway's HTTP address (the clinic web page and HTTP JSON API) in
/// [`Platform::addrs`] and the addr file of `dyad up`.
pub const GATEWAY_HTTP: &str = "gateway_http";

/// The URL of the clinic web page served at `addr` (over plaintext).
pub fn page_url(addr: SocketAddr) -> String {
    page_url_tls(addr, false)
}

/// The URL of the clinic web page served at `addr`, over TLS when `https`.
pub fn page_url_tls(addr: SocketAddr, https: bool) -> String {
    let scheme = if https { "https" } else { "http" };
    format!("{scheme}://{addr}/")
}

/// The records database's file name inside the data directory.
pub const RECORDS_DB: &str = "records.db";

/// What a service needs beside its listener: where its data lives and where the services it
/// calls listen.
#[derive(Debug, Clone)]
pub struct Context {
    pub data_dir: PathBuf,
    pub down: Downstream,
    /// A file holding the served service's database URL (`dyad serve
    /// records|comms-trainer|task-library --database-url-file`); those three read it.
    pub records_database_url_file: Option<PathBuf>,
    /// Records only: the database URL itself (the in-process platform's
    /// [`Config::records_database_url`]); wins over the file.
    pub records_database_url: Option<String>,
}

/// How to start the platform.
#[derive(Debug, Clone)]
pub struct Config {
    /// Directory of the records database (`records.db`); created if missing.
    pub data_dir: PathBuf,
    /// Address to bind every service to; ports are chosen by the OS unless `base_port` is set.
    pub host: IpAddr,
    /// When non-zero, service i listens on `base_port + i` in the order of [`SERVICES`].
    pub base_port: u16,
    /// The gateway's HTTP API and page; by default on `host`, at `base_port + 7` (after the
    /// gRPC services) when `base_port` is set, else on a port the OS picks.
    pub http_addr: Option<SocketAddr>,
    /// Bounds, tokens, and TLS (`limits.tls`): every listener serves TLS with its
    /// certificate when one is given, and the calls between services go over https when a
    /// CA is (the process's client configuration, installed by [`start`]).
    pub limits: Limits,
    /// The records database: `postgres://...` or a SQLite path; `None` (the default) is
    /// SQLite at `data_dir/records.db`.
    pub records_database_url: Option<String>,
    /// How many assessment replicas to run (default 1, at most
    /// [`dyad_kit::client::MAX_REPLICAS`]); the gateway balances its scoring over them. With
    /// `base_port` set, replicas after the first take ports after the gateway's HTTP port.
    pub assessment_replicas: usize,
    /// How many device simulator replicas to run (default 1, at most
    /// [`dyad_kit::client::MAX_REPLICAS`]); the gateway balances trials over them. With
    /// `base_port` set, replicas after the first take ports after the assessment replicas'.
    pub device_replicas: usize,
    /// How many gait replicas to run (default 1), all on gait's one store; the gateway
    /// serves gait on its port, balanced over them. With `base_port` set, replicas after the
    /// first take ports after the device simulator replicas'.
    pub gait_replicas: usize,
    /// How many task library replicas to run (default 1), all on its one store; the gateway
    /// serves the task library on its port, balanced over them (ports after gait's).
    pub tasks_replicas: usize,
    /// The task library's database (`postgres://...` or a SQLite path); `None` (the
    /// default): `DYAD_TASKS_DATABASE_URL`, else SQLite in `data_dir`.
    pub tasks_database_url: Option<String>,
    /// Gait's database, as `tasks_database_url` (`DYAD_GAIT_DATABASE_URL`).
    pub gait_database_url: Option<String>,
}

impl Config {
    /// Every service on 127.0.0.1, trusting request metadata (in-process harnesses); the
    /// `dyad` command adds tokens with [`Config::with_tokens`].
    pub fn loopback(data_dir: impl Into<PathBuf>) -> Self {
        Config {
            data_dir: data_dir.into(),
            host: IpAddr::V4(Ipv4Addr::LOCALHOST),
            base_port: 0,
            http_addr: None,
            limits: Limits::default(),
            records_database_url: None,
            assessment_replicas: 1,
            device_replicas: 1,
            gait_replicas: 1,
            tasks_replicas: 1,
            tasks_database_url: None,
            gait_database_url: None,
        }
    }

    /// The same platform, requiring a bearer token from the data directory's store on
    /// every call.
    pub fn with_tokens(mut self) -> anyhow::Result<Self> {
        require_tokens(&mut self.limits, &self.data_dir)?;
        Ok(self)
    }
}

/// Makes servers built with `limits` require a token from `data_dir`'s store, and loads
/// (or creates) the service token the platform's own processes share through `data_dir`.
pub fn require_tokens(limits: &mut Limits, data_dir: &std::path::Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(data_dir)
        .map_err(|e| anyhow::anyhow!("cannot create data dir {}: {e}", data_dir.display()))?;
    dyad_kit::tokens::init_service_token(data_dir)?;
    limits.auth = dyad_kit::auth::Auth::tokens_limited(data_dir, limits.rate_per_token)?;
    Ok(())
}

/// File (in the data directory) of the admin token `dyad up` and `dyad demo` create for
/// local use.
pub const LOCAL_TOKEN_FILE: &str = "local-admin.token";

/// The local admin token of `data_dir`, created on first use; with the file that holds it.
pub fn local_token(
    data_dir: &std::path::Path,
) -> anyhow::Result<(PathBuf, dyad_kit::tokens::Secret)> {
    Ok(dyad_kit::tokens::local_token(
        data_dir,
        LOCAL_TOKEN_FILE,
        dyad_kit::auth::Role::Admin,
        "local-admin",
    )?)
}

/// A running platform. Dropping it without [`Platform::stop`] aborts the servers.
pub struct Platform {
    /// Address of each service, keyed by its [`SERVICES`] name, and the gateway's HTTP
    /// address (the clinic page) as [`GATEWAY_HTTP`].
    pub addrs: BTreeMap<&'static str, SocketAddr>,
    /// Path of the records database (SQLite; unused when `records_url` is PostgreSQL's).
    pub records_db: PathBuf,
    /// What records opened: `records_db`, or the configured database URL.
    pub records_url: String,
    /// Every assessment replica, the first being `addrs["assessment"]`.
    pub assessment_replicas: Vec<SocketAddr>,
    /// Every device simulator replica, the first being `addrs["device-sim"]`.
    pub device_replicas: Vec<SocketAddr>,
    /// Every gait replica, the first being `addrs["gait"]`.
    pub gait_replicas: Vec<SocketAddr>,
    /// Every task library replica, the first being `addrs["task-library"]`.
    pub tasks_replicas: Vec<SocketAddr>,
    /// The TLS the platform serves and calls with (both `None`: plaintext).
    pub tls: dyad_kit::tls::Tls,
    stop: watch::Sender<bool>,
    tasks: Vec<(&'static str, JoinHandle<anyhow::Result<()>>)>,
}

impl Platform {
    pub fn addr(&self, service: &str) -> SocketAddr {
        self.addrs[service]
    }

    /// `http://host:port` of a service, for clients (`https://` when the platform serves
    /// TLS).
    pub fn url(&self, service: &str) -> String {
        let scheme = if self.tls.server.is_some() {
            "https"
        } else {
            "http"
        };
        format!("{scheme}://{}", self.addr(service))
    }

    /// The URL of the clinic web page.
    pub fn page_url(&self) -> String {
        page_url_tls(self.addr(GATEWAY_HTTP), self.tls.server.is_some())
    }

    /// A channel to `service`, connected now, with the platform's client TLS (plaintext
    /// without); each request bounded by `request_timeout`.
    pub async fn channel(
        &self,
        service: &str,
        request_timeout: std::time::Duration,
    ) -> anyhow::Result<tonic::transport::Channel> {
        Ok(dyad_kit::client::connect(
            self.addr(service),
            request_timeout,
            self.tls.client.as_deref(),
        )
        .await?)
    }

    /// Stops every service gracefully and reports the first failure.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        let _ = self.stop.send(true);
        let mut first = Ok(());
        for (name, t) in self.tasks.drain(..) {
            let r = match t.await {
                Ok(r) => r,
                Err(e) => Err(anyhow::anyhow!("{name} panicked: {e}")),
            };
            if let (Err(e), true) = (r, first.is_ok()) {
                first = Err(e.context(format!("service {name} failed")));
            }
        }
        first
    }

    /// Resolves when any service stops on its own (a failure), with its error.
    pub async fn wait_any(&mut self) -> anyhow::Result<()> {
        let (i, r) = {
            let futs = self.tasks.iter_mut().map(|(_, t)| t);
            let (r, i, _) = futures_util::future::select_all(futs).await;
            (i, r)
        };
        let (name, _) = self.tasks.remove(i);
        match r {
            Ok(Ok(())) => Err(anyhow::anyhow!("service {name} stopped")),
            Ok(Err(e)) => Err(e.context(format!("service {name} failed"))),
            Err(e) => Err(anyhow::anyhow!("service {name} panicked: {e}")),
        }
    }
}

impl Drop for Platform {
    fn drop(&mut self) {
        for (_, t) in &self.tasks {
            t.abort();
        }
    }
}

/// Binds the listeners of `service`'s replicas after the first (at `first`): `n` in all, from
/// 1 to [`dyad_kit::client::MAX_REPLICAS`]; with a base port, replica i + 1 listens on
/// `base_port + offset + i`. Returns every replica's address and the new listeners.
async fn bind_replicas(
    cfg: &Config,
    service: Service,
    first: SocketAddr,
    n: usize,
    offset: u16,
) -> anyhow::Result<(Vec<SocketAddr>, Vec<(Service, TcpListener)>)> {
    if n == 0 || n > dyad_kit::client::MAX_REPLICAS {
        anyhow::bail!(
            "{} replicas: {n} (from 1 to {})",
            service.name(),
            dyad_kit::client::MAX_REPLICAS
        );
    }
    let mut all = vec![first];
    let mut bound = Vec::new();
    for i in 0..n - 1 {
        let port = if cfg.base_port == 0 {
            0
        } else {
            cfg.base_port + offset + i as u16
        };
        let l = dyad_kit::server::bind(SocketAddr::new(cfg.host, port)).await?;
        all.push(l.local_addr()?);
        bound.push((service, l));
    }
    Ok((all, bound))
}

/// Starts every service. Listeners are bound before any server runs, so clients may
/// connect as soon as this returns.
pub async fn start(cfg: Config) -> anyhow::Result<Platform> {
    // TLS files are read and checked before anything listens; the calls between the
    // services take the client side from here on.
    let tls = cfg.limits.tls.load()?;
    if tls.server.is_some() != tls.client.is_some() {
        anyhow::bail!(
            "the platform's services call each other: give TLS both a certificate \
             (--tls-cert, --tls-key) and the CA that checks it (--tls-ca), or neither"
        );
    }
    dyad_kit::tls::install_client(tls.client.clone());
    std::fs::create_dir_all(&cfg.data_dir)
        .map_err(|e| anyhow::anyhow!("cannot create data dir {}: {e}", cfg.data_dir.display()))?;
    let mut listeners = Vec::new();
    let mut addrs = BTreeMap::new();
    for service in Service::ALL {
        let port = if cfg.base_port == 0 {
            0
        } else {
            cfg.base_port + service as u16
        };
        let l = dyad_kit::server::bind(SocketAddr::new(cfg.host, port)).await?;
        addrs.insert(service.name(), l.local_addr()?);
        listeners.push((service, l));
    }
    let http_addr = cfg.http_addr.unwrap_or_else(|| {
        let port = if cfg.base_port == 0 {
            0
        } else {
            cfg.base_port + Service::ALL.len() as u16
        };
        SocketAddr::new(cfg.host, port)
    });
    let mut http = Some(dyad_kit::server::bind(http_addr).await?);
    if let Some(l) = &http {
        addrs.insert(GATEWAY_HTTP, l.local_addr()?);
    }
    // Replicas after the first: with a base port, on the ports after the gateway's HTTP port
    // (assessment's first, then the device simulator's).
    let after_http = Service::ALL.len() as u16 + 1;
    let (assessment_replicas, bound) = bind_replicas(
        &cfg,
        Service::Assessment,
        addrs[Service::Assessment.name()],
        cfg.assessment_replicas,
        after_http,
    )
    .await?;
    listeners.extend(bound);
    let (device_replicas, bound) = bind_replicas(
        &cfg,
        Service::DeviceSim,
        addrs[Service::DeviceSim.name()],
        cfg.device_replicas,
        after_http + cfg.assessment_replicas as u16 - 1,
    )
    .await?;
    listeners.extend(bound);
    let (gait_replicas, bound) = bind_replicas(
        &cfg,
        Service::Gait,
        addrs[Service::Gait.name()],
        cfg.gait_replicas,
        after_http + (cfg.assessment_replicas + cfg.device_replicas) as u16 - 2,
    )
    .await?;
    listeners.extend(bound);
    let (tasks_replicas, bound) = bind_replicas(
        &cfg,
        Service::TaskLibrary,
        addrs[Service::TaskLibrary.name()],
        cfg.tasks_replicas,
        after_http + (cfg.assessment_replicas + cfg.device_replicas + cfg.gait_replicas) as u16 - 3,
    )
    .await?;
    listeners.extend(bound);
    let (stop, rx) = watch::channel(false);
    let records_db = cfg.data_dir.join(RECORDS_DB);
    let records_url = match &cfg.records_database_url {
        Some(url) => url.clone(),
        None => records_db.display().to_string(),
    };
    // Open the database before serving so a bad data dir (or database URL) fails start-up,
    // not the first call.
    match &cfg.records_database_url {
        Some(url) => dyad_records::Store::connect(url).await?.close().await,
        None => dyad_records::Store::open(&records_db).await?.close().await,
    }
    let ctx = Context {
        data_dir: cfg.data_dir.clone(),
        down: Downstream::new(
            addrs[Service::DeviceSim.name()],
            addrs[Service::Records.name()],
            dyad_kit::client::Replicas::new(&assessment_replicas)?,
        )
        .with_device_replicas(dyad_kit::client::Replicas::new(&device_replicas)?)
        .with_gait_replicas(dyad_kit::client::Replicas::new(&gait_replicas)?)
        .with_tasks_replicas(dyad_kit::client::Replicas::new(&tasks_replicas)?),
        records_database_url_file: None,
        records_database_url: cfg.records_database_url.clone(),
    };
    let mut tasks: Vec<(&'static str, JoinHandle<anyhow::Result<()>>)> = Vec::new();
    for (service, listener) in listeners {
        let limits = cfg.limits.clone();
        let ctx = ctx.clone();
        let mut rx = rx.clone();
        let http = if service == Service::Gateway {
            http.take()
        } else {
            None
        };
        // A configured task or gait database is served directly (the URL stays in memory).
        let url = match service {
            Service::TaskLibrary => cfg.tasks_database_url.clone(),
            Service::Gait => cfg.gait_database_url.clone(),
            _ => None,
        };
        let task = tokio::spawn(async move {
            let shutdown = async move {
                let _ = rx.wait_for(|s| *s).await;
            };
            match (service, url) {
                (Service::TaskLibrary, Some(url)) => {
                    dyad_task_library::serve_database(listener, &url, &limits, shutdown).await
                }
                (Service::Gait, Some(url)) => {
                    dyad_gait::serve_database(listener, &url, &limits, shutdown).await
                }
                _ => {
                    service
                        .serve_with_http(listener, http, &ctx, &limits, shutdown)
                        .await
                }
            }
        });
        tasks.push((service.name(), task));
    }
    Ok(Platform {
        addrs,
        records_db,
        records_url,
        assessment_replicas,
        device_replicas,
        gait_replicas,
        tasks_replicas,
        tls,
        stop,
        tasks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    #[tokio::test]
    async fn a_store_waits_for_its_database_within_the_bound() {
        // Nothing to wait for on SQLite.
        let t = Instant::now();
        wait_for_database("gait", "/var/lib/dyad/gait.db", Duration::from_secs(30))
            .await
            .unwrap();
        assert!(t.elapsed() < Duration::from_secs(1));
        // A server that never comes up: tried again until the bound, then a clear error that
        // names the store and the server, not the password.
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        drop(l);
        let url = format!("postgres://dyad:hunter2@127.0.0.1:{port}/records");
        let t = Instant::now();
        let e = wait_for_database("records", &url, Duration::from_secs(2))
            .await
            .unwrap_err()
            .to_string();
        let waited = t.elapsed();
        assert!(
            waited >= Duration::from_millis(1400) && waited < Duration::from_secs(5),
            "{waited:?}"
        );
        assert!(e.contains("records database"), "{e}");
        assert!(e.contains(&format!("127.0.0.1:{port}")), "{e}");
        assert!(!e.contains("hunter2"), "{e}");
        assert!(e.contains("3 tries"), "{e}");
        // A bad URL is not waited for.
        let t = Instant::now();
        assert!(
            wait_for_database("records", "postgres://[bad", Duration::from_secs(30))
                .await
                .is_err()
        );
        assert!(t.elapsed() < Duration::from_secs(1));
    }
}
