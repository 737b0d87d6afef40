//! `dyad score`: QADR metrics of a researcher's own CSV file, printed as JSON, with the same
//! library code as the service.
//!
//! The CSV has a header row; columns `fx` and `fy` are required, `lifted` and `green` (0/1)
//! are optional masks, any other column is ignored. Bad numbers are refused with the line and
//! the column.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde_json::{Value, json};

use crate::{Input, Method, Params};

/// Largest CSV read (bytes): 24 h at 100 Hz with a few columns is well under this.
pub const MAX_CSV_BYTES: u64 = 2 * 1024 * 1024 * 1024;

/// Arguments of `dyad score`.
#[derive(Debug, Clone, clap::Args)]
pub struct ScoreArgs {
    /// CSV file with a header row: columns fx, fy (N) required; lifted, green (0/1) optional;
    /// other columns ignored.
    #[arg(long, value_name = "FILE.csv")]
    pub input: PathBuf,
    /// Sample rate of the file in Hz.
    #[arg(long, value_name = "HZ")]
    pub rate: f64,
    /// The task's resonant frequency f0 in Hz, in (0, 4]; omit for tasks without resonance
    /// (then energy_at_resonance is null).
    #[arg(long = "task-frequency", value_name = "HZ")]
    pub task_frequency: Option<f64>,
    /// Window width w_f in Hz (0.4 in the validation study, 0.6 in the stroke study).
    #[arg(long, value_name = "HZ", default_value_t = crate::DEFAULT_WINDOW_HZ)]
    pub window: f64,
    /// Scoring method.
    #[arg(long, value_enum, default_value_t = Method::Standard)]
    pub method: Method,
    /// Also draw the spectrum, with the resonance window shaded, to this file: `.svg` or
    /// `.png` by its extension.
    #[arg(long, value_name = "FILE.svg|FILE.png")]
    pub plot: Option<PathBuf>,
}

/// A trial read from CSV.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CsvTrial {
    pub fx: Vec<f64>,
    pub fy: Vec<f64>,
    pub lifted: Option<Vec<f64>>,
    pub green: Option<Vec<f64>>,
}

/// Splits one CSV line into fields, trimming spaces and surrounding double quotes (values
/// here are numbers and simple names; quoted commas are not expected).
fn fields(line: &str) -> impl Iterator<Item = &str> {
    line.split(',').map(|f| f.trim().trim_matches('"').trim())
}

/// Parses CSV text (see the module documentation); `name` labels errors.
pub fn parse_csv(name: &str, text: &str) -> anyhow::Result<CsvTrial> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate();
    let header = loop {
        match lines.next() {
            Some((_, l)) if l.trim().is_empty() => continue,
            Some((_, l)) => break l,
            None => bail!("{name}: the file is empty (expected a header row with fx,fy)"),
        }
    };
    let names: Vec<&str> = fields(header).collect();
    let find = |col: &str| names.iter().position(|n| n.eq_ignore_ascii_case(col));
    let fx_i = find("fx");
    let fy_i = find("fy");
    let (Some(fx_i), Some(fy_i)) = (fx_i, fy_i) else {
        let missing: Vec<&str> = [("fx", fx_i), ("fy", fy_i)]
            .iter()
            .filter(|(_, i)| i.is_none())
            .map(|(c, _)| *c)
            .collect();
        bail!(
            "{name}: missing column {} (header: {}); fx and fy are required",
            missing.join(" and "),
            names.join(",")
        );
    };
    let cols: Vec<(&str, usize)> = [
        ("fx", Some(fx_i)),
        ("fy", Some(fy_i)),
        ("lifted", find("lifted")),
        ("green", find("green")),
    ]
    .into_iter()
    .filter_map(|(c, i)| i.map(|i| (c, i)))
    .collect();
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); cols.len()];
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let lineno = i + 1;
        let row: Vec<&str> = fields(line).collect();
        for (c, (col, idx)) in cols.iter().enumerate() {
            let Some(raw) = row.get(*idx) else {
                bail!(
                    "{name} line {lineno}: has {} fields, column {col} is field {}",
                    row.len(),
                    idx + 1
                );
            };
            let v: f64 = raw.parse().map_err(|_| {
                anyhow::anyhow!("{name} line {lineno}, column {col}: {raw:?} is not a number")
            })?;
            if !v.is_finite() {
                bail!("{name} line {lineno}, column {col}: {raw:?} is not a finite number");
            }
            if (*col == "lifted" || *col == "green") && v != 0.0 && v != 1.0 {
                bail!("{name} line {lineno}, column {col}: {raw:?} must be 0 or 1");
            }
            values[c].push(v);
        }
    }
    if values[0].is_empty() {
        bail!("{name}: no data rows after the header");
    }
    let mut it = cols.iter().map(|(c, _)| *c).zip(values);
    let mut out = CsvTrial::default();
    for (c, v) in it.by_ref() {
        match c {
            "fx" => out.fx = v,
            "fy" => out.fy = v,
            "lifted" => out.lifted = Some(v),
            _ => out.green = Some(v),
        }
    }
    Ok(out)
}

