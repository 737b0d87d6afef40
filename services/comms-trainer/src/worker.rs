//! Trainer workers (issue 14): processes that claim the runs of the shared job store and
//! train them, on this machine or on others (`dyad comms worker`).
//!
//! A worker claims one run at a time with a lease ([`Store::claim`]) and renews it by a
//! heartbeat every third of the lease, which also stores the run's progress and brings back
//! a CancelRun's request. It checkpoints every `checkpoint_every` steps to
//! `DATA_DIR/comms/<run_id>/checkpoint.json`, a path every worker must reach (a shared
//! directory), and resumes a run from there when it finds one written for the same settings.
//! When a worker dies, its lease runs out and another worker claims the run and continues
//! it from its last checkpoint; training is deterministic given the run's settings (the
//! generators are in the checkpoint), so the run ends with the metrics it would have had
//! undisturbed. The end is recorded once, by an update conditional on still owning the run
//! ([`Store::finish`]): a worker that lost its lease stops and writes nothing.

use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context as _;

use crate::server::CHECKPOINT_EVERY;
use crate::server::convert::StoredResult;
use crate::store::{Lease, Progress, RunRow, Store};
use crate::train::{Config, Trainer};

/// How a worker runs.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The worker's name in the store's `owner` column (unique among live workers).
    pub id: String,
    /// Checkpoints live under `checkpoint_dir/<run_id>/` (`DATA_DIR/comms`).
    pub checkpoint_dir: PathBuf,
    /// How long a claim holds without a heartbeat.
    pub lease: Duration,
    /// Wait between claims when the queue is empty.
    pub poll: Duration,
    /// Steps between checkpoints; at least 1.
    pub checkpoint_every: u64,
}

impl WorkerConfig {
    /// A worker with the defaults: a 15 s lease, a claim every 500 ms when idle.
    pub fn new(id: impl Into<String>, data_dir: &Path) -> WorkerConfig {
        WorkerConfig {
            id: id.into(),
            checkpoint_dir: data_dir.join("comms"),
            lease: Duration::from_secs(15),
            poll: Duration::from_millis(500),
            checkpoint_every: CHECKPOINT_EVERY,
        }
    }
}

/// How one claimed run ended for this worker.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The end (`completed`, `cancelled` or `failed`) was recorded by this worker.
    Finished {
        run_id: String,
        state: &'static str,
        steps: u64,
        attempt: u64,
    },
    /// The lease was lost (another worker owns the run): nothing written.
    Lost { run_id: String },
}

/// The progress the heartbeat stores.
#[derive(Debug, Clone, Default)]
struct Snapshot {
    steps_done: u64,
    seconds: f64,
    stage: u32,
    metrics: Option<String>,
}

/// Claims and trains runs until `shutdown` resolves, calling `report` after each run. On
/// shutdown a run in hand is given back to the queue (another worker resumes it).
pub async fn run(
    store: Store,
    cfg: WorkerConfig,
    shutdown: impl Future<Output = ()> + Send,
    mut report: impl FnMut(&Outcome) + Send,
) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let mut shutdown = std::pin::pin!(shutdown);
    std::fs::create_dir_all(&cfg.checkpoint_dir).with_context(|| {
        format!(
            "cannot create the checkpoint directory {}",
            cfg.checkpoint_dir.display()
        )
    })?;
    tracing::info!(worker = %cfg.id, lease_ms = cfg.lease.as_millis() as u64, "comms worker started");
    loop {
        if let Err(e) = store.reap_cancelled().await {
            tracing::warn!("cannot reap cancelled runs: {e}");
        }
        let claimed = tokio::select! {
            c = store.claim(&cfg.id, cfg.lease) => c,
            () = &mut shutdown => return Ok(()),
        };
        let row = match claimed {
            Ok(Some(row)) => row,
            Ok(None) => {
                tokio::select! {
                    () = tokio::time::sleep(cfg.poll) => continue,
                    () = &mut shutdown => return Ok(()),
                }
            }
            Err(e) => {
                // The database is unreachable for now: try again, as an idle worker would.
                tracing::warn!("cannot claim a run: {e}");
                tokio::select! {
                    () = tokio::time::sleep(cfg.poll) => continue,
                    () = &mut shutdown => return Ok(()),
                }
            }
        };
        let run_id = row.run_id.clone();
        tracing::info!(run = %run_id, attempt = row.attempts, "claimed");
        let work = train_one(&store, &cfg, row, stop.clone());
        let mut work = std::pin::pin!(work);
        let outcome = tokio::select! {
            o = &mut work => o,
            () = &mut shutdown => {
                // Stop training at the next update, then give the run back.
                stop.store(true, Ordering::SeqCst);
                let _ = work.await;
                if let Err(e) = store.release(&run_id, &cfg.id).await {
                    tracing::warn!(run = %run_id, "cannot give the run back: {e}");
                }
                return Ok(());
            }
        };
        match outcome {
            Ok(o) => report(&o),
            Err(e) => tracing::error!(run = %run_id, "the run's end could not be stored: {e:#}"),
        }
    }
}

