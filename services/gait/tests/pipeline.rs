//! NCD end to end on generated walking data, the store, the CLI and the gRPC service.

use clap::Parser;
use dyad_gait::events::{self, Kind};
use dyad_gait::walking::{self, WalkingParams};
use dyad_gait::{NcdConfig, codec, ncd};
use dyad_proto::gait::v1 as pb;

fn walking_100hz() -> walking::Walking {
    walking::generate(&WalkingParams {
        rate_hz: 100.0,
        duration_s: 30.0,
        ..WalkingParams::default()
    })
    .unwrap()
}

#[tokio::test]
async fn stored_model_reloads_byte_for_byte_and_classifies_identically() {
    let w = walking_100hz();
    // 80 % overlap (a third of the default's windows) keeps this debug-build test quick.
    let fit = ncd::fit(
        &w.series,
        &NcdConfig {
            overlap: 0.8,
            ..NcdConfig::default()
        },
    )
    .unwrap();
    assert!(fit.mode_count >= 2, "{} modes", fit.mode_count);
    let dir = tempfile::tempdir().unwrap();
    let store = dyad_gait::store::Store::open(&dir.path().join("gait.db"))
        .await
        .unwrap();
    let v1 = store.put("walker", &fit.model).await.unwrap();
    let v2 = store.put("walker", &fit.model).await.unwrap();
    assert_eq!((v1, v2), (1, 2));
    drop(store);
    // A fresh connection to the same file.
    let store = dyad_gait::store::Store::open(&dir.path().join("gait.db"))
        .await
        .unwrap();
    let back = store.get("walker", Some(1)).await.unwrap();
    assert_eq!(back.bytes, codec::encode(&fit.model));
    assert_eq!(codec::encode(&back.model), back.bytes);
    assert_eq!(back.model, fit.model);
    assert_eq!(back.model.classify_series(&w.series).unwrap(), fit.modes);
    // The streaming classifier gives the same raw labels sample by sample.
    let mut a = fit.model.classifier();
    let mut b = back.model.classifier();
    for i in 0..w.series.len() {
        let x: Vec<f64> = w.series.channels.iter().map(|c| c[i]).collect();
        assert_eq!(a.push(&x).unwrap(), b.push(&x).unwrap());
    }
    assert_eq!(store.get("walker", None).await.unwrap().version, 2);
    assert!(store.get("nobody", None).await.is_err());
    // Corrupt bytes are refused, not decoded.
    let mut bad = back.bytes.clone();
    bad.truncate(bad.len() - 3);
    assert!(codec::decode(&bad).is_err());
}

#[derive(Debug, Parser)]
struct Cli {
    #[command(subcommand)]
    cmd: dyad_gait::cli::Command,
}

