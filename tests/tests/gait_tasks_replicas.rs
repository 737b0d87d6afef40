//! Gait and task library replicas behind the gateway (issue 14).
//!
//! Two gait replicas and two task library replicas run as child processes of this test
//! binary (`DYAD_RESEARCH_CHILD`, serving exactly as `dyad serve gait|task-library` does),
//! each pair on one data directory, so on one SQLite file per store. The gateway, in this
//! process, serves both services as pass-throughs balanced over the pairs; every call of the
//! test goes through it, except the dedupe checks, which call the two replicas of a store at
//! once, directly, to show that the writes the gateway repeats are deduped across processes.
//!
//! Under a load of concurrent calls (unary calls, Plan and Classify streams), replica B of
//! each service is killed with SIGKILL. Every unary call answers, with the answer of an
//! undisturbed call; every stream started after the kill is complete and correct; a stream
//! in flight at the kill either completes or, only if its replica had already sent part of
//! it, ends with the documented UNAVAILABLE (the gateway does not repeat what reached the
//! caller). Fits right after the kill each answer, and the model's versions count the
//! answered fits exactly (none stored twice). Then B comes back on its address and A is
//! killed: the calls still answer, so B is back in the balance.

#![allow(
    clippy::unwrap_used,
    reason = "a failed step fails the test, as an assert does"
)]

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use dyad_cli::platform::{Context, Service};
use dyad_gateway::clinic::Downstream;
use dyad_kit::auth::{Caller, Role};
use dyad_kit::client::Replicas;
use dyad_kit::server::Limits;
use dyad_proto::gait::v1 as gpb;
use dyad_proto::tasks::v1 as tpb;
use dyad_tests::kill::{listener, serve, serve_child, spawn_child};
use tonic::transport::Channel;

type Gait = gpb::gait_client::GaitClient<Channel>;
type Tasks = tpb::task_library_client::TaskLibraryClient<Channel>;

const CHILD_ENV: &str = "DYAD_RESEARCH_CHILD";
const TASK: &str = "reach-r";
const MODEL: &str = "walker";
const PLAN_STEPS: u32 = 5;
const CLASSIFY_BATCH: usize = 100;

/// A replica: `<gait|task-library> <addr> <data dir>`; serves until killed.
#[test]
#[ignore = "the child process of gait_and_task_replicas_survive_a_kill"]
fn research_replica_child() {
    let Ok(args) = std::env::var(CHILD_ENV) else {
        panic!("run by gait_and_task_replicas_survive_a_kill only");
    };
    let a: Vec<&str> = args.split(' ').collect();
    let service = Service::from_name(a[0]).unwrap();
    let addr: SocketAddr = a[1].parse().unwrap();
    let dir = PathBuf::from(a[2]);
    serve_child(service, addr, move |addr| Context {
        data_dir: dir,
        // Gait and the task library call nothing.
        down: Downstream::new(addr, addr, Replicas::one(addr)),
        records_database_url_file: None,
        records_database_url: None,
    });
}

fn researcher() -> Caller {
    Caller {
        actor: "res-1".into(),
        role: Role::Researcher,
    }
}

fn req<T>(msg: T) -> tonic::Request<T> {
    researcher().request(msg)
}

struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Child {
    fn kill(&mut self) {
        self.0.kill().unwrap();
        self.0.wait().unwrap();
    }
}

fn replica(service: &str, addr: &str, dir: &std::path::Path) -> (Child, SocketAddr) {
    let args = format!("{service} {addr} {}", dir.display());
    let (c, a) = spawn_child("research_replica_child", (CHILD_ENV, &args));
    (Child(c), a)
}

async fn channel(addr: SocketAddr) -> Channel {
    Channel::from_shared(format!("http://{addr}"))
        .unwrap()
        .connect()
        .await
        .unwrap()
}

fn gait(ch: &Channel) -> Gait {
    dyad_kit::with_message_limits!(Gait::new(ch.clone()))
}

fn tasks(ch: &Channel) -> Tasks {
    dyad_kit::with_message_limits!(Tasks::new(ch.clone()))
}

