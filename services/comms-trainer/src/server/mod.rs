//! The gRPC face of the trainer: training runs and sweeps as jobs (stored in SQLite or
//! PostgreSQL), their progress, cancel and resume from checkpoints, and `PlayEpisode`.
//!
//! By default the service trains its runs itself, on the blocking pool, at most `workers` at
//! a time. With [`JobLimits::external_workers`] it only queues them in the store, and
//! `dyad comms worker` processes ([`crate::worker`]), on this machine or others, claim and
//! train them; the service then reads their progress from the store.

pub mod convert;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use dyad_kit::Error;
use dyad_kit::auth::{Caller, Role};
use dyad_proto::comms::v1 as pb;
use tokio::sync::{Semaphore, watch};
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

use crate::play::{Play, Seat};
use crate::store::{Executor, Progress, RunRow, Store};
use crate::train::{Config, Trainer};
use convert::{StoredResult, check_id, config_of, metrics_pb, run_pb, spec_json};

/// Steps between a job's checkpoints (and stored progress), by default.
pub const CHECKPOINT_EVERY: u64 = 50_000;
/// The roles that may train and play.
const ROLES: &[Role] = &[Role::Researcher, Role::Admin];

/// How the service runs its jobs.
#[derive(Debug, Clone)]
pub struct JobLimits {
    /// Runs trained at the same time (one core each).
    pub workers: usize,
    /// Most runs one sweep may hold.
    pub max_sweep_runs: usize,
    /// Steps between a run's checkpoints (and stored progress); at least 1.
    pub checkpoint_every: u64,
    /// Train nothing here: queue runs for `dyad comms worker` processes
    /// (`DYAD_COMMS_EXTERNAL_WORKERS=1` for `dyad serve comms-trainer`).
    pub external_workers: bool,
}

impl Default for JobLimits {
    /// All cores and no more; sweeps up to 400 runs (a 10-seed study of 5 regimes x 2
    /// visibilities x 4 sizes).
    fn default() -> Self {
        JobLimits {
            workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
            max_sweep_runs: 400,
            checkpoint_every: CHECKPOINT_EVERY,
            external_workers: false,
        }
    }
}

/// A run being trained or waiting for a worker.
struct Live {
    cancel: Arc<AtomicBool>,
    progress: watch::Receiver<pb::Run>,
}

/// The trainer service.
#[derive(Clone)]
pub struct Service {
    store: Store,
    dir: PathBuf,
    limits: JobLimits,
    workers: Arc<Semaphore>,
    live: Arc<Mutex<HashMap<String, Live>>>,
}

impl std::fmt::Debug for Service {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Service")
            .field("dir", &self.dir)
            .field("limits", &self.limits)
            .finish()
    }
}

fn status(e: Error) -> Status {
    Status::new(e.code(), e.to_string())
}

fn caller<T>(req: &Request<T>, action: &str) -> Result<Caller, Status> {
    let c = Caller::from_metadata(req.metadata()).map_err(status)?;
    c.require(ROLES, action).map_err(status)?;
    Ok(c)
}

fn is_terminal(state: &str) -> bool {
    matches!(state, "completed" | "cancelled" | "failed" | "interrupted")
}

impl Service {
    /// A service over the store at `data_dir/comms.db`, checkpoints under `data_dir/comms/`.
    pub async fn open(data_dir: &Path, limits: JobLimits) -> anyhow::Result<Service> {
        let db = data_dir.join("comms.db");
        Service::open_url(&db.to_string_lossy(), data_dir, limits).await
    }

    /// A service over the store at the database URL `url` (SQLite path or `postgres://`),
    /// checkpoints under `data_dir/comms/` (for workers: a directory every worker reaches).
    /// The service's own runs left queued or running by a previous process are marked
    /// `interrupted`; runs for workers are left to their leases.
    pub async fn open_url(
        url: &str,
        data_dir: &Path,
        limits: JobLimits,
    ) -> anyhow::Result<Service> {
        std::fs::create_dir_all(data_dir)?;
        let store = Store::connect(url).await?;
        store.interrupt_service_runs().await?;
        let dir = data_dir.join("comms");
        std::fs::create_dir_all(&dir)?;
        Ok(Service {
            store,
            dir,
            workers: Arc::new(Semaphore::new(limits.workers.max(1))),
            limits,
            live: Arc::new(Mutex::new(HashMap::new())),
        })
    }

    fn checkpoint_path(&self, run_id: &str) -> PathBuf {
        checkpoint_path(&self.dir, run_id)
    }

