//! `dyad comms ...` through `cli::run`, as the `dyad` binary calls it.

use clap::Parser;
use dyad_comms_trainer::cli::{Command, run};

#[derive(Debug, Parser)]
#[command(name = "dyad-comms")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
    Cli::try_parse_from(std::iter::once("dyad-comms").chain(args.iter().copied()))
}

/// A small run: 2 environments x 8 steps per update, so it is quick in a debug build.
fn small_train(dir: &str, seed: &str, steps: &str) -> Vec<String> {
    [
        "train",
        "--env",
        "tmaze",
        "--regime",
        "situated",
        "--visibility",
        "partial",
        "--seed",
        seed,
        "--steps",
        steps,
        "--envs",
        "2",
        "--output",
        dir,
        "--checkpoint-every",
        "16",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn metrics_of(dir: &std::path::Path) -> serde_json::Value {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    v["metrics"].clone()
}

#[test]
fn train_writes_its_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let args = small_train(d, "3", "160");
    let cli = parse(&args.iter().map(String::as_str).collect::<Vec<_>>()).unwrap();
    run(&cli.command).unwrap();
    let m = metrics_of(dir.path());
    for k in [
        "mean_return",
        "reward_per_step",
        "sparsity",
        "messages_per_episode",
    ] {
        assert!(m[k].is_number(), "{k} in {m}");
    }
    let curve = std::fs::read_to_string(dir.path().join("curve.csv")).unwrap();
    assert!(curve.starts_with("steps,stage,penalty,mean_return"));
    assert!(dir.path().join("protocol.csv").exists());
    assert!(dir.path().join("checkpoint.json").exists());
    let cfg = std::fs::read_to_string(dir.path().join("config.json")).unwrap();
    assert!(
        cfg.contains("\"situated\"") && cfg.contains("\"tmaze\""),
        "{cfg}"
    );
}

#[test]
fn bad_input_is_refused_clearly() {
    let base = ["train", "--visibility", "partial", "--seed", "1"];
    fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        let mut v: Vec<&str> = base.to_vec();
        v.extend_from_slice(extra);
        v
    }
    let e = parse(&with(&base, &["--env", "maze", "--regime", "situated"])).unwrap_err();
    assert!(e.to_string().contains("maze"), "{e}");
    let e = parse(&with(&base, &["--env", "tmaze", "--regime", "shouting"])).unwrap_err();
    assert!(e.to_string().contains("shouting"), "{e}");
    let cli = parse(&with(
        &base,
        &[
            "--env",
            "tmaze",
            "--regime",
            "situated",
            "--epsilon-start",
            "1.5",
        ],
    ))
    .unwrap();
    let e = run(&cli.command).unwrap_err();
    assert!(
        e.to_string().contains("epsilon_start must be in [0, 1]"),
        "{e}"
    );
    // The listener's memory: a bare --memory is the LSTM, an unknown kind is refused by name.
    let e = parse(&with(
        &base,
        &["--env", "tmaze", "--regime", "situated", "--memory", "gru"],
    ))
    .unwrap_err();
    assert!(
        e.to_string().contains("gru") && e.to_string().contains("--memory"),
        "{e}"
    );
    for extra in [&["--memory"][..], &["--memory", "lstm"][..]] {
        let mut args = vec!["--env", "tmaze", "--regime", "situated"];
        args.extend_from_slice(extra);
        assert!(parse(&with(&base, &args)).is_ok(), "{extra:?}");
    }
    let cli = parse(&with(
        &base,
        &[
            "--env",
            "tmaze",
            "--regime",
            "upfront",
            "--upfront-tokens",
            "4",
        ],
    ))
    .unwrap();
    let e = run(&cli.command).unwrap_err();
    assert!(e.to_string().contains("upfront_tokens"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let cli = parse(&["resume", "--output", dir.path().to_str().unwrap()]).unwrap();
    let e = run(&cli.command).unwrap_err();
    assert!(e.to_string().contains("no run to resume"), "{e}");
}

/// A run killed with SIGKILL mid-way and resumed from its last checkpoint ends with exactly
/// the metrics of an uninterrupted run with the same seed.
#[test]
fn killed_and_resumed_matches_uninterrupted() {
    const STEPS: &str = "320";
    if let Ok(dir) = std::env::var("COMMS_CHILD_RUN_DIR") {
        // The child: train until killed.
        let args = small_train(&dir, "11", STEPS);
        let cli = parse(&args.iter().map(String::as_str).collect::<Vec<_>>()).unwrap();
        run(&cli.command).unwrap();
        return;
    }
    let whole = tempfile::tempdir().unwrap();
    let args = small_train(whole.path().to_str().unwrap(), "11", STEPS);
    run(&parse(&args.iter().map(String::as_str).collect::<Vec<_>>())
        .unwrap()
        .command)
    .unwrap();

    let cut = tempfile::tempdir().unwrap();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "killed_and_resumed_matches_uninterrupted",
            "--nocapture",
        ])
        .env("COMMS_CHILD_RUN_DIR", cut.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let ck = cut.path().join("checkpoint.json");
    let started = std::time::Instant::now();
    while !ck.exists() {
        assert!(
            started.elapsed().as_secs() < 300,
            "the child wrote no checkpoint"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    assert!(
        !cut.path().join("metrics.json").exists(),
        "the child finished before it was killed; the test did not interrupt it"
    );
    let cli = parse(&["resume", "--output", cut.path().to_str().unwrap()]).unwrap();
    run(&cli.command).unwrap();
    assert_eq!(metrics_of(cut.path()), metrics_of(whole.path()));
    let curve = |d: &std::path::Path| std::fs::read_to_string(d.join("curve.csv")).unwrap();
    assert_eq!(curve(cut.path()), curve(whole.path()));
}

#[test]
fn play_draws_the_grid_and_takes_arrow_keys_in_the_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let args = small_train(d, "5", "32");
    run(&parse(&args.iter().map(String::as_str).collect::<Vec<_>>())
        .unwrap()
        .command)
    .unwrap();
    let cli = parse(&["play", "--output", d, "--seed", "2"]).unwrap();
    let Command::Play(play_args) = cli.command else {
        panic!("not play");
    };
    // An action outside the set, a word it does not know, then up (an arrow key's escape
    // sequence), stay, and quit.
    let mut input = std::io::Cursor::new("5\nfly\n\x1b[A\n.\nq\n");
    let mut out = Vec::new();
    let summary = dyad_comms_trainer::cli::play(&play_args, &mut input, &mut out).unwrap();
    let out = String::from_utf8(out).unwrap();
    assert!(out.contains("refused: action = 5"), "{out}");
    assert!(out.contains("not understood: \"fly\""), "{out}");
    assert!(out.contains("step 2"), "{out}");
    assert!(out.contains("no message (stay to ask)"), "{out}");
    assert!(
        out.contains("the speaker says:"),
        "situated: a message after the stay\n{out}"
    );
    assert!(out.contains('#') && out.contains('G'), "{out}");
    assert_eq!(summary["steps"], 2);
    let bad = parse(&["play", "--output", d, "--seat", "referee"]).unwrap();
    let Command::Play(bad) = bad.command else {
        panic!("not play");
    };
    let e = dyad_comms_trainer::cli::play(&bad, &mut std::io::Cursor::new(""), &mut Vec::new())
        .unwrap_err();
    assert!(e.to_string().contains("seat = \"referee\""), "{e}");
}
