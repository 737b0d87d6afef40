//! Diagnostic: trains a situated T-maze pair (partial visibility, seed 1), then prints the
//! listener's Q values (up, down, right, left, stay) at the start, in the start corridor,
//! at the first junction and at a second junction, for no message and for each symbol.
//!
//! `cargo run --release -p dyad-comms-trainer --example listener_probe -- STEPS ORACLE_SPEAKER LISTENER_TABLE SPEAKER_TABLE GAMMA LR`
//! (the flags 0 or 1; the tables learn at step 0.02). A collapsed listener shows Q near 0
//! for every input; a stay loop shows stay highest even with a message in hand.
use dyad_comms_trainer::env::{Env, EnvKind, Heading, Layout};
use dyad_comms_trainer::train::{Config, Regime, Trainer, Visibility};
use std::sync::Arc;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 7 {
        eprintln!(
            "usage: listener_probe STEPS ORACLE_SPEAKER LISTENER_TABLE SPEAKER_TABLE GAMMA LR"
        );
        std::process::exit(2);
    }
    let mut c = Config::new(EnvKind::TMaze, Regime::Situated, Visibility::Partial, 1);
    c.steps = a[1].parse().expect("STEPS");
    c.oracle_speaker = a[2] == "1";
    c.listener_table = a[3] == "1";
    c.speaker_table = a[4] == "1";
    c.table_lr = 0.02;
    c.gamma = a[5].parse().expect("GAMMA");
    c.lr_listener = a[6].parse().expect("LR");
    c.lr_speaker = c.lr_listener;
    let mut t = Trainer::new(c).expect("config");
    let r = t.run(|_| Ok(true)).expect("run");
    println!(
        "mean_return {:.3} after {} steps",
        r.metrics.mean_return, r.steps
    );
    let mut env = Env::new(Arc::new(Layout::new(EnvKind::TMaze)), 5);
    for (pos, h) in [((7, 4), 0), ((5, 4), 0), ((4, 4), 0), ((4, 1), 3)] {
        env.pos = pos;
        env.heading = Heading::from_index(h);
        for m in [None, Some(0), Some(1), Some(2), Some(3), Some(4)] {
            let q: Vec<f32> = t
                .listener_q(&env, m)
                .iter()
                .map(|x| (x * 1000.0).round() / 1000.0)
                .collect();
            println!("cell {pos:?} heading {h} message {m:?}: {q:?}");
        }
    }
}
