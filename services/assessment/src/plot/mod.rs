//! Spectrum plots as SVG and PNG, without a plotting or font stack.
//!
//! A [`Plot`] is laid out once as a small display list (rectangles, polylines, text) and then
//! written either as SVG text or rasterized into an RGB buffer (anti-aliased lines by
//! distance-to-segment coverage, text from the public-domain 8x8 bitmap font of `font8x8`)
//! and encoded with the `png` crate. Axes, ticks, labels, the resonance window shaded with
//! its centre dashed, and a legend.//!
//! Layout is here; [`svg`] writes the display list as SVG text, [`png`] rasterizes and encodes
//! it.

use dyad_kit::Error;

mod png;
mod svg;

/// One curve.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    pub label: &'a str,
    pub frequencies: &'a [f64],
    pub amplitude: &'a [f64],
}

/// What to draw around the curves.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotOptions {
    pub title: String,
    /// Pixels; each in [320, 4000].
    pub width: u32,
    pub height: u32,
    /// `(f0, w_f)`: the resonance window to shade.
    pub resonance: Option<(f64, f64)>,
    /// Upper end of the frequency axis in Hz.
    pub max_frequency_hz: f64,
}

impl Default for PlotOptions {
    fn default() -> Self {
        PlotOptions {
            title: String::new(),
            width: 800,
            height: 480,
            resonance: None,
            max_frequency_hz: crate::BAND_MAX_HZ,
        }
    }
}

/// Curve colours (colour-blind-safe Tableau 10, then two more).
const PALETTE: [[u8; 3]; 12] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
    [0, 0, 128],
    [128, 0, 0],
];
const INK: [u8; 3] = [34, 34, 34];
const GRID: [u8; 3] = [225, 225, 225];
const SHADE: [u8; 3] = [255, 200, 120];
const SHADE_ALPHA: f64 = 0.45;
const MARKER: [u8; 3] = [200, 100, 0];

#[derive(Debug, Clone, Copy, PartialEq)]
enum Anchor {
    Start,
    Middle,
    End,
}

#[derive(Debug, Clone, PartialEq)]
enum Item {
    Rect {
        x: f64,
        y: f64,
        w: f64,
        h: f64,
        fill: [u8; 3],
        alpha: f64,
    },
    Line {
        points: Vec<(f64, f64)>,
        width: f64,
        color: [u8; 3],
        dashed: bool,
    },
    /// `scale` is the bitmap font's integer scale: glyphs are 8 x 8 * scale pixels. `(x, y)`
    /// is the anchor point on the text's vertical middle; `vertical` turns it 90° left.
    Text {
        x: f64,
        y: f64,
        text: String,
        scale: u32,
        anchor: Anchor,
        vertical: bool,
        color: [u8; 3],
    },
}

/// A laid-out plot, ready to write as SVG or PNG.
#[derive(Debug, Clone, PartialEq)]
pub struct Plot {
    width: u32,
    height: u32,
    items: Vec<Item>,
}

/// A "nice" tick step (1, 2 or 5 times a power of ten) giving about `target` ticks.
fn nice_step(range: f64, target: f64) -> f64 {
    let raw = range / target;
    let mag = 10f64.powf(raw.log10().floor());
    let r = raw / mag;
    let m = if r <= 1.0 {
        1.0
    } else if r <= 2.0 {
        2.0
    } else if r <= 5.0 {
        5.0
    } else {
        10.0
    };
    m * mag
}

/// Tick label: as few decimals as the step needs (0.5 -> one, 0.25 -> two).
fn tick_label(v: f64, step: f64) -> String {
    let decimals = (0..=6)
        .find(|d| {
            let x = step * 10f64.powi(*d);
            (x - x.round()).abs() < 1e-9 * x.max(1.0)
        })
        .unwrap_or(6) as usize;
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".into()
    } else {
        s
    }
}

/// Text as the bitmap font can draw it: printable ASCII, others as '?'.
fn printable(s: &str, max: usize) -> String {
    s.chars()
        .take(max)
        .map(|c| if (' '..='~').contains(&c) { c } else { '?' })
        .collect()
}

