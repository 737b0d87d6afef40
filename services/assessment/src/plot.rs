//! Spectrum plots as SVG and PNG, without a plotting or font stack.
//!
//! A [`Plot`] is laid out once as a small display list (rectangles, polylines, text) and then
//! written either as SVG text or rasterized into an RGB buffer (anti-aliased lines by
//! distance-to-segment coverage, text from the public-domain 8x8 bitmap font of `font8x8`)
//! and encoded with the `png` crate. Axes, ticks, labels, the resonance window shaded with
//! its centre dashed, and a legend.

use std::fmt::Write as _;

use dyad_kit::Error;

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

    /// The plot as an SVG document.
    pub fn svg(&self) -> String {
        let mut o = String::new();
        let _ = write!(
            o,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans Mono, Menlo, Consolas, monospace">"#,
            w = self.width,
            h = self.height
        );
        o.push('\n');
        let hex = |c: [u8; 3]| format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2]);
        for it in &self.items {
            match it {
                Item::Rect {
                    x,
                    y,
                    w,
                    h,
                    fill,
                    alpha,
                } => {
                    let _ = writeln!(
                        o,
                        r#"<rect x="{x:.2}" y="{y:.2}" width="{w:.2}" height="{h:.2}" fill="{}" fill-opacity="{alpha}"/>"#,
                        hex(*fill)
                    );
                }
                Item::Line {
                    points,
                    width,
                    color,
                    dashed,
                } => {
                    if points.len() < 2 {
                        continue;
                    }
                    let pts: Vec<String> = points
                        .iter()
                        .map(|(x, y)| format!("{x:.2},{y:.2}"))
                        .collect();
                    let dash = if *dashed {
                        r#" stroke-dasharray="6,4""#
                    } else {
                        ""
                    };
                    let _ = writeln!(
                        o,
                        r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="{width}" stroke-linejoin="round"{dash}/>"#,
                        pts.join(" "),
                        hex(*color)
                    );
                }
                Item::Text {
                    x,
                    y,
                    text,
                    scale,
                    anchor,
                    vertical,
                    color,
                } => {
                    let a = match anchor {
                        Anchor::Start => "start",
                        Anchor::Middle => "middle",
                        Anchor::End => "end",
                    };
                    let rot = if *vertical {
                        format!(r#" transform="rotate(-90 {x:.2} {y:.2})""#)
                    } else {
                        String::new()
                    };
                    let _ = writeln!(
                        o,
                        r#"<text x="{x:.2}" y="{y:.2}" font-size="{}" text-anchor="{a}" dominant-baseline="central" fill="{}"{rot}>{}</text>"#,
                        10 * scale,
                        hex(*color),
                        xml_escape(text)
                    );
                }
            }
        }
        o.push_str("</svg>\n");
        o
    }

    /// The plot rasterized and encoded as PNG (8-bit RGB).
    pub fn png(&self) -> Result<Vec<u8>, Error> {
        let mut c = Canvas::new(self.width as usize, self.height as usize);
        for it in &self.items {
            match it {
                Item::Rect {
                    x,
                    y,
                    w,
                    h,
                    fill,
                    alpha,
                } => c.fill_rect(*x, *y, *w, *h, *fill, *alpha),
                Item::Line {
                    points,
                    width,
                    color,
                    dashed,
                } => c.polyline(points, *width, *color, *dashed),
                Item::Text {
                    x,
                    y,
                    text,
                    scale,
                    anchor,
                    vertical,
                    color,
                } => c.text(*x, *y, text, *scale as usize, *anchor, *vertical, *color),
            }
        }
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().map_err(Error::internal)?;
            wr.write_image_data(&c.rgb).map_err(Error::internal)?;
            wr.finish().map_err(Error::internal)?;
        }
        Ok(out)
    }
}

fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

/// An RGB raster with alpha blending.
struct Canvas {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Canvas {
        Canvas {
            w,
            h,
            rgb: vec![255; w * h * 3],
        }
    }

    fn blend(&mut self, x: usize, y: usize, c: [u8; 3], alpha: f64) {
        if x >= self.w || y >= self.h || alpha <= 0.0 {
            return;
        }
        let a = alpha.min(1.0);
        let i = (y * self.w + x) * 3;
        for (px, ck) in self.rgb[i..i + 3].iter_mut().zip(c) {
            let old = *px as f64;
            *px = (old + (ck as f64 - old) * a).round() as u8;
        }
    }

    fn fill_rect(&mut self, x: f64, y: f64, w: f64, h: f64, c: [u8; 3], alpha: f64) {
        let (xa, xb) = (x.max(0.0), (x + w).min(self.w as f64));
        let (ya, yb) = (y.max(0.0), (y + h).min(self.h as f64));
        if xb <= xa || yb <= ya {
            return;
        }
        for py in ya.floor() as usize..yb.ceil() as usize {
            // Partial coverage of edge pixels keeps edges smooth.
            let cy = (yb.min(py as f64 + 1.0) - ya.max(py as f64)).clamp(0.0, 1.0);
            for px in xa.floor() as usize..xb.ceil() as usize {
                let cx = (xb.min(px as f64 + 1.0) - xa.max(px as f64)).clamp(0.0, 1.0);
                self.blend(px, py, c, alpha * cx * cy);
            }
        }
    }

