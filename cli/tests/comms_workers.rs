//! Three trainer workers (`dyad comms worker`, the real binary as child processes) take a
//! sweep of six small runs from the jobs service's store; one is killed with SIGKILL while it
//! holds a run mid-way. Its lease runs out, another worker claims the run and resumes it from
//! its checkpoint: every run of the sweep finishes exactly once, with the metrics (and the
//! curve and protocol) of the same sweep trained undisturbed by the service itself. On SQLite,
//! then on PostgreSQL (the server of `DYAD_TEST_PG_URL`, or a throwaway cluster; skipped,
//! saying why, only without PostgreSQL's binaries) (issue 14).

use std::collections::BTreeMap;
use std::io::BufRead as _;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use dyad_comms_trainer::store::Store;
use dyad_comms_trainer::{JobLimits, Service};
use dyad_kit::auth::{Caller, Role};
use dyad_proto::comms::v1 as pb;
use pb::comms_trainer_server::CommsTrainer as _;

#[path = "../../services/records/tests/support/pg.rs"]
mod pg;

const DYAD: &str = env!("CARGO_BIN_EXE_dyad");
const STEPS: u64 = 960;
const CHECKPOINT_EVERY: u64 = 64;
const LEASE_MS: u64 = 1500;
/// Longest the test waits for a sweep.
const SWEEP_TIMEOUT: Duration = Duration::from_secs(240);

fn req<T>(msg: T) -> tonic::Request<T> {
    Caller {
        actor: "researcher-1".into(),
        role: Role::Researcher,
    }
    .request(msg)
}

/// Six small situated runs (seeds 1-6): 2 environments x 8 steps per update.
fn sweep() -> pb::StartSweepRequest {
    pb::StartSweepRequest {
        sweep_id: "sw".into(),
        base: Some(pb::RunSpec {
            env: "tmaze".into(),
            regime: "situated".into(),
            visibility: "partial".into(),
            steps: STEPS,
            envs: 2,
            log_every: 320,
            ..Default::default()
        }),
        seeds: (1..=6).collect(),
        ..Default::default()
    }
}

/// Each run's end as stored: (state, steps, metrics JSON, result JSON), by run id.
type Ends = BTreeMap<String, (String, u64, Option<String>, Option<String>)>;

async fn ends(store: &Store) -> Ends {
    store
        .list_runs(Some("sw"))
        .await
        .unwrap()
        .into_iter()
        .map(|r| (r.run_id, (r.state, r.steps_done, r.metrics, r.result)))
        .collect()
}