fn plane_task() -> tpb::CreateTaskRequest {
    let dim = |name: &str| tpb::Dimension {
        name: name.into(),
        unit: "m".into(),
        lo: 0.0,
        hi: 1.0,
        wraps: false,
    };
    tpb::CreateTaskRequest {
        task: Some(tpb::Task {
            task_id: TASK.into(),
            name: "reach".into(),
            dimensions: vec![dim("x"), dim("y")],
            order: 6,
            created_at: String::new(),
        }),
    }
}

fn line(n: usize, from: [f64; 2], to: [f64; 2]) -> tpb::Trajectory {
    let t = (0..n).map(|j| j as f64 * 0.05).collect();
    let values = (0..n)
        .flat_map(|j| {
            let a = j as f64 / (n - 1) as f64;
            [
                from[0] + a * (to[0] - from[0]),
                from[1] + a * (to[1] - from[1]),
            ]
        })
        .collect();
    tpb::Trajectory { t, values }
}

fn demo(label: tpb::Label, traj: tpb::Trajectory) -> tpb::AddDemonstrationRequest {
    tpb::AddDemonstrationRequest {
        task_id: TASK.into(),
        label: label as i32,
        weight: 1.0,
        demonstrator: "sim-7".into(),
        device: "keyboard".into(),
        recorded_at: "2026-12-15T12:00:00Z".into(),
        samples: Some(tpb::add_demonstration_request::Samples::Trajectory(traj)),
        format: 0,
    }
}

fn definition_request(ids: Vec<String>) -> tpb::GetDefinitionRequest {
    tpb::GetDefinitionRequest {
        task_id: TASK.into(),
        demonstration_ids: ids,
        image_width: 8,
        image_height: 8,
        ..Default::default()
    }
}

fn plan_request() -> tpb::PlanRequest {
    tpb::PlanRequest {
        task_id: TASK.into(),
        version: 1,
        model: "double-integrator".into(),
        initial_state: vec![0.2, 0.2, 0.0, 0.0],
        steps: PLAN_STEPS,
        horizon: Some(8),
        obstacles: vec![],
        negative_density_weight: None,
    }
}

fn walking_request(duration_s: f64, seed: u64) -> gpb::GenerateWalkingRequest {
    gpb::GenerateWalkingRequest {
        sample_rate_hz: 100.0,
        duration_s,
        seed,
        ..Default::default()
    }
}

/// A Plan through `c`, checked complete: steps 0..PLAN_STEPS once each, in order, with
/// 4-D states and 2-D controls, times increasing. Errors are returned with how many steps
/// had arrived.
async fn plan(c: &mut Tasks) -> Result<(), (usize, tonic::Status)> {
    let mut s = c
        .plan(req(plan_request()))
        .await
        .map_err(|e| (0, e))?
        .into_inner();
    let mut n = 0u32;
    let mut t = f64::NEG_INFINITY;
    loop {
        match s.message().await {
            Ok(Some(step)) => {
                assert_eq!(step.index, n, "Plan steps in order, none twice");
                assert_eq!((step.state.len(), step.control.len()), (4, 2));
                assert!(step.state.iter().all(|v| v.is_finite()));
                assert!(step.t > t, "time increases");
                t = step.t;
                n += 1;
            }
            Ok(None) => break,
            Err(e) => return Err((n as usize, e)),
        }
    }
    assert_eq!(n, PLAN_STEPS, "a Plan stream is complete");
    Ok(())
}

/// Classifies `samples` (interleaved, `channels` per sample) through `c` in batches;
/// returns every mode, or the error with how many responses had arrived.
async fn classify(
    c: &mut Gait,
    model_id: &str,
    samples: &[f64],
    channels: usize,
) -> Result<Vec<u32>, (usize, tonic::Status)> {
    let mut msgs = vec![gpb::ClassifyRequest {
        kind: Some(gpb::classify_request::Kind::Start(gpb::ClassifyStart {
            model_id: model_id.into(),
        })),
    }];
    for chunk in samples.chunks(CLASSIFY_BATCH * channels) {
        msgs.push(gpb::ClassifyRequest {
            kind: Some(gpb::classify_request::Kind::Samples(gpb::SampleBatch {
                values: chunk.to_vec(),
            })),
        });
    }
    let mut s = c
        .classify(req(tokio_stream::iter(msgs)))
        .await
        .map_err(|e| (0, e))?
        .into_inner();
    let mut modes = Vec::new();
    let mut responses = 0;
    loop {
        match s.message().await {
            Ok(Some(r)) => {
                assert_eq!(r.first_index as usize, modes.len(), "no batch twice");
                modes.extend(r.modes);
                responses += 1;
            }
            Ok(None) => return Ok(modes),
            Err(e) => return Err((responses, e)),
        }
    }
}

