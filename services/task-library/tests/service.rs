//! The gRPC service against a real server on 127.0.0.1:0 with its store in a temp dir, or,
//! when `DYAD_TEST_PG_URL` is set (`scripts/pg-test.sh cargo test -p dyad-task-library`), in
//! a fresh PostgreSQL database named by a database URL file.

#[path = "../../records/tests/support/pg.rs"]
mod pg;

use dyad_proto::tasks::v1 as pb;
use pb::task_library_client::TaskLibraryClient;
use tonic::Code;
use tonic::transport::Channel;

struct Server {
    client: TaskLibraryClient<Channel>,
    _dir: tempfile::TempDir,
    _stop: tokio::sync::oneshot::Sender<()>,
}

async fn start() -> Server {
    let dir = tempfile::tempdir().unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let path = dir.path().to_path_buf();
    let url_file = if pg::suite_on_postgres() {
        let url = pg::fresh_database("service").await.unwrap();
        let f = dir.path().join("database-url");
        std::fs::write(&f, format!("{url}\n")).unwrap();
        Some(f)
    } else {
        None
    };
    tokio::spawn(async move {
        let limits = dyad_kit::server::Limits::default();
        dyad_task_library::serve_url(listener, &path, url_file.as_deref(), &limits, async {
            let _ = rx.await;
        })
        .await
        .unwrap();
    });
    let channel = loop {
        // The listener is bound already, so the connection succeeds once serve runs.
        match Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
        {
            Ok(c) => break c,
            Err(_) => tokio::task::yield_now().await,
        }
    };
    Server {
        client: TaskLibraryClient::new(channel),
        _dir: dir,
        _stop: stop,
    }
}

fn plane_task(id: &str, order: u32) -> pb::CreateTaskRequest {
    let dim = |name: &str| pb::Dimension {
        name: name.into(),
        unit: "m".into(),
        lo: 0.0,
        hi: 1.0,
        wraps: false,
    };
    pb::CreateTaskRequest {
        task: Some(pb::Task {
            task_id: id.into(),
            name: "reach".into(),
            dimensions: vec![dim("x"), dim("y")],
            order,
            created_at: String::new(),
        }),
    }
}

fn demo(
    task: &str,
    label: pb::Label,
    t: Vec<f64>,
    values: Vec<f64>,
) -> pb::AddDemonstrationRequest {
    pb::AddDemonstrationRequest {
        task_id: task.into(),
        label: label as i32,
        weight: 1.0,
        demonstrator: "sim-7".into(),
        device: "keyboard".into(),
        recorded_at: "2026-12-14T21:00:00Z".into(),
        samples: Some(pb::add_demonstration_request::Samples::Trajectory(
            pb::Trajectory { t, values },
        )),
        format: 0,
    }
}

fn line(n: usize, from: [f64; 2], to: [f64; 2]) -> (Vec<f64>, Vec<f64>) {
    let t = (0..n).map(|j| j as f64 * 0.05).collect();
    let v = (0..n)
        .flat_map(|j| {
            let a = j as f64 / (n - 1) as f64;
            [
                from[0] + a * (to[0] - from[0]),
                from[1] + a * (to[1] - from[1]),
            ]
        })
        .collect();
    (t, v)
}

async fn count(c: &mut TaskLibraryClient<Channel>, task: &str) -> usize {
    c.list_demonstrations(pb::ListDemonstrationsRequest {
        task_id: task.into(),
    })
    .await
    .unwrap()
    .into_inner()
    .demonstrations
    .len()
}