#[test]
fn cli_segment_and_generate() {
    let dir = tempfile::tempdir().unwrap();
    let kin = dir.path().join("walk.csv");
    let pressure = dir.path().join("pressure.csv");
    let cli = Cli::parse_from([
        "dyad-gait",
        "generate",
        "--output",
        kin.to_str().unwrap(),
        "--pressure",
        pressure.to_str().unwrap(),
        "--rate",
        "100",
        "--duration",
        "20",
    ]);
    dyad_gait::cli::run(&cli.cmd).unwrap();
    let text = std::fs::read_to_string(&kin).unwrap();
    let series = dyad_gait::cli::read_csv(&text, 100.0).unwrap();
    assert_eq!(series.channels.len(), 12, "t is ignored");
    let plot = dir.path().join("phases.svg");
    let cli = Cli::parse_from([
        "dyad-gait",
        "segment",
        "--input",
        kin.to_str().unwrap(),
        "--rate",
        "100",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    dyad_gait::cli::run(&cli.cmd).unwrap();
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("knee_angle_l") && svg.contains("fill-opacity"));
    // Flags as the issue spells them.
    let cli = Cli::parse_from([
        "dyad-gait",
        "segment",
        "--input",
        "x.csv",
        "--rate",
        "500",
        "--basis",
        "quadratic+trig",
        "--window",
        "80",
        "--overlap",
        "0.8",
        "--min-cluster-size",
        "12",
    ]);
    let dyad_gait::cli::Command::Segment(a) = cli.cmd else {
        panic!()
    };
    assert_eq!(
        (a.window, a.overlap, a.min_cluster_size),
        (Some(80), 0.8, Some(12))
    );
}

#[test]
fn segment_takes_the_cluster_selection_and_min_samples() {
    let cli = Cli::parse_from([
        "dyad-gait",
        "segment",
        "--input",
        "x.csv",
        "--rate",
        "500",
        "--cluster-selection",
        "leaf",
        "--min-samples",
        "4",
    ]);
    let dyad_gait::cli::Command::Segment(a) = cli.cmd else {
        panic!()
    };
    assert_eq!(
        (a.cluster_selection.as_str(), a.min_samples),
        ("leaf", Some(4))
    );
    // A selection that is neither eom nor leaf is refused before anything is fitted.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("walk.csv");
    std::fs::write(&csv, "t,a\n0,1\n").unwrap();
    for bad in ["biggest", "count:0", "count:many"] {
        let cli = Cli::parse_from([
            "dyad-gait",
            "segment",
            "--input",
            csv.to_str().unwrap(),
            "--rate",
            "500",
            "--cluster-selection",
            bad,
        ]);
        let e = dyad_gait::cli::run(&cli.cmd).unwrap_err();
        assert!(
            e.to_string().contains(&format!(
                "--cluster-selection {bad:?}: expected eom, leaf or count:N"
            )),
            "{e}"
        );
    }
}

#[test]
fn count_selection_gives_the_number_of_modes_asked_for() {
    let w = dyad_gait::walking::generate(&dyad_gait::walking::WalkingParams {
        rate_hz: 100.0,
        duration_s: 20.0,
        ..Default::default()
    })
    .unwrap();
    let cfg = |k| dyad_gait::NcdConfig {
        cluster_selection: dyad_gait::cluster::Selection::Count(k),
        min_cluster_size: Some(5),
        min_samples: Some(5),
        ..Default::default()
    };
    for k in [2, 3, 4] {
        let fit = dyad_gait::ncd::fit(&w.series, &cfg(k)).unwrap();
        assert_eq!(fit.mode_count, k);
        let found: std::collections::BTreeSet<i32> = fit
            .window_labels
            .iter()
            .copied()
            .filter(|&l| l >= 0)
            .collect();
        assert_eq!(found.len(), k);
    }
    // More clusters than the condensed tree has leaves: refused by name, nothing fitted.
    let e = dyad_gait::ncd::fit(&w.series, &cfg(1000)).unwrap_err();
    assert!(
        e.to_string().contains("cluster_selection") && e.to_string().contains("count:1000"),
        "{e}"
    );
}

#[test]
fn segment_takes_the_regularization() {
    let parse = |extra: &[&str]| {
        let mut argv = vec!["dyad-gait", "segment", "--input", "x.csv", "--rate", "500"];
        argv.extend_from_slice(extra);
        let dyad_gait::cli::Command::Segment(a) = Cli::parse_from(argv).cmd else {
            panic!()
        };
        a
    };
    assert_eq!(
        parse(&[]).regularization,
        NcdConfig::default().regularization
    );
    assert_eq!(parse(&["--regularization", "0.3"]).regularization, 0.3);
    // A negative ridge is refused, naming the flag and the value, before anything is read.
    let e = dyad_gait::cli::segment(&parse(&["--regularization=-0.5"])).unwrap_err();
    assert!(e.to_string().contains("--regularization -0.5"), "{e}");
}

#[test]
fn cli_refuses_bad_csv() {
    let e = dyad_gait::cli::read_csv("t,label\n0,a\n1,b\n", 100.0).unwrap_err();
    assert!(e.to_string().contains("no numeric column"), "{e}");
    let e = dyad_gait::cli::read_csv("t,a,b\n0,1,2\n1,2\n", 100.0).unwrap_err();
    assert!(e.to_string().contains("line 3 has 2 fields"), "{e}");
    let e = dyad_gait::cli::read_csv("a\n1\nNaN\n", 100.0).unwrap_err();
    assert!(e.to_string().contains("line 3"), "{e}");
    let e = dyad_gait::cli::read_csv("a\n1\nx\n", 100.0).unwrap_err();
    assert!(e.to_string().contains("\"x\" is not a number"), "{e}");
}

#[test]
fn fit_refuses_bad_series() {
    let w = walking_100hz();
    let mut s = w.series.clone();
    s.channels[3].pop();
    let e = ncd::fit(&s, &NcdConfig::default()).unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.to_string().contains("knee_velocity_r"), "{e}");
    let mut s = w.series.clone();
    s.channels[0][17] = f64::NAN;
    let e = ncd::fit(&s, &NcdConfig::default()).unwrap_err();
    assert!(
        e.to_string().contains("knee_angle_l].values[17] = NaN"),
        "{e}"
    );
    let cfg = NcdConfig {
        basis: dyad_gait::Basis::parse("quadratic+trig").unwrap(),
        window: Some(30),
        ..NcdConfig::default()
    };
    let e = ncd::fit(&w.series, &cfg).unwrap_err();
    assert!(
        e.to_string().contains("window = 30") && e.to_string().contains("49 basis functions"),
        "{e}"
    );
}

