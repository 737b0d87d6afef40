//! Issue 15, "Done when": bad input to the population commands is refused clearly, naming
//! the file, the field and the value, and nothing is written: a data directory with a
//! missing column, an FMA outside 0-66, a population file from another model version.
//!
//! Each case starts from a copy of the lab's real data (`/work/shared/data/dynamictasks`
//! or `$DYAD_LAB_DATA`, MIT: its LICENSE is copied beside it) with one thing broken; when
//! the data is not on this machine, a small well-formed directory in the same format is
//! written instead.

use std::path::{Path, PathBuf};

use dyad_device_sim::cli::{
    CompareArgs, CrossValidateArgs, FitArgs, compare_command, cross_validate_command, fit_command,
};
use dyad_device_sim::fit::data::{
    ABLE_BODIED_FILE, LabData, STROKE_ENERGY_FILE, STROKE_SPECTRA_FILE,
};
use dyad_device_sim::human::{MODEL_VERSION, Population};

fn lab_dir() -> Option<PathBuf> {
    let d = std::env::var_os("DYAD_LAB_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/work/shared/data/dynamictasks"));
    d.join(STROKE_ENERGY_FILE).exists().then_some(d)
}

/// A well-formed data directory in `dir`: the real one copied (with its LICENSE), or a small
/// one in the same format.
fn good_data(dir: &Path) {
    if let Some(src) = lab_dir() {
        for f in [
            STROKE_ENERGY_FILE,
            STROKE_SPECTRA_FILE,
            ABLE_BODIED_FILE,
            "LICENSE",
        ] {
            if src.join(f).exists() {
                std::fs::copy(src.join(f), dir.join(f)).unwrap();
            }
        }
        return;
    }
    std::fs::write(
        dir.join(STROKE_ENERGY_FILE),
        "Subject,FMA,Severity,Arm,Loading,BallFreq,EResonance\n\
         S1,51,mild,paretic,0%,0.5Hz,0.4\nS1,51,mild,nonparetic,35%,1.5Hz,0.3\n",
    )
    .unwrap();
    let bins: Vec<String> = (0..25).map(|j| format!("{:.2}", 0.15 * j as f64)).collect();
    let ones: Vec<&str> = (0..25).map(|_| "1.0").collect();
    std::fs::write(
        dir.join(STROKE_SPECTRA_FILE),
        format!(
            "Subject,FMA,Arm,Loading,BallFreq,{}\nS1,51,paretic,0%,0.5Hz,{}\n",
            bins.join(","),
            ones.join(",")
        ),
    )
    .unwrap();
    std::fs::write(
        dir.join(ABLE_BODIED_FILE),
        "Subject,Force,BallFreq,Resonance\nA1,F1_B1,1.5Hz,0.8\nA1,F0_B1,1.5Hz,0.5\n",
    )
    .unwrap();
}

fn edit(path: &Path, f: impl FnOnce(String) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    std::fs::write(path, f(text)).unwrap();
}

/// `dyad simulate compare` on `data` (with `population`): the error, and that no report
/// was written.
fn compare_error(data: &Path, population: Option<PathBuf>) -> String {
    let out = data.join("report.json");
    let e = compare_command(&CompareArgs {
        data: data.to_path_buf(),
        population,
        seed: 1001,
        trials: 1,
        output: out.clone(),
    })
    .expect_err("bad input must be refused");
    assert!(
        !out.exists(),
        "nothing is written when the input is refused"
    );
    format!("{e:#}")
}

/// `dyad simulate fit`'s arguments on `data` writing `out`, from `from`, over `seeds` designs.
fn fit_args(data: &Path, out: &Path, from: Option<PathBuf>, seeds: usize) -> FitArgs {
    FitArgs {
        data: data.to_path_buf(),
        output: out.to_path_buf(),
        seed: 1,
        evaluations: 40,
        trials: 1,
        seeds,
        from,
        trends: false,
        name: "x".into(),
        report: None,
    }
}

/// `dyad simulate cross-validate`'s arguments on `data` writing `folds`.
fn cross_validate_args(
    data: &Path,
    folds: &Path,
    from: Option<PathBuf>,
    seeds: usize,
) -> CrossValidateArgs {
    CrossValidateArgs {
        data: data.to_path_buf(),
        seed: 1,
        evaluations: 40,
        trials: 1,
        check_trials: 1,
        seeds,
        from,
        trends: true,
        output: folds.to_path_buf(),
    }
}

