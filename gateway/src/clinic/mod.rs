//! The clinic session API (`dyad.clinic.v1.Clinic`).
//!
//! A session runs one visit of a study protocol ([`crate::protocol`]): its plan (calibration,
//! training, trials with their conditions, breaks) is expanded from a seed and stored in the
//! gateway's own SQLite store with the session, so the order can be reproduced. A runner
//! task works through the plan in the gateway, not in any client's call: each trial is
//! recorded (simulated participant or attached device), stored in records with its raw
//! samples, scored by assessment and its score stored before the step is marked done. Trial
//! ids derive from the session id and the trial's ordinal, so every step is idempotent and a
//! restarted gateway resumes its running sessions where they stopped.
//!
//! [`plan`] checks requests, [`store`] persists sessions, [`live`] keeps what readers and
//! watchers see, [`session`] is the runner, [`trial`] one trial, [`device`] the devices in
//! the loop, [`api`] the gRPC face.

mod api;
mod device;
mod live;
mod plan;
mod session;
pub mod store;
mod trial;

use plan::{arms, demo_protocol, validate_enrol};

use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::path::Path;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use dyad_kit::Error;
use dyad_kit::auth::{Caller, Role};
use dyad_kit::records::Records;
use dyad_kit::server::Limits;
use dyad_proto::assessment::v1 as apb;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{ArmRole, BallMotion, Group, Side, Task, TimeSeries};
use dyad_proto::device::v1 as dpb;
use dyad_proto::names::Named;
use dyad_proto::records::v1 as rpb;
use futures_util::Stream;
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tonic::transport::Channel;
use tonic::{Request, Response, Status};

use crate::protocol::{Protocol, plan::expand};
use live::{Control, Live, Registry};
use store::{SessionRow, State, Store};

type DeviceClient = dpb::device_simulator_client::DeviceSimulatorClient<Channel>;
type AssessmentClient = apb::assessment_client::AssessmentClient<Channel>;

use dyad_proto::study::{DEFAULT_WINDOW_HZ, MAX_RESONANCE_HZ, MAX_UE_FMA, RESONANCES_HZ};
/// Default repetitions of each (resonance, arm) condition.
pub const DEFAULT_REPETITIONS: u32 = 2;
/// Most repetitions a block may ask for.
pub const MAX_REPETITIONS: u32 = 10;
/// Protocol name stored with demo-block sessions.
pub const PROTOCOL: &str = "demo-block";

/// Where the gateway finds the services it orchestrates.
#[derive(Debug, Clone, Copy)]
pub struct Downstream {
    /// The first of `device_replicas`.
    pub device: SocketAddr,
    /// Every device simulator replica: the clinic balances its trials over them (health
    /// checked, as assessment's). A recording or calibration that failed because its replica
    /// was unreachable or died mid-call is run again (on a replica that serves): both are
    /// deterministic given the trial's seed and change nothing on the simulator, and only a
    /// complete recording is stored. A half-played Interact (an attached device's trial) is
    /// not moved: the session pauses, since a person played that half.
    pub device_replicas: dyad_kit::client::Replicas,
    pub records: SocketAddr,
    /// The first of `assessment_replicas` (what the report sources call).
    pub assessment: SocketAddr,
    /// Every assessment replica: the clinic balances its scoring over them, and a score
    /// that failed with UNAVAILABLE is retried (scoring a series is a pure computation and
    /// the score's id derives from the trial, so a retried score is stored once).
    pub assessment_replicas: dyad_kit::client::Replicas,
    /// Gait replicas: when given, the gateway serves `dyad.gait.v1.Gait` as a pass-through
    /// balanced over them ([`crate::research`]).
    pub gait_replicas: Option<dyad_kit::client::Replicas>,
    /// Task library replicas: when given, the gateway serves `dyad.tasks.v1.TaskLibrary` as
    /// a pass-through balanced over them.
    pub tasks_replicas: Option<dyad_kit::client::Replicas>,
}

impl Downstream {
    /// The services at these addresses, with one or more assessment replicas.
    pub fn new(
        device: SocketAddr,
        records: SocketAddr,
        assessment: dyad_kit::client::Replicas,
    ) -> Self {
        Downstream {
            device,
            device_replicas: dyad_kit::client::Replicas::one(device),
            records,
            assessment: assessment.first(),
            assessment_replicas: assessment,
            gait_replicas: None,
            tasks_replicas: None,
        }
    }

    /// The same services, and gait's replicas for the gateway's pass-through.
    pub fn with_gait_replicas(mut self, gait: dyad_kit::client::Replicas) -> Self {
        self.gait_replicas = Some(gait);
        self
    }

    /// The same services, and the task library's replicas for the gateway's pass-through.
    pub fn with_tasks_replicas(mut self, tasks: dyad_kit::client::Replicas) -> Self {
        self.tasks_replicas = Some(tasks);
        self
    }

    /// The same services with these device simulator replicas (the first becomes `device`).
    pub fn with_device_replicas(mut self, device: dyad_kit::client::Replicas) -> Self {
        self.device = device.first();
        self.device_replicas = device;
        self
    }
}

/// The clinic's own bound on one call to the device simulator or assessment: a trial's
/// simulation or scoring, well above the slowest of them. A downstream call gets what remains
/// of its deadline (the client's, or the session's), never more than this.
pub const DOWNSTREAM_TIMEOUT: Duration = Duration::from_secs(300);

