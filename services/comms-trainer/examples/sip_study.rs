//! The sip-and-puff study of thesis section 4.8 (docs/sip-and-puff.md), in release:
//!
//!     cargo run --release -p dyad-comms-trainer --example sip_study -- --output docs/img
//!
//! Takes the arguments of `dyad comms sip-study` (defaults: 5 users, 5 demos per symbol,
//! x1000 augmentation) and prints the Markdown tables of the results document: per-user
//! CNN and DTW accuracy, the confusion matrices, and streaming detection; with --output it
//! writes sip-study.json and the sip-*.svg plots there.

use clap::Parser;
use dyad_comms_trainer::sip::CLASSES;
use dyad_comms_trainer::sip::cli::{SipStudyArgs, summary, write_outputs};
use dyad_comms_trainer::sip::stream::Matching;
use dyad_comms_trainer::sip::study::{confusion_markdown, run};

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    study: SipStudyArgs,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse().study;
    let cfg = args.config();
    let mut last = u32::MAX;
    let (r, traces) = run(&cfg, &mut |user, f| {
        let pct = (f * 100.0) as u32;
        if pct / 10 != last {
            last = pct / 10;
            eprintln!("{pct:3}% {user}");
        }
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(dir) = &args.output {
        write_outputs(dir, &cfg, &r, &traces)?;
    }
    println!("{}\n", summary(&cfg, &r));
    println!(
        "{} users, {} demos per symbol (and {} rests), x{} augmentation + {} displaced per command demo, {} epochs, {} held-out trials per class; {:.1} s in all\n",
        cfg.users,
        cfg.demos,
        cfg.demos,
        cfg.train.augment,
        cfg.train.displaced,
        cfg.train.epochs,
        cfg.test_trials,
        r.seconds
    );
    println!(
        "| user | symbols (F, L, R, S) | CNN accuracy | DTW accuracy | CNN rests | DTW rests | train set | final loss | train s |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|");
    for u in &r.users {
        println!(
            "| {} | {} | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {} | {:.4} | {:.1} |",
            u.user,
            u.symbols.join(", "),
            100.0 * u.cnn_accuracy,
            100.0 * u.dtw_accuracy,
            100.0 * u.cnn_rest_accuracy,
            100.0 * u.dtw_rest_accuracy,
            u.train_size,
            u.final_loss,
            u.train_seconds
        );
    }
    let n = CLASSES.len();
    let mut cnn = vec![vec![0usize; n]; n];
    let mut dtw = vec![vec![0usize; n]; n];
    for u in &r.users {
        for i in 0..n {
            for j in 0..n {
                cnn[i][j] += u.cnn_confusion[i][j];
                dtw[i][j] += u.dtw_confusion[i][j];
            }
        }
    }
    println!(
        "\nCNN confusion, all users pooled:\n\n{}",
        confusion_markdown(&cnn)
    );
    println!(
        "DTW confusion, all users pooled:\n\n{}",
        confusion_markdown(&dtw)
    );
    for u in &r.users {
        if u.cnn_accuracy < 1.0 {
            println!(
                "CNN confusion, {}:\n\n{}",
                u.user,
                confusion_markdown(&u.cnn_confusion)
            );
        }
    }
    println!(
        "| user | commands | hits | wrong command | misses | false alarms | latency median s | latency max s |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut all = Matching::default();
    let fmt = |v: Option<f32>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    for u in &r.users {
        let s = &u.stream;
        all.add(s);
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            u.user,
            s.commands,
            s.hits,
            s.wrong,
            s.misses,
            s.false_alarms,
            fmt(s.median_latency_s()),
            fmt(s.max_latency_s())
        );
    }
    println!(
        "| all | {} | {} | {} | {} | {} | {} | {} |",
        all.commands,
        all.hits,
        all.wrong,
        all.misses,
        all.false_alarms,
        fmt(all.median_latency_s()),
        fmt(all.max_latency_s())
    );
    Ok(())
}