async fn wait_all_ended(store: &Store, what: &str) {
    let started = Instant::now();
    loop {
        let runs = store.list_runs(Some("sw")).await.unwrap();
        if runs
            .iter()
            .all(|r| !matches!(r.state.as_str(), "queued" | "running"))
        {
            return;
        }
        assert!(
            started.elapsed() < SWEEP_TIMEOUT,
            "{what}: the sweep did not end: {:?}",
            runs.iter()
                .map(|r| (&r.run_id, &r.state, &r.owner, r.steps_done))
                .collect::<Vec<_>>()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The sweep trained by the service itself, undisturbed.
async fn undisturbed() -> Ends {
    let dir = tempfile::tempdir().unwrap();
    let limits = JobLimits {
        workers: 2,
        checkpoint_every: CHECKPOINT_EVERY,
        ..JobLimits::default()
    };
    let svc = Service::open(dir.path(), limits).await.unwrap();
    svc.start_sweep(req(sweep())).await.unwrap();
    wait_all_ended(svc.store(), "undisturbed").await;
    let e = ends(svc.store()).await;
    svc.store().close().await;
    e
}

struct Worker {
    id: String,
    child: Child,
}

fn worker(id: &str, data_dir: &Path, url_file: Option<&Path>) -> Worker {
    let mut c = Command::new(DYAD);
    c.args(["comms", "worker", "--id", id, "--data-dir"])
        .arg(data_dir)
        .args(["--lease-ms", &LEASE_MS.to_string(), "--poll-ms", "50"])
        .args(["--checkpoint-every", &CHECKPOINT_EVERY.to_string()])
        .env_remove("DYAD_COMMS_DATABASE_URL")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    if let Some(f) = url_file {
        c.arg("--database-url-file").arg(f);
    }
    Worker {
        id: id.into(),
        child: c.spawn().expect("start dyad comms worker"),
    }
}

/// The JSON lines a worker printed (one per run it ended).
fn lines(w: &mut Worker) -> Vec<serde_json::Value> {
    let out = w.child.stdout.take().unwrap();
    std::io::BufReader::new(out)
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect()
}

/// The sweep on the store at `url` (checkpoints in `data_dir`), three workers, one killed.
async fn disturbed(what: &str, url: &str, data_dir: &Path, url_file: Option<&Path>) -> Ends {
    let limits = JobLimits {
        external_workers: true,
        ..JobLimits::default()
    };
    let svc = Service::open_url(url, data_dir, limits).await.unwrap();
    let started = svc.start_sweep(req(sweep())).await.unwrap().into_inner();
    assert_eq!(started.runs.len(), 6);
    // Nothing trains before a worker comes: the service only queues.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let store = svc.store().clone();
    assert!(
        store
            .list_runs(Some("sw"))
            .await
            .unwrap()
            .iter()
            .all(|r| r.state == "queued" && r.owner.is_none()),
        "{what}"
    );
    let mut workers: Vec<Worker> = (0..3)
        .map(|i| worker(&format!("w{i}"), data_dir, url_file))
        .collect();

    // Kill a worker while it holds a run mid-way: claimed, checkpointed, not finished.
    let t0 = Instant::now();
    let (victim, run_id, at) = 'found: loop {
        assert!(
            t0.elapsed() < SWEEP_TIMEOUT,
            "{what}: no run was held mid-way"
        );
        for r in store.list_runs(Some("sw")).await.unwrap() {
            let Some(owner) = r.owner.as_deref() else {
                continue;
            };
            if r.state != "running" {
                continue;
            }
            let ck = data_dir
                .join("comms")
                .join(&r.run_id)
                .join("checkpoint.json");
            let Ok(bytes) = std::fs::read(&ck) else {
                continue;
            };
            let Ok(ck) = serde_json::from_slice::<serde_json::Value>(&bytes) else {
                continue;
            };
            let at = ck["steps_done"].as_u64().unwrap_or(0);
            if at > 0 && at < STEPS {
                let i = workers.iter().position(|w| w.id == owner).unwrap();
                workers[i].child.kill().unwrap(); // SIGKILL
                workers[i].child.wait().unwrap();
                break 'found (i, r.run_id.clone(), at);
            }
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    eprintln!(
        "{what}: killed {} holding {run_id} at step {at} of {STEPS}",
        workers[victim].id
    );
    wait_all_ended(&store, what).await;
    for w in &mut workers {
        let _ = w.child.kill();
        w.child.wait().unwrap();
    }

    // Every run finished exactly once: one line, one worker, across all the workers' output.
    let mut finished: BTreeMap<String, Vec<(String, u64)>> = BTreeMap::new();
    for w in &mut workers {
        for l in lines(w) {
            assert_eq!(l["state"], "completed", "{what}: {l}");
            finished
                .entry(l["run_id"].as_str().unwrap().to_string())
                .or_default()
                .push((
                    l["worker"].as_str().unwrap().to_string(),
                    l["attempt"].as_u64().unwrap(),
                ));
        }
    }
    assert_eq!(finished.len(), 6, "{what}: {finished:?}");
    for (id, by) in &finished {
        assert_eq!(by.len(), 1, "{what}: {id} finished {by:?}");
    }
    // The killed worker's run was taken over and resumed by another worker.
    let (by, attempt) = &finished[&run_id][0];
    assert_ne!(by, &workers[victim].id, "{what}");
    assert!(
        *attempt >= 2,
        "{what}: {run_id} finished on attempt {attempt}"
    );
    let row = store.get_run(&run_id).await.unwrap().unwrap();
    assert_eq!(
        (row.owner.as_deref(), row.attempts),
        (Some(by.as_str()), *attempt),
        "{what}"
    );
    // The service reports the workers' runs from the store.
    let got = svc
        .get_run(req(pb::GetRunRequest {
            run_id: run_id.clone(),
            include_details: true,
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((got.state.as_str(), got.steps_done), ("completed", STEPS));
    assert!(!got.curve.is_empty(), "{what}");
    let e = ends(&store).await;
    store.close().await;
    e
}

fn assert_same(what: &str, got: &Ends, want: &Ends) {
    assert_eq!(got.len(), 6, "{what}");
    for (id, (state, steps, metrics, result)) in got {
        let (_, w_steps, w_metrics, w_result) = &want[id];
        assert_eq!(
            (state.as_str(), *steps),
            ("completed", *w_steps),
            "{what}: {id}"
        );
        assert!(metrics.is_some() && result.is_some(), "{what}: {id}");
        assert_eq!(
            metrics, w_metrics,
            "{what}: {id}: metrics differ from undisturbed"
        );
        assert_eq!(result, w_result, "{what}: {id}: curve or protocol differ");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_killed_mid_sweep_leaves_every_run_finished_once_as_undisturbed() {
    let want = undisturbed().await;
    for (id, (state, steps, ..)) in &want {
        assert_eq!((state.as_str(), *steps), ("completed", STEPS), "{id}");
    }

    let dir = tempfile::tempdir().unwrap();
    let url = dir.path().join("comms.db").to_str().unwrap().to_string();
    let got = disturbed("sqlite", &url, dir.path(), None).await;
    assert_same("sqlite", &got, &want);

    let Some(url) = pg::fresh_database("comms workers").await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // The URL from a file, as a deployment passes it (never a flag).
    let url_file = dir.path().join("database-url");
    std::fs::write(&url_file, format!("{url}\n")).unwrap();
    let got = disturbed("postgres", &url, &dir.path().join("data"), Some(&url_file)).await;
    assert_same("postgres", &got, &want);
}
