//! Crash test (issue 14): a real `dyad serve records` child process takes a stream of trials
//! from concurrent writers and is killed with SIGKILL mid-write, several times; after the
//! last restart every acknowledged trial is there, whole, and no trial is half-written
//! (channels without their trial, a trial with a missing or short channel, a trial without
//! its audit row). On SQLite and on PostgreSQL.
//!
//! It runs the `dyad` binary of the same target directory (`DYAD_BIN` overrides): build it
//! first with `cargo build -p dyad-cli`. Without it the test says so and is skipped.

#[path = "support/pg.rs"]
mod pg;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dyad_kit::auth::Role;
use dyad_proto::common::v1 as common;
use dyad_proto::records::v1 as pb;
use pb::records_client::RecordsClient;
use sqlx::Row as _;
use tonic::transport::Channel;

/// Kill-and-restart rounds.
const ROUNDS: u32 = 6;
/// Writers streaming trials at once (several writes are in flight when the kill lands).
const WRITERS: u32 = 4;
/// The series' channels.
const CHANNELS: [&str; 3] = ["fx", "fy", "lifted"];

fn dyad_bin() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("DYAD_BIN") {
        return Some(PathBuf::from(p));
    }
    // target/debug/deps/crash-HASH -> target/debug/dyad
    let exe = std::env::current_exe().ok()?;
    let bin = exe.parent()?.parent()?.join("dyad");
    bin.is_file().then_some(bin)
}

/// Samples of the trial with this ordinal: its length and values follow from the ordinal, so
/// any stored trial can be checked whole, acknowledged or not.
fn samples(ordinal: u32) -> usize {
    200 + (ordinal as usize * 37) % 2000
}

