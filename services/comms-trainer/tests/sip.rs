//! The sip-and-puff learner end to end, small enough for the default suite in debug: one
//! simulated user, 5 demos per symbol, a reduced augmentation and network; held-out
//! accuracy above a stated bar, the DTW baseline beside it, and the streaming classifier
//! finding commands placed among rests.

use dyad_comms_trainer::sip::cnn::TrainConfig;
use dyad_comms_trainer::sip::stream::{Rule, detect, match_detections};
use dyad_comms_trainer::sip::study::{StudyConfig, run_user};
use dyad_comms_trainer::sip::user::User;
use dyad_comms_trainer::sip::{COMMANDS, WINDOW, cnn, stream};

fn small() -> StudyConfig {
    StudyConfig {
        users: 1,
        demos: 5,
        seed: 3,
        test_trials: 15,
        stream_commands: 8,
        train: TrainConfig {
            augment: 100,
            displaced: 25,
            epochs: 3,
            channels: (4, 8),
            hidden: 16,
            lr: 3e-3,
            ..TrainConfig::default()
        },
        ..StudyConfig::default()
    }
}

#[test]
fn one_user_learns_their_symbols_from_five_demos_and_streams_them() {
    let cfg = small();
    let mut last = 0.0;
    let (r, trace) = run_user(&cfg, 0, &mut |f| {
        assert!(f >= last, "progress went back");
        last = f;
    })
    .unwrap();
    assert_eq!(last, 1.0);
    // 25 demos, 100 distortions each plus the demo, 25 displaced copies of each of the 20
    // command demos.
    assert_eq!(r.train_size, 25 * 101 + 20 * 25);
    let n: usize = r.cnn_confusion.iter().flatten().sum();
    assert_eq!(n, 5 * 15);
    eprintln!(
        "cnn {:.3} dtw {:.3} rest {:.3}/{:.3} stream {:?} loss {}",
        r.cnn_accuracy,
        r.dtw_accuracy,
        r.cnn_rest_accuracy,
        r.dtw_rest_accuracy,
        r.stream,
        r.final_loss
    );
    // The bar for this reduced setting (100 distortions instead of 1000, a quarter-size
    // network): 80 % of the 60 held-out commands; the study's target is 90 % at full size.
    assert!(r.cnn_accuracy >= 0.8, "CNN accuracy {}", r.cnn_accuracy);
    assert!(r.dtw_accuracy >= 0.5, "DTW accuracy {}", r.dtw_accuracy);
    // Streaming: most of the 8 commands among rests are found, few false alarms.
    let s = &r.stream;
    assert_eq!(s.commands, 8);
    assert_eq!(s.hits + s.misses + s.wrong, 8);
    assert!(s.hits >= 6, "{s:?}");
    assert!(s.false_alarms <= 2, "{s:?}");
    assert!(s.latencies_s.iter().all(|&l| l > 0.0 && l < 1.5), "{s:?}");
    assert_eq!(trace.truth.len(), 8);
    assert_eq!(trace.demos.len(), COMMANDS);
}

#[test]
fn streaming_refuses_bad_signals() {
    let cfg = small();
    let user = User::new(1, 0);
    let mut rng = dyad_comms_trainer::rng::Rng::new(5);
    let demos: Vec<_> = (0..5)
        .flat_map(|label| (0..2).map(move |_| label))
        .map(|label| dyad_comms_trainer::sip::Example {
            x: user.trial(label, &mut rng),
            label,
        })
        .collect();
    let tc = TrainConfig {
        augment: 2,
        displaced: 1,
        epochs: 1,
        ..cfg.train.clone()
    };
    let mut clf = cnn::train(&demos, &tc, &mut |_| {}).unwrap();
    let rule = Rule::default();
    let e = detect(&mut clf, &[], &rule).unwrap_err();
    assert!(e.0.contains("stream: the signal is empty"), "{e}");
    let mut x = vec![0.0f32; 3 * WINDOW];
    x[250] = f32::NAN;
    let e = detect(&mut clf, &x, &rule).unwrap_err();
    assert!(e.0.contains("sample 250 is NaN"), "{e}");
    let e = detect(&mut clf, &[0.0; 50], &rule).unwrap_err();
    assert!(e.0.contains("shorter than one window"), "{e}");
    let bad = stream::Rule {
        threshold: 1.5,
        ..rule
    };
    assert!(
        detect(&mut clf, &vec![0.0; WINDOW], &bad)
            .unwrap_err()
            .0
            .contains("threshold = 1.5")
    );
    // Zero demos of a class, or none at all.
    let e = cnn::train(&demos[..8], &tc, &mut |_| {}).unwrap_err();
    assert!(e.0.contains("no demo of class 4 (none)"), "{e}");
    let e = cnn::train(&[], &tc, &mut |_| {}).unwrap_err();
    assert!(e.0.contains("demos: none given"), "{e}");
    // Matching with no detections: every command is a miss.
    let truth = user.stream(3, &mut rng).unwrap().1;
    let m = match_detections(&truth, &[], 1.0);
    assert_eq!((m.misses, m.hits, m.false_alarms), (3, 0, 0));
}

#[derive(clap::Parser)]
struct Cli {
    #[command(subcommand)]
    cmd: dyad_comms_trainer::cli::Command,
}

fn sip_args(extra: &[&str]) -> dyad_comms_trainer::sip::cli::SipStudyArgs {
    use clap::Parser;
    let mut argv = vec!["comms", "sip-study"];
    argv.extend_from_slice(extra);
    match Cli::try_parse_from(argv).unwrap().cmd {
        dyad_comms_trainer::cli::Command::SipStudy(a) => a,
        other => panic!("parsed as {other:?}"),
    }
}

#[test]
fn sip_study_subcommand_prints_the_contracted_json_and_writes_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let args = sip_args(&[
        "--users",
        "2",
        "--demos",
        "2",
        "--seed",
        "4",
        "--augment",
        "3",
        "--epochs",
        "1",
        "--test-trials",
        "2",
        "--stream-commands",
        "2",
        "--output",
        out.to_str().unwrap(),
    ]);
    let j = dyad_comms_trainer::sip::cli::study(&args).unwrap();
    let users = j["users"].as_array().unwrap();
    assert_eq!(users.len(), 2);
    assert_eq!(users[1]["user"], "sim-02");
    for u in users {
        for k in ["cnn_accuracy", "dtw_accuracy"] {
            let a = u[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&a), "{k} {a}");
        }
        let s = &u["stream"];
        let n = ["hits", "misses", "wrong"]
            .iter()
            .map(|k| s[*k].as_u64().unwrap())
            .sum::<u64>();
        assert_eq!(n, 2, "{s}");
        assert!(s["false_alarms"].as_u64().is_some());
    }
    assert_eq!(j["demos"], 2);
    for f in ["sip-symbols.svg", "sip-accuracy.svg", "sip-stream.svg"] {
        let svg = std::fs::read_to_string(out.join(f)).unwrap();
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"), "{f}");
    }
    let full: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sip-study.json")).unwrap())
            .unwrap();
    assert_eq!(
        full["results"]["users"][0]["cnn_confusion"][4]
            .as_array()
            .unwrap()
            .len(),
        5
    );

    for (flag, want) in [
        ("--users", "users = 0"),
        ("--demos", "demos = 0"),
        ("--augment", "augment = 0"),
    ] {
        let a = sip_args(&[flag, "0", "--test-trials", "1", "--stream-commands", "1"]);
        let e = dyad_comms_trainer::sip::cli::study(&a).unwrap_err();
        assert!(e.to_string().contains(want), "{flag}: {e}");
    }
}
