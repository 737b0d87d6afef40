//! RenderSpectrum onto [`crate::plot`]: given spectra and scored trials as labelled curves,
//! the resonance window to shade, the plot's size.

use dyad_kit::Error;
use dyad_proto::assessment::v1 as pb;

use super::trial::Resolved;
use crate::Params;

/// Most curves in one plot.
pub(super) const MAX_PLOT_CURVES: usize = 12;

/// Builds the plot of a RenderSpectrum request.
pub(super) fn render(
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

#[cfg(test)]
mod tests {
    use super::super::trial::score_request;
    use super::super::trial::test_support::{req, sine};
    use super::*;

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
