//! The lab's recorded ball-in-bowl metrics (MurpheyLab DynamicTasks, MIT; the data
//! directory's README says what each column means): reading, with every column and value
//! checked, and refusing what does not fit (a missing column, an FMA outside 0-66, a
//! condition the studies did not have).

use std::collections::BTreeMap;
use std::path::Path;

use dyad_proto::study::MAX_UE_FMA;

use crate::cohort::MILD_ABOVE_UE_FMA;

/// The files of a data directory.
pub const STROKE_ENERGY_FILE: &str = "stroke-energy-at-resonance.csv";
pub const STROKE_SPECTRA_FILE: &str = "stroke-spectra.csv";
pub const ABLE_BODIED_FILE: &str = "able-bodied-energy.csv";

/// The resonances of the stroke study's ball-in-bowl conditions (the data's `BallFreq`).
pub const STROKE_RESONANCES_HZ: [f64; 4] = [0.5, 1.0, 1.5, 2.5];
/// The two loadings (`Loading`: 0% and 35% of the maximum abduction force).
pub const LOADINGS: [f64; 2] = [0.0, 0.35];
/// Spectrum bins of the `dynamictasks` method after bin 0 (0.15 ... 3.6 Hz).
pub const SPECTRUM_BINS: usize = 24;

/// One recorded stroke-study ball-in-bowl trial.
#[derive(Debug, Clone, PartialEq)]
pub struct StrokeTrial {
    pub subject: String,
    pub ue_fma: u32,
    /// Index into [`crate::domain::ArmRole`]'s paretic (0) or nonparetic (1).
    pub arm: usize,
    /// Index into [`LOADINGS`].
    pub loading: usize,
    /// Index into [`STROKE_RESONANCES_HZ`].
    pub resonance: usize,
    /// Energy@resonance (`dynamictasks`, w_f = 0.6 Hz); the lab's unscored trials (0) are
    /// dropped on reading.
    pub energy: f64,
}

/// One person's aggregate normalized spectrum for an arm, loading and resonance, bins
/// 0.15-3.6 Hz (renormalized to `sum A^2 0.15 = 1` over them).
#[derive(Debug, Clone, PartialEq)]
pub struct StrokeSpectrum {
    pub subject: String,
    pub arm: usize,
    pub loading: usize,
    pub resonance: usize,
    pub amplitude: [f64; SPECTRUM_BINS],
}

/// Conditions of the able-bodied study as the data codes them (`Force`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum AbleCondition {
    /// `F0_B1`: haptics off, ball moving.
    HapticsOffMoving,
    /// `F1_B1`: haptics on, ball moving.
    HapticsOnMoving,
    /// `F1_B0`: haptics on, ball still.
    HapticsOnStill,
    /// `F0_B0`: haptics off, ball still (recorded at 0.5 Hz only; not used in the ratios).
    HapticsOffStill,
}

/// One able-bodied attempt: energy at the trial's own resonance (the lab's controls
/// pipeline, +-0.2 Hz; compared by ratios only).
#[derive(Debug, Clone, PartialEq)]
pub struct AbleTrial {
    pub subject: String,
    pub condition: AbleCondition,
    /// Index into `dyad_proto::study::RESONANCES_HZ` (0.5, 1, 1.5, 2.5 Hz).
    pub resonance: usize,
    pub energy: f64,
}

/// A stroke survivor of the data.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Subject {
    pub code: String,
    pub ue_fma: u32,
}

impl Subject {
    /// Mild (UE-FMA > 45) or moderate-severe (thesis §3.4.1).
    pub fn mild(&self) -> bool {
        self.ue_fma > MILD_ABOVE_UE_FMA
    }
}

/// Everything read from a data directory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LabData {
    pub stroke: Vec<StrokeTrial>,
    pub spectra: Vec<StrokeSpectrum>,
    pub able: Vec<AbleTrial>,
}