/// The clinic service.
#[derive(Clone)]
pub struct Clinic {
    device: DeviceClient,
    records: Records,
    assessment: AssessmentClient,
    store: Store,
    registry: Arc<Registry>,
    devices: Arc<device::Devices>,
    /// Serializes session starts, so two cannot both find a device free.
    start_lock: Arc<tokio::sync::Mutex<()>>,
    /// Writes finished sessions' reports (under the store's data directory) and serves them.
    reports: crate::report::Reports,
}

impl Clinic {
    /// Opens the gateway's store at `db` (created if missing) and loads its sessions. Call
    /// [`Clinic::resume_all`] to restart the runners of the sessions that were running.
    pub async fn open(down: Downstream, db: &Path) -> anyhow::Result<Self> {
        let store = Store::open(db).await?;
        let registry = Arc::new(Registry::default());
        for row in store.sessions().await? {
            let steps = store.steps(&row.session_id).await?;
            registry.insert(Arc::new(Live::new(row, &steps)));
        }
        Ok(Clinic {
            device: dyad_kit::with_message_limits!(DeviceClient::new(
                dyad_kit::client::balanced_channel(down.device_replicas, DOWNSTREAM_TIMEOUT)
            )),
            records: Records::connect(down.records),
            assessment: dyad_kit::with_message_limits!(AssessmentClient::new(
                dyad_kit::client::balanced_channel(down.assessment_replicas, DOWNSTREAM_TIMEOUT)
            )),
            store,
            registry,
            devices: Arc::new(device::Devices::default()),
            start_lock: Arc::new(tokio::sync::Mutex::new(())),
            // Reports recompute spectra on the same assessment replicas the sessions use.
            reports: crate::report::Reports::new(
                crate::report::Sources::over(
                    down.records,
                    dyad_kit::client::balanced_channel(
                        down.assessment_replicas,
                        crate::report::ASSESSMENT_TIMEOUT,
                    ),
                ),
                Some(db.parent().unwrap_or(Path::new(".")).to_path_buf()),
            ),
        })
    }

    /// The Reports service over this clinic's stored reports.
    pub fn reports(&self) -> crate::report::Reports {
        self.reports.clone()
    }

    /// Restarts the runner of every session a previous gateway left running; returns their
    /// ids.
    pub fn resume_all(&self) -> Vec<String> {
        let mut resumed = Vec::new();
        for live in self.registry.all() {
            if live.state().is_active() {
                tracing::info!(session_id = %live.row.session_id, state = live.state().as_str(), "resuming session after restart");
                resumed.push(live.row.session_id.clone());
                self.spawn_runner(live);
            }
        }
        resumed
    }

    fn session(&self, id: &str) -> Result<Arc<Live>, Error> {
        dyad_kit::validate::client_id("session_id", id)?;
        self.registry
            .get(id)
            .ok_or_else(|| Error::not_found("session", id))
    }
}

/// A call to the device simulator or assessment on behalf of `caller`: the remaining
/// budget of `deadline` as its timeout (the downstream server sees it as `grpc-timeout`),
/// never more than [`DOWNSTREAM_TIMEOUT`].
fn down<T>(caller: &Caller, deadline: Option<Instant>, msg: T) -> Request<T> {
    dyad_kit::client::request_within(caller, deadline, DOWNSTREAM_TIMEOUT, msg)
}

fn caller_of<T>(req: &Request<T>) -> Result<(Caller, Option<Instant>), Status> {
    let caller = Caller::from_metadata(req.metadata())?;
    caller.require(
        &[Role::Clinician, Role::Researcher, Role::Admin],
        "run clinic sessions",
    )?;
    Ok((caller, dyad_kit::deadline::from_metadata(req.metadata())))
}

pub(crate) use api::SummaryRoute;
pub use api::serve;

/// What [`erase_offline`] removed: the gateway's sessions of the participant, their done
/// steps, and their stored report files.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OfflineErasure {
    pub sessions: u64,
    pub steps: u64,
    pub report_files: u32,
}

/// Erases what the gateway keeps of a participant in the data directory `data_dir` (its
/// store's sessions of them with their steps, and those sessions' stored reports), for
/// `dyad records erase` on a platform that is not running. A running gateway erases through
/// `Clinic/EraseParticipant` instead. Nothing to do without a gateway store.
pub async fn erase_offline(
    data_dir: &Path,
    participant_id: &str,
) -> anyhow::Result<OfflineErasure> {
    let db = data_dir.join(store::DB_FILE);
    if !db.exists() {
        return Ok(OfflineErasure::default());
    }
    let store = Store::open(&db).await?;
    let theirs: Vec<String> = store
        .sessions()
        .await?
        .into_iter()
        .filter(|s| s.participant_id == participant_id)
        .map(|s| s.session_id)
        .collect();
    let deleted = store.delete_participant(participant_id).await;
    store.close().await;
    let (sessions, steps) = deleted?;
    let mut report_files = 0;
    for id in &theirs {
        let html = crate::report::report_path(data_dir, id);
        for p in [html.with_extension("json"), html] {
            match std::fs::remove_file(&p) {
                Ok(()) => report_files += 1,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => anyhow::bail!("cannot delete {}: {e}", p.display()),
            }
        }
    }
    Ok(OfflineErasure {
        sessions,
        steps,
        report_files,
    })
}
