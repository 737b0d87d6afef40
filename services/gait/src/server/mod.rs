//! The gRPC face of the gait service: protobuf <-> domain conversion only. Fits run on the
//! blocking pool; the classify stream owns its model and answers one message per batch, and
//! when the client closes its side, one last message with no modes carrying the transition
//! into the run the end cut short (`Classifier::finish`), if there is one.

use dyad_kit::Error;
use dyad_proto::common::v1 as common;
use dyad_proto::gait::v1 as pb;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::basis::Basis;
use crate::events::{self, Kind};
use crate::ncd::{self, NcdConfig, Series, Transition};
use crate::store::{self, Store};
use crate::walking::{self, GaitKind, WalkingParams};

/// Most samples in one classify batch.
pub const MAX_BATCH_SAMPLES: usize = 10_000;
/// Responses buffered per classify stream before the reader waits for the client.
const STREAM_BUFFER: usize = 16;

/// The gait service.
#[derive(Debug, Clone)]
pub struct Service {
    store: Store,
}

impl Service {
    /// A service over `store`.
    pub fn new(store: Store) -> Service {
        Service { store }
    }
}

/// A common TimeSeries as a domain series (validated).
pub fn series_from_proto(field: &str, ts: Option<common::TimeSeries>) -> Result<Series, Error> {
    let ts = ts.ok_or_else(|| Error::invalid(field, "missing", "a time series is required"))?;
    let s = Series {
        rate_hz: ts.sample_rate_hz,
        names: ts.channels.iter().map(|c| c.name.clone()).collect(),
        channels: ts.channels.into_iter().map(|c| c.values).collect(),
    };
    s.validate()?;
    Ok(s)
}

fn config_from_proto(p: Option<pb::FitParams>) -> Result<NcdConfig, Error> {
    let p = p.unwrap_or_default();
    let d = NcdConfig::default();
    let nz = |v: u32| (v > 0).then_some(v as usize);
    Ok(NcdConfig {
        basis: if p.basis.is_empty() {
            Basis::LINEAR
        } else {
            Basis::parse(&p.basis)?
        },
        window: nz(p.window),
        overlap: p.overlap.unwrap_or(d.overlap),
        regularization: p.regularization.unwrap_or(d.regularization),
        min_cluster_size: nz(p.min_cluster_size),
        min_samples: nz(p.min_samples),
        allow_single_cluster: p.allow_single_cluster,
        cluster_selection: crate::cluster::Selection::parse(&p.cluster_selection)?,
        min_dwell: nz(p.min_dwell),
        svm_c: p.svm_c.unwrap_or(d.svm_c),
        // FitParams has no fields for them (yet): fits over gRPC are not mirror-symmetric.
        symmetric: false,
        mirror_windows: false,
    })
}

fn transition_pb(t: &Transition) -> pb::Transition {
    pb::Transition {
        index: t.index as u64,
        from: t.from as u32,
        to: t.to as u32,
    }
}

fn info(name: &str, version: u32, model: &ncd::Model, size: usize) -> pb::ModelInfo {
    pb::ModelInfo {
        model_id: format!("{name}@{version}"),
        name: name.to_string(),
        version,
        mode_count: model.modes() as u32,
        channels: model.channel_names.clone(),
        basis: model.basis.name(),
        sample_rate_hz: model.rate_hz,
        min_dwell: model.min_dwell as u32,
        size_bytes: size as u64,
    }
}

fn channel(name: &str, unit: &str, values: Vec<f64>) -> common::Channel {
    common::Channel {
        name: name.to_string(),
        unit: unit.to_string(),
        values,
    }
}

#[tonic::async_trait]
impl pb::gait_server::Gait for Service {
    async fn fit(&self, req: Request<pb::FitRequest>) -> Result<Response<pb::FitResponse>, Status> {
        let req = req.into_inner();
        store::check_name(&req.name)?;
        let series = series_from_proto("series", req.series)?;
        let config = config_from_proto(req.params)?;
        let fit = tokio::task::spawn_blocking(move || ncd::fit(&series, &config))
            .await
            .map_err(Error::internal)??;
        let version = self.store.put(&req.name, &fit.model).await?;
        let size = crate::codec::encode(&fit.model).len();
        let transitions = ncd::transitions(&fit.modes);
        Ok(Response::new(pb::FitResponse {
            model: Some(info(&req.name, version, &fit.model, size)),
            modes: fit.modes.iter().map(|&m| m as u32).collect(),
            transitions: transitions.iter().map(transition_pb).collect(),
            windows: fit.window_labels.len() as u32,
            noise_windows: fit.window_labels.iter().filter(|&&l| l < 0).count() as u32,
            window: fit.resolved.windows.len as u32,
            step: fit.resolved.windows.step as u32,
            min_cluster_size: fit.resolved.cluster.min_cluster_size as u32,
        }))
    }