impl LabData {
    /// Reads and checks the three files of `dir`.
    pub fn load(dir: &Path) -> Result<LabData, String> {
        let read = |name: &str| {
            let p = dir.join(name);
            std::fs::read_to_string(&p).map_err(|e| format!("{}: cannot read: {e}", p.display()))
        };
        let stroke = parse_stroke(&read(STROKE_ENERGY_FILE)?)
            .map_err(|e| format!("{STROKE_ENERGY_FILE}: {e}"))?;
        let spectra = parse_spectra(&read(STROKE_SPECTRA_FILE)?)
            .map_err(|e| format!("{STROKE_SPECTRA_FILE}: {e}"))?;
        let able =
            parse_able(&read(ABLE_BODIED_FILE)?).map_err(|e| format!("{ABLE_BODIED_FILE}: {e}"))?;
        let data = LabData {
            stroke,
            spectra,
            able,
        };
        data.check_consistent()?;
        Ok(data)
    }

    /// The stroke survivors, in code order.
    pub fn subjects(&self) -> Vec<Subject> {
        let mut m: BTreeMap<String, u32> = BTreeMap::new();
        for t in &self.stroke {
            m.insert(t.subject.clone(), t.ue_fma);
        }
        m.into_iter()
            .map(|(code, ue_fma)| Subject { code, ue_fma })
            .collect()
    }

    /// The data with only the stroke survivors `keep` says yes to (able-bodied data kept).
    pub fn filter_subjects(&self, keep: impl Fn(&str) -> bool) -> LabData {
        LabData {
            stroke: self
                .stroke
                .iter()
                .filter(|t| keep(&t.subject))
                .cloned()
                .collect(),
            spectra: self
                .spectra
                .iter()
                .filter(|s| keep(&s.subject))
                .cloned()
                .collect(),
            able: self.able.clone(),
        }
    }

    fn check_consistent(&self) -> Result<(), String> {
        if self.stroke.is_empty() {
            return Err(format!("{STROKE_ENERGY_FILE}: no scored trial"));
        }
        let mut fma: BTreeMap<&str, u32> = BTreeMap::new();
        for t in &self.stroke {
            if let Some(f) = fma.insert(&t.subject, t.ue_fma)
                && f != t.ue_fma
            {
                return Err(format!(
                    "{STROKE_ENERGY_FILE}: {} has two FMA values ({f} and {})",
                    t.subject, t.ue_fma
                ));
            }
        }
        for s in &self.spectra {
            if !fma.contains_key(s.subject.as_str()) {
                return Err(format!(
                    "{STROKE_SPECTRA_FILE}: subject {} has no trials in {STROKE_ENERGY_FILE}",
                    s.subject
                ));
            }
        }
        Ok(())
    }
}

/// A CSV table: the header's column positions and the rows (no quoting: the lab's files have
/// none).
struct Table<'a> {
    header: Vec<&'a str>,
    rows: Vec<(usize, Vec<&'a str>)>,
}

impl<'a> Table<'a> {
    fn parse(text: &'a str, required: &[&str]) -> Result<Self, String> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, head) = lines.next().ok_or("empty file: no header row")?;
        let header: Vec<&str> = head.split(',').map(str::trim).collect();
        let missing: Vec<&str> = required
            .iter()
            .filter(|c| !header.contains(c))
            .copied()
            .collect();
        if !missing.is_empty() {
            return Err(format!(
                "missing column(s) {}; the header has {}",
                missing.join(", "),
                header.join(", ")
            ));
        }
        let mut rows = Vec::new();
        for (i, line) in lines {
            let cells: Vec<&str> = line.split(',').map(str::trim).collect();
            if cells.len() != header.len() {
                return Err(format!(
                    "line {}: {} cells, the header has {}",
                    i + 1,
                    cells.len(),
                    header.len()
                ));
            }
            rows.push((i + 1, cells));
        }
        Ok(Table { header, rows })
    }

    fn col(&self, name: &str) -> usize {
        // Only called for required columns, which `parse` found.
        self.header.iter().position(|h| *h == name).unwrap_or(0)
    }
}

fn number(line: usize, col: &str, v: &str) -> Result<f64, String> {
    let x: f64 = v
        .parse()
        .map_err(|_| format!("line {line}: {col} = {v:?} is not a number"))?;
    if !x.is_finite() {
        return Err(format!("line {line}: {col} = {v}: must be finite"));
    }
    Ok(x)
}

