//! gRPC mapping of the assessment service onto the domain code ([`crate::score`],
//! [`crate::plot`]).

use std::future::Future;
use std::pin::Pin;
use std::time::Instant;

use dyad_kit::Error;
use dyad_kit::auth::Caller;
use dyad_kit::server::{Limits, MAX_MESSAGE_BYTES};
use dyad_proto::assessment::v1 as pb;
use dyad_proto::common::v1::{Task, TimeSeries};
use futures_util::FutureExt;
use futures_util::stream::{FuturesOrdered, Stream, StreamExt};
use pb::score_trial_request::Source;
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tonic::{Request, Response, Status, Streaming};

use crate::{Input, Method, Params, Score};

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

/// Most trials scored together in one blocking task of ScoreTrials: large enough to amortize
/// the hand-off, small enough to keep replies flowing.
const STREAM_BATCH: usize = 256;
/// Batches of one stream being scored at once: one per core of the target machine.
const STREAM_PARALLEL_BATCHES: usize = 2;
/// Replies buffered per stream before scoring waits for the client to read.
const STREAM_REPLY_QUEUE: usize = 1024;
/// Most curves in one plot.
const MAX_PLOT_CURVES: usize = 12;

/// Looks a channel up by name.
fn channel<'a>(series: &'a TimeSeries, name: &str) -> Option<&'a [f64]> {
    series
        .channels
        .iter()
        .find(|c| c.name == name)
        .map(|c| c.values.as_slice())
}

/// The method a request names.
fn method_of(req: &pb::ScoreTrialRequest) -> Result<Method, Error> {
    match pb::Method::try_from(req.method) {
        Ok(pb::Method::Unspecified | pb::Method::Standard) => Ok(Method::Standard),
        Ok(pb::Method::Dynamictasks) => Ok(Method::DynamicTasks),
        Err(_) => Err(Error::invalid(
            "method",
            req.method,
            "unknown method: 1 (standard) or 2 (dynamictasks)",
        )),
    }
}

/// What a stored trial contributes to scoring it: its resonance (None when its task has
/// none) and its id.
#[derive(Debug, Clone, Default)]
struct Stored {
    trial_id: String,
    resonance: Option<f64>,
    known: bool,
}

/// The parameters a request asks for, with a stored trial's conditions filling a zero f0.
fn params_of(req: &pb::ScoreTrialRequest, stored: &Stored) -> Result<Params, Error> {
    let window_hz = if req.window_hz == 0.0 {
        crate::DEFAULT_WINDOW_HZ
    } else {
        req.window_hz
    };
    let f0 = req.task_frequency_hz;
    let task_frequency_hz = if req.no_resonance {
        if f0 != 0.0 {
            return Err(Error::invalid(
                "task_frequency_hz",
                f0,
                "must be 0 when no_resonance is set",
            ));
        }
        None
    } else if f0 == 0.0 && stored.known {
        stored.resonance
    } else {
        Some(f0)
    };
    Ok(Params {
        task_frequency_hz,
        window_hz,
    })
}

/// Scores a series with the request's method, parameters and channel names.
fn score_series(
    req: &pb::ScoreTrialRequest,
    series: &TimeSeries,
    stored: &Stored,
) -> Result<pb::TrialScore, Error> {
    let method = method_of(req)?;
    let params = params_of(req, stored)?;
    let names = req.channels.clone().unwrap_or_default();
    let required = |field: &str, given: &str, default: &str| -> Result<&[f64], Error> {
        let name = if given.is_empty() { default } else { given };
        channel(series, name).ok_or_else(|| {
            let have: Vec<&str> = series.channels.iter().map(|c| c.name.as_str()).collect();
            if given.is_empty() {
                Error::invalid(
                    "series.channels",
                    format!("no {name}"),
                    &format!("channel {name} is required (channels: {})", have.join(",")),
                )
            } else {
                Error::invalid(
                    &format!("channels.{field}"),
                    format!("{name:?}"),
                    &format!("no such channel (channels: {})", have.join(",")),
                )
            }
        })
    };
    let optional = |field: &str, given: &str, default: &str| -> Result<Option<&[f64]>, Error> {
        if given.is_empty() {
            Ok(channel(series, default))
        } else {
            required(field, given, default).map(Some)
        }
    };
    let input = Input {
        sample_rate_hz: series.sample_rate_hz,
        fx: required("fx", &names.fx, "fx")?,
        fy: required("fy", &names.fy, "fy")?,
        lifted: optional("lifted", &names.lifted, "lifted")?,
        green: optional("green", &names.green, "green")?,
    };
    let s = crate::score(&input, &params, method)?;
    Ok(to_proto(&s, req, stored))
}