/// Trains one claimed run to its end (or until cancelled, the lease lost, or `stop`).
async fn train_one(
    store: &Store,
    wc: &WorkerConfig,
    row: RunRow,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<Outcome> {
    let snapshot = Arc::new(Mutex::new(Snapshot {
        steps_done: row.steps_done,
        seconds: row.seconds,
        stage: row.stage,
        metrics: row.metrics.clone(),
    }));
    let lost = Arc::new(AtomicBool::new(false));
    let cancel = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let heartbeat = tokio::spawn(heartbeat(
        store.clone(),
        row.run_id.clone(),
        wc.clone(),
        snapshot.clone(),
        [lost.clone(), cancel.clone(), done.clone()],
    ));
    let path = crate::server::checkpoint_path(&wc.checkpoint_dir, &row.run_id);
    let every = wc.checkpoint_every.max(1);
    let (config, seconds0) = (row.config.clone(), row.seconds);
    let flags = (lost.clone(), cancel.clone(), stop);
    let progress = snapshot.clone();
    let trained = tokio::task::spawn_blocking(move || {
        train_blocking(&path, &config, seconds0, every, &snapshot, flags)
    })
    .await;
    done.store(true, Ordering::SeqCst);
    heartbeat.abort();
    let (run_id, owner) = (row.run_id.as_str(), wc.id.as_str());
    if lost.load(Ordering::SeqCst) {
        tracing::warn!(run = %run_id, "lease lost: another worker has the run");
        return Ok(Outcome::Lost {
            run_id: run_id.into(),
        });
    }
    let end = match trained {
        Ok(Ok(Some(t))) => t,
        // Stopped by shutdown: the caller gives the run back.
        Ok(Ok(None)) => {
            return Ok(Outcome::Lost {
                run_id: run_id.into(),
            });
        }
        Ok(Err(e)) => Trained::failed(progress, format!("{e:#}")),
        Err(e) => Trained::failed(progress, format!("the training task failed: {e}")),
    };
    let s = {
        let g = end.snapshot.lock().unwrap_or_else(|p| p.into_inner());
        g.clone()
    };
    let p = Progress {
        state: end.state,
        steps_done: s.steps_done,
        seconds: s.seconds,
        stage: s.stage,
        metrics: s.metrics,
        result: end.result,
        error: end.error,
    };
    if store.finish(run_id, owner, &p).await? {
        tracing::info!(run = %run_id, state = end.state, "run ended");
        Ok(Outcome::Finished {
            run_id: run_id.into(),
            state: end.state,
            steps: p.steps_done,
            attempt: row.attempts,
        })
    } else {
        tracing::warn!(run = %run_id, "the end was refused: another worker has the run");
        Ok(Outcome::Lost {
            run_id: run_id.into(),
        })
    }
}

/// What training produced, to be recorded.
struct Trained {
    state: &'static str,
    snapshot: Arc<Mutex<Snapshot>>,
    result: Option<String>,
    error: Option<String>,
}

impl Trained {
    /// A failure, keeping the progress made so far.
    fn failed(snapshot: Arc<Mutex<Snapshot>>, error: String) -> Trained {
        Trained {
            state: "failed",
            snapshot,
            result: None,
            error: Some(error),
        }
    }
}

/// Trains on this thread: from the checkpoint at `path` when it was written for the same
/// settings, else from the start. `None` when stopped by shutdown or a lost lease.
fn train_blocking(
    path: &Path,
    config: &str,
    seconds0: f64,
    every: u64,
    snapshot: &Arc<Mutex<Snapshot>>,
    (lost, cancel, stop): (Arc<AtomicBool>, Arc<AtomicBool>, Arc<AtomicBool>),
) -> anyhow::Result<Option<Trained>> {
    let cfg: Config = serde_json::from_str(config).context("the run's stored settings")?;
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let mut trainer = match resumable(path, &cfg)? {
        Some(t) => t,
        None => Trainer::new(cfg).map_err(|e| anyhow::anyhow!(e))?,
    };
    let started = Instant::now();
    let mut next_ck = (trainer.steps_done / every + 1) * every;
    let mut last = Instant::now() - Duration::from_secs(1);
    let (mut cancelled, mut stopped) = (false, false);
    let publish = |t: &Trainer, seconds: f64| -> anyhow::Result<()> {
        let metrics = serde_json::to_string(&t.metrics())?;
        let mut g = snapshot.lock().unwrap_or_else(|p| p.into_inner());
        *g = Snapshot {
            steps_done: t.steps_done,
            seconds,
            stage: t.stage() as u32,
            metrics: Some(metrics),
        };
        Ok(())
    };
    let result = trainer.run(|t| {
        let seconds = seconds0 + started.elapsed().as_secs_f64();
        if lost.load(Ordering::SeqCst) || stop.load(Ordering::SeqCst) {
            stopped = true;
            return Ok(false);
        }
        if last.elapsed() >= Duration::from_millis(200) {
            last = Instant::now();
            publish(t, seconds)?;
        }
        if cancel.load(Ordering::SeqCst) {
            cancelled = true;
            return Ok(false);
        }
        if t.steps_done >= next_ck && t.steps_done < t.cfg.steps {
            next_ck = (t.steps_done / every + 1) * every;
            t.save_checkpoint(path)?;
        }
        Ok(true)
    })?;
    if stopped || lost.load(Ordering::SeqCst) {
        return Ok(None);
    }
    // The final state is checkpointed too: a cancelled run resumes from here, a finished one
    // can be played against.
    trainer.save_checkpoint(path)?;
    let mut result = result;
    result.seconds += seconds0;
    {
        let mut g = snapshot.lock().unwrap_or_else(|p| p.into_inner());
        *g = Snapshot {
            steps_done: trainer.steps_done,
            seconds: result.seconds,
            stage: result.stage as u32,
            metrics: Some(serde_json::to_string(&result.metrics)?),
        };
    }
    Ok(Some(Trained {
        state: if cancelled { "cancelled" } else { "completed" },
        snapshot: snapshot.clone(),
        result: Some(serde_json::to_string(&StoredResult::of(&result))?),
        error: None,
    }))
}

/// The trainer of the checkpoint at `path`, when there is one written for `cfg` (a run id
/// reused over a fresh store with an old data directory starts over instead).
fn resumable(path: &Path, cfg: &Config) -> anyhow::Result<Option<Trainer>> {
    if !path.exists() {
        return Ok(None);
    }
    let t = Trainer::load_checkpoint(path)
        .with_context(|| format!("cannot read the checkpoint {}", path.display()))?;
    if &t.cfg == cfg {
        tracing::info!(steps = t.steps_done, "resuming from the checkpoint");
        Ok(Some(t))
    } else {
        tracing::warn!(path = %path.display(), "a checkpoint of other settings: starting over");
        Ok(None)
    }
}

/// Renews the lease every third of it, storing the progress, until the run ends; sets
/// `lost` when another worker owns the run and `cancel` when CancelRun asked.
async fn heartbeat(
    store: Store,
    run_id: String,
    wc: WorkerConfig,
    snapshot: Arc<Mutex<Snapshot>>,
    [lost, cancel, done]: [Arc<AtomicBool>; 3],
) {
    let every = (wc.lease / 3).max(Duration::from_millis(10));
    loop {
        tokio::time::sleep(every).await;
        if done.load(Ordering::SeqCst) {
            return;
        }
        let s = snapshot.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let p = Progress {
            state: "running",
            steps_done: s.steps_done,
            seconds: s.seconds,
            stage: s.stage,
            metrics: s.metrics,
            result: None,
            error: None,
        };
        match store.heartbeat(&run_id, &wc.id, wc.lease, &p).await {
            Ok(Lease::Held { cancel: c }) => {
                if c {
                    cancel.store(true, Ordering::SeqCst);
                }
            }
            Ok(Lease::Lost) => {
                lost.store(true, Ordering::SeqCst);
                return;
            }
            // A database hiccup: try again at the next beat (the lease may run out meanwhile;
            // then the end is refused and another worker finishes the run).
            Err(e) => tracing::warn!(run = %run_id, "heartbeat failed: {e}"),
        }
    }
}

/// Arguments of `dyad comms worker`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The data directory: checkpoints under DIR/comms/ (shared by every worker and the
    /// service), and the SQLite store DIR/comms.db unless a database URL is given.
    #[arg(long, value_name = "DIR", env = "DYAD_DATA_DIR")]
    pub data_dir: PathBuf,
    /// A file whose first line is the database URL (`postgres://...` or a SQLite path).
    /// Without it, DYAD_COMMS_DATABASE_URL; without that, DIR/comms.db. The URL is never a
    /// flag: it can hold a password.
    #[arg(long, value_name = "FILE")]
    pub database_url_file: Option<PathBuf>,
    /// The worker's name in the store (default: HOSTNAME-PID).
    #[arg(long, value_name = "NAME")]
    pub id: Option<String>,
    /// Milliseconds a claim holds without a heartbeat (heartbeats every third of it).
    #[arg(long, value_name = "MS", default_value_t = 15_000,
        value_parser = clap::value_parser!(u64).range(30..=3_600_000))]
    pub lease_ms: u64,
    /// Milliseconds between claims while the queue is empty.
    #[arg(long, value_name = "MS", default_value_t = 500,
        value_parser = clap::value_parser!(u64).range(1..=60_000))]
    pub poll_ms: u64,
    /// Steps between a run's checkpoints.
    #[arg(long, value_name = "N", default_value_t = CHECKPOINT_EVERY,
        value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
}

