//! The whole platform in one process: every service on its own loopback port, speaking real
//! gRPC to each other. Used by `dyad up`, `dyad demo` and the end-to-end tests.

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;

use dyad_kit::server::Limits;
use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::clinic::Downstream;

/// The services of the platform, by the name `dyad serve` takes, in port order: with a base
/// port P (default 50051 for `dyad serve`), service i listens on P + i.
pub const SERVICES: [&str; 7] = [
    "gateway",
    "device-sim",
    "records",
    "assessment",
    "comms-trainer",
    "task-library",
    "gait",
];

/// The conventional port of a service: 50051 + its index in [`SERVICES`].
pub fn default_port(service: &str) -> u16 {
    50051 + SERVICES.iter().position(|s| *s == service).unwrap_or(0) as u16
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
    pub limits: Limits,
}

impl Config {
    pub fn loopback(data_dir: impl Into<PathBuf>) -> Self {
        Config {
            data_dir: data_dir.into(),
            host: IpAddr::V4(Ipv4Addr::LOCALHOST),
            base_port: 0,
            limits: Limits::default(),
        }
    }
}

/// A running platform. Dropping it without [`Platform::stop`] aborts the servers.
pub struct Platform {
    /// Address of each service, keyed by its [`SERVICES`] name.
    pub addrs: BTreeMap<&'static str, SocketAddr>,
    /// Path of the records database.
    pub records_db: PathBuf,
    stop: watch::Sender<bool>,
    tasks: Vec<(&'static str, JoinHandle<anyhow::Result<()>>)>,
}

impl Platform {
    pub fn addr(&self, service: &str) -> SocketAddr {
        self.addrs[service]
    }

    /// `http://host:port` of a service, for clients.
    pub fn url(&self, service: &str) -> String {
        format!("http://{}", self.addr(service))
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

/// Starts every service. Listeners are bound before any server runs, so clients may
/// connect as soon as this returns.
pub async fn start(cfg: Config) -> anyhow::Result<Platform> {
    std::fs::create_dir_all(&cfg.data_dir)
        .map_err(|e| anyhow::anyhow!("cannot create data dir {}: {e}", cfg.data_dir.display()))?;
    let mut listeners = BTreeMap::new();
    let mut addrs = BTreeMap::new();
    for (i, name) in SERVICES.iter().enumerate() {
        let port = if cfg.base_port == 0 {
            0
        } else {
            cfg.base_port + i as u16
        };
        let l = dyad_kit::server::bind(SocketAddr::new(cfg.host, port)).await?;
        addrs.insert(*name, l.local_addr()?);
        listeners.insert(*name, l);
    }
    let (stop, rx) = watch::channel(false);
    let shutdown = move || {
        let mut rx = rx.clone();
        async move {
            let _ = rx.wait_for(|s| *s).await;
        }
    };
    let records_db = cfg.data_dir.join("records.db");
    // Open the database before serving so a bad data dir fails start-up, not the first call.
    dyad_records::Store::open(&records_db).await?.close().await;
    let down = Downstream {
        device: addrs["device-sim"],
        records: addrs["records"],
        assessment: addrs["assessment"],
    };
    let mut tasks: Vec<(&'static str, JoinHandle<anyhow::Result<()>>)> = Vec::new();
    for (name, listener) in listeners {
        let limits = cfg.limits.clone();
        let sd = shutdown();
        let db = records_db.clone();
        let data_dir = cfg.data_dir.clone();
        let task = match name {
            "device-sim" => {
                tokio::spawn(async move { dyad_device_sim::serve(listener, &limits, sd).await })
            }
            "records" => {
                tokio::spawn(async move { dyad_records::serve(listener, &db, &limits, sd).await })
            }
            "assessment" => {
                let cfg = dyad_assessment::Config {
                    records_addr: Some(down.records),
                };
                tokio::spawn(
                    async move { dyad_assessment::serve(listener, &cfg, &limits, sd).await },
                )
            }
            "comms-trainer" => {
                tokio::spawn(async move { dyad_comms_trainer::serve(listener, &limits, sd).await })
            }
            "task-library" => tokio::spawn(async move {
                dyad_task_library::serve(listener, &data_dir, &limits, sd).await
            }),
            "gait" => {
                tokio::spawn(
                    async move { dyad_gait::serve(listener, &data_dir, &limits, sd).await },
                )
            }
            "gateway" => {
                tokio::spawn(async move { crate::clinic::serve(listener, down, &limits, sd).await })
            }
            other => anyhow::bail!("unknown service {other}"),
        };
        tasks.push((name, task));
    }
    Ok(Platform {
        addrs,
        records_db,
        stop,
        tasks,
    })
}