fn fma(line: usize, v: &str) -> Result<u32, String> {
    let x = number(line, "FMA", v)?;
    if !(0.0..=f64::from(MAX_UE_FMA)).contains(&x) || x.fract() != 0.0 {
        return Err(format!(
            "line {line}: FMA = {v}: must be a whole UE-FMA score in 0-{MAX_UE_FMA}"
        ));
    }
    Ok(x as u32)
}

fn arm(line: usize, v: &str) -> Result<usize, String> {
    match v {
        "paretic" => Ok(0),
        "nonparetic" => Ok(1),
        _ => Err(format!(
            "line {line}: Arm = {v:?}: must be paretic or nonparetic"
        )),
    }
}

fn loading(line: usize, v: &str) -> Result<usize, String> {
    match v {
        "0%" => Ok(0),
        "35%" => Ok(1),
        _ => Err(format!("line {line}: Loading = {v:?}: must be 0% or 35%")),
    }
}

fn resonance(line: usize, v: &str) -> Result<usize, String> {
    let hz = v
        .strip_suffix("Hz")
        .and_then(|s| s.parse::<f64>().ok())
        .ok_or_else(|| format!("line {line}: BallFreq = {v:?}: must be like 1.5Hz"))?;
    STROKE_RESONANCES_HZ
        .iter()
        .position(|f| (f - hz).abs() < 1e-9)
        .ok_or_else(|| format!("line {line}: BallFreq = {v}: the studies used 0.5, 1, 1.5, 2.5 Hz"))
}

fn parse_stroke(text: &str) -> Result<Vec<StrokeTrial>, String> {
    let cols = [
        "Subject",
        "FMA",
        "Severity",
        "Arm",
        "Loading",
        "BallFreq",
        "EResonance",
    ];
    let t = Table::parse(text, &cols)?;
    let c: Vec<usize> = cols.iter().map(|n| t.col(n)).collect();
    let mut out = Vec::new();
    for (line, r) in &t.rows {
        let ue_fma = fma(*line, r[c[1]])?;
        let severity = r[c[2]];
        let mild = ue_fma > MILD_ABOVE_UE_FMA;
        if !matches!((severity, mild), ("mild", true) | ("mod-severe", false)) {
            return Err(format!(
                "line {line}: Severity = {severity:?} does not fit FMA {ue_fma} (mild is UE-FMA > \
                 {MILD_ABOVE_UE_FMA}, mod-severe <= {MILD_ABOVE_UE_FMA})"
            ));
        }
        let energy = number(*line, "EResonance", r[c[6]])?;
        if !(0.0..=1.0 + 1e-9).contains(&energy) {
            return Err(format!(
                "line {line}: EResonance = {energy}: a unit-energy fraction is in [0, 1]"
            ));
        }
        let trial = StrokeTrial {
            subject: r[c[0]].to_string(),
            ue_fma,
            arm: arm(*line, r[c[3]])?,
            loading: loading(*line, r[c[4]])?,
            resonance: resonance(*line, r[c[5]])?,
            energy,
        };
        // The lab could not score these trials and drops them (README).
        if energy > 0.0 {
            out.push(trial);
        }
    }
    Ok(out)
}

fn parse_spectra(text: &str) -> Result<Vec<StrokeSpectrum>, String> {
    let cols = ["Subject", "FMA", "Arm", "Loading", "BallFreq"];
    let t = Table::parse(text, &cols)?;
    // The bin columns are named by their centres; bins 1..24 (0.15-3.6 Hz) are required.
    let mut bins = [0usize; SPECTRUM_BINS];
    for (j, b) in bins.iter_mut().enumerate() {
        let centre = 0.15 * (j + 1) as f64;
        *b = t
            .header
            .iter()
            .position(|h| h.parse::<f64>().is_ok_and(|f| (f - centre).abs() < 1e-6))
            .ok_or_else(|| format!("missing column for the {centre:.2} Hz spectrum bin"))?;
    }
    let c: Vec<usize> = cols.iter().map(|n| t.col(n)).collect();
    let mut out = Vec::new();
    for (line, r) in &t.rows {
        fma(*line, r[c[1]])?;
        let mut amplitude = [0.0; SPECTRUM_BINS];
        for (a, b) in amplitude.iter_mut().zip(bins) {
            *a = number(*line, t.header[b], r[b])?;
            if *a < 0.0 {
                return Err(format!("line {line}: amplitude {a} < 0"));
            }
        }
        let e: f64 = amplitude.iter().map(|a| a * a).sum::<f64>() * 0.15;
        if e.is_nan() || e <= 0.0 {
            return Err(format!(
                "line {line}: the spectrum has no energy in 0.15-3.6 Hz"
            ));
        }
        let s = (1.0 / e).sqrt();
        amplitude.iter_mut().for_each(|a| *a *= s);
        out.push(StrokeSpectrum {
            subject: r[c[0]].to_string(),
            arm: arm(*line, r[c[2]])?,
            loading: loading(*line, r[c[3]])?,
            resonance: resonance(*line, r[c[4]])?,
            amplitude,
        });
    }
    Ok(out)
}