/// Maps a domain score onto the reply.
fn to_proto(s: &Score, req: &pb::ScoreTrialRequest, stored: &Stored) -> pb::TrialScore {
    let mut parameters = s.parameters_json();
    if let Some(o) = parameters.as_object_mut() {
        if let Some(c) = &req.channels {
            o.insert(
                "channels".into(),
                serde_json::json!({"fx": c.fx, "fy": c.fy, "lifted": c.lifted, "green": c.green}),
            );
        }
        if stored.known {
            o.insert("trial_id".into(), serde_json::json!(stored.trial_id));
        }
    }
    let fe = |(f, e): &(f64, f64)| pb::FrequencyEnergy {
        frequency_hz: *f,
        energy: *e,
    };
    pb::TrialScore {
        method: s.method.as_str().into(),
        energy_at_resonance: s.energy_at_resonance.unwrap_or(0.0),
        valid_seconds: s.valid_seconds,
        excluded: s.excluded.is_some(),
        exclusion_reason: s.excluded.clone().unwrap_or_default(),
        spectrum: (!req.omit_spectrum).then(|| pb::Spectrum {
            frequencies: s.spectrum.frequencies.clone(),
            amplitude: s.spectrum.amplitude.clone(),
            bin_width_hz: s.spectrum.bin_width_hz,
        }),
        parameters_json: parameters.to_string(),
        code_version: crate::CODE_VERSION.into(),
        energy_at_frequency: s.energy_at_frequency.iter().map(fe).collect(),
        median_frequency_hz: s.median_frequency_hz,
        average_amplitude: s.average_amplitude.iter().map(fe).collect(),
        task_frequency_hz: s.params.task_frequency_hz.unwrap_or(0.0),
        window_hz: s.params.window_hz,
        has_energy_at_resonance: s.energy_at_resonance.is_some(),
        valid_samples: s.valid_samples as u64,
        trial_id: stored.trial_id.clone(),
        metrics_json: s.metrics_json().to_string(),
        request_id: req.request_id.clone(),
    }
}

/// Scores an inline request; pure apart from the CPU it takes. A request by `trial_id` is
/// FAILED_PRECONDITION here: it needs records ([`Service::resolve`]).
pub fn score_request(req: &pb::ScoreTrialRequest) -> Result<pb::TrialScore, Error> {
    match &req.source {
        Some(Source::Series(series)) => score_series(req, series, &Stored::default()),
        Some(Source::TrialId(_)) => Err(Error::FailedPrecondition(
            "a stored trial must be fetched from records first".into(),
        )),
        None => Err(Error::invalid(
            "series",
            "unset",
            "a recording is required: series or trial_id",
        )),
    }
}

/// A request with its recording at hand.
struct Resolved {
    req: pb::ScoreTrialRequest,
    series: TimeSeries,
    stored: Stored,
}

impl Resolved {
    fn score(&self) -> Result<pb::TrialScore, Error> {
        score_series(&self.req, &self.series, &self.stored)
    }
}

