//! Benchmark: period jitter of a real-time `Interact` stream at 100 Hz over loopback gRPC
//! (the open-loop task records at 100 Hz). A client answers every frame with a force, as a
//! device would; jitter is |period - 10 ms|, measured by the client on arrival and by the
//! server's clock thread.
//! `cargo run --release -p dyad-device-sim --example bench_realtime -- [SECONDS]`

use dyad_proto::common::v1 as common;
use dyad_proto::device::v1 as pb;

fn p(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * q).ceil() as usize).clamp(1, v.len()) - 1]
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let seconds: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10.0);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    tokio::spawn(async move {
        let _ = dyad_device_sim::serve(
            listener,
            &dyad_kit::server::Limits::default(),
            std::future::pending(),
        )
        .await;
    });
    let mut client =
        pb::device_simulator_client::DeviceSimulatorClient::connect(format!("http://{addr}"))
            .await?;
    let (tx, rx) = tokio::sync::mpsc::channel::<pb::InteractInput>(64);
    tx.send(pb::InteractInput {
        config: Some(pb::InteractConfig {
            conditions: Some(common::TrialConditions {
                task: common::Task::OpenLoop as i32,
                side: common::Side::Right as i32,
                arm_role: common::ArmRole::Unaffected as i32,
                duration_s: seconds,
                ..Default::default()
            }),
            clock: pb::Clock::Realtime as i32,
            seed: 1,
            ..Default::default()
        }),
        ..Default::default()
    })
    .await?;
    let mut stream = client
        .interact(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await?
        .into_inner();
    let mut arrivals = Vec::new();
    let mut summary = None;
    let mut k = 0u64;
    while let Some(m) = stream.message().await? {
        if m.summary.is_some() {
            summary = m.summary;
            break;
        }
        arrivals.push(std::time::Instant::now());
        k += 1;
        let _ = tx
            .send(pb::InteractInput {
                fx: (std::f64::consts::TAU * 3.0 * m.t).sin(),
                frame: Some(k),
                ..Default::default()
            })
            .await;
    }
    let mut jitter: Vec<f64> = arrivals
        .windows(2)
        .map(|w| ((w[1] - w[0]).as_secs_f64() - 0.010).abs())
        .collect();
    let s = summary.ok_or_else(|| anyhow::anyhow!("no summary"))?;
    println!(
        "{} periods at 100 Hz: client jitter p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; server p99 {:.3} ms, max {:.3} ms; missed {} late {}",
        arrivals.len(),
        p(&mut jitter, 0.5) * 1e3,
        p(&mut jitter, 0.99) * 1e3,
        p(&mut jitter, 1.0) * 1e3,
        s.period_jitter_p99_s * 1e3,
        s.period_jitter_max_s * 1e3,
        s.missed_inputs,
        s.late_inputs
    );
    Ok(())
}
