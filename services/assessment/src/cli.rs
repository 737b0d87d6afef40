//! `dyad score`: QADR metrics of a researcher's own CSV files, printed as JSON (or as one CSV
//! row per file), with the same library code as the service.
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
    /// other columns ignored. Several files (`--input a.csv b.csv ...`, or the flag repeated)
    /// are scored with the same settings, in parallel: JSON prints an array in their order.
    #[arg(long, value_name = "FILE.csv", num_args = 1.., required = true)]
    pub input: Vec<PathBuf>,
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
    /// Output: `json` (every metric and the spectrum) or `csv` (one row per file with the
    /// summary metrics, for R or a spreadsheet).
    #[arg(long, value_enum, default_value_t = ScoreFormat::Json)]
    pub format: ScoreFormat,
}

/// What `dyad score` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScoreFormat {
    /// Pretty JSON: one object for one file, an array for several.
    Json,
    /// A header and one row per file: file, rows, valid_seconds, excluded,
    /// energy_at_resonance, energy_at_0.5/1/1.5/2.5, median_frequency, method.
    Csv,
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

/// Scores one CSV file: the JSON `dyad score` prints for it (every metric, the spectrum, the
/// method, its parameters and the code version; see [`crate::Score::to_json`]).
pub fn score_file(args: &ScoreArgs, path: &Path) -> anyhow::Result<Value> {
    let t = read_csv(path)?;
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
        anyhow::anyhow!("{}: {msg}", path.display())
    })?;
    if let Some(plot) = &args.plot {
        write_plot(plot, path, &s)?;
    }
    let mut v = s.to_json();
    if let Some(o) = v.as_object_mut() {
        o.insert(
            "input".into(),
            json!({"path": path.display().to_string(), "rows": t.fx.len()}),
        );
    }
    Ok(v)
}

/// Scores every `--input` (in parallel, results in their order) and returns what `dyad score`
/// prints. The first file that cannot be scored fails the whole command, naming the file.
pub fn run_score(args: &ScoreArgs) -> anyhow::Result<String> {
    if args.input.is_empty() {
        bail!("--input: give at least one CSV file");
    }
    if args.plot.is_some() && args.input.len() > 1 {
        bail!(
            "--plot draws one trial: give one --input (got {})",
            args.input.len()
        );
    }
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(args.input.len());
    // Each thread takes the next file from a shared cursor, so a few long recordings among
    // short ones do not leave one thread with all of them.
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut indexed: Vec<(usize, anyhow::Result<Value>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(p) = args.input.get(i) else { break };
                        done.push((i, score_file(args, p)));
                    }
                    done
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| match h.join() {
                Ok(r) => r,
                Err(_) => vec![(0, Err(anyhow::anyhow!("a scoring thread panicked")))],
            })
            .collect()
    });
    // In the order given; the first failure (in that order) is the one reported.
    indexed.sort_by_key(|(i, _)| *i);
    let values = indexed
        .into_iter()
        .map(|(_, r)| r)
        .collect::<anyhow::Result<Vec<Value>>>()?;
    Ok(match args.format {
        ScoreFormat::Json if values.len() == 1 => serde_json::to_string_pretty(&values[0])? + "\n",
        ScoreFormat::Json => serde_json::to_string_pretty(&values)? + "\n",
        ScoreFormat::Csv => summary_csv(&values),
    })
}

/// Columns of `--format csv`.
pub const SUMMARY_COLUMNS: [&str; 11] = [
    "file",
    "rows",
    "valid_seconds",
    "excluded",
    "energy_at_resonance",
    "energy_at_0.5",
    "energy_at_1",
    "energy_at_1.5",
    "energy_at_2.5",
    "median_frequency",
    "method",
];

/// One field of CSV: quoted (with doubled quotes) when it holds a comma, a quote or a newline.
fn csv_field(v: &str) -> String {
    if v.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", v.replace('"', "\"\""))
    } else {
        v.to_string()
    }
}

