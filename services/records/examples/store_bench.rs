//! Times storing and reading back trials in a real SQLite file, as the records service does.
//!
//! `cargo run --release -p dyad-records --example store_bench -- [TRIALS]`
//! Prints, for a 30 s ball-in-bowl trial (20 Hz, 19 channels) and a 2-minute object-hit-sized
//! trial (200 Hz, 20 channels): median and worst store time (one `BEGIN IMMEDIATE`
//! transaction with its fsync) and read time.

use std::time::Instant;

use dyad_kit::auth::{Caller, Role};
use dyad_records::Store;
use dyad_records::model::{
    ArmRole, Channel, Conditions, Group, Participant, Series, Session, Side, Task, Trial,
    TrialHeader,
};

fn series(rate: f64, samples: usize, channels: usize) -> Series {
    Series {
        sample_rate_hz: rate,
        start_time_s: 0.0,
        channels: (0..channels)
            .map(|c| Channel {
                name: format!("ch{c:02}"),
                unit: "N".into(),
                values: (0..samples)
                    .map(|i| ((i * (c + 1)) as f64 * 1e-3).sin())
                    .collect(),
            })
            .collect(),
    }
}

fn median_max(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() - 1])
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(20);
    let dir = tempfile::tempdir()?;
    let store = Store::open(&dir.path().join("records.db")).await?;
    let who = Caller {
        actor: "bench".into(),
        role: Role::Admin,
    };
    store
        .create_participant(
            &who,
            &Participant {
                participant_id: "P1".into(),
                code: "B1".into(),
                group: Group::AbleBodied,
                ..Default::default()
            },
        )
        .await?;
    store
        .create_session(
            &who,
            &Session {
                session_id: "S1".into(),
                participant_id: "P1".into(),
                protocol: "bench".into(),
                ..Default::default()
            },
        )
        .await?;
    let kinds = [
        (
            "ball-in-bowl 30 s @ 20 Hz x 19 ch",
            series(20.0, 600, 19),
            Task::BallInBowl,
            1.0,
        ),
        (
            "object hit 2 min @ 200 Hz x 20 ch",
            series(200.0, 24_000, 20),
            Task::ObjectHit,
            0.0,
        ),
    ];
    let mut ordinal = 0;
    for (label, s, task, f0) in kinds {
        let (mut put, mut get) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let id = format!("T{ordinal}");
            let t = Trial {
                header: TrialHeader {
                    trial_id: id.clone(),
                    session_id: "S1".into(),
                    ordinal,
                    conditions: Conditions {
                        task,
                        resonance_hz: f0,
                        side: Side::Left,
                        arm_role: ArmRole::Unaffected,
                        ..Default::default()
                    },
                    status: "completed".into(),
                    ..Default::default()
                },
                series: s.clone(),
            };
            ordinal += 1;
            let t0 = Instant::now();
            store.store_trial(&who, &t).await?;
            put.push(t0.elapsed().as_secs_f64() * 1e3);
            let t0 = Instant::now();
            let back = store.get_trial(&who, &id).await?;
            get.push(t0.elapsed().as_secs_f64() * 1e3);
            assert_eq!(back.series.channels.len(), s.channels.len());
        }
        let (pm, px) = median_max(put);
        let (gm, gx) = median_max(get);
        println!(
            "{label}: store median {pm:.1} ms (max {px:.1}), read median {gm:.1} ms (max {gx:.1}), n = {n}"
        );
    }
    store.close().await;
    Ok(())
}