#[tokio::test]
async fn tasks_demonstrations_definitions_plan_and_evaluate() {
    let mut s = start().await;
    let c = &mut s.client;
    let task = c
        .create_task(plane_task("reach-1", 6))
        .await
        .unwrap()
        .into_inner();
    assert!(!task.created_at.is_empty());
    // Idempotent repeat; other content under the id is refused.
    c.create_task(plane_task("reach-1", 6)).await.unwrap();
    let e = c.create_task(plane_task("reach-1", 7)).await.unwrap_err();
    assert_eq!(e.code(), Code::AlreadyExists);

    let (t, v) = line(100, [0.1, 0.1], [0.9, 0.9]);
    let pos = c
        .add_demonstration(demo("reach-1", pb::Label::Positive, t, v))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(pos.demonstration_id.len(), 32);
    assert_eq!(pos.samples, 100);
    // CSV import; export and re-import give the same content address.
    let csv = "t,y,x\n0,0.5,0.2\n0.5,0.55,0.3\n1.0,0.6,0.25\n";
    let mut r = demo("reach-1", pb::Label::Negative, vec![], vec![]);
    r.samples = Some(pb::add_demonstration_request::Samples::Text(csv.into()));
    r.format = pb::Format::Csv as i32;
    let neg = c.add_demonstration(r.clone()).await.unwrap().into_inner();
    for format in [pb::Format::Csv, pb::Format::Json] {
        let text = c
            .export_demonstration(pb::ExportDemonstrationRequest {
                demonstration_id: neg.demonstration_id.clone(),
                format: format as i32,
            })
            .await
            .unwrap()
            .into_inner()
            .text;
        let mut again = r.clone();
        again.samples = Some(pb::add_demonstration_request::Samples::Text(text));
        again.format = format as i32;
        let back = c.add_demonstration(again).await.unwrap().into_inner();
        assert_eq!(
            back.demonstration_id, neg.demonstration_id,
            "{format:?} round trip"
        );
    }
    let got = c
        .get_demonstration(pb::GetDemonstrationRequest {
            demonstration_id: neg.demonstration_id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        got.trajectory.unwrap().values,
        vec![0.2, 0.5, 0.3, 0.55, 0.25, 0.6]
    );
    assert_eq!(count(c, "reach-1").await, 2);

    // Definitions are versioned by their set of demonstrations.
    let req = |ids: Vec<String>| pb::GetDefinitionRequest {
        task_id: "reach-1".into(),
        demonstration_ids: ids,
        image_width: 16,
        image_height: 8,
        ..Default::default()
    };
    let d1 = c
        .get_definition(req(vec![pos.demonstration_id.clone()]))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((d1.version, d1.kind.as_str()), (1, "posonly"));
    let d2 = c.get_definition(req(vec![])).await.unwrap().into_inner();
    assert_eq!((d2.version, d2.kind.as_str()), (2, "posneg"));
    assert_eq!(d2.coefficients.len(), 49);
    let img = d2.image.unwrap();
    assert_eq!((img.width, img.height, img.values.len()), (16, 8, 128));
    let again = c
        .get_definition(req(vec![pos.demonstration_id.clone()]))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again.version, 1);
    assert_eq!(again.coefficients, d1.coefficients);

    // Evaluate: the positive demonstration against the posonly version is 0.
    let (t, v) = line(100, [0.1, 0.1], [0.9, 0.9]);
    let m = c
        .evaluate(pb::EvaluateRequest {
            task_id: "reach-1".into(),
            version: 1,
            trajectory: Some(pb::Trajectory { t, values: v }),
        })
        .await
        .unwrap()
        .into_inner();
    assert!(m.ergodic_metric.abs() < 1e-20, "{}", m.ergodic_metric);

    // Plan: one message per step, each with a state, a control and a solve time.
    let plan = pb::PlanRequest {
        task_id: "reach-1".into(),
        version: 0,
        model: "double-integrator".into(),
        initial_state: vec![0.2, 0.2, 0.0, 0.0],
        steps: 5,
        horizon: Some(8),
        obstacles: vec![],
        negative_density_weight: None,
    };
    let mut stream = c.plan(plan.clone()).await.unwrap().into_inner();
    let mut n = 0;
    while let Some(step) = stream.message().await.unwrap() {
        assert_eq!(step.index, n);
        assert_eq!((step.state.len(), step.control.len()), (4, 2));
        assert!(step.solve_seconds > 0.0);
        n += 1;
    }
    assert_eq!(n, 5);

    // The same with the negative-density penalty on (the cleaning study's weight): the
    // request carries it to the planner, which plans every step.
    let mut stream = c
        .plan(pb::PlanRequest {
            negative_density_weight: Some(100.0),
            ..plan
        })
        .await
        .unwrap()
        .into_inner();
    let mut n = 0;
    while let Some(step) = stream.message().await.unwrap() {
        assert_eq!(step.index, n);
        assert!(step.state.iter().all(|x| x.is_finite()));
        n += 1;
    }
    assert_eq!(n, 5);
}