impl Service {
    /// Fetches the recording of a request by `trial_id` from records, on behalf of `caller`.
    async fn resolve(
        &self,
        mut req: pb::ScoreTrialRequest,
        caller: Option<&Caller>,
        deadline: Option<Instant>,
    ) -> Result<Resolved, Error> {
        match req.source.take() {
            Some(Source::Series(series)) => Ok(Resolved {
                req,
                series,
                stored: Stored::default(),
            }),
            Some(Source::TrialId(id)) => {
                dyad_kit::validate::client_id("trial_id", &id)?;
                let caller = caller.ok_or_else(|| {
                    Error::Unauthenticated(format!(
                        "scoring a stored trial needs caller metadata ({} and {})",
                        dyad_kit::auth::ACTOR_KEY,
                        dyad_kit::auth::ROLE_KEY
                    ))
                })?;
                let trial = self.records.get_trial(caller, deadline, &id).await?;
                let conditions = trial.conditions.unwrap_or_default();
                let resonance = (conditions.task == Task::BallInBowl as i32
                    && conditions.resonance_hz > 0.0)
                    .then_some(conditions.resonance_hz);
                let series = trial.series.ok_or_else(|| {
                    Error::FailedPrecondition(format!("trial {id:?} has no recording"))
                })?;
                Ok(Resolved {
                    req,
                    series,
                    stored: Stored {
                        trial_id: id,
                        resonance,
                        known: true,
                    },
                })
            }
            None => Err(Error::invalid(
                "series",
                "unset",
                "a recording is required: series or trial_id",
            )),
        }
    }
}

/// Scores a batch on a blocking thread.
async fn score_batch(
    batch: Vec<(u64, String, Result<Resolved, Error>)>,
) -> Vec<pb::ScoreTrialsResponse> {
    let n = batch.len();
    let work = move || {
        batch
            .into_iter()
            .map(|(index, request_id, r)| {
                let result = match r.and_then(|r| r.score()) {
                    Ok(s) => pb::score_trials_response::Result::Score(s),
                    Err(e) => pb::score_trials_response::Result::Error(item_error(e)),
                };
                pb::ScoreTrialsResponse {
                    index,
                    request_id,
                    result: Some(result),
                }
            })
            .collect::<Vec<_>>()
    };
    match tokio::task::spawn_blocking(work).await {
        Ok(v) => v,
        Err(e) => {
            tracing::error!(error = %e, trials = n, "scoring batch panicked");
            Vec::new()
        }
    }
}

/// A per-trial error of a stream, with the code ScoreTrial would return.
fn item_error(e: Error) -> pb::ItemError {
    let code = e.code() as i32;
    let message = match e {
        Error::Internal(detail) => {
            tracing::error!(%detail, "internal error scoring a streamed trial");
            "internal error".into()
        }
        other => other.to_string(),
    };
    pb::ItemError { code, message }
}

type ReplyStream = Pin<Box<dyn Stream<Item = Result<pb::ScoreTrialsResponse, Status>> + Send>>;

#[tonic::async_trait]
impl pb::assessment_server::Assessment for Service {
    async fn score_trial(
        &self,
        req: Request<pb::ScoreTrialRequest>,
    ) -> Result<Response<pb::TrialScore>, Status> {
        let caller = Caller::from_metadata(req.metadata()).ok();
        let deadline = dyad_kit::deadline::from_metadata(req.metadata());
        let resolved = self
            .resolve(req.into_inner(), caller.as_ref(), deadline)
            .await?;
        // Scoring is CPU work: keep it off the async workers.
        let out = tokio::task::spawn_blocking(move || resolved.score())
            .await
            .map_err(Error::internal)??;
        if out.excluded {
            tracing::info!(trial_id = %out.trial_id, reason = %out.exclusion_reason, "trial excluded");
        }
        Ok(Response::new(out))
    }

    type ScoreTrialsStream = ReplyStream;

