//! Hand-written SVG plots of the sip-and-puff study: each user's symbols, CNN and DTW
//! accuracy per user, and a stretch of the streaming classifier at work.

use std::fmt::Write;

use super::study::{StudyResult, UserTrace};
use super::{CLASSES, COMMANDS, SAMPLE_RATE_HZ};

const COLOURS: [&str; 5] = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#7f7f7f"];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn header(w: f64, h: f64) -> String {
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="11">
<rect width="{w}" height="{h}" fill="white"/>
"#
    )
}

/// A polyline of `y` in the box (x0, y0, w, h) with the value range (lo, hi).
fn polyline(y: &[f32], bx: (f64, f64, f64, f64), range: (f32, f32), colour: &str) -> String {
    let (x0, y0, w, h) = bx;
    let (lo, hi) = range;
    let span = (hi - lo).max(1e-6) as f64;
    let n = y.len().max(2) - 1;
    let mut pts = String::new();
    for (i, &v) in y.iter().enumerate() {
        let px = x0 + w * i as f64 / n as f64;
        let py = y0 + h * (1.0 - ((v - lo) as f64 / span).clamp(0.0, 1.0));
        let _ = write!(pts, "{px:.1},{py:.1} ");
    }
    format!(
        "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1\" points=\"{}\"/>\n",
        pts.trim_end()
    )
}

/// One raw demo of each user's 4 symbols (rows users, columns commands), in kPa.
pub fn symbols_svg(traces: &[UserTrace]) -> String {
    let (pw, ph, left, top) = (170.0, 70.0, 70.0, 30.0);
    let w = left + pw * COMMANDS as f64 + 10.0;
    let h = top + ph * traces.len() as f64 + 30.0;
    let mut s = header(w, h);
    for (c, name) in CLASSES.iter().take(COMMANDS).enumerate() {
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="18" text-anchor="middle" font-weight="bold">{name}</text>"#,
            left + pw * (c as f64 + 0.5)
        );
    }
    for (r, t) in traces.iter().enumerate() {
        let y0 = top + ph * r as f64;
        let peak = t
            .demos
            .iter()
            .flatten()
            .map(|v| v.abs())
            .fold(0.1f32, f32::max);
        let _ = writeln!(
            s,
            r##"<text x="5" y="{:.1}">{}</text><text x="5" y="{:.1}" fill="#666">+-{peak:.1} kPa</text>"##,
            y0 + ph / 2.0,
            esc(&t.user.code),
            y0 + ph / 2.0 + 13.0
        );
        for (c, d) in t.demos.iter().enumerate() {
            let bx = (left + pw * c as f64 + 4.0, y0 + 4.0, pw - 8.0, ph - 8.0);
            let _ = writeln!(
                s,
                r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="#ccc"/>"##,
                bx.0, bx.1, bx.2, bx.3
            );
            let _ = writeln!(
                s,
                r##"<line x1="{:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#eee"/>"##,
                bx.0,
                bx.0 + bx.2,
                bx.1 + bx.3 / 2.0,
                bx.1 + bx.3 / 2.0
            );
            s += &polyline(d, bx, (-peak, peak), COLOURS[c]);
            let _ = writeln!(
                s,
                r##"<text x="{:.1}" y="{:.1}" fill="#444">{}</text>"##,
                bx.0 + 3.0,
                bx.1 + 11.0,
                esc(&t.user.symbols[c].code())
            );
        }
    }
    let _ = writeln!(
        s,
        r##"<text x="{left}" y="{:.1}" fill="#444">2 s windows at 100 Hz; puffs up, sips down; code: P/S puff/sip, upper case long</text>"##,
        h - 10.0
    );
    s + "</svg>\n"
}