#[tokio::test]
async fn bad_input_is_refused_and_nothing_is_stored() {
    let mut s = start().await;
    let c = &mut s.client;
    for (order, why) in [(0, "order = 0"), (2000, "exceed the limit")] {
        let e = c.create_task(plane_task("bad", order)).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument);
        assert!(e.message().contains(why), "{}", e.message());
    }
    assert!(
        c.list_tasks(pb::ListTasksRequest {})
            .await
            .unwrap()
            .into_inner()
            .tasks
            .is_empty()
    );
    c.create_task(plane_task("t", 4)).await.unwrap();

    let cases = [
        // outside the bounds
        (
            vec![0.0, 1.0],
            vec![0.5, 0.5, 0.5, 1.5],
            "outside the bounds",
        ),
        // mismatched dimensions (3 values for 1 sample of a 2-D task)
        (vec![0.0, 1.0], vec![0.5, 0.5, 0.5], "values per sample"),
        // non-increasing timestamps
        (
            vec![0.0, 1.0, 1.0],
            vec![0.1, 0.1, 0.2, 0.2, 0.3, 0.3],
            "strictly increase",
        ),
    ];
    for (t, v, why) in cases {
        let e = c
            .add_demonstration(demo("t", pb::Label::Positive, t, v))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{why}");
        assert!(e.message().contains(why), "{}", e.message());
    }
    let mut unlabelled = demo(
        "t",
        pb::Label::Positive,
        vec![0.0, 1.0],
        vec![0.1, 0.1, 0.2, 0.2],
    );
    unlabelled.label = 0;
    assert_eq!(
        c.add_demonstration(unlabelled).await.unwrap_err().code(),
        Code::InvalidArgument
    );
    let e = c
        .add_demonstration(demo(
            "nope",
            pb::Label::Positive,
            vec![0.0, 1.0],
            vec![0.1; 4],
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert_eq!(count(c, "t").await, 0, "nothing stored half-way");

    // No definition yet: plan and evaluate say so.
    let plan = |model: &str, horizon: Option<u32>, steps: u32| pb::PlanRequest {
        task_id: "t".into(),
        version: 0,
        model: model.into(),
        initial_state: vec![],
        steps,
        horizon,
        obstacles: vec![],
        negative_density_weight: None,
    };
    let e = c
        .plan(plan("double-integrator", None, 3))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    c.add_demonstration(demo(
        "t",
        pb::Label::Positive,
        vec![0.0, 1.0],
        vec![0.1, 0.1, 0.2, 0.2],
    ))
    .await
    .unwrap();
    c.get_definition(pb::GetDefinitionRequest {
        task_id: "t".into(),
        ..Default::default()
    })
    .await
    .unwrap();
    let e = c.plan(plan("unicycle", None, 3)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("unicycle"), "{}", e.message());
    let e = c
        .plan(plan("double-integrator", Some(0), 3))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("horizon = 0"), "{}", e.message());
    for w in [-1.0, f64::NAN, f64::INFINITY] {
        let e = c
            .plan(pb::PlanRequest {
                negative_density_weight: Some(w),
                ..plan("double-integrator", None, 3)
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument);
        assert!(
            e.message().starts_with("negative_density_weight = "),
            "{}",
            e.message()
        );
    }
    let e = c
        .plan(plan("double-integrator", None, 0))
        .await
        .unwrap_err();
    assert!(e.message().starts_with("steps = 0"), "{}", e.message());
    let e = c
        .get_definition(pb::GetDefinitionRequest {
            task_id: "t".into(),
            beta: Some(1.0),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert!(e.message().starts_with("beta = 1"), "{}", e.message());
    let e = c
        .get_definition(pb::GetDefinitionRequest {
            task_id: "t".into(),
            image_width: 5000,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert!(e.message().starts_with("width = 5000"), "{}", e.message());
    // Only the one good request made a version.
    let d = c
        .get_definition(pb::GetDefinitionRequest {
            task_id: "t".into(),
            ..Default::default()
        })
        .await
        .unwrap();
    assert_eq!(d.into_inner().version, 1);
}