fn default_id() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".into());
    format!("{host}-{}", std::process::id())
}

/// `dyad comms worker`: claims and trains runs until SIGINT or SIGTERM (a run in hand is
/// given back); prints one JSON line per run it ended.
pub fn main(args: &WorkerArgs) -> anyhow::Result<()> {
    let id = args.id.clone().unwrap_or_else(default_id);
    anyhow::ensure!(
        !id.is_empty() && id.len() <= 128 && !id.chars().any(char::is_control),
        "--id {id:?}: a worker's name is 1-128 printable characters"
    );
    let url = crate::store::database_url(
        args.database_url_file.as_deref(),
        &args.data_dir.join("comms.db"),
    )?;
    let cfg = WorkerConfig {
        lease: Duration::from_millis(args.lease_ms),
        poll: Duration::from_millis(args.poll_ms),
        checkpoint_every: args.checkpoint_every,
        ..WorkerConfig::new(id.clone(), &args.data_dir)
    };
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?
        .block_on(async move {
            std::fs::create_dir_all(&args.data_dir).with_context(|| {
                format!("cannot create the data dir {}", args.data_dir.display())
            })?;
            let store = Store::connect(&url).await?;
            run(store, cfg, shutdown_signal(), |o| {
                if let Outcome::Finished {
                    run_id,
                    state,
                    steps,
                    attempt,
                } = o
                {
                    use std::io::Write as _;
                    let line = serde_json::json!({
                        "worker": id, "run_id": run_id, "state": state,
                        "steps": steps, "attempt": attempt,
                    });
                    let mut out = std::io::stdout().lock();
                    let _ = writeln!(out, "{line}");
                    let _ = out.flush();
                }
            })
            .await
        })
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        () = term => {}
    }
}
