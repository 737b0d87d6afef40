//! `ScoreStream` over gRPC: a 1 kHz stream sent faster than real time gets every update, in
//! order, each equal to the batch method (ScoreTrial's code) on its window; bad input ends
//! the stream with INVALID_ARGUMENT naming the field.

use std::net::SocketAddr;
use std::time::Instant;

use dyad_assessment::{Input, Method, Params, score};
use dyad_proto::assessment::v1 as pb;
use pb::score_stream_request::Kind;
use tokio::sync::oneshot;
use tokio_stream::StreamExt;
use tonic::Code;

async fn start() -> (SocketAddr, oneshot::Sender<()>) {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    let (stop, stopped) = oneshot::channel::<()>();
    tokio::spawn(async move {
        let cfg = dyad_assessment::Config::default();
        dyad_assessment::serve(l, &cfg, &dyad_kit::server::Limits::default(), async {
            let _ = stopped.await;
        })
        .await
    });
    (addr, stop)
}

async fn client(
    addr: SocketAddr,
) -> pb::assessment_client::AssessmentClient<tonic::transport::Channel> {
    for _ in 0..500 {
        if let Ok(ch) = tonic::transport::Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
        {
            return pb::assessment_client::AssessmentClient::new(ch);
        }
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
    panic!("cannot connect to {addr}");
}

/// A 1 kHz force recording: a 1 Hz rhythm, a weaker 2.4 Hz one, noise, an offset.
fn forces(n: usize, fs: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut s = 0x5EEDu64;
    let mut noise = || {
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let tau = std::f64::consts::TAU;
    let mut fx = Vec::with_capacity(n);
    let mut fy = Vec::with_capacity(n);
    let mut lifted = Vec::with_capacity(n);
    for i in 0..n {
        let t = i as f64 / fs;
        fx.push(4.0 + 2.0 * (tau * t).sin() + 0.6 * (tau * 2.4 * t).sin() + noise());
        fy.push(-1.0 + (tau * t + 0.5).cos() + 0.5 * noise());
        // The arm rests for 3 s of every 17.
        lifted.push(if (t % 17.0) < 3.0 { 0.0 } else { 1.0 });
    }
    (fx, fy, lifted)
}

fn config(fs: f64, window: u32, hop: u32, f0: f64) -> pb::ScoreStreamRequest {
    pb::ScoreStreamRequest {
        kind: Some(Kind::Config(pb::StreamConfig {
            sample_rate_hz: fs,
            window_samples: window,
            hop_samples: hop,
            task_frequency_hz: f0,
            window_hz: 0.6,
            no_resonance: false,
        })),
    }
}

fn samples(fx: &[f64], fy: &[f64], lifted: &[f64]) -> pb::ScoreStreamRequest {
    pb::ScoreStreamRequest {
        kind: Some(Kind::Samples(pb::StreamSamples {
            fx: fx.to_vec(),
            fy: fy.to_vec(),
            lifted: lifted.to_vec(),
            green: vec![],
        })),
    }
}

/// Sends `n` samples at 1 kHz in messages of `per_message` samples as fast as the server
/// takes them, and checks every update: in order, on its window, equal to the batch method.
async fn keeps_up(per_message: usize, seconds: usize) {
    let (addr, _stop) = start().await;
    let mut a = client(addr).await;
    let fs = 1000.0;
    let n = seconds * 1000;
    let (window, hop) = (2000usize, 50usize);
    let (fx, fy, lifted) = forces(n, fs);
    let mut msgs = vec![config(fs, window as u32, hop as u32, 1.0)];
    for s in (0..n).step_by(per_message) {
        let e = (s + per_message).min(n);
        msgs.push(samples(&fx[s..e], &fy[s..e], &lifted[s..e]));
    }
    let started = Instant::now();
    let mut updates = a
        .score_stream(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    let mut got = Vec::new();
    while let Some(u) = updates.next().await {
        got.push(u.unwrap());
    }
    let elapsed = started.elapsed().as_secs_f64();
    assert!(
        elapsed < seconds as f64,
        "{seconds} s of a 1 kHz stream took {elapsed:.2} s"
    );
    let expected = (n - window) / hop + 1;
    assert_eq!(got.len(), expected);
    let params = Params::resonant(1.0, 0.6);
    for (i, u) in got.iter().enumerate() {
        assert_eq!(u.index, i as u64);
        assert_eq!(u.first_sample, (i * hop) as u64);
        assert_eq!(u.last_sample, (i * hop + window - 1) as u64);
        assert!((u.end_time_s - (i * hop + window) as f64 / fs).abs() < 1e-12);
        let (s, e) = (i * hop, i * hop + window);
        let b = score(
            &Input {
                sample_rate_hz: fs,
                fx: &fx[s..e],
                fy: &fy[s..e],
                lifted: Some(&lifted[s..e]),
                green: None,
            },
            &params,
            Method::Standard,
        )
        .unwrap();
        assert_eq!(u.excluded, b.excluded.is_some(), "window {i}");
        assert_eq!(u.valid_samples, b.valid_samples as u64);
        assert!(
            (u.energy_at_resonance - b.energy_at_resonance.unwrap()).abs() <= 1e-9,
            "window {i}: {} vs {:?}",
            u.energy_at_resonance,
            b.energy_at_resonance
        );
        assert!((u.median_frequency_hz - b.median_frequency_hz).abs() <= 1e-9);
        for (p, q) in u.energy_at_frequency.iter().zip(&b.energy_at_frequency) {
            assert_eq!(p.frequency_hz, q.0);
            assert!((p.energy - q.1).abs() <= 1e-9);
        }
    }
    // Some windows hold under 1.25 s of valid time (the 3 s rests): excluded, as batch says.
    assert!(got.iter().any(|u| u.excluded));
    assert!(got.iter().filter(|u| !u.excluded).count() > expected / 2);
    eprintln!("{per_message} samples/message: {seconds} s of 1 kHz stream in {elapsed:.3} s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keeps_up_with_a_1khz_stream_sample_by_sample() {
    keeps_up(1, 20).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keeps_up_with_a_1khz_stream_in_hops() {
    keeps_up(50, 60).await;
}

/// The stream's error status and the updates that came before it.
async fn run(msgs: Vec<pb::ScoreStreamRequest>) -> (Vec<pb::ScoreStreamUpdate>, tonic::Status) {
    let (addr, _stop) = start().await;
    let mut a = client(addr).await;
    let mut s = match a.score_stream(tokio_stream::iter(msgs)).await {
        Ok(r) => r.into_inner(),
        Err(status) => return (Vec::new(), status),
    };
    let mut got = Vec::new();
    while let Some(u) = s.next().await {
        match u {
            Ok(u) => got.push(u),
            Err(status) => return (got, status),
        }
    }
    panic!(
        "the stream ended without an error after {} updates",
        got.len()
    );
}

#[tokio::test]
async fn bad_input_ends_the_stream_naming_the_field() {
    // A window shorter than one period of the task frequency.
    let (_, st) = run(vec![config(1000.0, 1300, 50, 0.5)]).await;
    assert_eq!(st.code(), Code::InvalidArgument);
    assert!(
        st.message().starts_with("config.window_samples = 1300")
            && st.message().contains("one period"),
        "{}",
        st.message()
    );
    for (c, needle) in [
        (config(1000.0, 2000, 0, 0.0), "config.task_frequency_hz = 0"),
        (config(0.0, 2000, 50, 1.0), "config.sample_rate_hz = 0"),
        (config(1000.0, 2000, 2001, 1.0), "config.hop_samples = 2001"),
        (config(1000.0, 1000, 50, 1.0), "1.25 s"),
    ] {
        let (_, st) = run(vec![c]).await;
        assert_eq!(st.code(), Code::InvalidArgument);
        assert!(st.message().contains(needle), "{}", st.message());
    }
    // Samples before the config.
    let (_, st) = run(vec![samples(&[1.0], &[1.0], &[])]).await;
    assert_eq!(st.code(), Code::InvalidArgument);
    assert!(
        st.message().starts_with("config = absent"),
        "{}",
        st.message()
    );
    // A NaN after some updates: those arrive, then the error names the sample.
    let (fx, fy, _) = forces(3000, 1000.0);
    let mut bad = fx[2500..].to_vec();
    bad[17] = f64::NAN;
    let (got, st) = run(vec![
        config(1000.0, 2000, 100, 1.0),
        samples(&fx[..2500], &fy[..2500], &[]),
        samples(&bad, &fy[2500..], &[]),
    ])
    .await;
    assert_eq!(got.len(), 6);
    assert_eq!(st.code(), Code::InvalidArgument);
    assert!(
        st.message().starts_with("samples.fx[17] = NaN") && st.message().contains("sample 2517"),
        "{}",
        st.message()
    );
    // A second config.
    let (_, st) = run(vec![
        config(1000.0, 2000, 100, 1.0),
        config(1000.0, 2000, 100, 1.0),
    ])
    .await;
    assert_eq!(st.code(), Code::InvalidArgument);
    assert!(
        st.message().starts_with("config = present"),
        "{}",
        st.message()
    );
    // A mask that is not 0/1, and a short fy.
    let (_, st) = run(vec![
        config(1000.0, 2000, 100, 1.0),
        samples(&[1.0, 2.0], &[1.0, 2.0], &[1.0, 0.3]),
    ])
    .await;
    assert!(
        st.message().starts_with("samples.lifted[1] = 0.3"),
        "{}",
        st.message()
    );
    let (_, st) = run(vec![
        config(1000.0, 2000, 100, 1.0),
        samples(&[1.0, 2.0], &[1.0], &[]),
    ])
    .await;
    assert!(
        st.message().starts_with("samples.fy = 1 samples"),
        "{}",
        st.message()
    );
}