/// Samples of `ts` interleaved, one row per sample.
fn interleave(ts: &dyad_proto::common::v1::TimeSeries) -> Vec<f64> {
    let n = ts.channels[0].values.len();
    (0..n)
        .flat_map(|i| ts.channels.iter().map(move |c| c.values[i]))
        .collect()
}

/// What an undisturbed run answers, to compare the calls under the kill with.
struct Reference {
    walking: gpb::GenerateWalkingResponse,
    demo_id: String,
    definition: tpb::TaskDefinition,
    metric: f64,
    model_id: String,
    samples: Vec<f64>,
    channels: usize,
    modes: Vec<u32>,
}

/// One round of the load: every call kind once, checked against `r`. Unary failures
/// panic; stream failures are returned with what had arrived and when the stream started.
async fn round(
    g: &mut Gait,
    t: &mut Tasks,
    r: &Reference,
) -> Vec<(&'static str, Instant, usize, tonic::Status)> {
    let mut stream_failures = Vec::new();
    let w = g
        .generate_walking(req(walking_request(5.0, 3)))
        .await
        .unwrap_or_else(|e| panic!("GenerateWalking: {e:?}"))
        .into_inner();
    assert_eq!(w, r.walking, "GenerateWalking answers as undisturbed");
    let info = g
        .get_model(req(gpb::GetModelRequest {
            model_id: r.model_id.clone(),
        }))
        .await
        .unwrap_or_else(|e| panic!("GetModel: {e:?}"))
        .into_inner();
    assert_eq!(info.model_id, r.model_id);
    let d = t
        .add_demonstration(req(demo(
            tpb::Label::Positive,
            line(60, [0.1, 0.1], [0.9, 0.9]),
        )))
        .await
        .unwrap_or_else(|e| panic!("AddDemonstration: {e:?}"))
        .into_inner();
    assert_eq!(
        d.demonstration_id, r.demo_id,
        "the same content, the same id"
    );
    let def = t
        .get_definition(req(definition_request(vec![r.demo_id.clone()])))
        .await
        .unwrap_or_else(|e| panic!("GetDefinition: {e:?}"))
        .into_inner();
    assert_eq!(
        def.version, r.definition.version,
        "a set seen before keeps its version"
    );
    assert_eq!(def.coefficients, r.definition.coefficients);
    let m = t
        .evaluate(req(tpb::EvaluateRequest {
            task_id: TASK.into(),
            version: 1,
            trajectory: Some(line(40, [0.2, 0.8], [0.8, 0.2])),
        }))
        .await
        .unwrap_or_else(|e| panic!("Evaluate: {e:?}"))
        .into_inner();
    assert_eq!(
        m.ergodic_metric, r.metric,
        "Evaluate answers as undisturbed"
    );
    let started = Instant::now();
    if let Err((n, e)) = plan(t).await {
        stream_failures.push(("Plan", started, n, e));
    }
    let started = Instant::now();
    match classify(g, &r.model_id, &r.samples, r.channels).await {
        Ok(modes) => assert_eq!(modes, r.modes, "Classify answers as undisturbed"),
        Err((n, e)) => stream_failures.push(("Classify", started, n, e)),
    }
    stream_failures
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gait_and_task_replicas_survive_a_kill() {
    dyad_kit::telemetry::init();
    let gait_dir = tempfile::tempdir().unwrap();
    let tasks_dir = tempfile::tempdir().unwrap();
    let (mut gait_a, ga) = replica("gait", "127.0.0.1:0", gait_dir.path());
    let (mut gait_b, gb) = replica("gait", "127.0.0.1:0", gait_dir.path());
    let (mut tasks_a, ta) = replica("task-library", "127.0.0.1:0", tasks_dir.path());
    let (mut tasks_b, tb) = replica("task-library", "127.0.0.1:0", tasks_dir.path());

    // The gateway: the clinic's services are not used here (nothing listens there).
    let lg = listener().await;
    let gateway = lg.local_addr().unwrap();
    let unused = gateway;
    let gw_dir = tempfile::tempdir().unwrap();
    let ctx = Context {
        data_dir: gw_dir.path().to_path_buf(),
        down: Downstream::new(unused, unused, Replicas::one(unused))
            .with_gait_replicas(Replicas::new(&[ga, gb]).unwrap())
            .with_tasks_replicas(Replicas::new(&[ta, tb]).unwrap()),
        records_database_url_file: None,
        records_database_url: None,
    };
    let gw = serve(Service::Gateway, lg, &ctx, &Limits::default());
    let ch = channel(gateway).await;
    let (mut g, mut t) = (gait(&ch), tasks(&ch));

    // A clinician may not reach the research services through the gateway.
    let clinician = dyad_tests::clinician();
    let e = t
        .list_tasks(clinician.request(tpb::ListTasksRequest {}))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::PermissionDenied, "{e:?}");

    // The stores dedupe across processes: the same writes on both replicas at once.
    let (mut t_a, mut t_b) = (tasks(&channel(ta).await), tasks(&channel(tb).await));
    let (x, y) = tokio::join!(
        t_a.create_task(req(plane_task())),
        t_b.create_task(req(plane_task()))
    );
    assert_eq!(
        x.unwrap().into_inner().created_at,
        y.unwrap().into_inner().created_at,
        "one task, stored once"
    );
    let pos = demo(tpb::Label::Positive, line(60, [0.1, 0.1], [0.9, 0.9]));
    let (x, y) = tokio::join!(
        t_a.add_demonstration(req(pos.clone())),
        t_b.add_demonstration(req(pos.clone()))
    );
    let (x, y) = (x.unwrap().into_inner(), y.unwrap().into_inner());
    assert_eq!(x.demonstration_id, y.demonstration_id);
    assert_eq!(x.created_at, y.created_at, "stored once");
    let neg = demo(tpb::Label::Negative, line(60, [0.9, 0.1], [0.1, 0.9]));
    t.add_demonstration(req(neg)).await.unwrap();
    let (x, y) = tokio::join!(
        t_a.get_definition(req(definition_request(vec![pos_id(&x)]))),
        t_b.get_definition(req(definition_request(vec![pos_id(&x)])))
    );
    let (d1, d1b) = (x.unwrap().into_inner(), y.unwrap().into_inner());
    assert_eq!((d1.version, d1b.version), (1, 1), "one version for one set");
    let listed = t
        .list_demonstrations(req(tpb::ListDemonstrationsRequest {
            task_id: TASK.into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .demonstrations;
    assert_eq!(listed.len(), 2, "two demonstrations, none twice");

    // The reference answers, through the gateway, before anything fails.
    let walking = g
        .generate_walking(req(walking_request(5.0, 3)))
        .await
        .unwrap()
        .into_inner();
    let train = g
        .generate_walking(req(walking_request(20.0, 1)))
        .await
        .unwrap()
        .into_inner()
        .kinematics
        .unwrap();
    let fit_request = gpb::FitRequest {
        name: MODEL.into(),
        series: Some(train.clone()),
        params: Some(gpb::FitParams {
            overlap: Some(0.8),
            ..Default::default()
        }),
    };
    let t0 = Instant::now();
    let fit = g.fit(req(fit_request.clone())).await.unwrap().into_inner();
    let fit_time = t0.elapsed();
    let model_id = fit.model.unwrap().model_id;
    assert_eq!(model_id, format!("{MODEL}@1"));
    let channels = walking.kinematics.as_ref().unwrap().channels.len();
    let samples = interleave(walking.kinematics.as_ref().unwrap());
    let modes = classify(&mut g, &model_id, &samples, channels)
        .await
        .unwrap();
    assert_eq!(modes.len() * channels, samples.len());
    let metric = t
        .evaluate(req(tpb::EvaluateRequest {
            task_id: TASK.into(),
            version: 1,
            trajectory: Some(line(40, [0.2, 0.8], [0.8, 0.2])),
        }))
        .await
        .unwrap()
        .into_inner()
        .ergodic_metric;
    plan(&mut t).await.unwrap();
    let r = Arc::new(Reference {
        walking,
        demo_id: pos_id(&d1_demo(&listed, tpb::Label::Positive)),
        definition: d1,
        metric,
        model_id,
        samples,
        channels,
        modes,
    });

    // A client's deadline bounds the call through the gateway: a long walk asked with 30 ms
    // to spare gets DEADLINE_EXCEEDED from the gateway, naming gait, within about that.
    let mut short = req(walking_request(600.0, 9));
    short.set_timeout(Duration::from_millis(30));
    let t0 = Instant::now();
    let e = g.generate_walking(short).await.unwrap_err();
    assert!(
        dyad_kit::deadline::is_expired(&e),
        "the deadline passed: {e:?}"
    );
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());

    // The load: three clients making every kind of call until told to stop.
    let stop = Arc::new(AtomicBool::new(false));
    let mut workers = Vec::new();
    for _ in 0..3 {
        let (ch, r, stop) = (ch.clone(), r.clone(), stop.clone());
        workers.push(tokio::spawn(async move {
            let (mut g, mut t) = (gait(&ch), tasks(&ch));
            let mut rounds = 0u32;
            let mut failures = Vec::new();
            while !stop.load(Ordering::Relaxed) {
                failures.extend(round(&mut g, &mut t, &r).await);
                rounds += 1;
            }
            (rounds, failures)
        }));
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    gait_b.kill();
    tasks_b.kill();
    let killed_at = Instant::now();

    // Fits right after the kill: each answers (one landing on the dead replica never
    // started, so it moves), and no fit is stored twice.
    let mut fits = 1;
    for _ in 0..2 {
        let f = g
            .fit(req(fit_request.clone()))
            .await
            .unwrap_or_else(|e| panic!("Fit after the kill: {e:?}"))
            .into_inner();
        fits += 1;
        assert_eq!(
            f.model.unwrap().version,
            fits,
            "each answered fit stored once"
        );
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    stop.store(true, Ordering::Relaxed);
    let mut rounds = 0;
    for w in workers {
        let (n, failures) = w.await.unwrap();
        rounds += n;
        for (rpc, started, got, e) in failures {
            // Only a stream in flight at the kill, which had already sent part of its answer,
            // may end early; and it says so.
            assert!(
                started < killed_at && got > 0,
                "{rpc} started {:?} after the kill with {got} messages failed: {e:?}",
                started.saturating_duration_since(killed_at)
            );
            assert_eq!(e.code(), tonic::Code::Unavailable, "{rpc}: {e:?}");
            assert!(e.message().contains("not repeated"), "{rpc}: {e:?}");
            eprintln!(
                "{rpc} in flight at the kill ended after {got} messages: {}",
                e.message()
            );
        }
    }
    eprintln!("{rounds} rounds of every call under the kill; a fit took {fit_time:?}");
    assert!(rounds >= 3, "the load ran ({rounds} rounds)");

    // B comes back on its address; A goes: the calls still answer, on B.
    let (gait_b2, gb2) = replica("gait", &gb.to_string(), gait_dir.path());
    let (tasks_b2, tb2) = replica("task-library", &tb.to_string(), tasks_dir.path());
    assert_eq!((gb2, tb2), (gb, tb));
    tokio::time::sleep(Duration::from_secs(1)).await;
    gait_a.kill();
    tasks_a.kill();
    for _ in 0..3 {
        let failures = round(&mut g, &mut t, &r).await;
        assert!(failures.is_empty(), "after the recovery: {failures:?}");
    }
    let f = g.fit(req(fit_request)).await.unwrap().into_inner();
    assert_eq!(
        f.model.unwrap().version,
        fits + 1,
        "a fit on B, stored once"
    );

    drop((g, t, ch, t_a, t_b));
    gw.stop().await;
    drop((gait_b2, tasks_b2));
}

fn pos_id(d: &tpb::Demonstration) -> String {
    d.demonstration_id.clone()
}

fn d1_demo(listed: &[tpb::Demonstration], label: tpb::Label) -> tpb::Demonstration {
    listed
        .iter()
        .find(|d| d.label == label as i32)
        .unwrap()
        .clone()
}
