//! The object-hit analysis of thesis chapter 3 (§3.4.2, §3.5, Fig. 3.6C): the task starts
//! slow (targets at about 0.5 Hz) and ends fast (up to 3.5 Hz), so each trial's force is
//! scored separately in its first and second half, and the median frequency is compared in
//! a repeated-measures ANOVA with arm (nonparetic/paretic) and trial half (first/second) as
//! within-subject factors (the thesis: arm F = 9.19, half F = 42.0, interaction F = 3.72).
//!
//! - [`half_scores`]: one trial cut at sample `n / 2` (the first half gets the shorter part
//!   when `n` is odd), each half scored by the batch method with its own masks.
//! - [`object_hit_anova`]: per subject and arm, the two halves' median frequencies (several
//!   trials of one subject and arm are averaged, as `aggregate(mean)` before `ezANOVA`), then
//!   [`rm_anova`] over the 2 x 2 within design. Every subject needs both arms; an excluded
//!   half (too little valid time) is refused by name rather than silently dropped.

use dyad_kit::Error;

use super::anova::{RmAnova, rm_anova};
use super::table::{Duplicates, LongTable, Row, WithinDesign};
use crate::{Input, Method, Params, Score, score};

/// Factor names and levels of the analysis, as the lab's R script spells them.
pub const ARM_FACTOR: &str = "Arm";
pub const HALF_FACTOR: &str = "Half";
pub const HALVES: [&str; 2] = ["first", "second"];

/// Scores the first and the second half of one trial (no resonance: median frequency and
/// average amplitude only).
pub fn half_scores(x: &Input<'_>, window_hz: f64, method: Method) -> Result<[Score; 2], Error> {
    let n = x.fx.len();
    if x.fy.len() != n {
        return Err(Error::invalid(
            "fy",
            x.fy.len(),
            &format!("must have as many samples as fx ({n})"),
        ));
    }
    let mid = n / 2;
    let p = Params {
        task_frequency_hz: None,
        window_hz,
    };
    let part = |a: usize, b: usize| Input {
        sample_rate_hz: x.sample_rate_hz,
        fx: &x.fx[a..b],
        fy: &x.fy[a..b],
        lifted: x.lifted.map(|m| &m[a.min(m.len())..b.min(m.len())]),
        green: x.green.map(|m| &m[a.min(m.len())..b.min(m.len())]),
    };
    Ok([
        score(&part(0, mid), &p, method)?,
        score(&part(mid, n), &p, method)?,
    ])
}

/// One object-hit trial's two half scores, by subject and arm.
#[derive(Debug, Clone, PartialEq)]
pub struct HalfTrial {
    pub subject: String,
    /// The arm's level, e.g. "nonparetic" or "paretic".
    pub arm: String,
    /// Median frequency of the first and second half, Hz.
    pub median_hz: [f64; 2],
}

impl HalfTrial {
    /// A trial's row from its [`half_scores`]; an excluded half is refused, naming it.
    pub fn from_scores(subject: &str, arm: &str, halves: &[Score; 2]) -> Result<Self, Error> {
        for (h, s) in HALVES.iter().zip(halves) {
            if let Some(why) = &s.excluded {
                return Err(Error::invalid(
                    &format!("{subject}.{arm}.{h}_half"),
                    "excluded",
                    &format!("the half has no median frequency: {why}"),
                ));
            }
        }
        Ok(HalfTrial {
            subject: subject.into(),
            arm: arm.into(),
            median_hz: [halves[0].median_frequency_hz, halves[1].median_frequency_hz],
        })
    }
}