/// CNN and DTW held-out accuracy per user, with the 90 % target.
pub fn accuracy_svg(r: &StudyResult) -> String {
    let (left, top, ph, gw) = (50.0, 30.0, 200.0, 90.0);
    let w = left + gw * r.users.len() as f64 + 120.0;
    let h = top + ph + 40.0;
    let mut s = header(w, h);
    let y = |a: f64| top + ph * (1.0 - a);
    for k in 0..=5 {
        let a = k as f64 * 0.2;
        let _ = writeln!(
            s,
            r##"<line x1="{left}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#eee"/><text x="{:.1}" y="{:.1}" text-anchor="end">{:.0}%</text>"##,
            w - 120.0,
            y(a),
            y(a),
            left - 4.0,
            y(a) + 4.0,
            a * 100.0
        );
    }
    let _ = writeln!(
        s,
        r##"<line x1="{left}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#000" stroke-dasharray="4 3"/>"##,
        w - 120.0,
        y(0.9),
        y(0.9)
    );
    for (i, u) in r.users.iter().enumerate() {
        let gx = left + gw * i as f64 + 10.0;
        for (k, (a, col)) in [(u.cnn_accuracy, COLOURS[0]), (u.dtw_accuracy, COLOURS[1])]
            .iter()
            .enumerate()
        {
            let bx = gx + 35.0 * k as f64;
            let _ = writeln!(
                s,
                r#"<rect x="{bx:.1}" y="{:.1}" width="30" height="{:.1}" fill="{col}"/><text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="9">{:.1}</text>"#,
                y(*a),
                ph * a,
                bx + 15.0,
                y(*a) - 3.0,
                a * 100.0
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            gx + 32.0,
            top + ph + 15.0,
            esc(&u.user)
        );
    }
    let lx = w - 110.0;
    let _ = writeln!(
        s,
        r##"<rect x="{lx}" y="{top}" width="12" height="12" fill="{}"/><text x="{:.1}" y="{:.1}">1D CNN</text>
<rect x="{lx}" y="{:.1}" width="12" height="12" fill="{}"/><text x="{:.1}" y="{:.1}">DTW 1-NN</text>
<text x="{lx}" y="{:.1}">- - 90 % target</text>
<text x="{left}" y="18" font-weight="bold">Held-out command accuracy, 5 demos per symbol</text>"##,
        COLOURS[0],
        lx + 16.0,
        top + 10.0,
        top + 20.0,
        COLOURS[1],
        lx + 16.0,
        top + 30.0,
        top + 52.0
    );
    s + "</svg>\n"
}

/// The first `seconds` of a user's continuous recording: the signal with the true commands
/// shaded and the emitted commands marked, and the classifier's probabilities below.
pub fn stream_svg(t: &UserTrace, seconds: f32) -> String {
    let n = ((seconds * SAMPLE_RATE_HZ) as usize).min(t.signal.len());
    let (left, top, pw, ph1, ph2) = (50.0, 25.0, 900.0, 140.0, 110.0);
    let w = left + pw + 20.0;
    let h = top + ph1 + 20.0 + ph2 + 45.0;
    let mut s = header(w, h);
    let px = |i: usize| left + pw * i as f64 / n.max(1) as f64;
    let sig = &t.signal[..n];
    let peak = sig.iter().map(|v| v.abs()).fold(0.1f32, f32::max);
    for c in &t.truth {
        if c.start >= n {
            continue;
        }
        let _ = writeln!(
            s,
            r#"<rect x="{:.1}" y="{top}" width="{:.1}" height="{ph1}" fill="{}" fill-opacity="0.15"/><text x="{:.1}" y="{:.1}" fill="{}">{}</text>"#,
            px(c.start),
            px(c.end.min(n)) - px(c.start),
            COLOURS[c.label],
            px(c.start),
            top + 11.0,
            COLOURS[c.label],
            CLASSES[c.label]
        );
    }
    s += &polyline(sig, (left, top, pw, ph1), (-peak, peak), "#000");
    for d in t.detections.iter().filter(|d| d.sample < n) {
        let _ = writeln!(
            s,
            r#"<line x1="{:.1}" x2="{:.1}" y1="{top}" y2="{:.1}" stroke="{}" stroke-width="2"/><text x="{:.1}" y="{:.1}" fill="{}" font-weight="bold">{}</text>"#,
            px(d.sample),
            px(d.sample),
            top + ph1,
            COLOURS[d.label],
            px(d.sample) + 2.0,
            top + ph1 - 4.0,
            COLOURS[d.label],
            CLASSES[d.label]
        );
    }
    let y2 = top + ph1 + 20.0;
    let frames: Vec<&(usize, [f32; 5])> = t.frames.iter().filter(|f| f.0 < n).collect();
    if let (Some(first), Some(last)) = (frames.first(), frames.last()) {
        let bx = (px(first.0), y2, (px(last.0) - px(first.0)).max(1.0), ph2);
        for (c, colour) in COLOURS.iter().enumerate() {
            let p: Vec<f32> = frames.iter().map(|f| f.1[c]).collect();
            s += &polyline(&p, bx, (0.0, 1.0), colour);
        }
    }
    let _ = writeln!(
        s,
        r##"<rect x="{left}" y="{y2}" width="{pw}" height="{ph2}" fill="none" stroke="#ccc"/>
<text x="5" y="{:.1}">kPa</text><text x="5" y="{:.1}">p</text>
<text x="{left}" y="16" font-weight="bold">{}: streaming recognition (shaded: true commands; lines: emitted commands at the deciding window's end)</text>"##,
        top + ph1 / 2.0,
        y2 + ph2 / 2.0,
        esc(&t.user.code)
    );
    for k in 0..=(seconds as usize / 5) {
        let i = k * 5 * SAMPLE_RATE_HZ as usize;
        if i > n {
            break;
        }
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{} s</text>"#,
            px(i),
            y2 + ph2 + 14.0,
            k * 5
        );
    }
    let mut lx = left;
    for (c, name) in CLASSES.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<rect x="{lx:.1}" y="{:.1}" width="10" height="10" fill="{}"/><text x="{:.1}" y="{:.1}">p({name})</text>"#,
            y2 + ph2 + 22.0,
            COLOURS[c],
            lx + 13.0,
            y2 + ph2 + 31.0
        );
        lx += 90.0;
    }
    s + "</svg>\n"
}
