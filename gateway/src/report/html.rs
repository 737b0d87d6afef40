//! The report as one self-contained HTML page: inline CSS and SVG plots, no script, no
//! external resource, so it opens from a file on any machine and prints as it shows.

use std::fmt::Write;

use super::model::{ConditionSummary, Report, Scope};
use super::spectrum::Spectrum;
use dyad_proto::common::v1::Task;
use dyad_proto::names::Named;

/// Upper edge of the plotted band in Hz (SPEC §3 analyses 0-4 Hz).
const PLOT_MAX_HZ: f64 = dyad_proto::study::MAX_RESONANCE_HZ;

/// Line colours, distinguishable in print and for common colour-vision deficiencies
/// (Okabe-Ito order).
const PALETTE: [&str; 8] = [
    "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442",
];
/// The resonance marker's colour.
const RESONANCE: &str = "#C00000";

/// Escapes text for HTML element content and attribute values.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

fn num(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "&ndash;".into(), |x| format!("{x:.digits$}"))
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "&ndash;".into(), |x| format!("{x:.1} %"))
}

const STYLE: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:24px;color:#222;max-width:1200px}\
h1{font-size:1.5em;margin-bottom:4px}h2{font-size:1.15em;border-bottom:1px solid #ccc;padding-bottom:3px;margin-top:28px}\
.sub{color:#555;margin-top:0}.cards{display:flex;flex-wrap:wrap;gap:10px;margin:14px 0}\
.card{border:1px solid #ccc;border-radius:6px;padding:8px 14px;min-width:110px}\
.card b{display:block;font-size:1.4em}.card span{color:#555;font-size:.85em}\
table{border-collapse:collapse;font-size:.85em;margin:6px 0}th,td{border:1px solid #ddd;padding:3px 7px;text-align:right}\
th{background:#f3f3f3}td.l,th.l{text-align:left}.ok{color:#08700f;font-weight:600}.bad{color:#b00020;font-weight:600}\
.plots{display:flex;flex-wrap:wrap;gap:18px}.plot{border:1px solid #eee;padding:6px}\
.legend{font-size:.8em;margin:4px 0 0 0;padding:0;list-style:none}.legend li{margin:1px 0}\
.sw{display:inline-block;width:14px;height:4px;margin-right:6px;vertical-align:middle}\
.note{color:#555;font-size:.85em}details{margin:8px 0}";

/// Renders the report.
pub fn render(r: &Report) -> String {
    let mut h = String::with_capacity(64 * 1024);
    let title = match r.scope {
        Scope::Session => format!(
            "Session report {}",
            r.sessions.first().map_or("", |s| s.session_id.as_str())
        ),
        Scope::Participant => format!("Participant report {}", r.participant.code),
    };
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width,initial-scale=1\">\
         <title>{t}</title><style>{STYLE}</style></head><body>\n<h1>{t}</h1>\n",
        t = esc(&title)
    );
    header(&mut h, r);
    inclusion(&mut h, r);
    percent_loss(&mut h, r);
    energy(&mut h, r);
    spectra(&mut h, r);
    median_frequency(&mut h, r);
    excluded(&mut h, r);
    trials(&mut h, r);
    if !r.notes.is_empty() {
        h.push_str("<h2>Notes</h2><ul class=\"note\">");
        for n in &r.notes {
            let _ = write!(h, "<li>{}</li>", esc(n));
        }
        h.push_str("</ul>");
    }
    let _ = writeln!(
        h,
        "<p class=\"note\">Built by {} from records; method {}, window w<sub>f</sub> = {} Hz. \
         Energies are fractions of a unit-energy spectrum (0-4 Hz).</p></body></html>",
        esc(&r.generated_by),
        esc(r.method),
        r.window_hz
    );
    h
}

fn header(h: &mut String, r: &Report) {
    let p = &r.participant;
    let fma = p
        .ue_fma_total
        .map_or_else(|| "not recorded".into(), |v| format!("{v} / 66"));
    let _ = write!(
        h,
        "<p class=\"sub\">Participant <b>{}</b> ({}), group {}, affected side {}, UE-FMA {}{}</p>",
        esc(&p.code),
        esc(&p.participant_id),
        esc(p.group),
        esc(p.affected_side),
        esc(&fma),
        p.assessed_on
            .as_deref()
            .map_or_else(String::new, |d| format!(" (assessed {})", esc(d))),
    );
    let c = &r.counts;
    h.push_str("<div class=\"cards\">");
    for (v, label) in [
        (c.trials, "trials stored"),
        (c.included, "included"),
        (c.excluded, "excluded"),
        (c.unscored, "not scored yet"),
        (r.sessions.len(), "sessions"),
    ] {
        let _ = write!(
            h,
            "<div class=\"card\"><b>{v}</b><span>{label}</span></div>"
        );
    }
    h.push_str("</div>");
    h.push_str("<table><tr><th class=\"l\">session</th><th class=\"l\">protocol</th><th class=\"l\">status</th><th class=\"l\">opened</th><th>trials</th></tr>");
    for s in &r.sessions {
        let _ = write!(
            h,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{}</td></tr>",
            esc(&s.session_id),
            esc(&s.protocol),
            esc(&s.status),
            esc(&s.created_at),
            s.trials
        );
    }
    h.push_str("</table>");
}

fn inclusion(h: &mut String, r: &Report) {
    if r.inclusion.is_empty() {
        return;
    }
    h.push_str("<h2>Inclusion check (nonparetic peak at resonance, appendix B.1)</h2><table><tr><th>resonance</th><th class=\"l\">arm checked</th><th>trials</th><th>peak</th><th>peak / mean A&sup2;</th><th class=\"l\">result</th></tr>");
    for i in &r.inclusion {
        let (peak, ratio, result) = match &i.check {
            Some(c) => (
                num(c.peak_frequency_hz, 3) + " Hz",
                num(c.peak_ratio, 2),
                if c.included {
                    "<span class=\"ok\">peak at resonance</span>".to_string()
                } else {
                    format!(
                        "<span class=\"bad\">{}</span>",
                        esc(c.reason.as_deref().unwrap_or("not included"))
                    )
                },
            ),
            None => (
                "&ndash;".into(),
                "&ndash;".into(),
                esc(i.note.as_deref().unwrap_or("")),
            ),
        };
        let _ = write!(
            h,
            "<tr><td>{} Hz</td><td class=\"l\">{}</td><td>{}</td><td>{peak}</td><td>{ratio}</td><td class=\"l\">{result}</td></tr>",
            i.resonance_hz,
            esc(i.reference_arm),
            i.trials
        );
    }
    h.push_str("</table>");
}

fn percent_loss(h: &mut String, r: &Report) {
    if r.percent_loss.is_empty() {
        return;
    }
    h.push_str(
        "<h2>Percent loss in function (paretic vs nonparetic, loading levels combined)</h2>",
    );
    let bars: Vec<(String, Option<f64>)> = r
        .percent_loss
        .iter()
        .map(|p| (format!("{} Hz", p.resonance_hz), p.percent_loss))
        .collect();
    h.push_str(&signed_bars(&bars, "% loss"));
    h.push_str("<table><tr><th>resonance</th><th>paretic trials</th><th>nonparetic trials</th><th>E@R paretic</th><th>E@R nonparetic</th><th>percent loss</th><th class=\"l\">note</th></tr>");
    for p in &r.percent_loss {
        let _ = write!(
            h,
            "<tr><td>{} Hz</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td><b>{}</b></td><td class=\"l\">{}</td></tr>",
            p.resonance_hz,
            p.paretic_trials,
            p.nonparetic_trials,
            num(p.energy_at_resonance_paretic, 3),
            num(p.energy_at_resonance_nonparetic, 3),
            pct(p.percent_loss),
            esc(p.note.as_deref().unwrap_or(""))
        );
    }
    h.push_str("</table><p class=\"note\">Positive: the paretic arm puts less of its energy at resonance.</p>");
}

fn is_ball(c: &ConditionSummary) -> bool {
    c.condition.task == Task::BallInBowl.name()
}

fn energy(h: &mut String, r: &Report) {
    let ball: Vec<&ConditionSummary> = r.conditions.iter().filter(|c| is_ball(c)).collect();
    if ball.is_empty() {
        return;
    }
    h.push_str("<h2>Energy@resonance by arm, loading and frequency (ball-in-bowl)</h2>");
    h.push_str(&energy_bars(&ball));
    h.push_str("<table><tr><th>resonance</th><th class=\"l\">arm, loading, conditions</th><th>trials</th><th>included</th><th>median E@R</th><th>mean E@R</th><th>E@R of aggregate spectrum</th></tr>");
    for c in ball {
        let _ = write!(
            h,
            "<tr><td>{} Hz</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            c.condition.resonance_hz.unwrap_or(0.0),
            esc(&c.condition.label()),
            c.trials,
            c.included,
            num(c.energy_at_resonance_median, 3),
            num(c.energy_at_resonance_mean, 3),
            num(c.energy_at_resonance_aggregate, 3)
        );
    }
    h.push_str("</table>");
}

fn spectra(h: &mut String, r: &Report) {
    // One panel per task and resonance, one line per remaining condition.
    let mut panels: Vec<(String, Option<f64>, Vec<&ConditionSummary>)> = Vec::new();
    for c in r.conditions.iter().filter(|c| c.spectrum.is_some()) {
        let key = (c.condition.task.to_string(), c.condition.resonance_hz);
        match panels
            .iter_mut()
            .find(|(t, f, _)| *t == key.0 && *f == key.1)
        {
            Some(p) => p.2.push(c),
            None => panels.push((key.0, key.1, vec![c])),
        }
    }
    if panels.is_empty() {
        return;
    }
    h.push_str("<h2>Aggregate spectra per condition</h2><p class=\"note\">Included trials of each condition combined by energy and renormalized; the red dashed line marks the resonance, the band its window.</p><div class=\"plots\">");
    for (task, f0, lines) in panels {
        let title = match f0 {
            Some(f) => format!("{task}, resonance {f} Hz"),
            None => task,
        };
        h.push_str("<div class=\"plot\">");
        h.push_str(&spectrum_plot(&title, f0, r.window_hz, &lines));
        h.push_str("<ul class=\"legend\">");
        for (i, c) in lines.iter().enumerate() {
            let _ = write!(
                h,
                "<li><span class=\"sw\" style=\"background:{}\"></span>{} (n = {})</li>",
                PALETTE[i % PALETTE.len()],
                esc(&c.condition.label()),
                c.spectrum_trials
            );
        }
        h.push_str("</ul></div>");
    }
    h.push_str("</div>");
}

fn median_frequency(h: &mut String, r: &Report) {
    if r.median_frequency.is_empty() {
        return;
    }
    h.push_str("<h2>Median frequency (nail-and-hammer)</h2><table><tr><th class=\"l\">arm</th><th class=\"l\">side</th><th>loading</th><th>trials</th><th>included</th><th>median of trial medians</th></tr>");
    for m in &r.median_frequency {
        let _ = write!(
            h,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{:.0} %</td><td>{}</td><td>{}</td><td><b>{}</b> Hz</td></tr>",
            esc(m.arm),
            esc(m.side),
            m.loading_fraction * 100.0,
            m.trials,
            m.values_hz.len(),
            num(m.median_hz, 2)
        );
    }
    h.push_str("</table>");
}

fn excluded(h: &mut String, r: &Report) {
    let _ = write!(h, "<h2>Excluded trials ({})</h2>", r.excluded.len());
    if r.excluded.is_empty() {
        h.push_str("<p>None: every stored trial is included.</p>");
        return;
    }
    h.push_str("<table><tr><th class=\"l\">trial</th><th>#</th><th class=\"l\">condition</th><th class=\"l\">reason</th></tr>");
    for e in &r.excluded {
        let _ = write!(
            h,
            "<tr><td class=\"l\">{}</td><td>{}</td><td class=\"l\">{} {}{}</td><td class=\"l\">{}</td></tr>",
            esc(&e.trial_id),
            e.ordinal,
            esc(e.condition.task),
            e.condition
                .resonance_hz
                .map_or_else(String::new, |f| format!("{f} Hz, ")),
            esc(&e.condition.label()),
            esc(&e.reason)
        );
    }
    h.push_str("</table>");
}

fn trials(h: &mut String, r: &Report) {
    let _ = write!(
        h,
        "<h2>Trials</h2><details open><summary>{} trials in stored order</summary><table><tr>{}<th>#</th><th class=\"l\">task</th><th>resonance</th><th class=\"l\">arm</th><th class=\"l\">side</th><th>loading</th><th class=\"l\">haptics</th><th class=\"l\">ball</th><th class=\"l\">status</th><th>task score</th><th>valid s</th><th>E@R</th><th>median f</th><th class=\"l\">included</th></tr>",
        r.trials.len(),
        if r.sessions.len() > 1 {
            "<th class=\"l\">session</th>"
        } else {
            ""
        }
    );
    for t in &r.trials {
        let c = &t.condition;
        let _ = write!(
            h,
            "<tr>{}<td>{}</td><td class=\"l\">{}</td><td>{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{:.0} %</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td></tr>",
            if r.sessions.len() > 1 {
                format!("<td class=\"l\">{}</td>", esc(&t.session_id))
            } else {
                String::new()
            },
            t.ordinal,
            esc(c.task),
            c.resonance_hz
                .map_or_else(|| "&ndash;".into(), |f| format!("{f} Hz")),
            esc(c.arm),
            esc(c.side),
            c.loading_fraction * 100.0,
            if c.haptics { "on" } else { "off" },
            esc(c.ball),
            esc(&t.status),
            t.task_score,
            num(t.valid_seconds, 1),
            num(t.energy_at_resonance, 3),
            num(t.median_frequency_hz, 2),
            if t.included {
                "<span class=\"ok\">yes</span>".to_string()
            } else {
                format!(
                    "<span class=\"bad\">no</span>: {}",
                    esc(t.exclusion.as_deref().unwrap_or(""))
                )
            }
        );
    }
    h.push_str("</table></details>");
}

// ---- SVG ----

const W: f64 = 380.0;
const H: f64 = 220.0;
const ML: f64 = 44.0;
const MR: f64 = 10.0;
const MT: f64 = 22.0;
const MB: f64 = 34.0;

/// A "nice" axis maximum at or above `v` (1, 2 or 5 times a power of ten).
fn nice_max(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|m| *m >= v * (1.0 - 1e-12))
        .unwrap_or(10.0 * p)
}

fn spectrum_plot(title: &str, f0: Option<f64>, w: f64, lines: &[&ConditionSummary]) -> String {
    let ymax = nice_max(
        lines
            .iter()
            .filter_map(|c| c.spectrum.as_ref())
            .flat_map(|s| {
                s.frequencies
                    .iter()
                    .zip(&s.amplitude)
                    .filter(|(f, _)| **f <= PLOT_MAX_HZ)
                    .map(|(_, a)| *a)
            })
            .fold(0.0, f64::max),
    );
    let x = |f: f64| ML + f / PLOT_MAX_HZ * (W - ML - MR);
    let y = |a: f64| MT + (1.0 - a / ymax) * (H - MT - MB);
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" viewBox=\"0 0 {W} {H}\" role=\"img\" aria-label=\"{t}\" font-size=\"11\" font-family=\"sans-serif\">\
         <text x=\"{}\" y=\"14\" text-anchor=\"middle\" font-weight=\"600\">{t}</text>",
        W / 2.0,
        t = esc(title)
    );
    if let Some(f0) = f0 {
        let _ = write!(
            s,
            "<rect x=\"{:.1}\" y=\"{MT}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{RESONANCE}\" fill-opacity=\"0.08\"/>\
             <line x1=\"{x0:.1}\" x2=\"{x0:.1}\" y1=\"{MT}\" y2=\"{:.1}\" stroke=\"{RESONANCE}\" stroke-dasharray=\"4 3\"/>",
            x((f0 - w / 2.0).max(0.0)),
            x((f0 + w / 2.0).min(PLOT_MAX_HZ)) - x((f0 - w / 2.0).max(0.0)),
            H - MT - MB,
            H - MB,
            x0 = x(f0)
        );
    }
    axes(&mut s, ymax, "frequency (Hz)", "amplitude");
    for f in 0..=4 {
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{f}</text>",
            x(f64::from(f)),
            H - MB + 13.0
        );
    }
    for (i, c) in lines.iter().enumerate() {
        let Some(sp) = &c.spectrum else { continue };
        let _ = write!(
            s,
            "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"1.6\" points=\"{}\"/>",
            PALETTE[i % PALETTE.len()],
            points(sp, &x, &y)
        );
    }
    s.push_str("</svg>");
    s
}

fn points(sp: &Spectrum, x: &dyn Fn(f64) -> f64, y: &dyn Fn(f64) -> f64) -> String {
    let mut p = String::new();
    for (f, a) in sp
        .frequencies
        .iter()
        .zip(&sp.amplitude)
        .filter(|(f, _)| **f <= PLOT_MAX_HZ)
    {
        let _ = write!(p, "{:.1},{:.1} ", x(*f), y(*a));
    }
    p
}

/// The frame, y ticks at 0, half and the maximum, and the axis labels.
fn axes(s: &mut String, ymax: f64, xlabel: &str, ylabel: &str) {
    let _ = write!(
        s,
        "<line x1=\"{ML}\" x2=\"{ML}\" y1=\"{MT}\" y2=\"{b}\" stroke=\"#444\"/>\
         <line x1=\"{ML}\" x2=\"{r}\" y1=\"{b}\" y2=\"{b}\" stroke=\"#444\"/>\
         <text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\
         <text x=\"12\" y=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 12 {})\">{}</text>",
        (ML + W - MR) / 2.0,
        H - 4.0,
        esc(xlabel),
        (MT + H - MB) / 2.0,
        (MT + H - MB) / 2.0,
        esc(ylabel),
        b = H - MB,
        r = W - MR,
    );
    for frac in [0.0, 0.5, 1.0] {
        let yy = MT + (1.0 - frac) * (H - MT - MB);
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            ML - 4.0,
            yy + 4.0,
            trim(frac * ymax)
        );
    }
}

fn trim(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() { "0".into() } else { s.into() }
}

/// Grouped bars of median energy@resonance: one group per resonance, one bar per arm and
/// loading (and other conditions), coloured as in the legend.
fn energy_bars(ball: &[&ConditionSummary]) -> String {
    let mut freqs: Vec<f64> = ball
        .iter()
        .filter_map(|c| c.condition.resonance_hz)
        .collect();
    freqs.sort_by(f64::total_cmp);
    freqs.dedup();
    let mut labels: Vec<String> = ball.iter().map(|c| c.condition.label()).collect();
    labels.sort();
    labels.dedup();
    let width = (W * 1.6).max(ML + MR + (freqs.len() * (labels.len() + 1) * 14) as f64);
    let ymax = nice_max(
        ball.iter()
            .filter_map(|c| c.energy_at_resonance_median)
            .fold(0.0, f64::max),
    );
    let plot_w = width - ML - MR;
    let group_w = plot_w / freqs.len().max(1) as f64;
    let bar_w = (group_w * 0.8 / labels.len().max(1) as f64).min(40.0);
    let y = |a: f64| MT + (1.0 - a / ymax) * (H - MT - MB);
    let mut s = String::new();
    let _ = write!(
        s,
        "<div class=\"plot\"><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width:.0}\" height=\"{H}\" viewBox=\"0 0 {width:.0} {H}\" role=\"img\" aria-label=\"median energy at resonance\" font-size=\"11\" font-family=\"sans-serif\">"
    );
    // The frame spans the wider plot: draw it by hand.
    let _ = write!(
        s,
        "<line x1=\"{ML}\" x2=\"{ML}\" y1=\"{MT}\" y2=\"{b}\" stroke=\"#444\"/><line x1=\"{ML}\" x2=\"{r:.1}\" y1=\"{b}\" y2=\"{b}\" stroke=\"#444\"/>\
         <text x=\"12\" y=\"{m}\" text-anchor=\"middle\" transform=\"rotate(-90 12 {m})\">median E@R</text>",
        b = H - MB,
        r = width - MR,
        m = (MT + H - MB) / 2.0
    );
    for frac in [0.0, 0.5, 1.0] {
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            ML - 4.0,
            y(frac * ymax) + 4.0,
            trim(frac * ymax)
        );
    }
    for (gi, f) in freqs.iter().enumerate() {
        let gx = ML + gi as f64 * group_w;
        let start = gx + (group_w - bar_w * labels.len() as f64) / 2.0;
        for c in ball.iter().filter(|c| c.condition.resonance_hz == Some(*f)) {
            let Some(v) = c.energy_at_resonance_median else {
                continue;
            };
            let li = labels
                .iter()
                .position(|l| *l == c.condition.label())
                .unwrap_or(0);
            let _ = write!(
                s,
                "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{}\"><title>{} Hz, {}: {v:.3}</title></rect>",
                start + li as f64 * bar_w,
                y(v),
                (bar_w - 2.0).max(1.0),
                (H - MB - y(v)).max(0.0),
                PALETTE[li % PALETTE.len()],
                f,
                esc(&c.condition.label())
            );
        }
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{f} Hz</text>",
            gx + group_w / 2.0,
            H - MB + 14.0
        );
    }
    s.push_str("</svg><ul class=\"legend\">");
    for (i, l) in labels.iter().enumerate() {
        let _ = write!(
            s,
            "<li><span class=\"sw\" style=\"background:{}\"></span>{}</li>",
            PALETTE[i % PALETTE.len()],
            esc(l)
        );
    }
    s.push_str("</ul></div>");
    s
}

/// Bars that may be negative (percent loss), around a zero line.
fn signed_bars(bars: &[(String, Option<f64>)], unit: &str) -> String {
    let m = nice_max(
        bars.iter()
            .filter_map(|(_, v)| v.map(f64::abs))
            .fold(0.0, f64::max),
    );
    let width = ML + MR + bars.len().max(1) as f64 * 80.0;
    let zero = MT + (H - MT - MB) / 2.0;
    let scale = (H - MT - MB) / 2.0 / m;
    let mut s = String::new();
    let _ = write!(
        s,
        "<div class=\"plot\"><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width:.0}\" height=\"{H}\" viewBox=\"0 0 {width:.0} {H}\" role=\"img\" aria-label=\"{u}\" font-size=\"11\" font-family=\"sans-serif\">\
         <line x1=\"{ML}\" x2=\"{ML}\" y1=\"{MT}\" y2=\"{b}\" stroke=\"#444\"/>\
         <line x1=\"{ML}\" x2=\"{r:.1}\" y1=\"{zero:.1}\" y2=\"{zero:.1}\" stroke=\"#444\"/>\
         <text x=\"{lx}\" y=\"{:.1}\" text-anchor=\"end\">{}</text><text x=\"{lx}\" y=\"{:.1}\" text-anchor=\"end\">0</text><text x=\"{lx}\" y=\"{:.1}\" text-anchor=\"end\">-{}</text>",
        MT + 4.0,
        trim(m),
        zero + 4.0,
        H - MB + 4.0,
        trim(m),
        u = esc(unit),
        b = H - MB,
        r = width - MR,
        lx = ML - 4.0,
    );
    for (i, (label, v)) in bars.iter().enumerate() {
        let cx = ML + 40.0 + i as f64 * 80.0;
        if let Some(v) = v {
            let top = if *v >= 0.0 { zero - v * scale } else { zero };
            let _ = write!(
                s,
                "<rect x=\"{:.1}\" y=\"{top:.1}\" width=\"36\" height=\"{:.1}\" fill=\"{}\"><title>{}: {v:.1}</title></rect><text x=\"{cx:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{v:.0}</text>",
                cx - 18.0,
                (v.abs() * scale).max(0.5),
                if *v >= 0.0 { PALETTE[1] } else { PALETTE[2] },
                esc(label),
                if *v >= 0.0 {
                    top - 3.0
                } else {
                    top + v.abs() * scale + 12.0
                }
            );
        }
        let _ = write!(
            s,
            "<text x=\"{cx:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            H - 6.0,
            esc(label)
        );
    }
    let _ = write!(
        s,
        "<text x=\"{:.1}\" y=\"14\" text-anchor=\"middle\" font-weight=\"600\">{}</text></svg></div>",
        width / 2.0,
        esc(unit)
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_covers_markup_and_quotes() {
        assert_eq!(
            esc("<a href=\"x\">'&'</a>"),
            "&lt;a href=&quot;x&quot;&gt;&#39;&amp;&#39;&lt;/a&gt;"
        );
    }

    #[test]
    fn axis_maxima_are_round() {
        assert_eq!(nice_max(0.0), 1.0);
        assert_eq!(nice_max(0.73), 1.0);
        assert_eq!(nice_max(0.18), 0.2);
        assert_eq!(nice_max(37.0), 50.0);
        assert_eq!(nice_max(5.0), 5.0);
        assert_eq!(trim(0.5), "0.5");
        assert_eq!(trim(0.0), "0");
    }
}
