//! The jobs service with its runs trained by a worker ([`dyad_comms_trainer::worker`], in
//! this process) over the shared store: runs wait queued until a worker claims them;
//! WatchRun follows a worker's run from the store to its end; CancelRun cancels a queued
//! run at once and stops a held one through the worker's heartbeat (checkpointed);
//! ResumeRun queues a stopped run again (issue 14).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dyad_comms_trainer::worker::{Outcome, WorkerConfig};
use dyad_comms_trainer::{JobLimits, Service};
use dyad_kit::auth::{Caller, Role};
use dyad_proto::comms::v1 as pb;
use pb::comms_trainer_server::CommsTrainer as _;
use tokio_stream::StreamExt as _;

fn req<T>(msg: T) -> tonic::Request<T> {
    Caller {
        actor: "researcher-1".into(),
        role: Role::Researcher,
    }
    .request(msg)
}

fn small(seed: u64, steps: u64) -> pb::RunSpec {
    pb::RunSpec {
        env: "tmaze".into(),
        regime: "situated".into(),
        visibility: "partial".into(),
        seed,
        steps,
        envs: 2,
        log_every: 320,
        ..Default::default()
    }
}

async fn start(svc: &Service, id: &str, spec: pb::RunSpec) -> pb::Run {
    svc.start_run(req(pb::StartRunRequest {
        run_id: id.into(),
        spec: Some(spec),
    }))
    .await
    .unwrap()
    .into_inner()
}

async fn get(svc: &Service, id: &str) -> pb::Run {
    svc.get_run(req(pb::GetRunRequest {
        run_id: id.into(),
        include_details: false,
    }))
    .await
    .unwrap()
    .into_inner()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_trains_the_services_runs_and_obeys_cancel_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    let limits = JobLimits {
        external_workers: true,
        ..JobLimits::default()
    };
    let svc = Service::open(dir.path(), limits).await.unwrap();
    assert_eq!(start(&svc, "a", small(1, 960)).await.state, "queued");
    // Long enough to be cancelled while the worker holds it.
    start(&svc, "b", small(2, 2_000_000)).await;
    start(&svc, "c", small(3, 640)).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(get(&svc, "a").await.state, "queued", "no worker yet");

    // A queued run is cancelled at once, and resumed to the queue.
    let c = svc
        .cancel_run(req(pb::CancelRunRequest { run_id: "c".into() }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(c.state, "cancelled");
    let c = svc
        .resume_run(req(pb::ResumeRunRequest { run_id: "c".into() }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(c.state, "queued");

    let ended: Arc<Mutex<Vec<Outcome>>> = Arc::default();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let worker = {
        let cfg = WorkerConfig {
            lease: Duration::from_millis(900),
            poll: Duration::from_millis(20),
            checkpoint_every: 64,
            ..WorkerConfig::new("w", dir.path())
        };
        let (store, ended) = (svc.store().clone(), ended.clone());
        tokio::spawn(dyad_comms_trainer::worker::run(
            store,
            cfg,
            async {
                let _ = stopped.await;
            },
            move |o| ended.lock().unwrap().push(o.clone()),
        ))
    };

    // WatchRun follows the worker's run from the store until it ends.
    let mut watch = svc
        .watch_run(req(pb::WatchRunRequest { run_id: "a".into() }))
        .await
        .unwrap()
        .into_inner();
    let mut seen = Vec::new();
    while let Some(r) = watch.next().await {
        seen.push(r.unwrap());
    }
    let last = seen.last().unwrap();
    assert_eq!((last.state.as_str(), last.steps_done), ("completed", 960));
    assert!(last.metrics.is_some());

    // The worker holds "b": CancelRun stops it through the heartbeat.
    let t0 = Instant::now();
    loop {
        let row = svc.store().get_run("b").await.unwrap().unwrap();
        if row.state == "running" && row.owner.as_deref() == Some("w") && row.steps_done > 0 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "b never ran");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let b = svc
        .cancel_run(req(pb::CancelRunRequest { run_id: "b".into() }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(b.state, "cancelled");
    assert!(
        b.steps_done > 0 && b.steps_done < 2_000_000,
        "{}",
        b.steps_done
    );
    assert!(dir.path().join("comms/b/checkpoint.json").is_file());
    // Cancelling it again is refused by name.
    let e = svc
        .cancel_run(req(pb::CancelRunRequest { run_id: "b".into() }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e:?}");

    // Then "c", resumed earlier, is trained to its end.
    let t0 = Instant::now();
    while get(&svc, "c").await.state != "completed" {
        assert!(t0.elapsed() < Duration::from_secs(60), "c never ended");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let _ = stop.send(());
    worker.await.unwrap().unwrap();
    let ended = ended.lock().unwrap().clone();
    let states: Vec<(String, &str)> = ended
        .iter()
        .map(|o| match o {
            Outcome::Finished { run_id, state, .. } => (run_id.clone(), *state),
            Outcome::Lost { run_id } => (run_id.clone(), "lost"),
        })
        .collect();
    assert_eq!(
        states,
        [
            ("a".to_string(), "completed"),
            ("b".to_string(), "cancelled"),
            ("c".to_string(), "completed")
        ]
    );
}
