//! Small SVG plots: a density image with trajectories drawn over it, and bar/point charts for
//! the studies. Plain SVG text, no dependencies.

use std::fmt::Write as _;

use crate::density::Image;

/// One polyline in data coordinates.
#[derive(Debug, Clone)]
pub struct Line {
    pub points: Vec<[f64; 2]>,
    pub color: &'static str,
    pub width: f64,
}

/// A density image over `[x0, x1] x [y0, y1]` (blue low, yellow high; negative values white)
/// with lines, circles (`(x, y, r, colour)`) and a title, `size` pixels square.
pub fn density_svg(
    image: &Image,
    extent: [f64; 4],
    lines: &[Line],
    circles: &[(f64, f64, f64, &'static str)],
    title: &str,
    labels: (&str, &str),
) -> String {
    let size = 480.0;
    let pad = 50.0;
    let [x0, x1, y0, y1] = extent;
    let sx = |x: f64| pad + (x - x0) / (x1 - x0) * size;
    let sy = |y: f64| pad + size - (y - y0) / (y1 - y0) * size;
    let max = image
        .values
        .iter()
        .cloned()
        .fold(0.0f64, f64::max)
        .max(1e-300);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#,
        w = size + 2.0 * pad,
        h = size + 2.0 * pad
    );
    let (cw, ch) = (size / image.width as f64, size / image.height as f64);
    for r in 0..image.height {
        for c in 0..image.width {
            let v = (image.values[r * image.width + c] / max).clamp(0.0, 1.0);
            // A two-stop ramp from dark blue to yellow.
            let (rr, gg, bb) = (
                (30.0 + 225.0 * v) as u8,
                (30.0 + 200.0 * v) as u8,
                (120.0 * (1.0 - v)) as u8,
            );
            let _ = write!(
                s,
                r#"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="rgb({rr},{gg},{bb})"/>"#,
                pad + c as f64 * cw,
                pad + size - (r + 1) as f64 * ch,
                cw + 0.3,
                ch + 0.3
            );
        }
    }
    for &(x, y, r, color) in circles {
        let _ = write!(
            s,
            r#"<ellipse cx="{:.2}" cy="{:.2}" rx="{:.2}" ry="{:.2}" fill="none" stroke="{color}" stroke-width="2"/>"#,
            sx(x),
            sy(y),
            r / (x1 - x0) * size,
            r / (y1 - y0) * size
        );
    }
    for l in lines {
        // Break the line where it jumps (an angle wrapping), so no stroke crosses the plot.
        let mut seg = String::new();
        let mut prev: Option<[f64; 2]> = None;
        let flush = |seg: &mut String, s: &mut String| {
            if !seg.is_empty() {
                let _ = write!(
                    s,
                    r#"<polyline fill="none" stroke="{}" stroke-width="{}" points="{}"/>"#,
                    l.color, l.width, seg
                );
                seg.clear();
            }
        };
        for p in &l.points {
            let jump = prev.is_some_and(|q: [f64; 2]| {
                (p[0] - q[0]).abs() > 0.5 * (x1 - x0) || (p[1] - q[1]).abs() > 0.5 * (y1 - y0)
            });
            if jump {
                flush(&mut seg, &mut s);
            }
            let _ = write!(seg, "{:.1},{:.1} ", sx(p[0]), sy(p[1]));
            prev = Some(*p);
        }
        flush(&mut seg, &mut s);
    }
    let _ = write!(
        s,
        r#"<rect x="{pad}" y="{pad}" width="{size}" height="{size}" fill="none" stroke="black"/>"#
    );
    let _ = write!(
        s,
        r#"<text x="{pad}" y="30" font-size="14">{}</text>"#,
        escape(title)
    );
    let _ = write!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        pad + size / 2.0,
        size + pad + 35.0,
        escape(labels.0)
    );
    let _ = write!(
        s,
        r#"<text x="15" y="{}" transform="rotate(-90 15 {})" text-anchor="middle">{}</text>"#,
        pad + size / 2.0,
        pad + size / 2.0,
        escape(labels.1)
    );
    for (v, x) in [(x0, sx(x0)), (x1, sx(x1))] {
        let _ = write!(
            s,
            r#"<text x="{x:.1}" y="{}" text-anchor="middle">{v:.2}</text>"#,
            size + pad + 16.0
        );
    }
    for (v, y) in [(y0, sy(y0)), (y1, sy(y1))] {
        let _ = write!(
            s,
            r#"<text x="{}" y="{y:.1}" text-anchor="end">{v:.2}</text>"#,
            pad - 4.0
        );
    }
    s.push_str("</svg>\n");
    s
}

/// Groups of values drawn as points with their mean as a bar: one column per group.
pub fn groups_svg(title: &str, ylabel: &str, groups: &[(&str, Vec<f64>)]) -> String {
    let (w, h, pad) = (120.0 * groups.len() as f64 + 80.0, 360.0, 50.0);
    let ymax = groups
        .iter()
        .flat_map(|g| g.1.iter().cloned())
        .fold(0.0f64, f64::max)
        .max(1e-9)
        * 1.1;
    let sy = |v: f64| h - pad - v / ymax * (h - 2.0 * pad);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = write!(
        s,
        r#"<text x="{pad}" y="25" font-size="14">{}</text>"#,
        escape(title)
    );
    let _ = write!(
        s,
        r#"<line x1="{pad}" y1="{}" x2="{}" y2="{}" stroke="black"/><line x1="{pad}" y1="{pad}" x2="{pad}" y2="{}" stroke="black"/>"#,
        h - pad,
        w - 20.0,
        h - pad,
        h - pad
    );
    let _ = write!(
        s,
        r#"<text x="{}" y="{}" text-anchor="end">{ymax:.2}</text>"#,
        pad - 4.0,
        pad + 4.0
    );
    let _ = write!(
        s,
        r#"<text x="{}" y="{}" text-anchor="end">0</text>"#,
        pad - 4.0,
        h - pad
    );
    let _ = write!(
        s,
        r#"<text x="14" y="{}" transform="rotate(-90 14 {})" text-anchor="middle">{}</text>"#,
        h / 2.0,
        h / 2.0,
        escape(ylabel)
    );
    for (i, (name, vals)) in groups.iter().enumerate() {
        let cx = pad + 60.0 + 120.0 * i as f64;
        let mean = vals.iter().sum::<f64>() / vals.len().max(1) as f64;
        let _ = write!(
            s,
            r##"<rect x="{:.1}" y="{:.1}" width="60" height="{:.1}" fill="#9ecae1"/>"##,
            cx - 30.0,
            sy(mean),
            (h - pad) - sy(mean)
        );
        for (j, v) in vals.iter().enumerate() {
            let jitter = ((j * 37) % 21) as f64 - 10.0;
            let _ = write!(
                s,
                r##"<circle cx="{:.1}" cy="{:.1}" r="3" fill="#08519c"/>"##,
                cx + jitter,
                sy(*v)
            );
        }
        let _ = write!(
            s,
            r#"<text x="{cx:.1}" y="{}" text-anchor="middle">{}</text>"#,
            h - pad + 18.0,
            escape(name)
        );
        let _ = write!(
            s,
            r#"<text x="{cx:.1}" y="{}" text-anchor="middle">mean {mean:.2}</text>"#,
            h - pad + 34.0
        );
    }
    s.push_str("</svg>\n");
    s
}

fn escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}
