//! The segmentation plot: every channel in its own lane (scaled to the lane), the phases
//! shaded behind, as a standalone SVG written by hand (no plotting dependency).

use std::fmt::Write as _;

use crate::ncd::Series;

/// Phase colours (Okabe-Ito, colour-blind safe), cycled past eight modes.
const COLOURS: [&str; 8] = [
    "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7", "#999999",
];

/// Most points drawn per channel (longer series are decimated by min/max per bucket, so
/// peaks survive).
const MAX_POINTS: usize = 2000;

/// An SVG of `series` with `modes` (one per sample) shaded; `marks` are optional sample
/// indices drawn as dark ticks at the top (for example ground-truth heel strikes).
pub fn segmentation_svg(series: &Series, modes: &[usize], marks: &[usize], title: &str) -> String {
    let n = series.len().max(1);
    let lanes = series.channels.len().max(1);
    let (w, lane_h, left, top) = (1200.0, 60.0, 130.0, 40.0);
    let plot_w = w - left - 20.0;
    let h = top + lane_h * lanes as f64 + 40.0;
    let x_of = |i: usize| left + plot_w * i as f64 / n as f64;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="11">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{left}" y="20" font-size="14">{}</text>"#,
        escape(title)
    );
    // Phase bands: one rectangle per run of equal mode.
    let mut i = 0;
    while i < modes.len() {
        let mut j = i;
        while j < modes.len() && modes[j] == modes[i] {
            j += 1;
        }
        let (x0, x1) = (x_of(i), x_of(j));
        let _ = writeln!(
            s,
            r#"<rect x="{x0:.2}" y="{top}" width="{:.2}" height="{:.1}" fill="{}" fill-opacity="0.35"/>"#,
            (x1 - x0).max(0.1),
            lane_h * lanes as f64,
            COLOURS[modes[i] % COLOURS.len()]
        );
        i = j;
    }
    for &m in marks {
        let x = x_of(m);
        let _ = writeln!(
            s,
            r#"<line x1="{x:.2}" y1="{}" x2="{x:.2}" y2="{top}" stroke="black" stroke-width="1.5"/>"#,
            top - 8.0
        );
    }
    let bucket = n.div_ceil(MAX_POINTS).max(1);
    for (k, (name, ch)) in series.names.iter().zip(&series.channels).enumerate() {
        let y0 = top + lane_h * k as f64;
        let (lo, hi) = ch
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let span = if hi > lo { hi - lo } else { 1.0 };
        let y_of = |v: f64| y0 + lane_h - 4.0 - (lane_h - 8.0) * (v - lo) / span;
        let mut path = String::new();
        for (b, chunk) in ch.chunks(bucket).enumerate() {
            let (mn, mx) = chunk
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, c), &v| {
                    (a.min(v), c.max(v))
                });
            let x = x_of(b * bucket);
            let cmd = if b == 0 { 'M' } else { 'L' };
            let _ = write!(path, "{cmd}{x:.1},{:.1}L{x:.1},{:.1}", y_of(mn), y_of(mx));
        }
        let _ = writeln!(
            s,
            r##"<path d="{path}" fill="none" stroke="#222" stroke-width="0.8"/>"##
        );
        let _ = writeln!(
            s,
            r#"<text x="4" y="{:.1}">{}</text>"#,
            y0 + lane_h / 2.0 + 4.0,
            escape(name)
        );
        let _ = writeln!(
            s,
            r##"<line x1="{left}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#ccc"/>"##,
            y0 + lane_h,
            left + plot_w,
            y0 + lane_h
        );
    }
    let secs = series.len() as f64 / series.rate_hz;
    let _ = writeln!(s, r#"<text x="{left}" y="{:.1}">0 s</text>"#, h - 15.0);
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{secs:.2} s</text>"#,
        left + plot_w,
        h - 15.0
    );
    s.push_str("</svg>\n");
    s
}

fn escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_band_per_run_and_a_path_per_channel() {
        let s = Series {
            rate_hz: 10.0,
            names: vec!["a".into(), "b<".into()],
            channels: vec![vec![0.0, 1.0, 2.0, 3.0], vec![1.0; 4]],
        };
        let svg = segmentation_svg(&s, &[0, 0, 1, 1], &[2], "t");
        assert_eq!(svg.matches("fill-opacity").count(), 2);
        assert_eq!(svg.matches("<path").count(), 2);
        assert!(svg.contains("b&lt;"));
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
    }
}
