//! Property: any finite recording survives the records round trip exactly. A trial with
//! arbitrary finite samples (any bit pattern that is not NaN or infinite: -0, subnormals,
//! the extremes), stored through the gRPC face and read back, has the same bits in every
//! value, the same rate and start time, and the same channel names and units in order; and
//! storing it again is an idempotent repeat (its digest is stable).
//!
//! One exception, found by this test and pinned by `a_negative_zero_start_time_reads_back_as_zero`:
//! SQLite writes a REAL whose value is integral as an integer, so a start time of -0.0 (a REAL
//! column of `trials`) reads back as +0.0. The samples are blobs and keep their -0.

use std::cell::Cell;

use dyad_kit::auth::{Caller, Role};
use dyad_proto::common::v1 as common;
use dyad_proto::records::v1 as pb;
use pb::records_server::Records as _;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};

use crate::{RecordsService, Store};

/// Any finite f64, by bit pattern (so every exponent and payload is reachable), plus the
/// values a text or lossy encoding would get wrong, often enough to be tried every run.
fn finite_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => any::<u64>()
            .prop_map(f64::from_bits)
            .prop_filter("finite", |v| v.is_finite()),
        1 => prop::sample::select(vec![
            0.0,
            -0.0,
            5e-324,
            -5e-324,
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            1.0 / 3.0,
        ]),
    ]
}

/// 1-4 channels of 1-300 equal-length finite samples, at a valid rate.
fn series() -> impl Strategy<Value = common::TimeSeries> {
    (1usize..=4, 1usize..=300)
        .prop_flat_map(|(channels, samples)| {
            (
                prop::collection::vec(prop::collection::vec(finite_f64(), samples), channels),
                prop::collection::vec(
                    prop::sample::select(vec!["N", "m", "", "1", "rad/s"]),
                    channels,
                ),
                // The validated range of rates, (0, 100000] Hz.
                1e-6..=100_000.0f64,
                finite_f64(),
            )
        })
        .prop_map(
            |(values, units, sample_rate_hz, start_time_s)| common::TimeSeries {
                sample_rate_hz,
                start_time_s,
                channels: values
                    .into_iter()
                    .zip(units)
                    .enumerate()
                    .map(|(i, (values, unit))| common::Channel {
                        name: format!("ch{i}"),
                        unit: unit.into(),
                        values,
                    })
                    .collect(),
            },
        )
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}

fn researcher() -> Caller {
    Caller {
        actor: "prop".into(),
        role: Role::Researcher,
    }
}

/// A runtime and a service over a new store (in `dir`) with participant P1 and session S1.
fn fixture(dir: &tempfile::TempDir) -> (tokio::runtime::Runtime, RecordsService) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let admin = Caller {
        actor: "prop-admin".into(),
        role: Role::Admin,
    };
    let svc = rt.block_on(async {
        let svc = RecordsService::new(
            Store::open(&dir.path().join("records.db"))
                .await
                .expect("open"),
        );
        svc.create_participant(admin.request(pb::Participant {
            participant_id: "P1".into(),
            code: "PROP1".into(),
            group: common::Group::AbleBodied as i32,
            ..Default::default()
        }))
        .await
        .expect("enrol");
        svc.create_session(researcher().request(pb::Session {
            session_id: "S1".into(),
            participant_id: "P1".into(),
            protocol: "proptest".into(),
            ..Default::default()
        }))
        .await
        .expect("session");
        svc
    });
    (rt, svc)
}

/// Trial `ordinal` of session S1 with this series and seed.
fn trial(ordinal: u32, series: common::TimeSeries, seed: u64) -> pb::Trial {
    pb::Trial {
        trial_id: format!("T{ordinal}"),
        session_id: "S1".into(),
        ordinal,
        conditions: Some(common::TrialConditions {
            task: common::Task::ObjectHit as i32,
            ..Default::default()
        }),
        status: "completed".into(),
        series: Some(series),
        seed,
        ..Default::default()
    }
}

#[test]
fn any_finite_series_round_trips_bit_for_bit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (rt, svc) = fixture(&dir);
    let who = researcher();

    // Each case (shrunk ones included) is a new trial of the one session.
    let next = Cell::new(0u32);
    let mut runner = TestRunner::new(Config {
        cases: 256,
        // Failures are reported with their minimal input; nothing is written to the tree.
        failure_persistence: None,
        ..Config::default()
    });
    let outcome = runner.run(&(series(), any::<u64>()), |(series, seed)| {
        let ordinal = next.get();
        next.set(ordinal + 1);
        let trial = trial(ordinal, series.clone(), seed);
        rt.block_on(async {
            let stored = svc
                .store_trial(who.request(trial.clone()))
                .await
                .map_err(|s| TestCaseError::fail(format!("store: {s}")))?
                .into_inner();
            prop_assert!(stored.created);
            let n = series.channels[0].values.len();
            prop_assert_eq!(stored.samples, n as u64);

            let back = svc
                .get_trial(who.request(pb::GetTrialRequest {
                    trial_id: trial.trial_id.clone(),
                }))
                .await
                .map_err(|s| TestCaseError::fail(format!("read: {s}")))?
                .into_inner();
            prop_assert_eq!(back.seed, seed);
            let got = back
                .series
                .ok_or_else(|| TestCaseError::fail("read back without its series"))?;
            prop_assert_eq!(
                got.sample_rate_hz.to_bits(),
                series.sample_rate_hz.to_bits()
            );
            // -0.0 comes back as +0.0 (see the module doc); every other start time bit for bit.
            let sent_start = if series.start_time_s == 0.0 {
                0.0
            } else {
                series.start_time_s
            };
            prop_assert_eq!(got.start_time_s.to_bits(), sent_start.to_bits());
            prop_assert_eq!(got.channels.len(), series.channels.len());
            for (g, s) in got.channels.iter().zip(&series.channels) {
                prop_assert_eq!(&g.name, &s.name);
                prop_assert_eq!(&g.unit, &s.unit);
                prop_assert_eq!(bits(&g.values), bits(&s.values));
            }

            let again = svc
                .store_trial(who.request(trial.clone()))
                .await
                .map_err(|s| TestCaseError::fail(format!("repeat: {s}")))?
                .into_inner();
            prop_assert!(!again.created, "an identical repeat must not store again");
            Ok(())
        })
    });
    if let Err(e) = outcome {
        panic!("{e}");
    }
    assert!(next.get() >= 256, "ran {} cases", next.get());
}

/// The one inexact header value: SQLite stores the integral REAL -0.0 as the integer 0, so a
/// trial that starts at -0.0 s reads back starting at +0.0 s (its samples keep their -0).
#[test]
fn a_negative_zero_start_time_reads_back_as_zero() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (rt, svc) = fixture(&dir);
    let series = common::TimeSeries {
        sample_rate_hz: 20.0,
        start_time_s: -0.0,
        channels: vec![common::Channel {
            name: "fx".into(),
            unit: "N".into(),
            values: vec![-0.0, 1.0],
        }],
    };
    let back = rt.block_on(async {
        svc.store_trial(researcher().request(trial(0, series, 1)))
            .await
            .expect("store");
        svc.get_trial(researcher().request(pb::GetTrialRequest {
            trial_id: "T0".into(),
        }))
        .await
        .expect("read")
        .into_inner()
    });
    let got = back.series.expect("series");
    assert_eq!(got.start_time_s.to_bits(), 0.0f64.to_bits());
    assert_eq!(bits(&got.channels[0].values), bits(&[-0.0, 1.0]));
}
