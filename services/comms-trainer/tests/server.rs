//! The gRPC jobs service against a real server on 127.0.0.1:0 with its store in a temp dir:
//! runs and sweeps, live progress, cancel and resume (ending exactly where an uninterrupted
//! run ends), results and checkpoints, PlayEpisode with a scripted client in the listener's
//! seat, and bad input refused by name.

use dyad_comms_trainer::{JobLimits, Service};
use dyad_kit::auth::{Caller, Role};
use dyad_proto::comms::v1 as pb;
use pb::comms_trainer_client::CommsTrainerClient;
use tonic::Code;
use tonic::transport::Channel;

struct Server {
    client: CommsTrainerClient<Channel>,
    _dir: Option<tempfile::TempDir>,
    _stop: tokio::sync::oneshot::Sender<()>,
}

async fn start(limits: JobLimits) -> Server {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start_at(dir.path(), limits).await;
    s._dir = Some(dir);
    s
}

async fn connect(addr: std::net::SocketAddr) -> CommsTrainerClient<Channel> {
    loop {
        match Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
        {
            Ok(c) => return CommsTrainerClient::new(c),
            Err(_) => tokio::task::yield_now().await,
        }
    }
}

/// A server over the store in `dir` (kept when the server stops).
async fn start_at(dir: &std::path::Path, limits: JobLimits) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let svc = Service::open(dir, limits).await.unwrap();
    tokio::spawn(async move {
        let limits = dyad_kit::server::Limits::default();
        dyad_comms_trainer::serve_service(listener, svc, &limits, async {
            let _ = rx.await;
        })
        .await
        .unwrap();
    });
    Server {
        client: connect(addr).await,
        _dir: None,
        _stop: stop,
    }
}

fn req<T>(msg: T) -> tonic::Request<T> {
    Caller {
        actor: "researcher-1".into(),
        role: Role::Researcher,
    }
    .request(msg)
}

/// A small situated run: 2 environments x 8 steps per update.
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

fn limits(workers: usize) -> JobLimits {
    JobLimits {
        workers,
        max_sweep_runs: 4,
        checkpoint_every: 64,
        external_workers: false,
    }
}

async fn start_run(c: &mut CommsTrainerClient<Channel>, id: &str, spec: pb::RunSpec) -> pb::Run {
    c.start_run(req(pb::StartRunRequest {
        run_id: id.into(),
        spec: Some(spec),
    }))
    .await
    .unwrap()
    .into_inner()
}

/// Watches a run to its end; returns every update.
async fn watch_to_end(c: &mut CommsTrainerClient<Channel>, id: &str) -> Vec<pb::Run> {
    let mut s = c
        .watch_run(req(pb::WatchRunRequest { run_id: id.into() }))
        .await
        .unwrap()
        .into_inner();
    let mut all = Vec::new();
    while let Some(r) = s.message().await.unwrap() {
        all.push(r);
    }
    all
}

