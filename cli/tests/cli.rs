//! Tests of the `dyad` binary itself: the demo, its data directory, and crash safety.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use dyad_kit::auth::{Caller, Role};
use dyad_proto::records::v1 as rpb;
use rpb::records_client::RecordsClient;

const DYAD: &str = env!("CARGO_BIN_EXE_dyad");

fn admin() -> Caller {
    Caller {
        actor: "test-admin".into(),
        role: Role::Admin,
    }
}

/// Serves records on `db` on 127.0.0.1:0 and returns a client and a stop handle.
async fn open_records(
    db: &Path,
) -> (
    RecordsClient<tonic::transport::Channel>,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<anyhow::Result<()>>,
) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let db = db.to_path_buf();
    let task = tokio::spawn(async move {
        dyad_records::serve(listener, &db, &dyad_kit::server::Limits::default(), async {
            let _ = rx.await;
        })
        .await
    });
    let client = RecordsClient::connect(format!("http://{addr}"))
        .await
        .unwrap()
        .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES);
    (client, tx, task)
}

fn demo(dir: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(DYAD)
        .args(["demo", "--data-dir"])
        .arg(dir)
        .args(extra)
        .output()
        .expect("dyad runs")
}

#[tokio::test(flavor = "multi_thread")]
async fn demo_prints_the_table_and_a_second_run_keeps_the_first() {
    let dir = tempfile::tempdir().unwrap();
    let first = demo(dir.path(), &["--repetitions", "1"]);
    let out = String::from_utf8_lossy(&first.stdout);
    assert!(
        first.status.success(),
        "demo failed: {out}\n{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let header = out
        .lines()
        .find(|l| l.starts_with("trial "))
        .expect("table header");
    for col in ["arm", "resonance_hz", "energy@resonance", "score"] {
        assert!(header.contains(col), "{header}");
    }
    let rows: Vec<&str> = out
        .lines()
        .filter(|l| l.contains("-t0"))
        .filter(|l| !l.starts_with('['))
        .collect();
    assert_eq!(rows.len(), 8, "{out}");
    assert!(dir.path().join("records.db").exists());
    // The terminal gets the table, not the services' logs: those go to DIR/dyad.log.
    let log_line = |l: &&str| {
        [" INFO ", " WARN ", " ERROR ", " DEBUG "]
            .iter()
            .any(|lvl| l.contains(lvl))
            || l.contains("dyad_")
    };
    let noisy: Vec<&str> = out.lines().filter(log_line).collect();
    assert!(noisy.is_empty(), "log lines on stdout: {noisy:?}");
    let log = std::fs::read_to_string(dir.path().join("dyad.log")).expect("DIR/dyad.log");
    assert!(
        log.lines()
            .any(|l| l.contains(" INFO ") && l.contains("serving")),
        "the services log to DIR/dyad.log: {log}"
    );
    let err = String::from_utf8_lossy(&first.stderr);
    assert!(
        !err.lines().any(|l| log_line(&l)),
        "log lines on stderr: {err}"
    );

    let second = demo(dir.path(), &["--repetitions", "1", "--seed", "2"]);
    assert!(
        second.status.success(),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    assert!(String::from_utf8_lossy(&second.stdout).contains("already enrolled"));

    let (mut rec, stop, task) = open_records(&dir.path().join("records.db")).await;
    let sessions = rec
        .list_sessions(admin().request(rpb::ListSessionsRequest {
            participant_id: String::new(),
        }))
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert_eq!(sessions.len(), 2, "both demo sessions are kept");
    assert_ne!(sessions[0].session_id, sessions[1].session_id);
    for s in &sessions {
        assert_eq!(s.status, "completed");
        let trials = rec
            .list_trials(admin().request(rpb::ListTrialsRequest {
                session_id: s.session_id.clone(),
            }))
            .await
            .unwrap()
            .into_inner()
            .trials;
        assert_eq!(trials.len(), 8);
    }
    stop.send(()).unwrap();
    task.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn records_survive_sigkill_mid_session() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(DYAD)
        .args(["demo", "--repetitions", "4", "--data-dir"])
        .arg(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut reported = Vec::new();
    for line in BufReader::new(stdout).lines() {
        let line = line.unwrap();
        if let Some(rest) = line.split("stored trial ").nth(1) {
            reported.push(rest.split_whitespace().next().unwrap().to_string());
            if reported.len() == 3 {
                break;
            }
        }
    }
    // SIGKILL: no destructors, no graceful shutdown, a session half done.
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(
        reported.len(),
        3,
        "demo reported fewer than 3 trials before the kill"
    );

    let (mut rec, stop, task) = open_records(&dir.path().join("records.db")).await;
    for id in &reported {
        let t = rec
            .get_trial(admin().request(rpb::GetTrialRequest {
                trial_id: id.clone(),
            }))
            .await
            .unwrap_or_else(|e| panic!("trial {id} reported stored is missing: {e}"))
            .into_inner();
        let fx = t
            .series
            .unwrap()
            .channels
            .into_iter()
            .find(|c| c.name == "fx")
            .unwrap();
        assert_eq!(fx.values.len(), 600);
        let scores = rec
            .list_scores(admin().request(rpb::ListScoresRequest {
                trial_id: id.clone(),
                session_id: String::new(),
            }))
            .await
            .unwrap()
            .into_inner()
            .scores;
        assert_eq!(scores.len(), 1, "trial {id} was reported with its score");
    }
    let sessions = rec
        .list_sessions(admin().request(rpb::ListSessionsRequest {
            participant_id: String::new(),
        }))
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert_eq!(sessions.len(), 1);
    assert_eq!(
        sessions[0].status, "open",
        "the killed session was not completed"
    );
    stop.send(()).unwrap();
    task.await.unwrap().unwrap();

    // The database file itself is consistent.
    use sqlx::{Connection, Row};
    let url = format!("sqlite://{}", dir.path().join("records.db").display());
    let mut conn = sqlx::SqliteConnection::connect(&url).await.unwrap();
    let row = sqlx::query("PRAGMA integrity_check")
        .fetch_one(&mut conn)
        .await
        .unwrap();
    assert_eq!(row.get::<String, _>(0), "ok");
}

#[test]
fn healthcheck_fails_on_a_closed_port() {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    drop(l);
    let out = Command::new(DYAD)
        .args([
            "healthcheck",
            "--timeout-ms",
            "500",
            "--addr",
            &addr.to_string(),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn demo_refuses_bad_flags_with_a_clear_message() {
    let out = Command::new(DYAD)
        .args(["demo", "--fma", "80"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--fma"));
}

/// Kills a child process when dropped, so a failed assertion leaves no server behind.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn every_service_serves_alone_and_answers_healthcheck() {
    let dir = tempfile::tempdir().unwrap();
    for service in dyad_cli::platform::SERVICES {
        // A free port: bind, read it, release it for the server.
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let addr = format!("127.0.0.1:{port}");
        let _server = KillOnDrop(
            Command::new(DYAD)
                .args(["serve", service, "--addr", &addr, "--data-dir"])
                .arg(dir.path())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        );
        // Poll (bounded: 10 s) until the process has started and answers.
        let healthy = (0..100).any(|attempt| {
            if attempt > 0 {
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            Command::new(DYAD)
                .args(["healthcheck", "--timeout-ms", "500", "--addr", &addr])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .unwrap()
                .success()
        });
        assert!(
            healthy,
            "dyad serve {service} never reported SERVING on {addr}"
        );
    }
    assert!(
        dir.path().join("records.db").exists(),
        "dyad serve records made its database"
    );
}

/// What `dyad args...` prints, asserting it succeeds.
fn stdout_of(args: &[&str]) -> String {
    let out = Command::new(DYAD).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "dyad {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("stdout is UTF-8")
}

fn json_of(args: &[&str]) -> serde_json::Value {
    serde_json::from_str(&stdout_of(args)).expect("stdout is JSON")
}

#[test]
fn simulate_then_score_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("trial.csv");
    let csv_s = csv.to_str().unwrap();
    let out = Command::new(DYAD)
        .args([
            "simulate",
            "--task",
            "ball-in-bowl",
            "--resonance",
            "1",
            "--haptics",
            "on",
            "--group",
            "able-bodied",
            "--arm",
            "left",
            "--seed",
            "4",
            "--output",
            csv_s,
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    assert!(header.starts_with("t,x,y,z,fx,fy"), "{header}");
    assert!(header.contains("lifted") && header.contains("green"));
    assert_eq!(text.lines().count(), 601, "header + 30 s at 20 Hz");

    for method in ["standard", "dynamictasks"] {
        let v = json_of(&[
            "score",
            "--input",
            csv_s,
            "--rate",
            "20",
            "--task-frequency",
            "1",
            "--window",
            "0.4",
            "--method",
            method,
        ]);
        for key in [
            "energy_at_resonance",
            "median_frequency",
            "valid_seconds",
            "excluded",
        ] {
            assert!(v.get(key).is_some(), "{method}: no {key}");
        }
        for f in ["0.5", "1", "1.5", "2.5"] {
            assert!(
                v["energy_at_frequency"][f].is_number(),
                "{method}: energy_at_frequency[{f}]"
            );
        }
        assert!(v["average_amplitude"][0]["center"].is_number());
        let freqs = v["spectrum"]["frequencies"].as_array().unwrap();
        assert_eq!(
            freqs.len(),
            v["spectrum"]["amplitude"].as_array().unwrap().len()
        );
        let e = v["energy_at_resonance"].as_f64().unwrap();
        assert!((0.0..=1.0 + 1e-9).contains(&e), "{method}: {e}");
    }

    // The spectrum as a picture, PNG or SVG by extension; any other extension is refused.
    let png = dir.path().join("spectrum.png");
    let svg = dir.path().join("spectrum.svg");
    for plot in [&png, &svg] {
        json_of(&[
            "score",
            "--input",
            csv_s,
            "--rate",
            "20",
            "--task-frequency",
            "1",
            "--plot",
            plot.to_str().unwrap(),
        ]);
    }
    assert!(
        std::fs::read(&png)
            .unwrap()
            .starts_with(b"\x89PNG\r\n\x1a\n")
    );
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
    let bad = Command::new(DYAD)
        .args([
            "score",
            "--input",
            csv_s,
            "--rate",
            "20",
            "--plot",
            "spectrum.jpg",
        ])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("--plot") && err.contains(".svg or .png"),
        "{err}"
    );

    // A study's files at once: a JSON array in order, or a CSV summary for R.
    let many = json_of(&[
        "score",
        "--input",
        csv_s,
        csv_s,
        "--rate",
        "20",
        "--task-frequency",
        "1",
    ]);
    let list = many.as_array().unwrap();
    assert_eq!(list.len(), 2);
    assert_eq!(
        list[0]["energy_at_resonance"],
        list[1]["energy_at_resonance"]
    );
    let table = stdout_of(&[
        "score", "--input", csv_s, "--input", csv_s, "--rate", "20", "--format", "csv",
    ]);
    let rows: Vec<&str> = table.lines().collect();
    assert_eq!(rows.len(), 3, "{table}");
    assert!(rows[0].starts_with("file,rows,valid_seconds,excluded,energy_at_resonance"));
    assert!(rows[1].starts_with(&format!("{csv_s},600,")), "{}", rows[1]);
}

#[test]
fn stats_commands_print_their_contract_keys() {
    let fixtures = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../services/assessment/tests/fixtures"
    );
    let anova_csv = format!("{fixtures}/stats_r_anova_2x4.csv");
    let v = json_of(&[
        "stats",
        "anova",
        "--csv",
        &anova_csv,
        "--subject",
        "subject",
        "--within",
        "arm,resonance",
        "--value",
        "value",
    ]);
    let effects: Vec<&str> = v["effects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["effect"].as_str().unwrap())
        .collect();
    assert_eq!(effects, ["arm", "resonance", "arm:resonance"]);
    for key in ["dfn", "dfd", "f", "p", "ges"] {
        assert!(v["effects"][0][key].is_number(), "effects[0].{key}");
    }
    assert!(v["mauchly"][0]["w"].is_number());
    assert!(v["sphericity"][0]["gg_epsilon"].is_number() && v["sphericity"][0]["p_hf"].is_number());

    // One factor with 4 levels, 5 subjects: 6 pairs.
    let dir = tempfile::tempdir().unwrap();
    let one_way = dir.path().join("one_way.csv");
    let mut rows = String::from("subject,resonance,value\n");
    for s in 0..5 {
        for (l, f) in ["0.5", "1", "1.5", "2.5"].iter().enumerate() {
            rows += &format!("s{s},{f},{}\n", (s * 7 + l * 3) % 5 + l);
        }
    }
    std::fs::write(&one_way, rows).unwrap();
    let v = json_of(&[
        "stats",
        "pairwise-t",
        "--csv",
        one_way.to_str().unwrap(),
        "--subject",
        "subject",
        "--factor",
        "resonance",
        "--value",
        "value",
        "--paired",
        "--adjust",
        "bonferroni",
    ]);
    let comparisons = v["comparisons"].as_array().unwrap();
    assert_eq!(comparisons.len(), 6, "4 levels: 6 pairs");
    assert!(comparisons.iter().all(|c| c["p"].as_f64().unwrap() <= 1.0));

    let corr_csv = format!("{fixtures}/stats_r_corr.csv");
    let header = std::fs::read_to_string(&corr_csv).unwrap();
    let cols: Vec<&str> = header.lines().next().unwrap().split(',').collect();
    let v = json_of(&[
        "stats",
        "correlate",
        "--csv",
        &corr_csv,
        "--x",
        cols[0],
        "--y",
        cols[1],
    ]);
    assert!(v["pearson"]["r"].is_number() && v["pearson"]["p"].is_number());
    assert!(v["spearman"]["rho"].is_number() && v["spearman"]["p"].is_number());
}

/// `dyad records erase` on a stopped platform: the participant goes from records and from
/// what the gateway keeps (its sessions, their steps with the trial rows, the stored reports),
/// and the one JSON object says how much of each was removed.
#[tokio::test]
async fn records_erase_removes_the_participant_from_records_and_the_gateway() {
    use sqlx::{Connection, Row};
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_str().unwrap();
    let protocol = dir.path().join("short.toml");
    std::fs::write(
        &protocol,
        r#"name = "short-block"
title = "Four ball-in-bowl trials (tests)"
window_hz = 0.4
[[visit]]
max_minutes = 30
arms = "one-random"
[[visit.step]]
kind = "trials"
task = "ball-in-bowl"
duration_s = 30
resonances_hz = [0.5, 1.0, 1.5, 2.5]
sets = 1
per_set = 1
conditions = [ { ball = "moving", haptics = true } ]
"#,
    )
    .unwrap();
    let run = json_of(&[
        "session",
        "run",
        "--data-dir",
        data,
        "--protocol",
        protocol.to_str().unwrap(),
        "--participant",
        "ER9",
        "--group",
        "stroke",
        "--fma",
        "30",
        "--session",
        "S-ER9",
    ]);
    assert_eq!(run["stored"], 4, "{run}");
    let html = std::path::PathBuf::from(run["report_html"].as_str().unwrap());
    assert!(html.exists());

    let erased = json_of(&[
        "records",
        "erase",
        "--data-dir",
        data,
        "--participant",
        "ER9",
    ]);
    assert_eq!(erased["participant_id"], "ER9", "{erased}");
    assert_eq!(erased["rows_erased"]["trials"], 4, "{erased}");
    assert_eq!(erased["rows_erased"]["scores"], 4, "{erased}");
    assert_eq!(erased["gateway_sessions"], 1, "{erased}");
    assert_eq!(erased["gateway_steps"], 4, "{erased}");
    assert_eq!(erased["report_files"], 2, "{erased}");
    assert!(!html.exists() && !html.with_extension("json").exists());

    // Nothing of theirs is left in the gateway's store.
    let url = format!("sqlite://{}", dir.path().join("gateway.db").display());
    let mut conn = sqlx::SqliteConnection::connect(&url).await.unwrap();
    for table in ["sessions", "session_steps"] {
        let n: i64 = sqlx::query(&format!("SELECT count(*) AS n FROM {table}"))
            .fetch_one(&mut conn)
            .await
            .unwrap()
            .get("n");
        assert_eq!(n, 0, "{table}");
    }
    // Erasing again names the unknown participant.
    let out = Command::new(DYAD)
        .args([
            "records",
            "erase",
            "--data-dir",
            data,
            "--participant",
            "ER9",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("ER9"));
}