    /// Who trains the runs this service starts.
    fn executor(&self) -> Executor {
        if self.limits.external_workers {
            Executor::Workers
        } else {
            Executor::Service
        }
    }

    /// The store (tests and tools read runs' leases from it).
    pub fn store(&self) -> &Store {
        &self.store
    }

    fn live_lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Live>> {
        // A worker that panicked while holding the lock leaves the map as it was: usable.
        self.live.lock().unwrap_or_else(|p| p.into_inner())
    }

    async fn row(&self, run_id: &str) -> Result<RunRow, Error> {
        check_id("run_id", run_id)?;
        self.store
            .get_run(run_id)
            .await?
            .ok_or_else(|| Error::not_found("run", run_id))
    }

    /// Queues the run of `row` (fresh, or from its checkpoint when `resume`) on a worker.
    fn launch(&self, row: RunRow, cfg: Config, resume: bool) -> Result<(), Error> {
        let run_id = row.run_id.clone();
        let mut first = run_pb(&row, false)?;
        first.state = "queued".into();
        let (tx, rx) = watch::channel(first);
        let cancel = Arc::new(AtomicBool::new(false));
        self.live_lock().insert(
            run_id.clone(),
            Live {
                cancel: cancel.clone(),
                progress: rx,
            },
        );
        let svc = self.clone();
        tokio::spawn(async move {
            let outcome = svc.work(&row, cfg, resume, &cancel, &tx).await;
            let (state, error) = match &outcome {
                Ok(s) => (*s, None),
                Err(e) => ("failed", Some(e.to_string())),
            };
            if let Err(e) = svc.store.set_state(&row.run_id, state).await {
                tracing::error!(run = %row.run_id, "cannot store the run's end: {e}");
            }
            if let Some(err) = error {
                let (steps_done, seconds, stage) = {
                    let r = tx.borrow();
                    (r.steps_done, r.seconds, r.stage)
                };
                let _ = svc
                    .store
                    .update(
                        &row.run_id,
                        &Progress {
                            state,
                            steps_done,
                            seconds,
                            stage,
                            metrics: None,
                            result: None,
                            error: Some(err.clone()),
                        },
                    )
                    .await;
                tx.send_modify(|r| r.error = err);
            }
            tx.send_modify(|r| r.state = state.into());
            svc.live_lock().remove(&row.run_id);
        });
        Ok(())
    }

