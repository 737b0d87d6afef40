//! Where the 2-phase transitions' offset comes from (issue 11): for one fit, the signed
//! offset to the heel strikes of (a) the window labels placed at the window centres, with
//! noise windows' samples given to the mode before or after the gap, (b) the SVM's raw
//! answer, (c) the SVM with the dwell filter (what a fit returns).
//!
//!     cargo run --release -p dyad-gait --example label_study
use dyad_gait::events::{self, Kind, Validation};
use dyad_gait::walking::{self, WalkingParams};
use dyad_gait::{Basis, NcdConfig, ncd};

fn signed(v: &Validation) -> String {
    let all: Vec<f64> = v
        .groups
        .iter()
        .flat_map(|g| g.offsets_ms.iter().copied())
        .collect();
    if all.is_empty() {
        return format!("0/{}", v.events);
    }
    let m = all.iter().sum::<f64>() / all.len() as f64;
    let a = all.iter().map(|x| x.abs()).sum::<f64>() / all.len() as f64;
    format!("{}/{} signed {m:+.1} abs {a:.1} ms", all.len(), v.events)
}

fn main() {
    let w = walking::generate(&WalkingParams::default()).unwrap();
    let ev = events::detect(&w.heel, &w.toe, 0.5);
    let rate = w.series.rate_hz;
    let tol = (50.0 * rate / 1000.0).round() as usize;
    let hs = [Kind::HeelStrike];
    let args: Vec<String> = std::env::args().skip(1).collect();
    let settings: Vec<(String, usize)> = if args.len() >= 2 {
        args.chunks(2)
            .map(|c| (c[0].clone(), c[1].parse().unwrap()))
            .collect()
    } else {
        vec![("linear".into(), 75), ("cubic".into(), 40)]
    };
    for (basis, window) in settings {
        let cfg = NcdConfig {
            basis: Basis::parse(&basis).unwrap(),
            window: Some(window),
            ..NcdConfig::default()
        };
        let fit = ncd::fit(&w.series, &cfg).unwrap();
        let n = w.series.len();
        let near = fit.resolved.windows.nearest_window(n);
        let lab: Vec<i32> = near
            .iter()
            .map(|o| o.map_or(-1, |k| fit.window_labels[k]))
            .collect();
        // Noise to the mode before (transition at the gap's end) or after (at its start).
        let mut fwd = vec![0usize; n];
        let mut cur = lab.iter().find(|&&l| l >= 0).copied().unwrap_or(0) as usize;
        for i in 0..n {
            if lab[i] >= 0 {
                cur = lab[i] as usize;
            }
            fwd[i] = cur;
        }
        let mut bwd = vec![0usize; n];
        let mut cur = lab.iter().rev().find(|&&l| l >= 0).copied().unwrap_or(0) as usize;
        for i in (0..n).rev() {
            if lab[i] >= 0 {
                cur = lab[i] as usize;
            }
            bwd[i] = cur;
        }
        let mut cl = fit.model.classifier();
        let raw: Vec<usize> = (0..n)
            .map(|i| {
                let x: Vec<f64> = w.series.channels.iter().map(|c| c[i]).collect();
                cl.push(&x).unwrap().raw_mode
            })
            .collect();
        let v = |m: &[usize]| events::validate(&ev, &ncd::transitions(m), &hs, tol, rate);
        let gaps = lab.iter().filter(|&&l| l < 0).count();
        println!(
            "{basis}/{window}: modes {}, unlabelled samples {gaps}/{n}, raw transitions {}, filtered {}",
            fit.mode_count,
            ncd::transitions(&raw).len(),
            ncd::transitions(&fit.modes).len()
        );
        println!("  windows, gap end  : {}", signed(&v(&fwd)));
        println!("  windows, gap start: {}", signed(&v(&bwd)));
        println!("  svm raw           : {}", signed(&v(&raw)));
        println!("  svm + dwell       : {}", signed(&v(&fit.modes)));
        // Per window: fraction of post-heel-strike samples in the first window of the new
        // mode after each heel strike's preceding mode.
        let hs_idx: Vec<usize> = ev
            .iter()
            .filter(|e| e.kind == Kind::HeelStrike)
            .map(|e| e.index)
            .collect();
        let b = &fit.window_bounds;
        let mut fr = Vec::new();
        for t in ncd::transitions(&fwd) {
            // the first window labelled `to` around this transition
            if let Some(k) = (0..b.len()).find(|&k| {
                fit.window_labels[k] == t.to as i32 && b[k].1 > t.index.saturating_sub(window)
            }) {
                let (s, e) = b[k];
                if let Some(&h) = hs_idx.iter().find(|&&h| h + tol >= s && h <= e + tol) {
                    let post = e.saturating_sub(h.max(s)).min(e - s);
                    fr.push(post as f64 / (e - s) as f64);
                }
            }
        }
        if !fr.is_empty() {
            let m = fr.iter().sum::<f64>() / fr.len() as f64;
            println!(
                "  first window of the new mode: {:.2} of it after the heel strike (n {})",
                m,
                fr.len()
            );
        }
    }
}