/// The 2 x 2 repeated-measures ANOVA of median frequency with arm and trial half as factors.
/// Needs at least two subjects, each with both arms (exactly two arm levels in all).
pub fn object_hit_anova(trials: &[HalfTrial]) -> Result<RmAnova, Error> {
    let mut arms: Vec<&str> = trials.iter().map(|t| t.arm.as_str()).collect();
    arms.sort_unstable();
    arms.dedup();
    if arms.len() != 2 {
        return Err(Error::invalid(
            "arm",
            format!("{arms:?}"),
            "the object-hit analysis compares exactly two arms",
        ));
    }
    let mut rows = Vec::with_capacity(2 * trials.len());
    for (i, t) in trials.iter().enumerate() {
        for (h, v) in HALVES.iter().zip(t.median_hz) {
            if !v.is_finite() {
                return Err(Error::invalid(
                    &format!("trials[{i}].median_hz"),
                    v,
                    "must be finite",
                ));
            }
            rows.push(Row {
                subject: t.subject.clone(),
                levels: vec![t.arm.clone(), (*h).to_string()],
                value: v,
            });
        }
    }
    let table = LongTable::new(vec![ARM_FACTOR.into(), HALF_FACTOR.into()], rows)?;
    let design = WithinDesign::from_table(&table, Duplicates::Mean)?;
    rm_anova(&design)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(n: usize, fs: f64, f: &dyn Fn(f64) -> f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let mut s = seed;
        let mut noise = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                let ph = std::f64::consts::TAU * f(t) * t;
                (ph.sin() + 0.2 * noise(), ph.cos() + 0.2 * noise())
            })
            .unzip()
    }

    #[test]
    fn halves_are_the_batch_method_on_each_half() {
        let fs = 200.0;
        // A chirp-like trial: 0.8 Hz in the first half, 2.2 Hz in the second.
        let n = 4001;
        let (fx, fy) = tone(n, fs, &|t| if t < 10.0 { 0.8 } else { 2.2 }, 1);
        let lifted = vec![1.0; n];
        let x = Input {
            sample_rate_hz: fs,
            fx: &fx,
            fy: &fy,
            lifted: Some(&lifted),
            green: None,
        };
        let [a, b] = half_scores(&x, 1.0, Method::Standard).unwrap();
        let p = Params {
            task_frequency_hz: None,
            window_hz: 1.0,
        };
        let first = score(
            &Input {
                sample_rate_hz: fs,
                fx: &fx[..2000],
                fy: &fy[..2000],
                lifted: Some(&lifted[..2000]),
                green: None,
            },
            &p,
            Method::Standard,
        )
        .unwrap();
        assert_eq!(a.samples, 2000);
        assert_eq!(b.samples, 2001);
        assert_eq!(a.median_frequency_hz, first.median_frequency_hz);
        assert!(a.median_frequency_hz < 1.2 && b.median_frequency_hz > 1.8);
        // A half with the arm down throughout is excluded and refused by name.
        let mut down = lifted.clone();
        down[2000..].iter_mut().for_each(|v| *v = 0.0);
        let h = half_scores(
            &Input {
                lifted: Some(&down),
                ..x
            },
            1.0,
            Method::Standard,
        )
        .unwrap();
        let e = HalfTrial::from_scores("S1", "paretic", &h).unwrap_err();
        assert!(e.to_string().starts_with("S1.paretic.second_half"), "{e}");
    }

    /// R reference (scripts/reference/object_hit_r.R, R 4.2.2): `aov(mf ~ Arm * Half +
    /// Error(Subject / (Arm * Half)))` on the data below.
    #[test]
    fn the_anova_matches_r_aov_with_error_strata() {
        // (subject, arm, first-half median, second-half median), from the script.
        let data = [
            ("S1", [1.10, 1.62], [1.02, 1.41]),
            ("S2", [0.95, 1.55], [0.91, 1.30]),
            ("S3", [1.21, 1.80], [1.05, 1.52]),
            ("S4", [1.03, 1.49], [1.00, 1.38]),
            ("S5", [0.88, 1.71], [0.90, 1.44]),
            ("S6", [1.15, 1.66], [0.97, 1.29]),
        ];
        let mut trials = Vec::new();
        for (s, non, par) in data {
            trials.push(HalfTrial {
                subject: s.into(),
                arm: "nonparetic".into(),
                median_hz: non,
            });
            trials.push(HalfTrial {
                subject: s.into(),
                arm: "paretic".into(),
                median_hz: par,
            });
        }
        let a = object_hit_anova(&trials).unwrap();
        let names: Vec<&str> = a.effects.iter().map(|e| e.effect.as_str()).collect();
        assert_eq!(names, ["Arm", "Half", "Arm:Half"]);
        // F and p from R (printed with 15 significant digits by the script).
        let want = R_REFERENCE;
        for (e, (f, p)) in a.effects.iter().zip(want) {
            assert!(
                (e.f - f).abs() <= 1e-8 * f.abs(),
                "{}: {} vs {f}",
                e.effect,
                e.f
            );
            assert!(
                (e.p - p).abs() <= 1e-8 * p.abs().max(1e-12),
                "{}: {} vs {p}",
                e.effect,
                e.p
            );
            assert_eq!((e.dfn, e.dfd), (1.0, 5.0));
        }
        // One arm only, or a subject without the other arm, is refused by name.
        let e = object_hit_anova(&trials[..1]).unwrap_err();
        assert!(e.to_string().starts_with("arm = "), "{e}");
        let e = object_hit_anova(&trials[..trials.len() - 1]).unwrap_err();
        assert!(matches!(e, Error::InvalidArgument(_)), "{e}");
        let mut nan = trials.clone();
        nan[3].median_hz[1] = f64::NAN;
        let e = object_hit_anova(&nan).unwrap_err();
        assert!(
            e.to_string().starts_with("trials[3].median_hz = NaN"),
            "{e}"
        );
    }

    const R_REFERENCE: [(f64, f64); 3] = [
        (30.1633165829147, 0.00273223456669435),
        (147.63779527559, 6.6726467539623e-05),
        (30.3146853146849, 0.00270238547808081),
    ];
}