    /// Draws a polyline with anti-aliased edges: each pixel's coverage is the largest over the
    /// segments (so joints are not darkened twice), then blended once.
    fn polyline(&mut self, points: &[(f64, f64)], width: f64, c: [u8; 3], dashed: bool) {
        if points.len() < 2 {
            return;
        }
        let mut segs: Vec<((f64, f64), (f64, f64))> = Vec::new();
        for p in points.windows(2) {
            let (a, b) = (p[0], p[1]);
            if dashed {
                let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
                let (on, off) = (6.0, 4.0);
                let mut t = 0.0;
                while t < len {
                    let e = (t + on).min(len);
                    let lerp = |s: f64| (a.0 + (b.0 - a.0) * s / len, a.1 + (b.1 - a.1) * s / len);
                    segs.push((lerp(t), lerp(e)));
                    t += on + off;
                }
            } else {
                segs.push((a, b));
            }
        }
        let hw = width / 2.0;
        let (mut xa, mut xb, mut ya, mut yb) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (a, b) in &segs {
            xa = xa.min(a.0.min(b.0));
            xb = xb.max(a.0.max(b.0));
            ya = ya.min(a.1.min(b.1));
            yb = yb.max(a.1.max(b.1));
        }
        let pad = hw + 1.0;
        let bx0 = (xa - pad).floor().max(0.0) as usize;
        let by0 = (ya - pad).floor().max(0.0) as usize;
        let bx1 = ((xb + pad).ceil().max(0.0) as usize).min(self.w);
        let by1 = ((yb + pad).ceil().max(0.0) as usize).min(self.h);
        if bx1 <= bx0 || by1 <= by0 {
            return;
        }
        let bw = bx1 - bx0;
        let mut cov = vec![0.0f32; bw * (by1 - by0)];
        for (a, b) in &segs {
            let sx0 = ((a.0.min(b.0) - pad).floor().max(bx0 as f64)) as usize;
            let sx1 = ((a.0.max(b.0) + pad).ceil() as usize).min(bx1);
            let sy0 = ((a.1.min(b.1) - pad).floor().max(by0 as f64)) as usize;
            let sy1 = ((a.1.max(b.1) + pad).ceil() as usize).min(by1);
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let l2 = dx * dx + dy * dy;
            for py in sy0..sy1 {
                for px in sx0..sx1 {
                    let (qx, qy) = (px as f64 + 0.5, py as f64 + 0.5);
                    let t = if l2 > 0.0 {
                        (((qx - a.0) * dx + (qy - a.1) * dy) / l2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let (ex, ey) = (a.0 + t * dx - qx, a.1 + t * dy - qy);
                    let d = (ex * ex + ey * ey).sqrt();
                    let v = (hw + 0.5 - d).clamp(0.0, 1.0) as f32;
                    let cell = &mut cov[(py - by0) * bw + (px - bx0)];
                    if v > *cell {
                        *cell = v;
                    }
                }
            }
        }
        for py in by0..by1 {
            for px in bx0..bx1 {
                let v = cov[(py - by0) * bw + (px - bx0)];
                if v > 0.0 {
                    self.blend(px, py, c, v as f64);
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn text(
        &mut self,
        x: f64,
        y: f64,
        text: &str,
        scale: usize,
        anchor: Anchor,
        vertical: bool,
        c: [u8; 3],
    ) {
        let s = scale.max(1);
        let len = text.chars().count() * 8 * s;
        let offset = match anchor {
            Anchor::Start => 0.0,
            Anchor::Middle => len as f64 / 2.0,
            Anchor::End => len as f64,
        };
        let half = 4.0 * s as f64;
        for (ci, ch) in text.chars().enumerate() {
            let code = ch as usize;
            let glyph = if code < 128 {
                font8x8::legacy::BASIC_LEGACY[code]
            } else {
                font8x8::legacy::BASIC_LEGACY[b'?' as usize]
            };
            for (gy, bits) in glyph.iter().enumerate() {
                for gx in 0..8 {
                    if bits & (1 << gx) == 0 {
                        continue;
                    }
                    // Position along and across the text line, in pixels from its anchor.
                    let along = (ci * 8 + gx) as f64 * s as f64 - offset;
                    let across = gy as f64 * s as f64 - half;
                    for dy in 0..s {
                        for dx in 0..s {
                            let (px, py) = if vertical {
                                (x + across + dy as f64, y - along - dx as f64)
                            } else {
                                (x + along + dx as f64, y + across + dy as f64)
                            };
                            if px >= 0.0 && py >= 0.0 {
                                self.blend(px as usize, py as usize, c, 1.0);
                            }
                        }
                    }
                }
            }
        }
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
