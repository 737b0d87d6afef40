//! One ScoreTrial request onto the domain code: its recording (inline, or a stored trial
//! fetched from records), channel names, method and parameters, and the reply built from a
//! [`Score`].

use std::time::Instant;

use dyad_kit::Error;
use dyad_kit::auth::Caller;
use dyad_proto::assessment::v1 as pb;
use dyad_proto::common::v1::{Task, TimeSeries};
use pb::score_trial_request::Source;

use super::records_link::RecordsLink;
use crate::{Input, Method, Params, Score};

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
pub(super) struct Stored {
    pub(super) trial_id: String,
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
/// FAILED_PRECONDITION here: it needs records ([`resolve`]).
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
pub(super) struct Resolved {
    pub(super) req: pb::ScoreTrialRequest,
    series: TimeSeries,
    pub(super) stored: Stored,
}

impl Resolved {
    pub(super) fn score(&self) -> Result<pb::TrialScore, Error> {
        score_series(&self.req, &self.series, &self.stored)
    }
}

/// Fetches the recording of a request by `trial_id` from records, on behalf of `caller`;
/// an inline series is taken as it is.
pub(super) async fn resolve(
    records: &RecordsLink,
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
            let trial = records.get_trial(caller, deadline, &id).await?;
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

/// Requests and recordings for the unit tests of this module and of [`super::render`].
#[cfg(test)]
pub(super) mod test_support {
    use super::*;
    use dyad_proto::common::v1::Channel;

    pub fn series(fs: f64, fx: Vec<f64>) -> TimeSeries {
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

    pub fn req(fs: f64, fx: Vec<f64>, f0: f64) -> pb::ScoreTrialRequest {
        pb::ScoreTrialRequest {
            source: Some(Source::Series(series(fs, fx))),
            task_frequency_hz: f0,
            ..Default::default()
        }
    }

    pub fn sine(n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| (2.0 * std::f64::consts::PI * i as f64 / 20.0).sin())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::{req, sine};
    use super::*;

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
}
