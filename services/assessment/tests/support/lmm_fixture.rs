//! The R parity fixture of the mixed models (`tests/fixtures/lmm_r.json`, written by
//! `scripts/reference/lmm_r.R`), shared by the parity tests and the fit-time bench.

use std::path::PathBuf;

use serde_json::Value;

/// `tests/fixtures/lmm_r.json`.
pub fn path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lmm_r.json")
}

/// The case's columns as CSV text (the order of the fixture's columns).
pub fn csv_text(case: &Value) -> String {
    let cols = case["columns"].as_object().expect("columns");
    let names: Vec<&String> = cols.keys().collect();
    let n = cols
        .values()
        .next()
        .and_then(Value::as_array)
        .map_or(0, Vec::len);
    let mut s = names
        .iter()
        .map(|k| k.as_str())
        .collect::<Vec<_>>()
        .join(",");
    s.push('\n');
    for i in 0..n {
        let row: Vec<String> = names
            .iter()
            .map(|k| match &cols[k.as_str()][i] {
                Value::String(t) => t.clone(),
                v => v.to_string(),
            })
            .collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}