async fn details(c: &mut CommsTrainerClient<Channel>, id: &str) -> pb::Run {
    c.get_run(req(pb::GetRunRequest {
        run_id: id.into(),
        include_details: true,
    }))
    .await
    .unwrap()
    .into_inner()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_is_watched_cancelled_resumed_and_ends_like_an_uninterrupted_one() {
    let mut s = start(limits(1)).await;
    let c = &mut s.client;
    // A release build steps about ten times faster: the run is longer there, so that the
    // cancel below still lands while the run is under way.
    const STEPS: u64 = if cfg!(debug_assertions) { 1920 } else { 19_200 };
    // The uninterrupted run.
    let r = start_run(c, "whole", small(7, STEPS)).await;
    assert_eq!((r.state.as_str(), r.steps_total), ("queued", STEPS));
    let updates = watch_to_end(c, "whole").await;
    let last = updates.last().unwrap();
    assert_eq!(last.state, "completed", "{last:?}");
    assert_eq!(last.steps_done, STEPS);
    assert!(
        updates
            .iter()
            .any(|u| u.state == "running" && u.steps_done < STEPS),
        "no live progress among {} updates",
        updates.len()
    );
    let steps: Vec<u64> = updates.iter().map(|u| u.steps_done).collect();
    assert!(steps.windows(2).all(|w| w[0] <= w[1]), "{steps:?}");
    let whole = details(c, "whole").await;
    assert_eq!(
        whole.curve.len() as u64,
        STEPS / 320,
        "a point every 320 steps"
    );
    assert!(!whole.protocol.is_empty());
    assert_eq!(whole.metrics, last.metrics);

    // The same seed, cancelled mid-way and resumed.
    start_run(c, "cut", small(7, STEPS)).await;
    let mut w = c
        .watch_run(req(pb::WatchRunRequest {
            run_id: "cut".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    while let Some(u) = w.message().await.unwrap() {
        if u.state == "running" && u.steps_done > 0 {
            break;
        }
    }
    let cancelled = c
        .cancel_run(req(pb::CancelRunRequest {
            run_id: "cut".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(cancelled.state, "cancelled");
    assert!(
        cancelled.steps_done > 0 && cancelled.steps_done < STEPS,
        "cancelled at {} of {STEPS}",
        cancelled.steps_done
    );
    let ck = c
        .get_checkpoint(req(pb::GetCheckpointRequest {
            run_id: "cut".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(ck.steps_done, cancelled.steps_done);
    let v: serde_json::Value = serde_json::from_slice(&ck.data).unwrap();
    assert_eq!(v["steps_done"], cancelled.steps_done);
    // A cancelled run cannot be cancelled again, and resumes once.
    let e = c
        .cancel_run(req(pb::CancelRunRequest {
            run_id: "cut".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    let r = c
        .resume_run(req(pb::ResumeRunRequest {
            run_id: "cut".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.state, "queued");
    let last = watch_to_end(c, "cut").await.pop().unwrap();
    assert_eq!(last.state, "completed");
    let cut = details(c, "cut").await;
    assert_eq!(cut.metrics, whole.metrics);
    assert_eq!(cut.curve, whole.curve);
    assert_eq!(cut.protocol, whole.protocol);
    let e = c
        .resume_run(req(pb::ResumeRunRequest {
            run_id: "cut".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");

    let all = c
        .list_runs(req(pb::ListRunsRequest::default()))
        .await
        .unwrap()
        .into_inner()
        .runs;
    let mut ids: Vec<&str> = all.iter().map(|r| r.run_id.as_str()).collect();
    ids.sort();
    assert_eq!(ids, ["cut", "whole"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sweep_runs_every_combination_on_at_most_the_workers() {
    let mut s = start(limits(2)).await;
    let c = &mut s.client;
    let sweep = c
        .start_sweep(req(pb::StartSweepRequest {
            sweep_id: "sw".into(),
            base: Some(small(0, 320)),
            regimes: vec!["cheap-talk".into(), "situated".into()],
            seeds: vec![1, 2],
            lrs: vec![],
            features: vec![],
        }))
        .await
        .unwrap()
        .into_inner();
    let ids: Vec<&str> = sweep.runs.iter().map(|r| r.run_id.as_str()).collect();
    assert_eq!(ids, ["sw.0", "sw.1", "sw.2", "sw.3"]);
    let combos: Vec<(String, u64)> = sweep
        .runs
        .iter()
        .map(|r| {
            let s = r.spec.as_ref().unwrap();
            (s.regime.clone(), s.seed)
        })
        .collect();
    assert_eq!(
        combos,
        [
            ("cheap-talk".to_string(), 1),
            ("cheap-talk".to_string(), 2),
            ("situated".to_string(), 1),
            ("situated".to_string(), 2)
        ]
    );
    // Poll until all have ended: never more running than workers.
    let mut max_running = 0;
    loop {
        let runs = c
            .list_runs(req(pb::ListRunsRequest {
                sweep_id: "sw".into(),
            }))
            .await
            .unwrap()
            .into_inner()
            .runs;
        assert_eq!(runs.len(), 4);
        let running = runs.iter().filter(|r| r.state == "running").count();
        max_running = max_running.max(running);
        if runs.iter().all(|r| r.state == "completed") {
            break;
        }
        assert!(
            runs.iter().all(|r| r.state != "failed"),
            "{:?}",
            runs.iter().map(|r| &r.error).collect::<Vec<_>>()
        );
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    assert!(max_running <= 2, "{max_running} runs at once on 2 workers");
    // Same seed, same regime in a sweep and alone: the same result.
    start_run(c, "alone", small(2, 320)).await;
    watch_to_end(c, "alone").await;
    assert_eq!(
        details(c, "alone").await.metrics,
        details(c, "sw.3").await.metrics
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_refused_by_name_and_nothing_is_stored() {
    let mut s = start(limits(1)).await;
    let c = &mut s.client;
    let refuse = |spec: pb::RunSpec| pb::StartRunRequest {
        run_id: "bad".into(),
        spec: Some(spec),
    };
    let cases: Vec<(pb::RunSpec, &str)> = vec![
        (
            pb::RunSpec {
                env: "maze".into(),
                ..small(1, 64)
            },
            "spec.env = \"maze\"",
        ),
        (
            pb::RunSpec {
                regime: "shouting".into(),
                ..small(1, 64)
            },
            "spec.regime = \"shouting\"",
        ),
        (
            pb::RunSpec {
                lambda: Some(1.5),
                ..small(1, 64)
            },
            "lambda must be in [0, 1], got 1.5",
        ),
        (
            pb::RunSpec {
                epsilon: Some(-0.1),
                ..small(1, 64)
            },
            "epsilon must be in [0, 1], got -0.1",
        ),
    ];
    for (spec, want) in cases {
        let e = c.start_run(req(refuse(spec))).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
        assert!(e.message().contains(want), "{} lacks {want}", e.message());
    }
    let e = c
        .start_run(req(pb::StartRunRequest {
            run_id: "a/b".into(),
            spec: Some(small(1, 64)),
        }))
        .await
        .unwrap_err();
    assert!(
        e.code() == Code::InvalidArgument && e.message().contains("run_id"),
        "{e:?}"
    );
    let sweep = |seeds: Vec<u64>, regimes: Vec<String>| pb::StartSweepRequest {
        sweep_id: "sw".into(),
        base: Some(small(1, 64)),
        regimes,
        seeds,
        lrs: vec![1e-3],
        features: vec![8],
    };
    let e = c.start_sweep(req(sweep(vec![], vec![]))).await.unwrap_err();
    assert!(
        e.code() == Code::InvalidArgument && e.message().contains("seeds"),
        "{e:?}"
    );
    let e = c
        .start_sweep(req(sweep(
            vec![1, 2, 3],
            vec!["situated".into(), "cheap-talk".into()],
        )))
        .await
        .unwrap_err();
    assert!(
        e.code() == Code::InvalidArgument
            && e.message().contains("6 runs")
            && e.message().contains("at most 4"),
        "{e:?}"
    );
    let e = c
        .start_sweep(req(sweep(
            vec![1],
            vec!["situated".into(), "chatty".into()],
        )))
        .await
        .unwrap_err();
    assert!(
        e.code() == Code::InvalidArgument && e.message().contains("\"chatty\""),
        "{e:?}"
    );
    for e in [
        c.resume_run(req(pb::ResumeRunRequest {
            run_id: "nobody".into(),
        }))
        .await
        .unwrap_err(),
        c.get_run(req(pb::GetRunRequest {
            run_id: "nobody".into(),
            include_details: false,
        }))
        .await
        .unwrap_err(),
        c.get_checkpoint(req(pb::GetCheckpointRequest {
            run_id: "nobody".into(),
        }))
        .await
        .unwrap_err(),
    ] {
        assert_eq!(e.code(), Code::NotFound, "{e:?}");
        assert!(e.message().contains("nobody"), "{e:?}");
    }
    // Nothing was stored by the refusals.
    let runs = c
        .list_runs(req(pb::ListRunsRequest::default()))
        .await
        .unwrap()
        .into_inner()
        .runs;
    assert!(runs.is_empty(), "{runs:?}");
    // No role, or a role the trainer does not serve.
    let e = c
        .list_runs(tonic::Request::new(pb::ListRunsRequest::default()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    let clinician = Caller {
        actor: "clin-1".into(),
        role: Role::Clinician,
    };
    let e = c
        .list_runs(clinician.request(pb::ListRunsRequest::default()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    // A duplicate id.
    start_run(c, "once", small(1, 32)).await;
    let e = c
        .start_run(req(pb::StartRunRequest {
            run_id: "once".into(),
            spec: Some(small(1, 32)),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::AlreadyExists);
    watch_to_end(c, "once").await;
}

/// Plays one episode over the stream: sends the start, then asks `policy` for each action.
async fn play(
    c: &mut CommsTrainerClient<Channel>,
    start: pb::PlayStart,
    mut policy: impl FnMut(&pb::PlayOutput) -> u32,
) -> Result<Vec<pb::PlayOutput>, tonic::Status> {
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(pb::PlayInput {
        input: Some(pb::play_input::Input::Start(start)),
    })
    .await
    .unwrap();
    let mut out = c
        .play_episode(req(tokio_stream::wrappers::ReceiverStream::new(rx)))
        .await?
        .into_inner();
    let mut seen = Vec::new();
    while let Some(o) = out.message().await? {
        let done = o.done;
        let a = policy(&o);
        seen.push(o);
        if done {
            break;
        }
        tx.send(pb::PlayInput {
            input: Some(pb::play_input::Input::Action(pb::PlayAction { action: a })),
        })
        .await
        .unwrap();
    }
    Ok(seen)
}

/// A speaker trained (tabular, cheap talk, against the obeying listener of the sanity check)
/// steers a scripted client in the listener's seat that obeys its messages (action m - 1 on
/// message m > 0, ahead on null): every goal is reached.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scripted_listener_follows_a_trained_speaker_to_the_goal() {
    let mut s = start(limits(1)).await;
    let c = &mut s.client;
    let spec = pb::RunSpec {
        env: "tmaze".into(),
        regime: "cheap-talk".into(),
        visibility: "partial".into(),
        seed: 1,
        steps: 20_000,
        envs: 8,
        gamma: Some(0.9),
        oracle_listener: true,
        speaker_table: true,
        // The settings this test was written with (before session 8's defaults).
        epsilon_start: Some(0.5),
        epsilon_decay_steps: Some(100_000),
        replay: Some(0),
        epochs: Some(2),
        ..Default::default()
    };
    start_run(c, "speaker", spec).await;
    let last = watch_to_end(c, "speaker").await.pop().unwrap();
    assert_eq!(last.state, "completed", "{last:?}");
    let obey = |o: &pb::PlayOutput| match o.message {
        Some(m) if m > 0 => m - 1,
        _ => 0,
    };
    let mut goals = std::collections::BTreeSet::new();
    for seed in 0..12 {
        let start = pb::PlayStart {
            run_id: "speaker".into(),
            seat: "listener".into(),
            seed,
        };
        let seen = play(c, start, obey).await.unwrap();
        let end = seen.last().unwrap();
        assert!(end.done && end.reached, "seed {seed}: {end:?}");
        assert!(end.step <= 20, "seed {seed}: {} steps", end.step);
        assert_eq!(seen[0].listener_view.len(), 9);
        assert!(
            seen.iter().all(|o| o.message.is_some()),
            "cheap talk: a message every step"
        );
        goals.insert(seen[0].board.find('G').unwrap());
    }
    assert!(goals.len() >= 3, "only {} goals drawn", goals.len());

    // An action outside the action set, a bad seat, an unknown run.
    let start = |seat: &str, run: &str| pb::PlayStart {
        run_id: run.into(),
        seat: seat.into(),
        seed: 1,
    };
    let e = play(c, start("listener", "speaker"), |_| 7)
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("action = 7"), "{e:?}");
    let e = play(c, start("speaker", "speaker"), |_| 5)
        .await
        .unwrap_err();
    assert!(
        e.code() == Code::InvalidArgument && e.message().contains("symbols are 0 (null) to 4"),
        "{e:?}"
    );
    let e = play(c, start("referee", "speaker"), |_| 0)
        .await
        .unwrap_err();
    assert!(
        e.code() == Code::InvalidArgument && e.message().contains("seat"),
        "{e:?}"
    );
    let e = play(c, start("listener", "nobody"), |_| 0)
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
}

/// A served run whose server process is killed with SIGKILL mid-way is `interrupted` when
/// the service opens its store again, and ResumeRun continues it from its last checkpoint
/// to exactly the result of an uninterrupted run with the same seed. The server is this
/// test binary run again as a child process.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_served_run_killed_with_its_server_resumes_to_the_uninterrupted_result() {
    // A release build steps about ten times faster: the run is longer there, so that the
    // cancel below still lands while the run is under way.
    const STEPS: u64 = if cfg!(debug_assertions) { 1920 } else { 19_200 };
    if let Ok(dir) = std::env::var("COMMS_CHILD_SERVER_DIR") {
        // The child: serve on a free port, say which, and train until killed.
        let dir = std::path::PathBuf::from(dir);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = listener.local_addr().unwrap().port();
        let svc = Service::open(&dir, limits(1)).await.unwrap();
        std::fs::write(dir.join("port.tmp"), port.to_string()).unwrap();
        std::fs::rename(dir.join("port.tmp"), dir.join("port")).unwrap();
        let limits = dyad_kit::server::Limits::default();
        dyad_comms_trainer::serve_service(listener, svc, &limits, std::future::pending())
            .await
            .unwrap();
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "a_served_run_killed_with_its_server_resumes_to_the_uninterrupted_result",
            "--nocapture",
        ])
        .env("COMMS_CHILD_SERVER_DIR", dir.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let port_file = dir.path().join("port");
    let t0 = std::time::Instant::now();
    while !port_file.exists() {
        assert!(
            t0.elapsed().as_secs() < 60,
            "the child server did not start"
        );
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
    let port: u16 = std::fs::read_to_string(&port_file)
        .unwrap()
        .parse()
        .unwrap();
    let mut c = connect(([127, 0, 0, 1], port).into()).await;
    start_run(&mut c, "served", small(21, STEPS)).await;
    let ck = dir.path().join("comms/served/checkpoint.json");
    while !ck.exists() {
        assert!(t0.elapsed().as_secs() < 120, "no checkpoint written");
        tokio::time::sleep(std::time::Duration::from_millis(2)).await;
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    drop(c);

    let mut s = start_at(dir.path(), limits(1)).await;
    let c = &mut s.client;
    let r = details(c, "served").await;
    assert_eq!(r.state, "interrupted", "{r:?}");
    assert!(
        r.steps_done < STEPS,
        "killed at {} of {STEPS}",
        r.steps_done
    );
    c.resume_run(req(pb::ResumeRunRequest {
        run_id: "served".into(),
    }))
    .await
    .unwrap();
    assert_eq!(
        watch_to_end(c, "served").await.pop().unwrap().state,
        "completed"
    );
    start_run(c, "whole", small(21, STEPS)).await;
    assert_eq!(
        watch_to_end(c, "whole").await.pop().unwrap().state,
        "completed"
    );
    let (cut, whole) = (details(c, "served").await, details(c, "whole").await);
    assert_eq!(cut.metrics, whole.metrics);
    assert_eq!(cut.curve, whole.curve);
    assert_eq!(cut.protocol, whole.protocol);
    assert_eq!(cut.steps_done, STEPS);
}