#[test]
fn the_real_data_reads() {
    let dir = tempfile::tempdir().unwrap();
    good_data(dir.path());
    let d = LabData::load(dir.path()).unwrap();
    assert!(!d.stroke.is_empty() && !d.spectra.is_empty() && !d.able.is_empty());
    if lab_dir().is_some() {
        assert_eq!(d.subjects().len(), 6, "the data's 6 stroke survivors");
    }
}

#[test]
fn a_data_directory_with_a_missing_column_is_refused_by_file_and_column() {
    let dir = tempfile::tempdir().unwrap();
    good_data(dir.path());
    // Drop the Loading column (the header and every row's cell).
    edit(&dir.path().join(STROKE_ENERGY_FILE), |t| {
        let head: Vec<&str> = t.lines().next().unwrap().split(',').collect();
        let k = head.iter().position(|h| h.trim() == "Loading").unwrap();
        t.lines()
            .map(|l| {
                let mut c: Vec<&str> = l.split(',').collect();
                c.remove(k);
                c.join(",") + "\n"
            })
            .collect()
    });
    let e = compare_error(dir.path(), None);
    assert!(
        e.contains(STROKE_ENERGY_FILE) && e.contains("missing column(s) Loading"),
        "{e}"
    );

    // A spectrum bin's column missing from the spectra file.
    let dir = tempfile::tempdir().unwrap();
    good_data(dir.path());
    edit(&dir.path().join(STROKE_SPECTRA_FILE), |t| {
        let mut lines = t.lines();
        let head = lines.next().unwrap().replacen(",0.3,", ",0.3x,", 1);
        let head = if head.contains("0.3x") {
            head
        } else {
            head.replacen(",0.30,", ",0.30x,", 1)
        };
        std::iter::once(head)
            .chain(lines.map(str::to_string))
            .map(|l| l + "\n")
            .collect()
    });
    let e = compare_error(dir.path(), None);
    assert!(
        e.contains(STROKE_SPECTRA_FILE) && e.contains("0.30 Hz spectrum bin"),
        "{e}"
    );

    // The able-bodied file without its Force column.
    let dir = tempfile::tempdir().unwrap();
    good_data(dir.path());
    edit(&dir.path().join(ABLE_BODIED_FILE), |t| {
        t.replacen("Force", "Forse", 1)
    });
    let e = compare_error(dir.path(), None);
    assert!(
        e.contains(ABLE_BODIED_FILE) && e.contains("missing column(s) Force"),
        "{e}"
    );
}

#[test]
fn an_fma_outside_0_to_66_is_refused_with_its_line_and_value() {
    for bad in ["67", "-3", "45.5"] {
        let dir = tempfile::tempdir().unwrap();
        good_data(dir.path());
        // The first data row's FMA (the second column).
        edit(&dir.path().join(STROKE_ENERGY_FILE), |t| {
            let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
            let mut c: Vec<String> = lines[1].split(',').map(str::to_string).collect();
            c[1] = bad.to_string();
            // Keep the severity consistent so the FMA itself is what is refused.
            c[2] = "mild".into();
            lines[1] = c.join(",");
            lines.join("\n") + "\n"
        });
        let e = compare_error(dir.path(), None);
        assert!(
            e.contains(STROKE_ENERGY_FILE)
                && e.contains("line 2")
                && e.contains(&format!("FMA = {bad}"))
                && e.contains("0-66"),
            "{bad}: {e}"
        );
    }
    // And one trial's --fma on the command line.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t.csv");
    let args = dyad_device_sim::cli::SimulateArgs {
        command: None,
        task: Some(dyad_device_sim::domain::TaskKind::BallInBowl),
        resonance: 1.0,
        haptics: dyad_device_sim::cli::OnOff::Off,
        ball: dyad_device_sim::domain::BallMotion::Moving,
        group: Some(dyad_device_sim::domain::Group::Stroke),
        fma: Some(70),
        arm: Some(dyad_device_sim::cli::ArmArg::Role(
            dyad_device_sim::domain::ArmRole::Paretic,
        )),
        loading: 0.0,
        seed: Some(1),
        population: None,
        output: Some(out.clone()),
    };
    let e = format!("{:#}", dyad_device_sim::cli::simulate(&args).unwrap_err());
    assert!(e.contains("--fma") && e.contains("70"), "{e}");
    assert!(!out.exists());
}