    /// Waits for a worker, trains, stores the end; returns the final state.
    async fn work(
        &self,
        row: &RunRow,
        cfg: Config,
        resume: bool,
        cancel: &Arc<AtomicBool>,
        tx: &watch::Sender<pb::Run>,
    ) -> anyhow::Result<&'static str> {
        // Wait for a worker, but leave the queue at once when cancelled.
        let _permit = loop {
            if cancel.load(Ordering::SeqCst) {
                return Ok("cancelled");
            }
            match self.workers.clone().try_acquire_owned() {
                Ok(p) => break p,
                Err(tokio::sync::TryAcquireError::NoPermits) => {
                    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                }
                Err(e) => return Err(e.into()),
            }
        };
        self.store.set_state(&row.run_id, "running").await?;
        tx.send_modify(|r| r.state = "running".into());
        let path = self.checkpoint_path(&row.run_id);
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d)?;
        }
        let (cancel2, tx2) = (cancel.clone(), tx.clone());
        let store = self.store.clone();
        let run_id = row.run_id.clone();
        let handle = tokio::runtime::Handle::current();
        let every = self.limits.checkpoint_every.max(1);
        let (result, cancelled, steps, stage) = tokio::task::spawn_blocking(move || {
            let mut trainer = if resume && path.exists() {
                Trainer::load_checkpoint(&path)?
            } else {
                Trainer::new(cfg).map_err(|e| anyhow::anyhow!(e))?
            };
            let started = std::time::Instant::now();
            let seconds0 = tx2.borrow().seconds;
            let mut next_ck = (trainer.steps_done / every + 1) * every;
            let mut last_sent = std::time::Instant::now();
            let mut cancelled = false;
            let result = trainer.run(|t| {
                let seconds = seconds0 + started.elapsed().as_secs_f64();
                if last_sent.elapsed().as_millis() >= 200 || t.steps_done >= t.cfg.steps {
                    last_sent = std::time::Instant::now();
                    let m = t.metrics();
                    tx2.send_modify(|r| {
                        r.steps_done = t.steps_done;
                        r.seconds = seconds;
                        r.stage = t.stage() as u32;
                        r.metrics = Some(metrics_pb(&m));
                    });
                }
                if cancel2.load(Ordering::SeqCst) {
                    cancelled = true;
                    return Ok(false);
                }
                if t.steps_done >= next_ck && t.steps_done < t.cfg.steps {
                    next_ck = (t.steps_done / every + 1) * every;
                    t.save_checkpoint(&path)?;
                    handle.block_on(store.update(
                        &run_id,
                        &Progress {
                            state: "running",
                            steps_done: t.steps_done,
                            seconds,
                            stage: t.stage() as u32,
                            metrics: Some(serde_json::to_string(&t.metrics())?),
                            result: None,
                            error: None,
                        },
                    ))?;
                }
                Ok(true)
            })?;
            // The final state is checkpointed too: a cancelled run resumes from here, a
            // finished one can be played against.
            trainer.save_checkpoint(&path)?;
            let mut result = result;
            result.seconds += seconds0;
            let (steps, stage) = (trainer.steps_done, result.stage as u32);
            anyhow::Ok((result, cancelled, steps, stage))
        })
        .await??;
        let state = if cancelled { "cancelled" } else { "completed" };
        self.store
            .update(
                &row.run_id,
                &Progress {
                    state,
                    steps_done: steps,
                    seconds: result.seconds,
                    stage,
                    metrics: Some(serde_json::to_string(&result.metrics)?),
                    result: Some(serde_json::to_string(&StoredResult::of(&result))?),
                    error: None,
                },
            )
            .await?;
        tx.send_modify(|r| {
            r.steps_done = steps;
            r.seconds = result.seconds;
            r.stage = stage;
            r.metrics = Some(metrics_pb(&result.metrics));
        });
        Ok(state)
    }

    fn new_row(
        &self,
        run_id: &str,
        sweep_id: Option<&str>,
        spec: &pb::RunSpec,
        cfg: &Config,
    ) -> Result<RunRow, Error> {
        Ok(RunRow::queued(
            run_id,
            sweep_id,
            spec_json(spec),
            serde_json::to_string(cfg).map_err(Error::internal)?,
            cfg.steps,
            self.executor(),
        ))
    }

    /// Trains `row` here, unless workers train this service's runs (they claim it).
    fn start(&self, row: RunRow, cfg: Config, resume: bool) -> Result<(), Error> {
        if self.limits.external_workers {
            return Ok(());
        }
        self.launch(row, cfg, resume)
    }

    /// The run as it stands: the live progress while it trains, else the stored row.
    async fn current(&self, run_id: &str, details: bool) -> Result<pb::Run, Error> {
        let row = self.row(run_id).await?;
        if !details && let Some(l) = self.live_lock().get(run_id) {
            return Ok(l.progress.borrow().clone());
        }
        run_pb(&row, details)
    }
}

impl Service {
    /// CancelRun of a run for workers: at once when nobody holds it, else the worker is
    /// asked (it sees the flag at its next heartbeat, checkpoints and records `cancelled`);
    /// waits for the end, or for the worker's lease to run out if it died meanwhile.
    async fn cancel_for_workers(&self, row: &RunRow) -> Result<Response<pb::Run>, Status> {
        use crate::store::leases::CancelOutcome;
        let started = std::time::Instant::now();
        let mut first = true;
        loop {
            match self
                .store
                .cancel_for_workers(&row.run_id)
                .await
                .map_err(status)?
            {
                CancelOutcome::Cancelled => break,
                CancelOutcome::Asked => {}
                // Ended before the call (refused), or by its worker since it was asked.
                CancelOutcome::NotActive if first => {
                    let now = self.row(&row.run_id).await.map_err(status)?;
                    return Err(status(Error::FailedPrecondition(format!(
                        "run {:?} is {}, not queued or running",
                        row.run_id, now.state
                    ))));
                }
                CancelOutcome::NotActive => break,
            }
            first = false;
            if started.elapsed() > CANCEL_WAIT {
                break;
            }
            tokio::time::sleep(WORKER_POLL).await;
        }
        let run = self.current(&row.run_id, false).await.map_err(status)?;
        Ok(Response::new(run))
    }
}

/// How often the service reads a worker's run from the store (WatchRun, CancelRun).
const WORKER_POLL: std::time::Duration = std::time::Duration::from_millis(200);
/// Longest CancelRun waits for a worker to stop a run (it returns the run as it stands).
const CANCEL_WAIT: std::time::Duration = std::time::Duration::from_secs(60);