/// The summary table of scored files (the JSON of [`score_file`]); empty fields for nulls.
fn summary_csv(values: &[Value]) -> String {
    let text = |v: &Value| match v {
        Value::Null => String::new(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    let mut out = SUMMARY_COLUMNS.join(",") + "\n";
    for v in values {
        let row = [
            &v["input"]["path"],
            &v["input"]["rows"],
            &v["valid_seconds"],
            &v["excluded"],
            &v["energy_at_resonance"],
            &v["energy_at_frequency"]["0.5"],
            &v["energy_at_frequency"]["1"],
            &v["energy_at_frequency"]["1.5"],
            &v["energy_at_frequency"]["2.5"],
            &v["median_frequency"],
            &v["method"],
        ];
        out += &row.map(|f| csv_field(&text(f))).join(",");
        out += "\n";
    }
    out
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
            input: vec![f.path().to_path_buf()],
            rate: 20.0,
            task_frequency: Some(1.0),
            window: 0.4,
            method,
            plot: None,
            format: ScoreFormat::Json,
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
                let j = score_file(&args(&f, m), f.path()).unwrap();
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
            let e = score_file(&args(&f, Method::Standard), f.path())
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{e} lacks {needle}");
        }
        let f = write(&sine_csv(false));
        let mut a = args(&f, Method::Standard);
        a.window = 5.0;
        let e = score_file(&a, f.path()).unwrap_err().to_string();
        assert!(e.contains("--window = 5"), "{e}");
        a.window = 0.4;
        a.rate = 0.0;
        let e = score_file(&a, f.path()).unwrap_err().to_string();
        assert!(e.contains("--rate = 0"), "{e}");
        a.rate = 20.0;
        a.input = vec![f.path().to_path_buf(), PathBuf::from("/nonexistent/x.csv")];
        let e = run_score(&a).unwrap_err().to_string();
        assert!(
            e.contains("cannot read") && e.contains("/nonexistent/x.csv"),
            "{e}"
        );
        a.plot = Some(PathBuf::from("x.svg"));
        let e = run_score(&a).unwrap_err().to_string();
        assert!(e.contains("--plot draws one trial"), "{e}");
    }

    /// Several files: a JSON array in their order, or one CSV row each (an excluded trial's
    /// reason quoted when it holds a comma).
    #[test]
    fn scores_several_files_as_json_or_csv() {
        let good = write(&sine_csv(true));
        let mut short = String::from("fx,fy\n");
        for i in 0..20 {
            short += &format!("{},{}\n", (i as f64).sin(), (i as f64).cos());
        }
        let short = write(&short);
        let mut a = args(&good, Method::Standard);
        a.input = vec![
            good.path().to_path_buf(),
            short.path().to_path_buf(),
            good.path().to_path_buf(),
        ];
        let j: Value = serde_json::from_str(&run_score(&a).unwrap()).unwrap();
        let list = j.as_array().unwrap();
        assert_eq!(list.len(), 3);
        assert_eq!(list[0], list[2]);
        assert_eq!(list[1]["input"]["path"], short.path().display().to_string());
        assert!(list[1]["excluded"].is_string());
        a.format = ScoreFormat::Csv;
        let csv = run_score(&a).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0], SUMMARY_COLUMNS.join(","));
        let first: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(first[0], good.path().display().to_string());
        assert_eq!(first[1], "600");
        assert_eq!(first[2], "27.5");
        assert_eq!(first[3], "", "not excluded");
        assert_eq!(
            first[4].parse::<f64>().unwrap(),
            list[0]["energy_at_resonance"].as_f64().unwrap()
        );
        assert_eq!(first[10], "standard");
        let excluded = list[1]["excluded"].as_str().unwrap();
        assert!(lines[2].contains(&csv_field(excluded)), "{}", lines[2]);
        // One file prints one object, as before.
        a.input.truncate(1);
        a.format = ScoreFormat::Json;
        let one: Value = serde_json::from_str(&run_score(&a).unwrap()).unwrap();
        assert!(one.is_object() && one["energy_at_resonance"].is_number());
    }

    #[test]
    fn many_files_keep_their_order_and_the_first_bad_one_is_named() {
        // Recordings of different lengths, so threads finish them out of order.
        let files: Vec<tempfile::NamedTempFile> = (0..9)
            .map(|j| {
                let mut s = String::from("fx,fy\n");
                for i in 0..(200 + 300 * j) {
                    let t = i as f64 / 20.0;
                    s += &format!("{},{}\n", (6.0 * t).sin(), (4.0 * t).cos());
                }
                write(&s)
            })
            .collect();
        let mut a = args(&files[0], Method::Standard);
        a.input = files.iter().rev().map(|f| f.path().to_path_buf()).collect();
        let j: Value = serde_json::from_str(&run_score(&a).unwrap()).unwrap();
        let list = j.as_array().unwrap();
        assert_eq!(list.len(), 9);
        for (v, f) in list.iter().zip(files.iter().rev()) {
            assert_eq!(v["input"]["path"], f.path().display().to_string());
        }
        let seconds: Vec<f64> = list
            .iter()
            .map(|v| v["valid_seconds"].as_f64().unwrap())
            .collect();
        assert!(seconds.windows(2).all(|w| w[0] > w[1]), "{seconds:?}");
        // Two unreadable files: the error names the first in the order given.
        let bad = write("fx,fy\n1,oops\n");
        let worse = write("fx\n1\n");
        a.input.insert(6, bad.path().to_path_buf());
        a.input.insert(2, worse.path().to_path_buf());
        let e = format!("{:#}", run_score(&a).unwrap_err());
        assert!(e.contains(&worse.path().display().to_string()), "{e}");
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
        assert_eq!(c.a.format, ScoreFormat::Json);
        let c = Cli::try_parse_from([
            "dyad", "--input", "a.csv", "b.csv", "--input", "c.csv", "--rate", "20", "--format",
            "csv",
        ])
        .unwrap();
        assert_eq!(c.a.input.len(), 3);
        assert_eq!(c.a.format, ScoreFormat::Csv);
        assert!(Cli::try_parse_from(["dyad", "--rate", "20"]).is_err());
        assert_eq!(c.a.window, 0.4);
        assert!(
            Cli::try_parse_from(["dyad", "--input", "x", "--rate", "20", "--method", "fft"])
                .is_err()
        );
    }
}