    async fn score_trials(
        &self,
        req: Request<Streaming<pb::ScoreTrialRequest>>,
    ) -> Result<Response<Self::ScoreTrialsStream>, Status> {
        let caller = Caller::from_metadata(req.metadata()).ok();
        let deadline = dyad_kit::deadline::from_metadata(req.metadata());
        let mut inbound = req.into_inner();
        let (tx, rx) = mpsc::channel::<Result<pb::ScoreTrialsResponse, Status>>(STREAM_REPLY_QUEUE);
        let svc = self.clone();
        tokio::spawn(async move {
            let mut index = 0u64;
            let mut in_flight = FuturesOrdered::new();
            let mut open = true;
            while open || !in_flight.is_empty() {
                // Take what the client has sent: wait for one request, then whatever else is
                // already decoded, up to a batch.
                let mut batch = Vec::new();
                if open && in_flight.len() < STREAM_PARALLEL_BATCHES {
                    let first = if in_flight.is_empty() {
                        inbound.next().await
                    } else {
                        // Don't wait for the client while finished work could be sent.
                        match inbound.next().now_or_never() {
                            Some(x) => x,
                            None => {
                                if let Some(done) = in_flight.next().await
                                    && !send_all(&tx, done).await
                                {
                                    return;
                                }
                                continue;
                            }
                        }
                    };
                    let mut item = first;
                    loop {
                        match item {
                            None => {
                                open = false;
                                break;
                            }
                            Some(Err(status)) => {
                                // The stream itself broke: report it after what was scored.
                                while let Some(done) = in_flight.next().await {
                                    if !send_all(&tx, done).await {
                                        return;
                                    }
                                }
                                let _ = tx.send(Err(status)).await;
                                return;
                            }
                            Some(Ok(r)) => {
                                let request_id = r.request_id.clone();
                                let resolved = svc.resolve(r, caller.as_ref(), deadline).await;
                                batch.push((index, request_id, resolved));
                                index += 1;
                            }
                        }
                        if batch.len() >= STREAM_BATCH {
                            break;
                        }
                        match inbound.next().now_or_never() {
                            Some(x) => item = x,
                            None => break,
                        }
                    }
                    if !batch.is_empty() {
                        in_flight.push_back(score_batch(batch));
                    }
                } else if let Some(done) = in_flight.next().await
                    && !send_all(&tx, done).await
                {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn render_spectrum(
        &self,
        req: Request<pb::RenderSpectrumRequest>,
    ) -> Result<Response<pb::RenderSpectrumResponse>, Status> {
        let caller = Caller::from_metadata(req.metadata()).ok();
        let deadline = dyad_kit::deadline::from_metadata(req.metadata());
        let mut req = req.into_inner();
        if req.spectra.len() + req.trials.len() > MAX_PLOT_CURVES {
            return Err(Error::invalid(
                "spectra",
                format!("{} curves", req.spectra.len() + req.trials.len()),
                "at most 12 curves per plot",
            )
            .into());
        }
        let mut resolved = Vec::new();
        for t in std::mem::take(&mut req.trials) {
            resolved.push(self.resolve(t, caller.as_ref(), deadline).await?);
        }
        let out = tokio::task::spawn_blocking(move || render(&req, &resolved))
            .await
            .map_err(Error::internal)??;
        Ok(Response::new(out))
    }
}

/// Sends a batch's replies in order; false when the client has gone.
async fn send_all(
    tx: &mpsc::Sender<Result<pb::ScoreTrialsResponse, Status>>,
    replies: Vec<pb::ScoreTrialsResponse>,
) -> bool {
    for r in replies {
        if tx.send(Ok(r)).await.is_err() {
            return false;
        }
    }
    true
}

/// Builds the plot of a RenderSpectrum request.
fn render(
    req: &pb::RenderSpectrumRequest,
    trials: &[Resolved],
) -> Result<pb::RenderSpectrumResponse, Error> {
    let mut curves: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    for (i, s) in req.spectra.iter().enumerate() {
        let sp = s.spectrum.clone().unwrap_or_default();
        if sp.frequencies.len() != sp.amplitude.len() {
            return Err(Error::invalid(
                &format!("spectra[{i}].spectrum.amplitude"),
                format!("{} values", sp.amplitude.len()),
                &format!(
                    "must have one value per frequency ({})",
                    sp.frequencies.len()
                ),
            ));
        }
        let label = if s.label.is_empty() {
            format!("spectrum {}", i + 1)
        } else {
            s.label.clone()
        };
        curves.push((label, sp.frequencies, sp.amplitude));
    }
    let mut shade = None;
    for (i, t) in trials.iter().enumerate() {
        let s = t.score().map_err(|e| match e {
            Error::InvalidArgument(m) => Error::InvalidArgument(format!("trials[{i}]: {m}")),
            other => other,
        })?;
        let label = if !t.req.request_id.is_empty() {
            t.req.request_id.clone()
        } else if !t.stored.trial_id.is_empty() {
            t.stored.trial_id.clone()
        } else {
            format!("trial {}", i + 1)
        };
        if s.excluded {
            return Err(Error::invalid(
                &format!("trials[{i}]"),
                &label,
                &format!(
                    "the trial is excluded ({}): it has no spectrum",
                    s.exclusion_reason
                ),
            ));
        }
        if s.has_energy_at_resonance {
            shade = Some((s.task_frequency_hz, s.window_hz));
        }
        let sp = s.spectrum.unwrap_or_default();
        curves.push((label, sp.frequencies, sp.amplitude));
    }
    if curves.is_empty() {
        return Err(Error::invalid(
            "spectra",
            "[]",
            "at least one spectrum or trial is required",
        ));
    }
    let resonance = if req.task_frequency_hz != 0.0 {
        let w = if req.window_hz == 0.0 {
            crate::DEFAULT_WINDOW_HZ
        } else {
            req.window_hz
        };
        crate::input::validate_params(&Params::resonant(req.task_frequency_hz, w))?;
        Some((req.task_frequency_hz, w))
    } else if trials.len() == 1 && req.spectra.is_empty() {
        shade
    } else {
        None
    };
    let series: Vec<crate::plot::Series<'_>> = curves
        .iter()
        .map(|(l, f, a)| crate::plot::Series {
            label: l,
            frequencies: f,
            amplitude: a,
        })
        .collect();
    let opts = crate::plot::PlotOptions {
        title: req.title.clone(),
        width: if req.width == 0 { 800 } else { req.width },
        height: if req.height == 0 { 480 } else { req.height },
        resonance,
        max_frequency_hz: if req.max_frequency_hz == 0.0 {
            crate::BAND_MAX_HZ
        } else {
            req.max_frequency_hz
        },
    };
    let plot = crate::plot::Plot::new(&series, &opts)?;
    Ok(pb::RenderSpectrumResponse {
        svg: plot.svg(),
        png: plot.png()?,
    })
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
    // One server, two services: QADR scoring and the study statistics over its scores.
    let stats = crate::stats_server::service(cfg.records_addr)?;
    dyad_kit::server::serve_many(
        listener,
        &[
            dyad_proto::service_names::ASSESSMENT,
            crate::stats_server::SERVICE_NAME,
        ],
        tonic::service::Routes::new(svc).add_service(stats),
        limits,
        shutdown,
    )
    .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_proto::common::v1::Channel;

    fn series(fs: f64, fx: Vec<f64>) -> TimeSeries {
        let fy = vec![0.0; fx.len()];
        TimeSeries {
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
        }
    }

    fn req(fs: f64, fx: Vec<f64>, f0: f64) -> pb::ScoreTrialRequest {
        pb::ScoreTrialRequest {
            source: Some(Source::Series(series(fs, fx))),
            task_frequency_hz: f0,
            ..Default::default()
        }
    }

    fn sine(n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| (2.0 * std::f64::consts::PI * i as f64 / 20.0).sin())
            .collect()
    }

    #[test]
    fn names_method_parameters_and_version() {
        let s = score_request(&req(20.0, sine(600), 1.0)).unwrap();
        assert_eq!(s.method, "standard");
        assert!((s.energy_at_resonance - 1.0).abs() < 1e-9);
        assert!(s.has_energy_at_resonance);
        assert_eq!(s.energy_at_frequency.len(), 4);
        assert_eq!(s.average_amplitude.len(), 14);
        assert!((s.median_frequency_hz - 1.0).abs() < 1e-9);
        let p: serde_json::Value = serde_json::from_str(&s.parameters_json).unwrap();
        assert_eq!(p["window_hz"], 0.4);
        assert!(s.code_version.starts_with("dyad-assessment "));
        let m: serde_json::Value = serde_json::from_str(&s.metrics_json).unwrap();
        assert!(m["energy_at_frequency"]["1"].as_f64().unwrap() > 0.99);
        let mut r = req(20.0, sine(600), 1.0);
        r.method = pb::Method::Dynamictasks as i32;
        r.omit_spectrum = true;
        let s = score_request(&r).unwrap();
        assert_eq!(s.method, "dynamictasks");
        assert!(s.spectrum.is_none());
    }

    #[test]
    fn refuses_missing_or_unknown_channels_and_methods() {
        let mut r = req(20.0, vec![0.0; 10], 1.0);
        if let Some(Source::Series(s)) = r.source.as_mut() {
            s.channels.remove(0);
        }
        let e = score_request(&r).unwrap_err().to_string();
        assert!(e.contains("channel fx is required"), "{e}");
        let mut r = req(20.0, vec![0.0; 10], 1.0);
        r.method = 9;
        assert!(
            score_request(&r)
                .unwrap_err()
                .to_string()
                .starts_with("method = 9")
        );
        let mut r = req(20.0, sine(600), 1.0);
        r.channels = Some(pb::ChannelNames {
            lifted: "arm_up".into(),
            ..Default::default()
        });
        let e = score_request(&r).unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);
        assert!(
            e.to_string()
                .starts_with("channels.lifted = \"arm_up\": no such channel"),
            "{e}"
        );
        let mut r = req(20.0, sine(600), 1.0);
        r.channels = Some(pb::ChannelNames {
            fx: "fy".into(),
            fy: "fx".into(),
            ..Default::default()
        });
        assert!(score_request(&r).is_ok());
        let e = score_request(&pb::ScoreTrialRequest::default()).unwrap_err();
        assert!(e.to_string().starts_with("series = unset"), "{e}");
    }

    #[test]
    fn no_resonance_is_explicit() {
        let mut r = req(20.0, sine(600), 0.0);
        let e = score_request(&r).unwrap_err().to_string();
        assert!(e.starts_with("task_frequency_hz = 0"), "{e}");
        r.no_resonance = true;
        let s = score_request(&r).unwrap();
        assert!(!s.has_energy_at_resonance);
        assert_eq!(s.task_frequency_hz, 0.0);
        r.task_frequency_hz = 1.0;
        assert!(
            score_request(&r)
                .unwrap_err()
                .to_string()
                .contains("no_resonance")
        );
    }

    #[test]
    fn renders_given_and_scored_spectra() {
        let s = score_request(&req(20.0, sine(600), 1.0)).unwrap();
        let r = pb::RenderSpectrumRequest {
            spectra: vec![pb::LabeledSpectrum {
                label: "a".into(),
                spectrum: s.spectrum.clone(),
            }],
            task_frequency_hz: 1.0,
            window_hz: 0.4,
            title: "t".into(),
            ..Default::default()
        };
        let out = render(&r, &[]).unwrap();
        assert!(out.svg.starts_with("<svg"));
        // A realistic pair: a noisy trial under both methods, to look at
        // (DYAD_PLOT_OUT=dir cargo test -p dyad-assessment renders_given).
        if let Ok(dir) = std::env::var("DYAD_PLOT_OUT") {
            let fx: Vec<f64> = (0..600)
                .map(|i| {
                    let t = i as f64 / 20.0;
                    (2.0 * std::f64::consts::PI * 1.5 * t).sin()
                        + 0.6 * (2.0 * std::f64::consts::PI * 0.9 * t).sin()
                        + 0.4 * ((i * 7919 % 101) as f64 / 50.0 - 1.0)
                })
                .collect();
            let mut a = req(20.0, fx.clone(), 1.5);
            a.window_hz = 0.6;
            let mut b = a.clone();
            b.method = pb::Method::Dynamictasks as i32;
            let sa = score_request(&a).unwrap();
            let sb = score_request(&b).unwrap();
            let r = pb::RenderSpectrumRequest {
                spectra: vec![
                    pb::LabeledSpectrum {
                        label: "standard".into(),
                        spectrum: sa.spectrum,
                    },
                    pb::LabeledSpectrum {
                        label: "dynamictasks".into(),
                        spectrum: sb.spectrum,
                    },
                ],
                task_frequency_hz: 1.5,
                window_hz: 0.6,
                title: "Ball-in-bowl 1.5 Hz, one trial".into(),
                ..Default::default()
            };
            let out = render(&r, &[]).unwrap();
            std::fs::write(format!("{dir}/trial.png"), &out.png).unwrap();
            std::fs::write(format!("{dir}/trial.svg"), &out.svg).unwrap();
        }
        assert_eq!(&out.png[1..4], b"PNG");
        let e = render(&pb::RenderSpectrumRequest::default(), &[]).unwrap_err();
        assert!(e.to_string().starts_with("spectra = []"), "{e}");
    }
}
