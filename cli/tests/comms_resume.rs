//! `dyad comms train` killed with SIGKILL mid-way and continued with `dyad comms resume`
//! ends with exactly the metrics (and learning curve) of an uninterrupted run with the same
//! seed: the real `dyad` binary as a child process (issue 9).

use std::path::Path;
use std::process::{Command, Stdio};

const DYAD: &str = env!("CARGO_BIN_EXE_dyad");
const STEPS: &str = "960";

/// A small situated run: 2 environments x 8 steps per update, a checkpoint every 16 steps.
fn train(dir: &Path) -> Command {
    let mut c = Command::new(DYAD);
    c.args(["comms", "train", "--env", "tmaze", "--regime", "situated"])
        .args(["--visibility", "partial", "--seed", "13", "--steps", STEPS])
        .args(["--envs", "2", "--checkpoint-every", "16", "--output"])
        .arg(dir)
        .stdin(Stdio::null());
    c
}

fn metrics(dir: &Path) -> serde_json::Value {
    let s = std::fs::read_to_string(dir.join("metrics.json")).unwrap();
    serde_json::from_str::<serde_json::Value>(&s).unwrap()["metrics"].clone()
}

#[test]
fn a_killed_training_run_resumes_to_the_uninterrupted_result() {
    let whole = tempfile::tempdir().unwrap();
    let out = train(whole.path()).stderr(Stdio::null()).output().unwrap();
    assert!(out.status.success(), "{out:?}");
    // The JSON line on stdout carries the final metrics.
    let line: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(line["steps"], 960);

    let cut = tempfile::tempdir().unwrap();
    let mut child = train(cut.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ck = cut.path().join("checkpoint.json");
    let started = std::time::Instant::now();
    while !ck.exists() {
        assert!(started.elapsed().as_secs() < 120, "no checkpoint written");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run finished before it was killed");
    assert!(!cut.path().join("metrics.json").exists());
    let ck: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ck).unwrap()).unwrap();
    let at = ck["steps_done"].as_u64().unwrap();
    assert!(at > 0 && at < 960, "killed at step {at}");

    let out = Command::new(DYAD)
        .args(["comms", "resume", "--output"])
        .arg(cut.path())
        .stderr(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    assert_eq!(metrics(cut.path()), metrics(whole.path()));
    let curve = |d: &Path| std::fs::read_to_string(d.join("curve.csv")).unwrap();
    assert_eq!(curve(cut.path()), curve(whole.path()));
    let protocol = |d: &Path| std::fs::read_to_string(d.join("protocol.csv")).unwrap();
    assert_eq!(protocol(cut.path()), protocol(whole.path()));
}