/// Reads a trial from a CSV file.
pub fn read_csv(path: &Path) -> anyhow::Result<CsvTrial> {
    let name = path.display().to_string();
    let meta = std::fs::metadata(path).with_context(|| format!("cannot read {name}"))?;
    if meta.len() > MAX_CSV_BYTES {
        bail!(
            "{name}: {} bytes is larger than the 2 GiB limit",
            meta.len()
        );
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {name}"))?;
    parse_csv(&name, &text)
}

/// Scores a CSV file: the JSON `dyad score` prints (every metric, the spectrum, the method,
/// its parameters and the code version; see [`crate::Score::to_json`]).
pub fn score_file(args: &ScoreArgs) -> anyhow::Result<Value> {
    let t = read_csv(&args.input)?;
    let input = Input {
        sample_rate_hz: args.rate,
        fx: &t.fx,
        fy: &t.fy,
        lifted: t.lifted.as_deref(),
        green: t.green.as_deref(),
    };
    let params = Params {
        task_frequency_hz: args.task_frequency,
        window_hz: args.window,
    };
    let s = crate::score(&input, &params, args.method).map_err(|e| {
        // Name the CLI flags rather than the gRPC fields.
        let msg = e
            .to_string()
            .replace("series.sample_rate_hz", "--rate")
            .replace("task_frequency_hz", "--task-frequency")
            .replace("window_hz", "--window");
        anyhow::anyhow!("{}: {msg}", args.input.display())
    })?;
    if let Some(path) = &args.plot {
        write_plot(path, &args.input, &s)?;
    }
    let mut v = s.to_json();
    if let Some(o) = v.as_object_mut() {
        o.insert(
            "input".into(),
            json!({"path": args.input.display().to_string(), "rows": t.fx.len()}),
        );
    }
    Ok(v)
}

/// Draws a score's spectrum to `path` as SVG or PNG (by extension).
fn write_plot(path: &Path, input: &Path, s: &crate::Score) -> anyhow::Result<()> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("svg" | "png")) {
        bail!(
            "--plot = {}: the file must end in .svg or .png",
            path.display()
        );
    }
    if s.spectrum.frequencies.is_empty() {
        bail!(
            "--plot: the trial is excluded ({}), so it has no spectrum to draw",
            s.excluded.as_deref().unwrap_or("no spectrum")
        );
    }
    let label = input
        .file_stem()
        .and_then(|f| f.to_str())
        .unwrap_or("trial");
    let series = [crate::plot::Series {
        label,
        frequencies: &s.spectrum.frequencies,
        amplitude: &s.spectrum.amplitude,
    }];
    let opts = crate::plot::PlotOptions {
        title: format!("{label}: {} method", s.method.as_str()),
        resonance: s
            .params
            .task_frequency_hz
            .map(|f0| (f0, s.params.window_hz)),
        ..Default::default()
    };
    let plot =
        crate::plot::Plot::new(&series, &opts).map_err(|e| anyhow::anyhow!("--plot: {e}"))?;
    let bytes = if ext.as_deref() == Some("svg") {
        plot.svg().into_bytes()
    } else {
        plot.png().map_err(|e| anyhow::anyhow!("--plot: {e}"))?
    };
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write(text: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::Builder::new().suffix(".csv").tempfile().unwrap();
        f.write_all(text.as_bytes()).unwrap();
        f
    }

    fn args(f: &tempfile::NamedTempFile, method: Method) -> ScoreArgs {
        ScoreArgs {
            input: f.path().to_path_buf(),
            rate: 20.0,
            task_frequency: Some(1.0),
            window: 0.4,
            method,
            plot: None,
        }
    }

    fn sine_csv(extra: bool) -> String {
        let mut s = String::from(if extra {
            "t, fx ,fy,z,lifted,green\n"
        } else {
            "fx,fy\n"
        });
        for i in 0..600 {
            let t = i as f64 / 20.0;
            let fx = (2.0 * std::f64::consts::PI * t).sin();
            let fy = 0.5 * (2.0 * std::f64::consts::PI * t + 0.3).sin();
            if extra {
                let lifted = if i < 50 { 0 } else { 1 };
                s += &format!("{t},{fx},{fy},0.1,{lifted},0\n");
            } else {
                s += &format!("{fx},{fy}\n");
            }
        }
        s
    }

    #[test]
    fn scores_a_csv_with_every_key() {
        for extra in [false, true] {
            let f = write(&sine_csv(extra));
            for m in [Method::Standard, Method::DynamicTasks] {
                let j = score_file(&args(&f, m)).unwrap();
                assert_eq!(j["method"], m.as_str());
                assert!(j["excluded"].is_null());
                let e = j["energy_at_resonance"].as_f64().unwrap();
                assert!(e > 0.9, "{m}: {e}");
                for k in ["0.5", "1", "1.5", "2.5"] {
                    assert!(j["energy_at_frequency"][k].is_number(), "{k}");
                }
                assert!(j["median_frequency"].is_number());
                assert_eq!(j["average_amplitude"][1]["center"], 0.25);
                assert!(j["average_amplitude"][1]["energy"].is_number());
                let vs = j["valid_seconds"].as_f64().unwrap();
                assert!((vs - if extra { 27.5 } else { 30.0 }).abs() < 1e-12);
                let sp = &j["spectrum"];
                assert_eq!(
                    sp["frequencies"].as_array().unwrap().len(),
                    sp["amplitude"].as_array().unwrap().len()
                );
                assert!(j["code_version"].is_string());
                assert!(j["parameters"].is_object());
            }
        }
    }

    #[test]
    fn names_the_line_and_column_of_bad_input() {
        let cases = [
            ("a,b\n1,2\n", "missing column fx and fy (header: a,b)"),
            ("fx,b\n1,2\n", "missing column fy"),
            (
                "fx,fy\n1,2\n1,abc\n",
                "line 3, column fy: \"abc\" is not a number",
            ),
            (
                "fx,fy\n1,2\nnan,1\n",
                "line 3, column fx: \"nan\" is not a finite number",
            ),
            (
                "fx,fy,lifted\n1,2,1\n1,2,0.5\n",
                "line 3, column lifted: \"0.5\" must be 0 or 1",
            ),
            (
                "fx,fy\n1,2\n3\n",
                "line 3: has 1 fields, column fy is field 2",
            ),
            ("fx,fy\n", "no data rows"),
            ("", "the file is empty"),
        ];
        for (text, needle) in cases {
            let f = write(text);
            let e = score_file(&args(&f, Method::Standard))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{e} lacks {needle}");
        }
        let f = write(&sine_csv(false));
        let mut a = args(&f, Method::Standard);
        a.window = 5.0;
        let e = score_file(&a).unwrap_err().to_string();
        assert!(e.contains("--window = 5"), "{e}");
        a.window = 0.4;
        a.rate = 0.0;
        let e = score_file(&a).unwrap_err().to_string();
        assert!(e.contains("--rate = 0"), "{e}");
        a.input = PathBuf::from("/nonexistent/x.csv");
        assert!(
            score_file(&a)
                .unwrap_err()
                .to_string()
                .contains("cannot read")
        );
    }

    #[test]
    fn parses_flags() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            a: ScoreArgs,
        }
        let c = Cli::try_parse_from([
            "dyad",
            "--input",
            "x.csv",
            "--rate",
            "20",
            "--task-frequency",
            "1.5",
            "--window",
            "0.6",
            "--method",
            "dynamictasks",
        ])
        .unwrap();
        assert_eq!(c.a.method, Method::DynamicTasks);
        assert_eq!(c.a.task_frequency, Some(1.5));
        let c = Cli::try_parse_from(["dyad", "--input", "x.csv", "--rate", "20"]).unwrap();
        assert_eq!(c.a.method, Method::Standard);
        assert_eq!(c.a.window, 0.4);
        assert!(
            Cli::try_parse_from(["dyad", "--input", "x", "--rate", "20", "--method", "fft"])
                .is_err()
        );
    }
}