    async fn get_model(
        &self,
        req: Request<pb::GetModelRequest>,
    ) -> Result<Response<pb::ModelInfo>, Status> {
        let (name, version) = store::parse_id(&req.into_inner().model_id)?;
        let s = self.store.get(&name, version).await?;
        Ok(Response::new(info(
            &s.name,
            s.version,
            &s.model,
            s.bytes.len(),
        )))
    }

    type ClassifyStream = ReceiverStream<Result<pb::ClassifyResponse, Status>>;

    async fn classify(
        &self,
        req: Request<Streaming<pb::ClassifyRequest>>,
    ) -> Result<Response<Self::ClassifyStream>, Status> {
        let mut input = req.into_inner();
        let first = input.message().await?.ok_or_else(|| {
            Error::invalid("start", "missing", "the first message must name the model")
        })?;
        let model_id = match first.kind {
            Some(pb::classify_request::Kind::Start(s)) => s.model_id,
            _ => {
                return Err(Error::invalid(
                    "start",
                    "missing",
                    "the first message must be `start` with the model id",
                )
                .into());
            }
        };
        let (name, version) = store::parse_id(&model_id)?;
        let model = self.store.get(&name, version).await?.model;
        let (tx, rx) = tokio::sync::mpsc::channel(STREAM_BUFFER);
        tokio::spawn(async move {
            let mut classifier = model.classifier();
            let channels = model.channel_names.len();
            let mut next_index: u64 = 0;
            loop {
                let msg = match input.message().await {
                    Ok(Some(m)) => m,
                    Ok(None) => {
                        // The client closed its side: the run the end cut short lasts, as
                        // in the offline fit, so its transition is sent in a last message
                        // with no modes.
                        if let Some(t) = classifier.finish() {
                            let last = pb::ClassifyResponse {
                                first_index: next_index,
                                modes: Vec::new(),
                                transitions: vec![transition_pb(&t)],
                            };
                            let _ = tx.send(Ok(last)).await;
                        }
                        break;
                    }
                    Err(e) => {
                        tracing::debug!(error = %e, "classify stream ended by the client");
                        break;
                    }
                };
                let reply = match msg.kind {
                    Some(pb::classify_request::Kind::Samples(b)) => {
                        classify_batch(&mut classifier, channels, &b.values, next_index)
                    }
                    _ => Err(Error::invalid(
                        "samples",
                        "missing",
                        "after `start`, every message must be a sample batch",
                    )),
                };
                let failed = reply.is_err();
                if let Ok(r) = &reply {
                    next_index += r.modes.len() as u64;
                }
                if tx.send(reply.map_err(Status::from)).await.is_err() || failed {
                    break;
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn validate_events(
        &self,
        req: Request<pb::ValidateEventsRequest>,
    ) -> Result<Response<pb::ValidateEventsResponse>, Status> {
        let req = req.into_inner();
        let p = series_from_proto("pressure", req.pressure)?;
        let get = |n: &str| -> Result<Vec<f64>, Error> {
            p.names
                .iter()
                .position(|x| x == n)
                .map(|i| p.channels[i].clone())
                .ok_or_else(|| {
                    Error::invalid(
                        "pressure.channels",
                        format!("{:?}", p.names),
                        &format!("channel {n} is required (heel_l, heel_r, toe_l, toe_r)"),
                    )
                })
        };
        let heel = [get("heel_l")?, get("heel_r")?];
        let toe = [get("toe_l")?, get("toe_r")?];
        let threshold = req.threshold.unwrap_or(0.5);
        if !threshold.is_finite() {
            return Err(Error::invalid("threshold", threshold, "must be finite").into());
        }
        let tol_ms = req.tolerance_ms.unwrap_or(50.0);
        if !(tol_ms.is_finite() && tol_ms > 0.0) {
            return Err(Error::invalid("tolerance_ms", tol_ms, "must be finite and > 0").into());
        }
        let n = p.len() as u64;
        let mut transitions = Vec::with_capacity(req.transitions.len());
        for (i, t) in req.transitions.iter().enumerate() {
            if t.index >= n {
                return Err(Error::invalid(
                    &format!("transitions[{i}].index"),
                    t.index,
                    &format!("past the {n} pressure samples"),
                )
                .into());
            }
            transitions.push(Transition {
                index: t.index as usize,
                from: t.from as usize,
                to: t.to as usize,
            });
        }
        transitions.sort_by_key(|t| t.index);
        let ev = events::detect(&heel, &toe, threshold);
        let kinds: &[Kind] = if req.toe_off {
            &[Kind::HeelStrike, Kind::ToeOff]
        } else {
            &[Kind::HeelStrike]
        };
        let tolerance = (tol_ms * p.rate_hz / 1000.0).round() as usize;
        let v = events::validate(&ev, &transitions, kinds, tolerance, p.rate_hz);
        Ok(Response::new(pb::ValidateEventsResponse {
            events: v.events as u32,
            matched: v.matched as u32,
            classification_rate: v.classification_rate,
            mean_abs_offset_ms: v.mean_abs_offset_ms,
            sd_abs_offset_ms: v.sd_abs_offset_ms,
            mean_offset_ms: v.mean_offset_ms,
            groups: v
                .groups
                .iter()
                .map(|g| pb::EventGroup {
                    side: match g.side {
                        events::Side::Left => "left",
                        events::Side::Right => "right",
                    }
                    .to_string(),
                    kind: match g.kind {
                        Kind::HeelStrike => "heel-strike",
                        Kind::ToeOff => "toe-off",
                    }
                    .to_string(),
                    has_transition: g.transition.is_some(),
                    from: g.transition.map_or(0, |t| t.0 as u32),
                    to: g.transition.map_or(0, |t| t.1 as u32),
                    events: g.events as u32,
                    matched: g.matched as u32,
                    offsets_ms: g.offsets_ms.clone(),
                })
                .collect(),
        }))
    }

    async fn generate_walking(
        &self,
        req: Request<pb::GenerateWalkingRequest>,
    ) -> Result<Response<pb::GenerateWalkingResponse>, Status> {
        let r = req.into_inner();
        let d = WalkingParams::default();
        let p = WalkingParams {
            rate_hz: if r.sample_rate_hz == 0.0 {
                d.rate_hz
            } else {
                r.sample_rate_hz
            },
            duration_s: if r.duration_s == 0.0 {
                d.duration_s
            } else {
                r.duration_s
            },
            stride_s: if r.stride_s == 0.0 {
                d.stride_s
            } else {
                r.stride_s
            },
            variability: r.variability.unwrap_or(d.variability),
            speed_change: r.speed_change.unwrap_or(d.speed_change),
            noise: r.noise.unwrap_or(d.noise),
            kind: GaitKind::parse(&r.gait)?,
            seed: r.seed,
        };
        let w = tokio::task::spawn_blocking(move || walking::generate(&p))
            .await
            .map_err(Error::internal)??;
        let units = [
            "rad", "rad", "rad/s", "rad/s", "rad", "rad", "rad/s", "rad/s", "A", "A", "A", "A",
        ];
        let kinematics = common::TimeSeries {
            sample_rate_hz: w.series.rate_hz,
            start_time_s: 0.0,
            channels: w
                .series
                .names
                .iter()
                .zip(w.series.channels)
                .zip(units)
                .map(|((n, v), u)| channel(n, u, v))
                .collect(),
        };
        let [heel_l, heel_r] = w.heel;
        let [toe_l, toe_r] = w.toe;
        let pressure = common::TimeSeries {
            sample_rate_hz: w.series.rate_hz,
            start_time_s: 0.0,
            channels: vec![
                channel("heel_l", "1", heel_l),
                channel("heel_r", "1", heel_r),
                channel("toe_l", "1", toe_l),
                channel("toe_r", "1", toe_r),
            ],
        };
        Ok(Response::new(pb::GenerateWalkingResponse {
            kinematics: Some(kinematics),
            pressure: Some(pressure),
        }))
    }
}

/// Classifies one batch; refuses a batch whose length is not a multiple of the channel count.
fn classify_batch(
    cl: &mut ncd::Classifier<'_>,
    channels: usize,
    values: &[f64],
    first_index: u64,
) -> Result<pb::ClassifyResponse, Error> {
    if channels == 0 || !values.len().is_multiple_of(channels) {
        return Err(Error::invalid(
            "samples.values",
            format!("{} values", values.len()),
            &format!("must be a multiple of the model's {channels} channels"),
        ));
    }
    let count = values.len() / channels;
    if count > MAX_BATCH_SAMPLES {
        return Err(Error::invalid(
            "samples.values",
            format!("{count} samples"),
            &format!("at most {MAX_BATCH_SAMPLES} samples a batch"),
        ));
    }
    // Check the whole batch before classifying any of it, so a refused batch leaves the
    // stream's dwell state untouched.
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            &format!(
                "samples[{}].values[{}]",
                first_index + (i / channels) as u64,
                i % channels
            ),
            values[i],
            "must be finite",
        ));
    }
    let mut out = pb::ClassifyResponse {
        first_index,
        modes: Vec::with_capacity(count),
        transitions: Vec::new(),
    };
    for (i, x) in values.chunks_exact(channels).enumerate() {
        let step = cl.push(x).map_err(|e| match e {
            Error::InvalidArgument(m) => {
                Error::InvalidArgument(format!("samples[{}].{m}", first_index + i as u64))
            }
            other => other,
        })?;
        out.modes.push(step.mode as u32);
        if let Some(t) = step.transition {
            out.transitions.push(transition_pb(&t));
        }
    }
    Ok(out)
}