#[test]
fn default_segmentation_finds_heel_strikes_at_100hz() {
    let w = walking_100hz();
    let fit = ncd::fit(&w.series, &NcdConfig::default()).unwrap();
    let ev = events::detect(&w.heel, &w.toe, 0.5);
    let v = events::validate(
        &ev,
        &ncd::transitions(&fit.modes),
        &[Kind::HeelStrike],
        5,
        100.0,
    );
    println!(
        "{} modes; heel strikes {}/{} within 50 ms, {:.1} ± {:.1} ms",
        fit.mode_count, v.matched, v.events, v.mean_abs_offset_ms, v.sd_abs_offset_ms
    );
    assert!(v.classification_rate >= 0.95, "{v:?}");
}

mod grpc {
    use super::*;
    use tokio::sync::oneshot;

    async fn start() -> (
        pb::gait_client::GaitClient<tonic::transport::Channel>,
        oneshot::Sender<()>,
        tempfile::TempDir,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (stop, stopped) = oneshot::channel::<()>();
        let data = dir.path().to_path_buf();
        tokio::spawn(async move {
            dyad_gait::serve(
                listener,
                &data,
                &dyad_kit::server::Limits::default(),
                async {
                    let _ = stopped.await;
                },
            )
            .await
        });
        for _ in 0..500 {
            if let Ok(ch) = tonic::transport::Channel::from_shared(format!("http://{addr}"))
                .unwrap()
                .connect()
                .await
            {
                return (
                    pb::gait_client::GaitClient::new(ch)
                        .max_decoding_message_size(256 << 20)
                        .max_encoding_message_size(256 << 20),
                    stop,
                    dir,
                );
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
        panic!("gait server did not start");
    }

    /// 30 s of generated walking at 100 Hz, over gRPC.
    async fn generate_30s(
        c: &mut pb::gait_client::GaitClient<tonic::transport::Channel>,
    ) -> pb::GenerateWalkingResponse {
        c.generate_walking(pb::GenerateWalkingRequest {
            sample_rate_hz: 100.0,
            duration_s: 30.0,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
    }

    /// Fits `kin` as model "walker" with 80 % overlap (which keeps the debug build quick;
    /// the defaults have their own test).
    async fn fit_walker(
        c: &mut pb::gait_client::GaitClient<tonic::transport::Channel>,
        kin: &dyad_proto::common::v1::TimeSeries,
    ) -> pb::FitResponse {
        c.fit(pb::FitRequest {
            name: "walker".into(),
            series: Some(kin.clone()),
            params: Some(pb::FitParams {
                overlap: Some(0.8),
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner()
    }

    /// Streams `prefix` samples of `kin` to `model_id` in batches of 50 and returns every
    /// transition the stream sent, with the number of messages that carried no modes.
    async fn stream_prefix(
        c: &mut pb::gait_client::GaitClient<tonic::transport::Channel>,
        model_id: &str,
        kin: &dyad_proto::common::v1::TimeSeries,
        prefix: usize,
    ) -> (Vec<(u64, u32, u32)>, usize) {
        let mut reqs = vec![pb::ClassifyRequest {
            kind: Some(pb::classify_request::Kind::Start(pb::ClassifyStart {
                model_id: model_id.into(),
            })),
        }];
        for b in (0..prefix).step_by(50) {
            let values = (b..(b + 50).min(prefix))
                .flat_map(|i| kin.channels.iter().map(move |ch| ch.values[i]))
                .collect();
            reqs.push(pb::ClassifyRequest {
                kind: Some(pb::classify_request::Kind::Samples(pb::SampleBatch {
                    values,
                })),
            });
        }
        let mut stream = c
            .classify(tokio_stream::iter(reqs))
            .await
            .unwrap()
            .into_inner();
        let (mut seen, mut empty, mut out) = (0u64, 0, Vec::new());
        while let Some(r) = stream.message().await.unwrap() {
            assert_eq!(r.first_index, seen);
            seen += r.modes.len() as u64;
            empty += usize::from(r.modes.is_empty());
            out.extend(r.transitions.iter().map(|t| (t.index, t.from, t.to)));
        }
        assert_eq!(seen as usize, prefix);
        (out, empty)
    }

    /// When the client closes its stream, the server sends `Classifier::finish`'s transition
    /// (the run the end cut short lasts, as offline) in a last message with no modes: the
    /// stream's transitions then equal the library classifier's followed by `finish`, for
    /// streams that end just around each of the first transitions of the fit.
    #[tokio::test]
    async fn classify_stream_sends_the_transition_the_end_cut_short() {
        let (mut c, _stop, _dir) = start().await;
        let kin = generate_30s(&mut c).await.kinematics.unwrap();
        let fit = fit_walker(&mut c, &kin).await;
        // The same fit in process (the fit is deterministic), for the expected stream.
        let series = ncd::Series {
            rate_hz: kin.sample_rate_hz,
            names: kin.channels.iter().map(|c| c.name.clone()).collect(),
            channels: kin.channels.iter().map(|c| c.values.clone()).collect(),
        };
        let local = ncd::fit(
            &series,
            &NcdConfig {
                overlap: 0.8,
                ..NcdConfig::default()
            },
        )
        .unwrap();
        assert_eq!(local.modes.len(), fit.modes.len());
        assert!(
            local
                .modes
                .iter()
                .zip(&fit.modes)
                .all(|(a, &b)| *a as u32 == b)
        );
        let mut finished = 0;
        for t in fit.transitions.iter().take(3) {
            let at = t.index as usize;
            for prefix in at.saturating_sub(2).max(1)..=at + 3 {
                let mut cl = local.model.classifier();
                let mut want = Vec::new();
                for i in 0..prefix {
                    let x: Vec<f64> = series.channels.iter().map(|ch| ch[i]).collect();
                    if let Some(t) = cl.push(&x).unwrap().transition {
                        want.push((t.index as u64, t.from as u32, t.to as u32));
                    }
                }
                let end = cl.finish();
                if let Some(t) = end {
                    want.push((t.index as u64, t.from as u32, t.to as u32));
                }
                let (got, empty) = stream_prefix(&mut c, "walker@1", &kin, prefix).await;
                assert_eq!(got, want, "stream of {prefix} samples");
                assert_eq!(
                    empty,
                    usize::from(end.is_some()),
                    "stream of {prefix} samples"
                );
                finished += usize::from(end.is_some());
            }
        }
        // Some of these streams end inside a run too short to be confirmed.
        assert!(finished > 0);
    }

    #[tokio::test]
    async fn fit_classify_validate_and_refuse() {
        let (mut c, _stop, _dir) = start().await;
        let generated = generate_30s(&mut c).await;
        let kin = generated.kinematics.unwrap();
        assert_eq!(kin.channels.len(), 12);
        let fit = fit_walker(&mut c, &kin).await;
        let info = fit.model.unwrap();
        assert_eq!(info.model_id, "walker@1");
        assert_eq!(fit.modes.len(), 3000);
        let got = c
            .get_model(pb::GetModelRequest {
                model_id: "walker".into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(got, info);

        // Validate the fit's own transitions against the generator's pressure.
        let v = c
            .validate_events(pb::ValidateEventsRequest {
                pressure: generated.pressure.clone(),
                transitions: fit.transitions.clone(),
                threshold: None,
                tolerance_ms: None,
                toe_off: false,
            })
            .await
            .unwrap()
            .into_inner();
        assert!(v.events > 40 && v.classification_rate >= 0.95, "{v:?}");

        // Stream: the start message, then batches of 50 samples; the dwell-filtered causal
        // stream agrees with the offline labels once each transition is confirmed.
        let n = kin.channels[0].values.len();
        let (online, _) = stream_prefix(&mut c, "walker@1", &kin, n).await;
        // Confirmed transitions are dated as offline (the midpoint of the flicker before them).
        let offline: Vec<(u64, u32, u32)> = fit
            .transitions
            .iter()
            .map(|t| (t.index, t.from, t.to))
            .collect();
        let same = online.iter().filter(|t| offline.contains(t)).count();
        assert!(
            same * 10 >= offline.len() * 9,
            "{same} of {} offline transitions reproduced online",
            offline.len()
        );

        // An unknown cluster selection.
        let e = c
            .fit(pb::FitRequest {
                name: "walker".into(),
                series: Some(kin.clone()),
                params: Some(pb::FitParams {
                    cluster_selection: "biggest".into(),
                    ..Default::default()
                }),
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);
        assert!(e.message().contains("cluster_selection"), "{}", e.message());

        // A model fitted on 12 channels fed 10.
        let reqs = vec![
            pb::ClassifyRequest {
                kind: Some(pb::classify_request::Kind::Start(pb::ClassifyStart {
                    model_id: "walker@1".into(),
                })),
            },
            pb::ClassifyRequest {
                kind: Some(pb::classify_request::Kind::Samples(pb::SampleBatch {
                    values: vec![0.1; 25],
                })),
            },
        ];
        let mut stream = c
            .classify(tokio_stream::iter(reqs))
            .await
            .unwrap()
            .into_inner();
        let e = stream.message().await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);
        assert!(e.message().contains("12 channels"), "{}", e.message());

        // A model that does not exist, a stream that does not start with `start`.
        let e = c
            .get_model(pb::GetModelRequest {
                model_id: "walker@9".into(),
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound);
        let reqs = vec![pb::ClassifyRequest {
            kind: Some(pb::classify_request::Kind::Samples(pb::SampleBatch {
                values: vec![0.0; 12],
            })),
        }];
        let e = c.classify(tokio_stream::iter(reqs)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);

        // Unequal channels, NaN, and no channels at all.
        let mut bad = kin.clone();
        bad.channels[2].values.pop();
        let e = c
            .fit(pb::FitRequest {
                name: "x".into(),
                series: Some(bad),
                params: None,
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);
        assert!(e.message().contains("knee_velocity_l"), "{}", e.message());
        let mut bad = kin.clone();
        bad.channels[0].values[5] = f64::NAN;
        let e = c
            .fit(pb::FitRequest {
                name: "x".into(),
                series: Some(bad),
                params: None,
            })
            .await
            .unwrap_err();
        assert!(e.message().contains("NaN"), "{}", e.message());
        let e = c
            .fit(pb::FitRequest {
                name: "x".into(),
                series: Some(kin.clone()),
                params: Some(pb::FitParams {
                    basis: "cubic+trig".into(),
                    window: 40,
                    ..Default::default()
                }),
            })
            .await
            .unwrap_err();
        assert!(e.message().contains("window = 40"), "{}", e.message());
        let e = c
            .fit(pb::FitRequest {
                name: "bad name!".into(),
                series: Some(kin),
                params: None,
            })
            .await
            .unwrap_err();
        assert!(e.message().starts_with("name = "), "{}", e.message());
        let e = c
            .generate_walking(pb::GenerateWalkingRequest {
                gait: "limp".into(),
                ..Default::default()
            })
            .await
            .unwrap_err();
        assert!(e.message().contains("gait = \"limp\""), "{}", e.message());
    }
}