/// The hand-tuned population as a file of an older model `version`, without the parameters
/// whose names start with one of `added_since` (those the older model did not have).
fn older_version(version: &str, added_since: &[&str]) -> String {
    Population::thesis_tuned()
        .to_toml()
        .replace(MODEL_VERSION, version)
        .lines()
        .filter(|l| !added_since.iter().any(|p| l.starts_with(p)))
        .map(|l| format!("{l}\n"))
        .collect()
}

#[test]
fn a_population_file_from_another_model_version_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    good_data(dir.path());
    let old = dir.path().join("old.toml");
    // A population written for the previous model (before the motor cutoff and the reach
    // plan's lag were parameters).
    let text = older_version(
        "human_operator_v3",
        &["motor_cutoff_ratio", "reach_smoothing_s"],
    );
    std::fs::write(&old, text).unwrap();
    let e = compare_error(dir.path(), Some(old.clone()));
    assert!(
        e.contains("--population")
            && e.contains("old.toml")
            && e.contains("human_operator_v3")
            && e.contains(MODEL_VERSION)
            && e.contains("refit"),
        "{e}"
    );
    // The fit refuses it as a starting point too, and writes no output.
    let out = dir.path().join("fitted.toml");
    let e = fit_command(&fit_args(dir.path(), &out, Some(old.clone()), 1)).unwrap_err();
    let e = format!("{e:#}");
    assert!(
        e.contains("--from") && e.contains("human_operator_v3"),
        "{e}"
    );
    assert!(!out.exists());
    // So does leave-one-out as its folds' start, before any fold runs.
    let folds = dir.path().join("folds.json");
    let e =
        cross_validate_command(&cross_validate_args(dir.path(), &folds, Some(old), 1)).unwrap_err();
    let e = format!("{e:#}");
    assert!(
        e.contains("--from") && e.contains("old.toml") && e.contains("human_operator_v3"),
        "{e}"
    );
    assert!(!folds.exists());
    // The current version reads.
    let good = dir.path().join("good.toml");
    std::fs::write(&good, Population::thesis_tuned().to_toml()).unwrap();
    assert!(Population::load(&good).is_ok());
}

#[test]
fn a_fit_averaged_over_no_seeds_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    good_data(dir.path());
    let out = dir.path().join("fitted.toml");
    let e = fit_command(&fit_args(dir.path(), &out, None, 0)).unwrap_err();
    let e = format!("{e:#}");
    assert!(e.contains("--seeds 0") && e.contains("at least 1"), "{e}");
    assert!(!out.exists());
    let folds = dir.path().join("folds.json");
    let e = cross_validate_command(&cross_validate_args(dir.path(), &folds, None, 0)).unwrap_err();
    let e = format!("{e:#}");
    assert!(e.contains("--seeds 0") && e.contains("at least 1"), "{e}");
    assert!(!folds.exists());
}

#[test]
fn a_v6_population_file_is_refused_as_another_model_version() {
    // v6 files have every field but v7's push harmonic and strength spread; their numbers
    // would run, but as another model: the commands refuse them by version.
    let dir = tempfile::tempdir().unwrap();
    good_data(dir.path());
    let old = dir.path().join("v6.toml");
    let text = older_version("human_operator_v6", &["strength_spread", "push_harmonic"]);
    std::fs::write(&old, text).unwrap();
    let e = compare_error(dir.path(), Some(old));
    assert!(
        e.contains("--population")
            && e.contains("v6.toml")
            && e.contains("human_operator_v6")
            && e.contains(MODEL_VERSION),
        "{e}"
    );
}

#[test]
fn the_shipped_fit_reads_and_is_of_this_model_version() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("populations/dynamictasks-fit.toml");
    let p = Population::load(&path).unwrap();
    assert_eq!(p.model, MODEL_VERSION);
    assert!(p.id().starts_with("dynamictasks-fit-"), "{}", p.id());
    assert_ne!(p.params, Population::thesis_tuned().params);
}