impl Plot {
    /// Lays out `series` with `opts`; refuses sizes, axes or values it cannot draw.
    pub fn new(series: &[Series<'_>], opts: &PlotOptions) -> Result<Plot, Error> {
        for (field, v) in [("width", opts.width), ("height", opts.height)] {
            if !(320..=4000).contains(&v) {
                return Err(Error::invalid(field, v, "must be in [320, 4000] pixels"));
            }
        }
        let fmax = opts.max_frequency_hz;
        if !(fmax.is_finite() && fmax > 0.0 && fmax <= 1e5) {
            return Err(Error::invalid(
                "max_frequency_hz",
                fmax,
                "must be in (0, 100000] Hz",
            ));
        }
        if series.is_empty() {
            return Err(Error::invalid("spectra", "[]", "nothing to plot"));
        }
        if series.len() > PALETTE.len() {
            return Err(Error::invalid(
                "spectra",
                format!("{} curves", series.len()),
                "at most 12 curves per plot",
            ));
        }
        let mut ymax = 0.0f64;
        for (i, s) in series.iter().enumerate() {
            if s.frequencies.len() != s.amplitude.len() {
                return Err(Error::invalid(
                    &format!("spectra[{i}].amplitude"),
                    format!("{} values", s.amplitude.len()),
                    &format!(
                        "must have one value per frequency ({})",
                        s.frequencies.len()
                    ),
                ));
            }
            for (name, vals) in [("frequencies", s.frequencies), ("amplitude", s.amplitude)] {
                if let Some(j) = vals.iter().position(|v| !v.is_finite()) {
                    return Err(Error::invalid(
                        &format!("spectra[{i}].{name}[{j}]"),
                        vals[j],
                        "must be finite",
                    ));
                }
            }
            for (f, a) in s.frequencies.iter().zip(s.amplitude) {
                if *f <= fmax {
                    ymax = ymax.max(*a);
                }
            }
        }
        if ymax <= 0.0 {
            ymax = 1.0;
        }
        let (w, h) = (opts.width as f64, opts.height as f64);
        // Text scale grows with the canvas so labels stay legible on large renders.
        let s: u32 = if opts.width >= 1400 { 3 } else { 2 };
        let small = s.saturating_sub(1).max(1);
        let glyph = 8.0 * s as f64;
        let (left, right, top, bottom) = (
            14.0 + glyph + 8.0 * small as f64 * 6.0 + 14.0,
            24.0,
            22.0 + glyph * 1.6,
            24.0 + glyph * 2.4,
        );
        let (x0, x1, y0, y1) = (left, w - right, top, h - bottom);
        let ystep = nice_step(ymax * 1.05, 5.0);
        let ytop = (ymax * 1.05 / ystep).ceil() * ystep;
        let px = |f: f64| x0 + (f / fmax) * (x1 - x0);
        let py = |a: f64| y1 - (a / ytop) * (y1 - y0);
        let mut items = vec![Item::Rect {
            x: 0.0,
            y: 0.0,
            w,
            h,
            fill: [255, 255, 255],
            alpha: 1.0,
        }];
        // Resonance window, clipped to the axes.
        if let Some((f0, wf)) = opts.resonance {
            let (a, b) = ((f0 - wf / 2.0).max(0.0), (f0 + wf / 2.0).min(fmax));
            if b > a {
                items.push(Item::Rect {
                    x: px(a),
                    y: y0,
                    w: px(b) - px(a),
                    h: y1 - y0,
                    fill: SHADE,
                    alpha: SHADE_ALPHA,
                });
            }
        }
        // Grid and ticks.
        let xstep = nice_step(fmax, 8.0);
        let nx = (fmax / xstep + 1e-9).floor() as usize;
        for i in 0..=nx {
            let f = i as f64 * xstep;
            let x = px(f);
            items.push(Item::Line {
                points: vec![(x, y0), (x, y1)],
                width: 1.0,
                color: GRID,
                dashed: false,
            });
            items.push(Item::Line {
                points: vec![(x, y1), (x, y1 + 5.0)],
                width: 1.0,
                color: INK,
                dashed: false,
            });
            items.push(Item::Text {
                x,
                y: y1 + 10.0 + 4.0 * small as f64,
                text: tick_label(f, xstep),
                scale: small,
                anchor: Anchor::Middle,
                vertical: false,
                color: INK,
            });
        }
        let ny = (ytop / ystep + 1e-9).round() as usize;
        for i in 0..=ny {
            let a = i as f64 * ystep;
            let y = py(a);
            items.push(Item::Line {
                points: vec![(x0, y), (x1, y)],
                width: 1.0,
                color: GRID,
                dashed: false,
            });
            items.push(Item::Line {
                points: vec![(x0 - 5.0, y), (x0, y)],
                width: 1.0,
                color: INK,
                dashed: false,
            });
            items.push(Item::Text {
                x: x0 - 8.0,
                y,
                text: tick_label(a, ystep),
                scale: small,
                anchor: Anchor::End,
                vertical: false,
                color: INK,
            });
        }
        if let Some((f0, _)) = opts.resonance
            && f0 <= fmax
        {
            items.push(Item::Line {
                points: vec![(px(f0), y0), (px(f0), y1)],
                width: 1.5,
                color: MARKER,
                dashed: true,
            });
        }
        // Curves.
        for (i, sr) in series.iter().enumerate() {
            let points: Vec<(f64, f64)> = sr
                .frequencies
                .iter()
                .zip(sr.amplitude)
                .filter(|(f, _)| **f >= 0.0 && **f <= fmax)
                .map(|(f, a)| (px(*f), py(a.clamp(0.0, ytop))))
                .collect();
            items.push(Item::Line {
                points,
                width: 2.0,
                color: PALETTE[i],
                dashed: false,
            });
        }
        // Axes box.
        items.push(Item::Line {
            points: vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)],
            width: 1.0,
            color: INK,
            dashed: false,
        });
        // Labels and title.
        items.push(Item::Text {
            x: (x0 + x1) / 2.0,
            y: h - 10.0 - glyph / 2.0,
            text: "Frequency (Hz)".into(),
            scale: s,
            anchor: Anchor::Middle,
            vertical: false,
            color: INK,
        });
        items.push(Item::Text {
            x: 10.0 + glyph / 2.0,
            y: (y0 + y1) / 2.0,
            text: "Amplitude (unit energy)".into(),
            scale: s,
            anchor: Anchor::Middle,
            vertical: true,
            color: INK,
        });
        let title = printable(&opts.title, 120);
        if !title.is_empty() {
            items.push(Item::Text {
                x: w / 2.0,
                y: 12.0 + glyph / 2.0,
                text: title,
                scale: s,
                anchor: Anchor::Middle,
                vertical: false,
                color: INK,
            });
        }
        // Legend, top right inside the axes.
        let mut entries: Vec<(String, [u8; 3], bool)> = series
            .iter()
            .enumerate()
            .map(|(i, sr)| (printable(sr.label, 80), PALETTE[i], false))
            .collect();
        if let Some((f0, wf)) = opts.resonance {
            entries.push((format!("resonance {f0} +- {} Hz", wf / 2.0), SHADE, true));
        }
        let lg = 8.0 * small as f64;
        let row = lg + 8.0;
        let longest = entries.iter().map(|e| e.0.len()).max().unwrap_or(0) as f64;
        let bw = (28.0 + longest * lg + 12.0).min(x1 - x0 - 20.0);
        let bh = entries.len() as f64 * row + 8.0;
        let (bx, by) = (x1 - bw - 10.0, y0 + 10.0);
        items.push(Item::Rect {
            x: bx,
            y: by,
            w: bw,
            h: bh,
            fill: [255, 255, 255],
            alpha: 0.9,
        });
        items.push(Item::Line {
            points: vec![
                (bx, by),
                (bx + bw, by),
                (bx + bw, by + bh),
                (bx, by + bh),
                (bx, by),
            ],
            width: 1.0,
            color: [160, 160, 160],
            dashed: false,
        });
        for (i, (label, color, is_shade)) in entries.into_iter().enumerate() {
            let cy = by + 4.0 + row * (i as f64 + 0.5);
            if is_shade {
                items.push(Item::Rect {
                    x: bx + 6.0,
                    y: cy - lg / 2.0,
                    w: 18.0,
                    h: lg,
                    fill: color,
                    alpha: SHADE_ALPHA,
                });
            } else {
                items.push(Item::Line {
                    points: vec![(bx + 6.0, cy), (bx + 24.0, cy)],
                    width: 2.5,
                    color,
                    dashed: false,
                });
            }
            items.push(Item::Text {
                x: bx + 30.0,
                y: cy,
                text: label,
                scale: small,
                anchor: Anchor::Start,
                vertical: false,
                color: INK,
            });
        }
        Ok(Plot {
            width: opts.width,
            height: opts.height,
            items,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let f: Vec<f64> = (1..=120).map(|k| k as f64 / 30.0).collect();
        let a: Vec<f64> = f
            .iter()
            .map(|x| (-(x - 1.5f64).powi(2) / 0.05).exp() + 0.1)
            .collect();
        let b: Vec<f64> = f
            .iter()
            .map(|x| (-(x - 1.0f64).powi(2) / 0.1).exp() * 0.7 + 0.05)
            .collect();
        (f, a, b)
    }

    #[test]
    fn svg_and_png_have_axes_legend_and_shading() {
        let (f, a, b) = demo();
        let series = [
            Series {
                label: "nonparetic <0%>",
                frequencies: &f,
                amplitude: &a,
            },
            Series {
                label: "paretic",
                frequencies: &f,
                amplitude: &b,
            },
        ];
        let opts = PlotOptions {
            title: "Ball-in-bowl 1.5 Hz".into(),
            resonance: Some((1.5, 0.6)),
            ..PlotOptions::default()
        };
        let p = Plot::new(&series, &opts).unwrap();
        let svg = p.svg();
        assert!(svg.starts_with("<svg"));
        assert!(svg.contains("Frequency (Hz)"));
        assert!(svg.contains("nonparetic &lt;0%&gt;"));
        assert!(svg.contains("resonance 1.5 +- 0.3 Hz"));
        assert!(svg.contains("stroke-dasharray"));
        assert!(svg.matches("<polyline").count() > 20);
        let png = p.png().unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        if let Ok(dir) = std::env::var("DYAD_PLOT_OUT") {
            std::fs::write(format!("{dir}/spectrum.png"), &png).unwrap();
            std::fs::write(format!("{dir}/spectrum.svg"), &svg).unwrap();
        }
    }

    #[test]
    fn refuses_what_it_cannot_draw() {
        let (f, a, _) = demo();
        let ok = [Series {
            label: "a",
            frequencies: &f,
            amplitude: &a,
        }];
        let small = PlotOptions {
            width: 100,
            ..PlotOptions::default()
        };
        assert!(
            Plot::new(&ok, &small)
                .unwrap_err()
                .to_string()
                .starts_with("width = 100")
        );
        let bad = [Series {
            label: "a",
            frequencies: &f,
            amplitude: &a[..3],
        }];
        assert!(Plot::new(&bad, &PlotOptions::default()).is_err());
        let mut nan = a.clone();
        nan[4] = f64::NAN;
        let bad = [Series {
            label: "a",
            frequencies: &f,
            amplitude: &nan,
        }];
        let e = Plot::new(&bad, &PlotOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("spectra[0].amplitude[4] = NaN"), "{e}");
    }

    #[test]
    fn ticks_are_nice() {
        assert_eq!(nice_step(4.0, 8.0), 0.5);
        assert_eq!(nice_step(1.05, 5.0), 0.5);
        assert_eq!(tick_label(1.5, 0.5), "1.5");
        assert_eq!(tick_label(2.0, 0.5), "2.0");
        assert_eq!(tick_label(0.4, 0.2), "0.4");
        assert_eq!(tick_label(3.0, 1.0), "3");
    }
}
