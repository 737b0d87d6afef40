//! Parity of every QADR metric, both methods, with the independent numpy reference
//! (`scripts/reference/qadr_numpy.py`), through the fixture it wrote
//! (`tests/fixtures/qadr_numpy.json`; regenerate with
//! `python3 scripts/reference/qadr_numpy.py --fixture services/assessment/tests/fixtures/qadr_numpy.json`).
//!
//! Signals are stored as recipes (tones, splitmix64 noise, random walks, run-length masks),
//! regenerated here and checked against the fixture's checksums; then every metric must agree
//! within 1e-9 relative (with a 1e-12 absolute floor for values near 0).

use dyad_assessment::spectrum::Spectrum;
use dyad_assessment::study::{self, InclusionCriteria};
use dyad_assessment::{Input, Method, Params, Score};
use serde_json::Value;

const FIXTURE: &str = include_str!("fixtures/qadr_numpy.json");

fn splitmix_uniform(seed: u64, n: usize) -> Vec<f64> {
    (1..=n as u64)
        .map(|i| {
            let mut z = seed.wrapping_add(i.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64) * 2.0 - 1.0
        })
        .collect()
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn channel(recipe: &Value, n: usize, fs: f64) -> Vec<f64> {
    let mut x = vec![0.0; n];
    for c in recipe.as_array().unwrap() {
        match c["kind"].as_str().unwrap() {
            "tone" => {
                let (a, f, p) = (num(&c["amp"]), num(&c["freq"]), num(&c["phase"]));
                for (i, v) in x.iter_mut().enumerate() {
                    *v += a * (2.0 * std::f64::consts::PI * f * i as f64 / fs + p).sin();
                }
            }
            "noise" => {
                let a = num(&c["amp"]);
                let u = splitmix_uniform(c["seed"].as_u64().unwrap(), n);
                for (v, u) in x.iter_mut().zip(u) {
                    *v += a * u;
                }
            }
            "walk" => {
                let a = num(&c["amp"]);
                let mut acc = 0.0;
                for (v, u) in x
                    .iter_mut()
                    .zip(splitmix_uniform(c["seed"].as_u64().unwrap(), n))
                {
                    acc += u;
                    *v += a * acc;
                }
            }
            "offset" => {
                let o = num(&c["value"]);
                for v in x.iter_mut() {
                    *v += o;
                }
            }
            k => panic!("unknown component {k}"),
        }
    }
    x
}

fn mask(rle: &Value, n: usize) -> Option<Vec<f64>> {
    let runs = rle.as_array()?;
    let mut m = Vec::with_capacity(n);
    for r in runs {
        let (v, count) = (num(&r[0]), r[1].as_u64().unwrap() as usize);
        m.extend(std::iter::repeat_n(v, count));
    }
    assert_eq!(m.len(), n);
    Some(m)
}

/// Agreement within 1e-9 relative, or `floor` absolute for values near 0.
#[track_caller]
fn close(what: &str, ours: f64, theirs: f64, floor: f64) {
    let tol = 1e-9 * ours.abs().max(theirs.abs()) + floor;
    assert!(
        (ours - theirs).abs() <= tol,
        "{what}: ours {ours:e}, numpy {theirs:e} (diff {:e})",
        (ours - theirs).abs()
    );
}

fn check_sum(what: &str, x: &[f64], c: &Value) {
    let sum: f64 = x.iter().sum();
    let sumsq: f64 = x.iter().map(|v| v * v).sum();
    let scale = x.iter().map(|v| v.abs()).fold(0.0, f64::max) * x.len() as f64;
    close(&format!("{what} sum"), sum, num(&c["sum"]), 1e-12 * scale);
    close(
        &format!("{what} sumsq"),
        sumsq,
        num(&c["sumsq"]),
        1e-12 * scale * scale,
    );
    for (i, h) in c["head"].as_array().unwrap().iter().enumerate() {
        close(&format!("{what}[{i}]"), x[i], num(h), 1e-12);
    }
}

fn compare(name: &str, m: Method, s: &Score, r: &Value) {
    let what = |k: &str| format!("{name} [{m}] {k}");
    assert_eq!(
        s.valid_samples as u64,
        r["valid_samples"].as_u64().unwrap(),
        "{}",
        what("valid_samples")
    );
    close(
        &what("valid_seconds"),
        s.valid_seconds,
        num(&r["valid_seconds"]),
        0.0,
    );
    let theirs_excluded = !r["excluded"].is_null();
    assert_eq!(
        s.is_excluded(),
        theirs_excluded,
        "{}: ours {:?}, numpy {}",
        what("excluded"),
        s.excluded,
        r["excluded"]
    );
    if theirs_excluded {
        return;
    }
    match (s.energy_at_resonance, r["energy_at_resonance"].as_f64()) {
        (Some(a), Some(b)) => close(&what("energy_at_resonance"), a, b, 1e-12),
        (None, None) => {}
        (a, b) => panic!("{}: {a:?} vs {b:?}", what("energy_at_resonance")),
    }
    for (i, (_, e)) in s.energy_at_frequency.iter().enumerate() {
        close(
            &what(&format!("energy_at_frequency[{i}]")),
            *e,
            num(&r["energy_at_frequency"][i]),
            1e-12,
        );
    }
    close(
        &what("median_frequency"),
        s.median_frequency_hz,
        num(&r["median_frequency"]),
        1e-12,
    );
    let aa = r["average_amplitude"].as_array().unwrap();
    assert_eq!(aa.len(), s.average_amplitude.len());
    for (i, ((_, e), t)) in s.average_amplitude.iter().zip(aa).enumerate() {
        close(&what(&format!("average_amplitude[{i}]")), *e, num(t), 1e-12);
    }
    close(
        &what("bin_width_hz"),
        s.spectrum.bin_width_hz,
        num(&r["bin_width_hz"]),
        0.0,
    );
    let f = r["frequencies"].as_array().unwrap();
    let a = r["amplitude"].as_array().unwrap();
    assert_eq!(s.spectrum.frequencies.len(), f.len(), "{}", what("bins"));
    let peak = s.spectrum.amplitude.iter().fold(0.0, |m: f64, v| m.max(*v));
    for k in 0..f.len() {
        close(
            &what(&format!("f[{k}]")),
            s.spectrum.frequencies[k],
            num(&f[k]),
            0.0,
        );
        close(
            &what(&format!("A[{k}]")),
            s.spectrum.amplitude[k],
            num(&a[k]),
            1e-12 * peak,
        );
    }
}

#[test]
fn every_metric_of_both_methods_matches_numpy() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let cases = fixture["cases"].as_array().unwrap();
    assert!(cases.len() >= 40);
    let mut spectra: Vec<[Option<Spectrum>; 2]> = Vec::new();
    let mut compared = 0;
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let (n, fs) = (c["n"].as_u64().unwrap() as usize, num(&c["fs"]));
        let fx = channel(&c["fx"], n, fs);
        let fy = channel(&c["fy"], n, fs);
        check_sum(&format!("{name} fx"), &fx, &c["checks"]["fx"]);
        check_sum(&format!("{name} fy"), &fy, &c["checks"]["fy"]);
        let lifted = mask(&c["lifted"], n);
        let green = mask(&c["green"], n);
        let input = Input {
            sample_rate_hz: fs,
            fx: &fx,
            fy: &fy,
            lifted: lifted.as_deref(),
            green: green.as_deref(),
        };
        let params = Params {
            task_frequency_hz: c["task_frequency_hz"].as_f64(),
            window_hz: num(&c["window_hz"]),
        };
        let mut mine = [None, None];
        for (i, m) in [Method::Standard, Method::DynamicTasks]
            .into_iter()
            .enumerate()
        {
            let s = dyad_assessment::score(&input, &params, m).unwrap();
            compare(name, m, &s, &c["results"][m.as_str()]);
            compared += 1;
            if !s.is_excluded() {
                mine[i] = Some(s.spectrum);
            }
        }
        spectra.push(mine);
    }
    assert_eq!(compared, 2 * cases.len());

    // Comparisons of groups, on our own spectra of the same cases.
    let groups = fixture["groups"].as_array().unwrap();
    assert!(groups.len() >= 10);
    for (gi, g) in groups.iter().enumerate() {
        let m = Method::parse(g["method"].as_str().unwrap()).unwrap();
        let mi = usize::from(m == Method::DynamicTasks);
        let pick = |k: &str| -> Vec<Spectrum> {
            g[k].as_array()
                .unwrap()
                .iter()
                .map(|i| spectra[i.as_u64().unwrap() as usize][mi].clone().unwrap())
                .collect()
        };
        let (a, b) = (pick("a"), pick("b"));
        let p = Params::resonant(num(&g["task_frequency_hz"]), num(&g["window_hz"]));
        let what = |k: &str| format!("group {gi} [{m}] {k}");
        let pl = study::percent_loss(&a, &b, &p).unwrap();
        close(
            &what("energy paretic"),
            pl.energy_at_resonance_paretic,
            num(&g["energy_a"]),
            1e-12,
        );
        close(
            &what("energy nonparetic"),
            pl.energy_at_resonance_nonparetic,
            num(&g["energy_b"]),
            1e-12,
        );
        close(
            &what("percent_loss"),
            pl.percent_loss,
            num(&g["percent_loss"]),
            1e-10,
        );
        let (_, _, h) = study::haptic_improvement_spectra(&a, &b, &p).unwrap();
        close(
            &what("haptic_improvement"),
            h,
            num(&g["haptic_improvement"]),
            1e-12,
        );
        let inc = study::inclusion_check(&b, &p, &InclusionCriteria::default()).unwrap();
        let t = &g["inclusion"];
        assert_eq!(
            inc.included,
            t["included"].as_bool().unwrap(),
            "{}",
            what("included")
        );
        close(
            &what("peak_frequency"),
            inc.peak_frequency_hz,
            num(&t["peak_frequency_hz"]),
            0.0,
        );
        close(
            &what("peak_ratio"),
            inc.peak_ratio,
            num(&t["peak_ratio"]),
            1e-12,
        );
    }
}