/// Where run `run_id`'s checkpoint lives under the checkpoint directory `dir`.
pub fn checkpoint_path(dir: &Path, run_id: &str) -> PathBuf {
    dir.join(run_id).join("checkpoint.json")
}

type PlayStream = Pin<Box<dyn Stream<Item = Result<pb::PlayOutput, Status>> + Send>>;
type WatchStream = Pin<Box<dyn Stream<Item = Result<pb::Run, Status>> + Send>>;

fn output_pb(o: &crate::play::Observation) -> pb::PlayOutput {
    pb::PlayOutput {
        step: o.step,
        done: o.done,
        reached: o.reached,
        listener_view: o.listener_view.clone(),
        message: o.message.map(|m| m as u32),
        speaker_view: o.speaker_view.clone(),
        board: o.board.clone(),
        listener_action: o.listener_action.map(|a| a as u32),
        asked: o.asked,
    }
}

#[tonic::async_trait]
impl pb::comms_trainer_server::CommsTrainer for Service {
    async fn start_run(
        &self,
        req: Request<pb::StartRunRequest>,
    ) -> Result<Response<pb::Run>, Status> {
        caller(&req, "start training runs")?;
        let r = req.into_inner();
        check_id("run_id", &r.run_id).map_err(status)?;
        let spec = r.spec.unwrap_or_default();
        let cfg = config_of("spec", &spec).map_err(status)?;
        let row = self.new_row(&r.run_id, None, &spec, &cfg).map_err(status)?;
        self.store.insert_run(&row).await.map_err(status)?;
        let run = run_pb(&row, false).map_err(status)?;
        self.start(row, cfg, false).map_err(status)?;
        Ok(Response::new(run))
    }

    async fn start_sweep(
        &self,
        req: Request<pb::StartSweepRequest>,
    ) -> Result<Response<pb::Sweep>, Status> {
        caller(&req, "start training sweeps")?;
        let r = req.into_inner();
        check_id("sweep_id", &r.sweep_id).map_err(status)?;
        let base = r.base.clone().unwrap_or_default();
        let regimes: Vec<String> = if r.regimes.is_empty() {
            vec![base.regime.clone()]
        } else {
            r.regimes.clone()
        };
        if r.seeds.is_empty() {
            return Err(status(Error::invalid(
                "seeds",
                "[]",
                "a sweep needs at least one seed",
            )));
        }
        let lrs: Vec<Option<f32>> = if r.lrs.is_empty() {
            vec![base.lr]
        } else {
            r.lrs.iter().map(|&x| Some(x)).collect()
        };
        let features: Vec<Option<u32>> = if r.features.is_empty() {
            vec![base.features]
        } else {
            r.features.iter().map(|&x| Some(x)).collect()
        };
        let total = regimes.len() * r.seeds.len() * lrs.len() * features.len();
        if total > self.limits.max_sweep_runs {
            return Err(status(Error::invalid(
                "sweep",
                format!("{total} runs"),
                &format!(
                    "a sweep may hold at most {} runs (regimes x seeds x lrs x features)",
                    self.limits.max_sweep_runs
                ),
            )));
        }
        let mut rows = Vec::with_capacity(total);
        let mut cfgs = Vec::with_capacity(total);
        for regime in &regimes {
            for &seed in &r.seeds {
                for &lr in &lrs {
                    for &f in &features {
                        let spec = pb::RunSpec {
                            regime: regime.clone(),
                            seed,
                            lr,
                            features: f,
                            ..base.clone()
                        };
                        let field = format!("sweep run {}", rows.len());
                        let cfg = config_of(&field, &spec).map_err(status)?;
                        let id = format!("{}.{}", r.sweep_id, rows.len());
                        check_id("run_id", &id).map_err(status)?;
                        rows.push(
                            self.new_row(&id, Some(&r.sweep_id), &spec, &cfg)
                                .map_err(status)?,
                        );
                        cfgs.push(cfg);
                    }
                }
            }
        }
        let sweep_spec = serde_json::json!({
            "base": spec_json(&base), "regimes": regimes, "seeds": r.seeds,
            "lrs": r.lrs, "features": r.features,
        })
        .to_string();
        self.store
            .insert_sweep(&r.sweep_id, &sweep_spec, &rows)
            .await
            .map_err(status)?;
        let mut runs = Vec::with_capacity(total);
        for (row, cfg) in rows.into_iter().zip(cfgs) {
            runs.push(run_pb(&row, false).map_err(status)?);
            self.start(row, cfg, false).map_err(status)?;
        }
        Ok(Response::new(pb::Sweep {
            sweep_id: r.sweep_id,
            runs,
        }))
    }

