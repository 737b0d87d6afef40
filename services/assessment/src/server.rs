//! gRPC mapping of the assessment service onto [`crate::standard`].

use std::future::Future;

use dyad_kit::Error;
use dyad_kit::server::{Limits, MAX_MESSAGE_BYTES};
use dyad_proto::assessment::v1 as pb;
use dyad_proto::common::v1::TimeSeries;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status};

use crate::standard::{self, Input, Params};

/// How the assessment service reaches the rest of the platform.
#[derive(Debug, Clone, Default)]
pub struct Config {
    /// Records, for scoring stored trials by id and for statistics over stored scores.
    pub records_addr: Option<std::net::SocketAddr>,
}

/// The assessment gRPC service. Scoring itself is pure; records is reached over gRPC.
#[derive(Debug, Default, Clone)]
pub struct Service {
    pub records: crate::records_link::RecordsLink,
}

/// Looks a channel up by name.
fn channel<'a>(series: &'a TimeSeries, name: &str) -> Option<&'a [f64]> {
    series
        .channels
        .iter()
        .find(|c| c.name == name)
        .map(|c| c.values.as_slice())
}

/// Scores one request; pure apart from the CPU it takes.
pub fn score_request(req: &pb::ScoreTrialRequest) -> Result<pb::TrialScore, Error> {
    let method = pb::Method::try_from(req.method)
        .map_err(|_| Error::invalid("method", req.method, "unknown method"))?;
    match method {
        pb::Method::Unspecified | pb::Method::Standard => {}
        pb::Method::Dynamictasks => {
            return Err(Error::Unimplemented(
                "method dynamictasks is not built yet; see the assessment issue".into(),
            ));
        }
    }
    let series = req
        .series
        .as_ref()
        .ok_or_else(|| Error::invalid("series", "unset", "a recording is required"))?;
    let fx = channel(series, "fx")
        .ok_or_else(|| Error::invalid("series.channels", "no fx", "channel fx is required"))?;
    let fy = channel(series, "fy")
        .ok_or_else(|| Error::invalid("series.channels", "no fy", "channel fy is required"))?;
    let params = Params {
        task_frequency_hz: req.task_frequency_hz,
        window_hz: if req.window_hz == 0.0 {
            crate::DEFAULT_WINDOW_HZ
        } else {
            req.window_hz
        },
    };
    let input = Input {
        sample_rate_hz: series.sample_rate_hz,
        fx,
        fy,
        lifted: channel(series, "lifted"),
        green: channel(series, "green"),
    };
    let s = standard::score(&input, &params)?;
    let parameters = serde_json::json!({
        "method": "standard",
        "task_frequency_hz": params.task_frequency_hz,
        "window_hz": params.window_hz,
        "band_hz": [0.0, crate::BAND_MAX_HZ],
        "valid_rule": if input.lifted.is_some() || input.green.is_some() { "lifted && !green" } else { "all samples" },
        "min_valid_seconds": crate::MIN_VALID_SECONDS,
        "sample_rate_hz": input.sample_rate_hz,
        "samples": fx.len(),
    });
    Ok(pb::TrialScore {
        method: "standard".into(),
        energy_at_resonance: s.energy_at_resonance,
        valid_seconds: s.valid_seconds,
        excluded: s.excluded.is_some(),
        exclusion_reason: s.excluded.unwrap_or_default(),
        spectrum: Some(pb::Spectrum {
            frequencies: s.spectrum.frequencies,
            amplitude: s.spectrum.amplitude,
            bin_width_hz: s.spectrum.bin_width_hz,
        }),
        parameters_json: parameters.to_string(),
        code_version: crate::CODE_VERSION.into(),
    })
}

#[tonic::async_trait]
impl pb::assessment_server::Assessment for Service {
    async fn score_trial(
        &self,
        req: Request<pb::ScoreTrialRequest>,
    ) -> Result<Response<pb::TrialScore>, Status> {
        let req = req.into_inner();
        // Scoring is CPU work: keep it off the async workers.
        let out = tokio::task::spawn_blocking(move || score_request(&req))
            .await
            .map_err(Error::internal)??;
        if out.excluded {
            tracing::info!(reason = %out.exclusion_reason, "trial excluded");
        }
        Ok(Response::new(out))
    }
}

/// Serves the assessment service on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    cfg: &Config,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let records = crate::records_link::RecordsLink::new(cfg.records_addr)?;
    let svc = pb::assessment_server::AssessmentServer::new(Service { records })
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    dyad_kit::server::serve(
        listener,
        dyad_proto::service_names::ASSESSMENT,
        tonic::service::Routes::new(svc),
        limits,
        shutdown,
    )
    .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_proto::common::v1::Channel;

    fn req(fs: f64, fx: Vec<f64>, f0: f64) -> pb::ScoreTrialRequest {
        let fy = vec![0.0; fx.len()];
        pb::ScoreTrialRequest {
            series: Some(TimeSeries {
                sample_rate_hz: fs,
                start_time_s: 0.0,
                channels: vec![
                    Channel {
                        name: "fx".into(),
                        unit: "N".into(),
                        values: fx,
                    },
                    Channel {
                        name: "fy".into(),
                        unit: "N".into(),
                        values: fy,
                    },
                ],
            }),
            task_frequency_hz: f0,
            window_hz: 0.0,
            method: 0,
        }
    }

    #[test]
    fn names_method_parameters_and_version() {
        let fx: Vec<f64> = (0..600)
            .map(|i| (2.0 * std::f64::consts::PI * i as f64 / 20.0).sin())
            .collect();
        let s = score_request(&req(20.0, fx, 1.0)).unwrap();
        assert_eq!(s.method, "standard");
        assert!((s.energy_at_resonance - 1.0).abs() < 1e-9);
        let p: serde_json::Value = serde_json::from_str(&s.parameters_json).unwrap();
        assert_eq!(p["window_hz"], 0.4);
        assert!(s.code_version.starts_with("dyad-assessment "));
    }

    #[test]
    fn missing_channel_and_unknown_method_are_refused() {
        let mut r = req(20.0, vec![0.0; 10], 1.0);
        r.series.as_mut().unwrap().channels.remove(0);
        assert!(
            score_request(&r)
                .unwrap_err()
                .to_string()
                .contains("channel fx")
        );
        let mut r = req(20.0, vec![0.0; 10], 1.0);
        r.method = 9;
        assert!(
            score_request(&r)
                .unwrap_err()
                .to_string()
                .starts_with("method = 9")
        );
    }
}
