//! Parity of the Shapiro-Wilk test with R's `shapiro.test`, on the samples of
//! `scripts/reference/shapiro_r.R` (R 4.2.2): W and p to 1e-6 relative for every sample,
//! n from 3 to 5000, normal and non-normal, with ties. Set SHAPIRO_PARITY_VERBOSE=1 to
//! print the errors.

use std::path::PathBuf;

use dyad_assessment::stats::shapiro::shapiro_wilk;
use serde_json::Value;

const REL: f64 = 1e-6;

#[test]
fn w_and_p_match_r() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/shapiro_r.json");
    let fx: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cases = fx["cases"].as_array().unwrap();
    assert!(cases.len() >= 10);
    let (mut worst_w, mut worst_p) = (0.0f64, 0.0f64);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let x: Vec<f64> = c["x"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let (w, p) = (c["w"].as_f64().unwrap(), c["p"].as_f64().unwrap());
        let r = shapiro_wilk(&x).unwrap_or_else(|e| panic!("{name}: {e}"));
        let ew = ((r.w - w) / w).abs();
        let ep = ((r.p - p) / p).abs();
        if std::env::var_os("SHAPIRO_PARITY_VERBOSE").is_some() {
            eprintln!(
                "{name}: n {} W {:.10} ({ew:.1e}) p {:.6e} ({ep:.1e})",
                r.n, r.w, r.p
            );
        }
        assert!(ew <= REL, "{name}: W {} vs R {w} ({ew:e})", r.w);
        assert!(ep <= REL, "{name}: p {} vs R {p} ({ep:e})", r.p);
        worst_w = worst_w.max(ew);
        worst_p = worst_p.max(ep);
    }
    eprintln!("worst relative error: W {worst_w:.1e}, p {worst_p:.1e}");
}