fn trial(ordinal: u32) -> pb::Trial {
    let n = samples(ordinal);
    let o = f64::from(ordinal);
    let ch = |name: &str, unit: &str, f: &dyn Fn(f64) -> f64| common::Channel {
        name: name.into(),
        unit: unit.into(),
        values: (0..n).map(|k| f(k as f64)).collect(),
    };
    pb::Trial {
        trial_id: format!("K{ordinal}"),
        session_id: "S1".into(),
        ordinal,
        conditions: Some(common::TrialConditions {
            task: common::Task::BallInBowl as i32,
            resonance_hz: 1.5,
            haptics: ordinal.is_multiple_of(2),
            ball: common::BallMotion::Moving as i32,
            side: common::Side::Left as i32,
            arm_role: common::ArmRole::Paretic as i32,
            loading_fraction: 0.35,
            duration_s: n as f64 / 100.0,
        }),
        status: "completed".into(),
        excluded: false,
        exclusion_reason: String::new(),
        series: Some(common::TimeSeries {
            sample_rate_hz: 100.0,
            start_time_s: 0.0,
            channels: vec![
                ch(CHANNELS[0], "N", &|k| (k * 0.01 + o).sin() * 3.7),
                ch(CHANNELS[1], "N", &|k| (k * 0.37 - o).cos() * 1e-7),
                ch(CHANNELS[2], "1", &|k| {
                    f64::from(u8::from(!(k as u64 + u64::from(ordinal)).is_multiple_of(7)))
                }),
            ],
        }),
        config_json: format!(r#"{{"ordinal": {ordinal}}}"#),
        seed: u64::MAX - u64::from(ordinal),
        created_at: String::new(),
        task_score: ordinal % 11,
    }
}

fn bits(t: &pb::Trial) -> Vec<Vec<u64>> {
    t.series
        .iter()
        .flat_map(|s| &s.channels)
        .map(|c| c.values.iter().map(|v| v.to_bits()).collect())
        .collect()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Where the records service keeps its data in this test.
struct Target {
    data_dir: PathBuf,
    /// PostgreSQL: the URL, handed over in a file (`--database-url-file`).
    url_file: Option<PathBuf>,
    /// What the checks open directly.
    check_url: String,
}

struct Server {
    child: Child,
    addr: SocketAddr,
}

fn start(bin: &Path, target: &Target, round: u32) -> Server {
    let addr = SocketAddr::from(([127, 0, 0, 1], free_port()));
    let log = std::fs::File::create(target.data_dir.join(format!("serve-{round}.log"))).unwrap();
    let mut cmd = Command::new(bin);
    cmd.args([
        "serve",
        "records",
        "--addr",
        &addr.to_string(),
        "--data-dir",
    ])
    .arg(&target.data_dir)
    .env_remove("DYAD_RECORDS_DATABASE_URL")
    .env_remove("DYAD_DATA_DIR")
    .env_remove("DYAD_ADDR")
    .stdin(Stdio::null())
    .stdout(log.try_clone().unwrap())
    .stderr(log);
    if let Some(file) = &target.url_file {
        cmd.arg("--database-url-file").arg(file);
    }
    Server {
        child: cmd.spawn().expect("spawn dyad serve records"),
        addr,
    }
}

async fn connect(server: &mut Server, target: &Target) -> RecordsClient<Channel> {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some(status) = server.child.try_wait().unwrap() {
            let logs: Vec<String> = std::fs::read_dir(&target.data_dir)
                .unwrap()
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().ends_with(".log"))
                .map(|e| std::fs::read_to_string(e.path()).unwrap_or_default())
                .collect();
            panic!("dyad serve records exited ({status}):\n{}", logs.join("\n"));
        }
        if let Ok(c) = RecordsClient::connect(format!("http://{}", server.addr)).await {
            return c.max_decoding_message_size(64 << 20);
        }
        assert!(Instant::now() < deadline, "records did not come up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn req<T>(token: &str, msg: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    dyad_kit::auth::set_bearer(r.metadata_mut(), token).unwrap();
    r
}

/// Writes until the server goes; returns the ordinals it acknowledged and whether a write
/// was refused or cut off (rather than never started).
async fn writer(
    mut client: RecordsClient<Channel>,
    token: String,
    first: u32,
    acked: Arc<Mutex<Vec<u32>>>,
) -> bool {
    for ordinal in first.. {
        match client.store_trial(req(&token, trial(ordinal))).await {
            Ok(r) => {
                assert!(r.into_inner().created, "K{ordinal} is new");
                acked.lock().unwrap().push(ordinal);
            }
            Err(_) => return true,
        }
    }
    false
}

async fn crash_and_check(bin: &Path, target: Target) {
    let (secret, _) =
        dyad_kit::tokens::create(&target.data_dir, Role::Admin, "crash-writer").expect("token");
    let token = secret.expose().to_string();
    let acked = Arc::new(Mutex::new(Vec::<u32>::new()));
    let mut cut_off = 0;

    for round in 0..ROUNDS {
        let mut server = start(bin, &target, round);
        let mut client = connect(&mut server, &target).await;
        if round == 0 {
            // The participant and session the trials belong to (retried until up).
            let deadline = Instant::now() + Duration::from_secs(60);
            loop {
                let p = pb::Participant {
                    participant_id: "P1".into(),
                    code: "CRASH01".into(),
                    age: 61,
                    sex: "female".into(),
                    dominant_hand: common::Side::Right as i32,
                    affected_side: common::Side::Left as i32,
                    years_since_stroke: 2.5,
                    group: common::Group::Stroke as i32,
                    created_at: String::new(),
                };
                match client.create_participant(req(&token, p)).await {
                    Ok(_) => break,
                    Err(e) if Instant::now() < deadline => {
                        eprintln!("waiting for records: {e}");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                    Err(e) => panic!("records never answered: {e}"),
                }
            }
            let s = pb::Session {
                session_id: "S1".into(),
                participant_id: "P1".into(),
                protocol: "crash-test".into(),
                status: String::new(),
                created_at: String::new(),
            };
            client.create_session(req(&token, s)).await.unwrap();
        }
        let before = acked.lock().unwrap().len();
        let mut writers = tokio::task::JoinSet::new();
        for w in 0..WRITERS {
            let first = round * 1_000_000 + w * 100_000;
            writers.spawn(writer(client.clone(), token.clone(), first, acked.clone()));
        }
        // Let writes flow (at least a few acknowledged), then kill at a varying moment.
        let deadline = Instant::now() + Duration::from_secs(60);
        while acked.lock().unwrap().len() < before + 3 {
            assert!(Instant::now() < deadline, "no write was acknowledged");
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        tokio::time::sleep(Duration::from_millis(50 + 97 * u64::from(round))).await;
        server.child.kill().expect("SIGKILL"); // std's kill is SIGKILL on Unix
        server.child.wait().unwrap();
        while let Some(r) = writers.join_next().await {
            cut_off += u32::from(r.unwrap());
        }
        eprintln!(
            "round {round}: {} trials acknowledged before SIGKILL",
            acked.lock().unwrap().len() - before
        );
    }
    assert!(
        cut_off >= ROUNDS,
        "every kill landed while writers were writing"
    );

    // Restart and check.
    let mut server = start(bin, &target, ROUNDS);
    let mut client = connect(&mut server, &target).await;
    let acked: Vec<u32> = acked.lock().unwrap().clone();
    let listed = loop {
        match client
            .list_trials(req(
                &token,
                pb::ListTrialsRequest {
                    session_id: "S1".into(),
                },
            ))
            .await
        {
            Ok(r) => break r.into_inner().trials,
            Err(e) if e.code() == tonic::Code::Unavailable => {
                tokio::time::sleep(Duration::from_millis(100)).await
            }
            Err(e) => panic!("list trials: {e}"),
        }
    };
    let stored: BTreeMap<u32, String> = listed
        .iter()
        .map(|t| (t.ordinal, t.trial_id.clone()))
        .collect();
    for o in &acked {
        assert!(
            stored.contains_key(o),
            "acknowledged trial K{o} is missing after restart"
        );
    }
    // Every stored trial, acknowledged or not, is whole and exactly what was sent.
    for (&ordinal, id) in &stored {
        let got = client
            .get_trial(req(
                &token,
                pb::GetTrialRequest {
                    trial_id: id.clone(),
                },
            ))
            .await
            .unwrap()
            .into_inner();
        let sent = trial(ordinal);
        assert_eq!(bits(&got), bits(&sent), "{id}: samples");
        assert_eq!(
            pb::Trial {
                created_at: String::new(),
                ..got
            },
            sent,
            "{id}"
        );
    }
    server.child.kill().unwrap();
    server.child.wait().unwrap();

    // The tables themselves: no orphan channel, every trial with all its channels at full
    // length, and with exactly one audit row.
    sqlx::any::install_default_drivers();
    let db = sqlx::AnyPool::connect(&target.check_url).await.unwrap();
    let scalar = |sql: &'static str| {
        let db = db.clone();
        async move {
            sqlx::query(sql)
                .fetch_one(&db)
                .await
                .unwrap_or_else(|e| panic!("{sql}: {e}"))
                .try_get::<i64, _>(0)
                .unwrap()
        }
    };
    assert_eq!(
        scalar("SELECT count(*) FROM trial_channels c WHERE NOT EXISTS (SELECT 1 FROM trials t WHERE t.trial_id = c.trial_id)").await,
        0,
        "channels without their trial"
    );
    assert_eq!(
        scalar("SELECT count(*) FROM trials t WHERE (SELECT count(*) FROM trial_channels c WHERE c.trial_id = t.trial_id AND length(c.data) = 8 * t.n_samples) <> 3").await,
        0,
        "trials with a missing or short channel"
    );
    assert_eq!(
        scalar("SELECT count(*) FROM trials t WHERE (SELECT count(*) FROM audit_log a WHERE a.action = 'store_trial' AND a.entity_id = t.trial_id) <> 1").await,
        0,
        "trials without exactly one audit row"
    );
    let n_trials = scalar("SELECT count(*) FROM trials").await;
    assert_eq!(n_trials, i64::try_from(stored.len()).unwrap());
    db.close().await;
    eprintln!(
        "{ROUNDS} SIGKILLs: {} trials acknowledged, {} stored, all whole; {cut_off} writes cut off",
        acked.len(),
        n_trials
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_during_writes_loses_nothing_on_sqlite() {
    let Some(bin) = dyad_bin() else {
        eprintln!("skipped: no dyad binary beside this test; cargo build -p dyad-cli first");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data_dir = dir.path().to_path_buf();
    let db = data_dir.join("records.db");
    crash_and_check(
        &bin,
        Target {
            data_dir,
            url_file: None,
            check_url: format!("sqlite://{}", db.display()),
        },
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_during_writes_loses_nothing_on_postgres() {
    let Some(bin) = dyad_bin() else {
        eprintln!("skipped: no dyad binary beside this test; cargo build -p dyad-cli first");
        return;
    };
    let Some(url) = pg::fresh_database("sigkill_during_writes_loses_nothing_on_postgres").await
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let url_file = dir.path().join("records-url");
    std::fs::write(&url_file, format!("{url}\n")).unwrap();
    crash_and_check(
        &bin,
        Target {
            data_dir: dir.path().to_path_buf(),
            url_file: Some(url_file),
            check_url: url,
        },
    )
    .await;
}