    async fn get_run(&self, req: Request<pb::GetRunRequest>) -> Result<Response<pb::Run>, Status> {
        caller(&req, "read training runs")?;
        let r = req.into_inner();
        let run = self
            .current(&r.run_id, r.include_details)
            .await
            .map_err(status)?;
        Ok(Response::new(run))
    }

    async fn list_runs(
        &self,
        req: Request<pb::ListRunsRequest>,
    ) -> Result<Response<pb::ListRunsResponse>, Status> {
        caller(&req, "list training runs")?;
        let r = req.into_inner();
        let sweep = (!r.sweep_id.is_empty()).then_some(r.sweep_id.as_str());
        if let Some(s) = sweep {
            check_id("sweep_id", s).map_err(status)?;
        }
        let rows = self.store.list_runs(sweep).await.map_err(status)?;
        let mut runs = Vec::with_capacity(rows.len());
        for row in &rows {
            let live = self
                .live_lock()
                .get(&row.run_id)
                .map(|l| l.progress.borrow().clone());
            runs.push(match live {
                Some(run) => run,
                None => run_pb(row, false).map_err(status)?,
            });
        }
        Ok(Response::new(pb::ListRunsResponse { runs }))
    }

    type WatchRunStream = WatchStream;

    async fn watch_run(
        &self,
        req: Request<pb::WatchRunRequest>,
    ) -> Result<Response<Self::WatchRunStream>, Status> {
        caller(&req, "watch training runs")?;
        let r = req.into_inner();
        let row = self.row(&r.run_id).await.map_err(status)?;
        let rx = self.live_lock().get(&r.run_id).map(|l| l.progress.clone());
        let (out, stream) = tokio::sync::mpsc::channel(16);
        match rx {
            None if row.executor == Executor::Workers.name() && !is_terminal(&row.state) => {
                // A worker trains it: follow its row, sending each change, until it ends.
                let store = self.store.clone();
                tokio::spawn(async move {
                    let mut last: Option<pb::Run> = None;
                    loop {
                        let run = match store.get_run(&row.run_id).await {
                            Ok(Some(r)) => run_pb(&r, false),
                            Ok(None) => Err(Error::not_found("run", &row.run_id)),
                            Err(e) => Err(e),
                        };
                        let run = match run {
                            Ok(run) => run,
                            Err(e) => {
                                let _ = out.send(Err(status(e))).await;
                                return;
                            }
                        };
                        let end = is_terminal(&run.state);
                        if last.as_ref() != Some(&run) {
                            last = Some(run.clone());
                            if out.send(Ok(run)).await.is_err() {
                                return;
                            }
                        }
                        if end {
                            return;
                        }
                        tokio::time::sleep(WORKER_POLL).await;
                    }
                });
            }
            None => {
                let run = run_pb(&row, false).map_err(status)?;
                let _ = out.send(Ok(run)).await;
            }
            Some(mut rx) => {
                tokio::spawn(async move {
                    loop {
                        let run = rx.borrow_and_update().clone();
                        let end = is_terminal(&run.state);
                        if out.send(Ok(run)).await.is_err() || end {
                            return;
                        }
                        if rx.changed().await.is_err() {
                            // The worker is gone: its last value was terminal and sent.
                            let run = rx.borrow().clone();
                            if !end {
                                let _ = out.send(Ok(run)).await;
                            }
                            return;
                        }
                    }
                });
            }
        }
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(stream),
        )))
    }

    async fn cancel_run(
        &self,
        req: Request<pb::CancelRunRequest>,
    ) -> Result<Response<pb::Run>, Status> {
        caller(&req, "cancel training runs")?;
        let r = req.into_inner();
        let row = self.row(&r.run_id).await.map_err(status)?;
        let live = self
            .live_lock()
            .get(&r.run_id)
            .map(|l| (l.cancel.clone(), l.progress.clone()));
        if live.is_none() && row.executor == Executor::Workers.name() {
            return self.cancel_for_workers(&row).await;
        }
        let Some((cancel, mut rx)) = live else {
            return Err(status(Error::FailedPrecondition(format!(
                "run {:?} is {}, not queued or running",
                r.run_id, row.state
            ))));
        };
        cancel.store(true, Ordering::SeqCst);
        // Wait for the worker to stop at its next update and store the checkpoint.
        while !is_terminal(&rx.borrow_and_update().state) {
            if rx.changed().await.is_err() {
                break;
            }
        }
        let run = self.current(&r.run_id, false).await.map_err(status)?;
        Ok(Response::new(run))
    }

    async fn resume_run(
        &self,
        req: Request<pb::ResumeRunRequest>,
    ) -> Result<Response<pb::Run>, Status> {
        caller(&req, "resume training runs")?;
        let r = req.into_inner();
        let mut row = self.row(&r.run_id).await.map_err(status)?;
        if !matches!(row.state.as_str(), "cancelled" | "failed" | "interrupted")
            || self.live_lock().contains_key(&r.run_id)
        {
            return Err(status(Error::FailedPrecondition(format!(
                "run {:?} is {}; only cancelled, failed or interrupted runs resume",
                r.run_id, row.state
            ))));
        }
        let cfg: Config =
            serde_json::from_str(&row.config).map_err(|e| status(Error::internal(e)))?;
        if !self
            .store
            .requeue(&r.run_id, self.executor())
            .await
            .map_err(status)?
        {
            return Err(status(Error::FailedPrecondition(format!(
                "run {:?} is no longer stopped",
                r.run_id
            ))));
        }
        row.state = "queued".into();
        row.executor = self.executor().name().into();
        let run = run_pb(&row, false).map_err(status)?;
        self.start(row, cfg, true).map_err(status)?;
        Ok(Response::new(run))
    }

    async fn get_checkpoint(
        &self,
        req: Request<pb::GetCheckpointRequest>,
    ) -> Result<Response<pb::Checkpoint>, Status> {
        caller(&req, "read checkpoints")?;
        let r = req.into_inner();
        self.row(&r.run_id).await.map_err(status)?;
        let path = self.checkpoint_path(&r.run_id);
        let data = match std::fs::read(&path) {
            Ok(d) => d,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(status(Error::FailedPrecondition(format!(
                    "run {:?} has no checkpoint yet",
                    r.run_id
                ))));
            }
            Err(e) => return Err(status(Error::internal(e))),
        };
        let ck: crate::train::Checkpoint =
            serde_json::from_slice(&data).map_err(|e| status(Error::internal(e)))?;
        Ok(Response::new(pb::Checkpoint {
            run_id: r.run_id,
            steps_done: ck.steps_done,
            data,
        }))
    }

    type PlayEpisodeStream = PlayStream;

    async fn play_episode(
        &self,
        req: Request<Streaming<pb::PlayInput>>,
    ) -> Result<Response<Self::PlayEpisodeStream>, Status> {
        caller(&req, "play episodes")?;
        let mut input = req.into_inner();
        let first = input.message().await?.ok_or_else(|| {
            Status::invalid_argument("input: the stream ended before a PlayStart")
        })?;
        let Some(pb::play_input::Input::Start(start)) = first.input else {
            return Err(Status::invalid_argument(
                "input: the first message must be a PlayStart",
            ));
        };
        let seat = Seat::from_name(&start.seat).ok_or_else(|| {
            status(Error::invalid(
                "start.seat",
                format!("{:?}", start.seat),
                "must be listener or speaker",
            ))
        })?;
        self.row(&start.run_id).await.map_err(status)?;
        let path = self.checkpoint_path(&start.run_id);
        if !path.exists() {
            return Err(status(Error::FailedPrecondition(format!(
                "run {:?} has no checkpoint yet: nothing trained to play against",
                start.run_id
            ))));
        }
        let trainer = tokio::task::spawn_blocking(move || Trainer::load_checkpoint(&path))
            .await
            .map_err(|e| status(Error::internal(e)))?
            .map_err(|e| status(Error::internal(e)))?;
        let mut play = Play::new(trainer, seat, start.seed);
        let (out, stream) = tokio::sync::mpsc::channel(16);
        let _ = out.send(Ok(output_pb(&play.observe()))).await;
        tokio::spawn(async move {
            loop {
                let msg = match input.message().await {
                    Ok(Some(m)) => m,
                    Ok(None) => return,
                    Err(e) => {
                        let _ = out.send(Err(e)).await;
                        return;
                    }
                };
                let reply = match msg.input {
                    Some(pb::play_input::Input::Action(a)) => play
                        .act(a.action as usize)
                        .map(|o| output_pb(&o))
                        .map_err(Status::invalid_argument),
                    _ => Err(Status::invalid_argument(
                        "input: after the PlayStart only PlayActions may follow",
                    )),
                };
                let stop = reply.is_err();
                if out.send(reply).await.is_err() || stop {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(stream),
        )))
    }
}