fn parse_able(text: &str) -> Result<Vec<AbleTrial>, String> {
    let cols = ["Subject", "Force", "BallFreq", "Resonance"];
    let t = Table::parse(text, &cols)?;
    let c: Vec<usize> = cols.iter().map(|n| t.col(n)).collect();
    let mut out = Vec::new();
    for (line, r) in &t.rows {
        let condition = match r[c[1]] {
            "F0_B1" => AbleCondition::HapticsOffMoving,
            "F1_B1" => AbleCondition::HapticsOnMoving,
            "F1_B0" => AbleCondition::HapticsOnStill,
            "F0_B0" => AbleCondition::HapticsOffStill,
            v => {
                return Err(format!(
                    "line {line}: Force = {v:?}: must be F0_B0, F0_B1, F1_B0 or F1_B1"
                ));
            }
        };
        let energy = number(*line, "Resonance", r[c[3]])?;
        if energy < 0.0 {
            return Err(format!("line {line}: Resonance = {energy}: must be >= 0"));
        }
        out.push(AbleTrial {
            subject: r[c[0]].to_string(),
            condition,
            resonance: resonance(*line, r[c[2]])?,
            energy,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const STROKE: &str = "Subject,FMA,Severity,Arm,Loading,BallFreq,EResonance\n\
        S1,51,mild,paretic,0%,0.5Hz,0.4\nS1,51,mild,nonparetic,35%,2.5Hz,0\n";

    #[test]
    fn reads_trials_and_drops_the_unscored_ones() {
        let t = parse_stroke(STROKE).unwrap();
        assert_eq!(t.len(), 1);
        assert_eq!((t[0].arm, t[0].loading, t[0].resonance), (0, 0, 0));
        assert_eq!(t[0].ue_fma, 51);
    }

    #[test]
    fn refuses_missing_columns_bad_fma_and_unknown_conditions() {
        let e = parse_stroke("Subject,FMA,Arm,Loading,BallFreq,EResonance\n").unwrap_err();
        assert!(e.contains("missing column(s) Severity"), "{e}");
        let e = parse_stroke(&STROKE.replace("51,mild", "67,mild")).unwrap_err();
        assert!(e.contains("FMA = 67") && e.contains("0-66"), "{e}");
        let e = parse_stroke(&STROKE.replace("51,mild", "-1,mild")).unwrap_err();
        assert!(e.contains("FMA = -1"), "{e}");
        let e = parse_stroke(&STROKE.replace("51,mild", "30,mild")).unwrap_err();
        assert!(e.contains("Severity"), "{e}");
        let e = parse_stroke(&STROKE.replace("0.5Hz", "0.7Hz")).unwrap_err();
        assert!(e.contains("BallFreq = 0.7Hz"), "{e}");
        let e = parse_stroke(&STROKE.replace("0.4", "NaN")).unwrap_err();
        assert!(e.contains("EResonance"), "{e}");
        let e = parse_able("Subject,Force,BallFreq\n").unwrap_err();
        assert!(e.contains("Resonance"), "{e}");
        let e = parse_spectra("Subject,FMA,Arm,Loading,BallFreq,0.0,0.15\n").unwrap_err();
        assert!(e.contains("0.30 Hz spectrum bin"), "{e}");
    }
}
