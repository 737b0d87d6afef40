//! Runs a simulated thesis cohort through the assessment library and reduces it to the
//! numbers the calibration test checks (shared by `tests/calibration.rs` and
//! `examples/calibrate.rs`).

#![allow(dead_code)]
// Index loops over the small fixed condition grids read more plainly than zips here.
#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

use dyad_assessment::spectrum::combine;
use dyad_assessment::stats::ttest::{TTestKind, t_test};
use dyad_assessment::{Input, Method, Params, Score, Spectrum};
use dyad_device_sim::cohort::{Member, thesis_cohort};
use dyad_device_sim::human::Population;
use dyad_device_sim::trial::{
    ArmRole, BallMotion, Conditions, Group, ParticipantSpec, Recording, Side, TaskKind, TrialSpec,
    run_trial,
};

/// Window of the validation study (thesis ch. 2: +-0.2 Hz, the platform's default) and the
/// stroke study (+-0.3 Hz).
pub use dyad_proto::study::DEFAULT_WINDOW_HZ as W_VALIDATION;
/// The study's four ball-in-bowl resonances.
pub use dyad_proto::study::RESONANCES_HZ as FREQS;
pub const W_STROKE: f64 = 0.6;
/// Ball-in-bowl attempts per stroke condition (arm x loading x frequency).
pub const STROKE_ATTEMPTS: usize = 2;

fn spec(
    m: &Member,
    task: TaskKind,
    f0: f64,
    haptics: bool,
    ball: BallMotion,
    role: ArmRole,
    loading: f64,
    seed: u64,
    population: &Population,
) -> TrialSpec {
    let side = match (role, m.paretic_side) {
        (ArmRole::Paretic, Some(s)) => s,
        (ArmRole::Nonparetic, Some(Side::Left)) => Side::Right,
        (ArmRole::Nonparetic, Some(Side::Right)) => Side::Left,
        _ => Side::Right,
    };
    let mut spec = TrialSpec::new(
        Conditions {
            task,
            resonance_hz: f0,
            haptics,
            ball,
            side,
            arm_role: role,
            loading_fraction: loading,
            duration_s: 0.0,
        },
        ParticipantSpec {
            group: m.group,
            ue_fma: m.ue_fma,
            seed,
            person_seed: Some(m.person_seed),
        },
    );
    spec.population = population.clone();
    spec
}

pub fn score(rec: &Recording, f0: f64, w: f64) -> Score {
    let input = Input {
        sample_rate_hz: rec.sample_rate_hz,
        fx: rec.channel("fx").unwrap_or_default(),
        fy: rec.channel("fy").unwrap_or_default(),
        lifted: rec.channel("lifted"),
        green: rec.channel("green"),
    };
    dyad_assessment::score(&input, &Params::resonant(f0, w), Method::Standard)
        .expect("scorable recording")
}

/// Spectra summed and renormalized to unit energy (SPEC §3, percent loss), as the
/// assessment library combines them.
pub fn pooled(spectra: &[Spectrum]) -> Spectrum {
    combine("spectra", spectra).expect("same grid")
}

pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Peak frequency of the x force over (0.5, 10] Hz (the population fit's, so its open-loop
/// term and these checks read the same number).
pub use dyad_device_sim::fit::simulate::peak_frequency;

/// Every number the calibration test checks, for one cohort seed.
#[derive(Debug, Clone, Default)]
pub struct CohortReport {
    /// Able-bodied, mean over people: [haptics off, on][task f0 index][frequency index].
    pub energy_at_frequency: [[[f64; 4]; 4]; 2],
    /// Able-bodied mean energy@resonance, moving ball: [haptics off, on][f0 index].
    pub able_e_at_r: [[f64; 4]; 2],
    /// Able-bodied mean energy@resonance with a still ball (haptics on).
    pub able_still_e_at_r: [f64; 4],
    /// Median percent loss at 1, 1.5, 2.5 Hz: moderate-severe, mild.
    pub loss_moderate_severe: [f64; 3],
    pub loss_mild: [f64; 3],
    pub losses_moderate_severe: Vec<[f64; 3]>,
    pub losses_mild: Vec<[f64; 3]>,
    /// Nail-and-hammer median of the trials' median frequencies: all nonparetic arms,
    /// moderate-severe paretic, mild paretic.
    pub nail_nonparetic_hz: f64,
    pub nail_moderate_severe_paretic_hz: f64,
    pub nail_mild_paretic_hz: f64,
    /// Two-sided p of the thesis's comparisons of nail-and-hammer median frequency (§3.5.2):
    /// mild survivors' paretic against their nonparetic arms, paired by person and loading;
    /// moderate-severe paretic against mild paretic trials (Welch). NaN when a test could
    /// not be computed (too few trials, no variance).
    pub nail_mild_paired_p: f64,
    pub nail_mild_vs_moderate_severe_p: f64,
    /// Mean of mild paretic minus moderate-severe paretic trial medians, Hz.
    pub nail_mild_minus_moderate_severe_hz: f64,
    /// Open-loop peak frequency per able-bodied person.
    pub open_loop_peaks_hz: Vec<f64>,
    pub trials: usize,
    /// Every nail-and-hammer trial, in the order run.
    pub nail_trials: Vec<NailTrial>,
    /// Their spectra, in the same order.
    pub nail_spectra: Vec<Spectrum>,
}

/// Runs `jobs` on two threads (the machine has 2 cores), keeping order.
fn par_map<T: Send, R: Send>(jobs: Vec<T>, f: impl Fn(T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(4);
    let mut slots: Vec<Option<R>> = (0..jobs.len()).map(|_| None).collect();
    let chunks: Vec<Vec<(usize, T)>> = {
        let mut c: Vec<Vec<(usize, T)>> = (0..threads).map(|_| Vec::new()).collect();
        for (i, j) in jobs.into_iter().enumerate() {
            c[i % threads].push((i, j));
        }
        c
    };
    let results: Vec<Vec<(usize, R)>> = std::thread::scope(|s| {
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                s.spawn(|| {
                    chunk
                        .into_iter()
                        .map(|(i, j)| (i, f(j)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("worker"))
            .collect()
    });
    for r in results.into_iter().flatten() {
        slots[r.0] = Some(r.1);
    }
    slots
        .into_iter()
        .map(|s| s.expect("every job ran"))
        .collect()
}

#[derive(Clone, Copy)]
enum Job {
    Able {
        who: usize,
        f: usize,
        haptics: bool,
        ball: BallMotion,
    },
    Stroke {
        who: usize,
        f: usize,
        role: ArmRole,
        loading: usize,
    },
    Nail {
        who: usize,
        role: ArmRole,
        loading: usize,
    },
    OpenLoop {
        who: usize,
    },
}

/// [`run_cohort_with`] with the shipped default population.
pub fn run_cohort(seed: u64) -> CohortReport {
    run_cohort_with(seed, &Population::default())
}

/// One whole simulated study of `seed` with the participants drawn from `population`.
pub fn run_cohort_with(seed: u64, population: &Population) -> CohortReport {
    run_cohort_part(seed, population, false)
}

/// The nail-and-hammer trials of [`run_cohort_with`] only, with the same trial seeds (the
/// nail fields of the report; the others are left empty): for tuning the hammering model
/// (`examples/nail_probe.rs`).
pub fn run_nail_only(seed: u64, population: &Population) -> CohortReport {
    run_cohort_part(seed, population, true)
}

/// One nail-and-hammer trial of a cohort: who (index among the stroke survivors), UE-FMA,
/// arm, loading, median frequency.
pub type NailTrial = (usize, u32, ArmRole, f64, f64);

fn run_cohort_part(seed: u64, population: &Population, nail_only: bool) -> CohortReport {
    let cohort = thesis_cohort(seed);
    let able: Vec<Member> = cohort
        .iter()
        .filter(|m| m.group == Group::AbleBodied)
        .cloned()
        .collect();
    let stroke: Vec<Member> = cohort
        .iter()
        .filter(|m| m.group == Group::Stroke)
        .cloned()
        .collect();
    let loadings = [0.0, 0.35];
    let stroke_freqs = [1.0, 1.5, 2.5];
    let mut jobs = Vec::new();
    for who in 0..able.len() {
        for f in 0..4 {
            for haptics in [false, true] {
                jobs.push(Job::Able {
                    who,
                    f,
                    haptics,
                    ball: BallMotion::Moving,
                });
            }
            jobs.push(Job::Able {
                who,
                f,
                haptics: true,
                ball: BallMotion::Still,
            });
        }
        jobs.push(Job::OpenLoop { who });
    }
    for who in 0..stroke.len() {
        for role in [ArmRole::Paretic, ArmRole::Nonparetic] {
            for loading in 0..2 {
                for f in 0..3 {
                    // Two attempts per condition (the study had nine), pooled with the
                    // loading levels into each arm's spectrum.
                    for _ in 0..STROKE_ATTEMPTS {
                        jobs.push(Job::Stroke {
                            who,
                            f,
                            role,
                            loading,
                        });
                    }
                }
                jobs.push(Job::Nail { who, role, loading });
            }
        }
    }
    let trial_seed = |i: u64| dyad_kit::rng::derive_seed(seed ^ 0x5EED, i);
    let indexed: Vec<(u64, Job)> = jobs
        .into_iter()
        .enumerate()
        .map(|(i, j)| (trial_seed(i as u64), j))
        .filter(|(_, j)| !nail_only || matches!(j, Job::Nail { .. }))
        .collect();
    let n = indexed.len();
    let results = par_map(indexed, |(s, job)| match job {
        Job::Able {
            who,
            f,
            haptics,
            ball,
        } => {
            let rec = run_trial(&spec(
                &able[who],
                TaskKind::BallInBowl,
                FREQS[f],
                haptics,
                ball,
                ArmRole::Unaffected,
                0.0,
                s,
                population,
            ))
            .expect("trial");
            (job, Some(score(&rec, FREQS[f], W_VALIDATION)), 0.0)
        }
        Job::Stroke {
            who,
            f,
            role,
            loading,
        } => {
            let rec = run_trial(&spec(
                &stroke[who],
                TaskKind::BallInBowl,
                stroke_freqs[f],
                true,
                BallMotion::Moving,
                role,
                loadings[loading],
                s,
                population,
            ))
            .expect("trial");
            (job, Some(score(&rec, stroke_freqs[f], W_STROKE)), 0.0)
        }
        Job::Nail { who, role, loading } => {
            let rec = run_trial(&spec(
                &stroke[who],
                TaskKind::NailAndHammer,
                0.0,
                true,
                BallMotion::Moving,
                role,
                loadings[loading],
                s,
                population,
            ))
            .expect("trial");
            let sc = score(&rec, 2.0, W_STROKE);
            let m = sc.median_frequency_hz;
            (job, Some(sc), m)
        }
        Job::OpenLoop { who } => {
            let rec = run_trial(&spec(
                &able[who],
                TaskKind::OpenLoop,
                0.0,
                false,
                BallMotion::Moving,
                ArmRole::Unaffected,
                0.0,
                s,
                population,
            ))
            .expect("trial");
            (job, None, peak_frequency(&rec))
        }
    });
    let mut r = CohortReport {
        trials: n,
        ..Default::default()
    };
    let mut ef: Vec<Vec<Vec<[f64; 4]>>> = vec![vec![Vec::new(); 4]; 2];
    let mut er: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); 4]; 2];
    let mut still: Vec<Vec<f64>> = vec![Vec::new(); 4];
    // stroke spectra: [who][role 0 paretic 1 nonparetic][f] -> spectra of both loadings
    let mut spectra: Vec<Vec<Vec<Vec<Spectrum>>>> =
        vec![vec![vec![Vec::new(); 3]; 2]; stroke.len()];
    let (mut nail_np, mut nail_ms, mut nail_mild) = (Vec::new(), Vec::new(), Vec::new());
    // Mild survivors' trials by (person, loading): [paretic, nonparetic].
    let mut nail_mild_pairs: std::collections::BTreeMap<(usize, usize), [f64; 2]> =
        Default::default();
    for (job, sc, value) in results {
        match job {
            Job::Able {
                f, haptics, ball, ..
            } => {
                let sc = sc.expect("score");
                match ball {
                    BallMotion::Moving => {
                        ef[usize::from(haptics)][f].push(sc.energy_at_frequency.map(|e| e.1));
                        er[usize::from(haptics)][f].push(sc.energy_at_resonance.unwrap_or(0.0));
                    }
                    BallMotion::Still => still[f].push(sc.energy_at_resonance.unwrap_or(0.0)),
                }
            }
            Job::Stroke { who, f, role, .. } => {
                let sc = sc.expect("score");
                let ri = usize::from(role == ArmRole::Nonparetic);
                spectra[who][ri][f].push(sc.spectrum);
            }
            Job::Nail { who, role, loading } => {
                if let Some(sc) = sc {
                    r.nail_spectra.push(sc.spectrum);
                }
                r.nail_trials
                    .push((who, stroke[who].ue_fma, role, loadings[loading], value));
                if stroke[who].mild() {
                    let i = usize::from(role == ArmRole::Nonparetic);
                    nail_mild_pairs
                        .entry((who, loading))
                        .or_insert([f64::NAN; 2])[i] = value;
                }
                match role {
                    ArmRole::Nonparetic => nail_np.push(value),
                    _ if stroke[who].moderate_severe() => nail_ms.push(value),
                    _ => nail_mild.push(value),
                }
            }
            Job::OpenLoop { .. } => r.open_loop_peaks_hz.push(value),
        }
    }
    for h in 0..2 {
        for f in 0..4 {
            for k in 0..4 {
                let v: Vec<f64> = ef[h][f].iter().map(|e| e[k]).collect();
                r.energy_at_frequency[h][f][k] = mean(&v);
            }
            r.able_e_at_r[h][f] = mean(&er[h][f]);
        }
    }
    for f in 0..4 {
        r.able_still_e_at_r[f] = mean(&still[f]);
    }
    for (who, m) in stroke.iter().enumerate() {
        if nail_only {
            break;
        }
        let mut loss = [0.0; 3];
        for (f, f0) in stroke_freqs.iter().enumerate() {
            let e = |ri: usize| pooled(&spectra[who][ri][f]).energy_within(*f0, W_STROKE);
            let (p, np) = (e(0), e(1));
            loss[f] = (np - p) / np * 100.0;
        }
        if m.moderate_severe() {
            r.losses_moderate_severe.push(loss);
        } else {
            r.losses_mild.push(loss);
        }
    }
    for f in 0..3 {
        r.loss_moderate_severe[f] = median(
            &r.losses_moderate_severe
                .iter()
                .map(|l| l[f])
                .collect::<Vec<_>>(),
        );
        r.loss_mild[f] = median(&r.losses_mild.iter().map(|l| l[f]).collect::<Vec<_>>());
    }
    r.nail_nonparetic_hz = median(&nail_np);
    r.nail_moderate_severe_paretic_hz = median(&nail_ms);
    r.nail_mild_paretic_hz = median(&nail_mild);
    let (paretic, nonparetic): (Vec<f64>, Vec<f64>) =
        nail_mild_pairs.values().map(|p| (p[0], p[1])).unzip();
    r.nail_mild_paired_p =
        t_test(TTestKind::Paired, &paretic, &nonparetic, 0.95).map_or(f64::NAN, |t| t.p);
    let welch = t_test(TTestKind::Welch, &nail_mild, &nail_ms, 0.95);
    r.nail_mild_vs_moderate_severe_p = welch.as_ref().map_or(f64::NAN, |t| t.p);
    r.nail_mild_minus_moderate_severe_hz = welch.map_or(f64::NAN, |t| t.mean_difference);
    r
}

/// Every trend the calibration test asserts; the failures, described (empty when all hold).
pub fn check(r: &CohortReport) -> Vec<String> {
    let mut bad = check_trends(r);
    bad.extend(check_mild_nail(r));
    bad
}

/// The mild survivors' nail-and-hammer comparisons (checked since issue 8; the model was
/// tuned before they were), the failures described.
pub fn check_mild_nail(r: &CohortReport) -> Vec<String> {
    let mut bad = Vec::new();
    // Thesis §3.5.2: the moderate-severe survivors' paretic median frequency is
    // significantly lower than the mild survivors' (t = -7.2, p < 0.001), and for mild
    // stroke no primary metric differs significantly between the paretic and nonparetic
    // arm. The same two tests on the simulated trials, at the 5 % level.
    // Both comparisons are false for NaN (a test that could not be computed fails).
    let above =
        r.nail_mild_minus_moderate_severe_hz > 0.0 && r.nail_mild_vs_moderate_severe_p < 0.05;
    if !above {
        bad.push(format!(
            "nail mild paretic {:.2} Hz not significantly above moderate-severe paretic {:.2} Hz \
             (mean difference {:.2} Hz, Welch p = {:.3})",
            r.nail_mild_paretic_hz,
            r.nail_moderate_severe_paretic_hz,
            r.nail_mild_minus_moderate_severe_hz,
            r.nail_mild_vs_moderate_severe_p
        ));
    }
    let not_different = r.nail_mild_paired_p >= 0.05;
    if !not_different {
        bad.push(format!(
            "nail mild paretic {:.2} Hz differs significantly from the nonparetic arms \
             (paired p = {:.3})",
            r.nail_mild_paretic_hz, r.nail_mild_paired_p
        ));
    }
    bad
}

/// Every trend checked before issue 8 (and every number finite), the failures described.
pub fn check_trends(r: &CohortReport) -> Vec<String> {
    let mut bad = Vec::new();
    // A NaN fails no comparison below, so every number must first be finite (and every
    // group present: an empty group's median is NaN).
    let mut numbers: Vec<(&str, f64)> = vec![
        ("nail nonparetic", r.nail_nonparetic_hz),
        (
            "nail moderate-severe paretic",
            r.nail_moderate_severe_paretic_hz,
        ),
        ("nail mild paretic", r.nail_mild_paretic_hz),
        ("nail mild paired p", r.nail_mild_paired_p),
        (
            "nail mild vs moderate-severe p",
            r.nail_mild_vs_moderate_severe_p,
        ),
        (
            "nail mild minus moderate-severe",
            r.nail_mild_minus_moderate_severe_hz,
        ),
    ];
    numbers.extend(
        r.energy_at_frequency
            .iter()
            .flatten()
            .flatten()
            .map(|e| ("E@F", *e)),
    );
    numbers.extend(r.able_e_at_r.iter().flatten().map(|e| ("E@R", *e)));
    numbers.extend(r.able_still_e_at_r.iter().map(|e| ("still E@R", *e)));
    numbers.extend(
        r.loss_moderate_severe
            .iter()
            .map(|e| ("moderate-severe loss", *e)),
    );
    numbers.extend(r.loss_mild.iter().map(|e| ("mild loss", *e)));
    numbers.extend(r.open_loop_peaks_hz.iter().map(|e| ("open-loop peak", *e)));
    for (name, v) in numbers {
        if !v.is_finite() {
            bad.push(format!("{name} = {v}: not finite"));
        }
    }
    if r.open_loop_peaks_hz.len() != 7 || r.losses_mild.len() != 4 {
        bad.push(format!(
            "groups: {} open-loop peaks (want 7), {} mild survivors (want 4)",
            r.open_loop_peaks_hz.len(),
            r.losses_mild.len()
        ));
    }
    for h in 0..2 {
        for f in 0..4 {
            let e = r.energy_at_frequency[h][f];
            for k in 0..4 {
                if k != f && e[f] <= e[k] {
                    bad.push(format!(
                        "haptics {h} task {} Hz: E@F {e:?} not peaked at resonance",
                        FREQS[f]
                    ));
                }
            }
        }
    }
    for f in 0..3 {
        if r.able_e_at_r[1][f] <= r.able_e_at_r[0][f] {
            bad.push(format!(
                "{} Hz: haptics do not raise E@R ({:.3} vs {:.3})",
                FREQS[f], r.able_e_at_r[1][f], r.able_e_at_r[0][f]
            ));
        }
    }
    for f in 0..4 {
        if r.able_still_e_at_r[f] >= r.able_e_at_r[1][f] {
            bad.push(format!(
                "{} Hz: still ball E@R {:.3} >= moving {:.3}",
                FREQS[f], r.able_still_e_at_r[f], r.able_e_at_r[1][f]
            ));
        }
    }
    let ms = r.loss_moderate_severe;
    let ranges = [(-10.0, 10.0), (0.0, 25.0), (25.0, 60.0)];
    for (i, (lo, hi)) in ranges.iter().enumerate() {
        if !(ms[i] >= *lo && ms[i] <= *hi) {
            bad.push(format!(
                "moderate-severe median loss at {} Hz = {:.1} % not in [{lo}, {hi}]",
                [1.0, 1.5, 2.5][i],
                ms[i]
            ));
        }
        if r.loss_mild[i].is_nan() || r.loss_mild[i].abs() > 15.0 {
            bad.push(format!(
                "mild median loss at {} Hz = {:.1} %",
                [1.0, 1.5, 2.5][i],
                r.loss_mild[i]
            ));
        }
    }
    if !(1.8..=2.3).contains(&r.nail_nonparetic_hz) {
        bad.push(format!(
            "nail nonparetic median frequency {:.2} Hz",
            r.nail_nonparetic_hz
        ));
    }
    if r.nail_moderate_severe_paretic_hz > r.nail_nonparetic_hz - 0.2 {
        bad.push(format!(
            "nail moderate-severe paretic {:.2} Hz not 0.2 Hz below nonparetic {:.2}",
            r.nail_moderate_severe_paretic_hz, r.nail_nonparetic_hz
        ));
    }
    for p in &r.open_loop_peaks_hz {
        if !(3.0..=5.0).contains(p) {
            bad.push(format!("open-loop peak {p:.2} Hz"));
        }
    }
    bad
}

/// How far each checked trend is from failing, one entry per trend (the same checks as
/// [`check_trends`] and [`check_mild_nail`], none loosened): the smallest distance over the
/// trend's instances to its threshold, in the trend's unit, positive when it holds and
/// negative when it misses (NaN when a number is not finite). The names say the unit.
pub fn margins(r: &CohortReport) -> Vec<(&'static str, f64)> {
    let min = |v: &[f64]| {
        if v.iter().any(|x| !x.is_finite()) {
            f64::NAN
        } else {
            v.iter().copied().fold(f64::INFINITY, f64::min)
        }
    };
    let band = |x: f64, lo: f64, hi: f64| (x - lo).min(hi - x);
    let mut peaked = Vec::new();
    for h in 0..2 {
        for f in 0..4 {
            let e = r.energy_at_frequency[h][f];
            for k in 0..4 {
                if k != f {
                    peaked.push(e[f] - e[k]);
                }
            }
        }
    }
    let haptics: Vec<f64> = (0..3)
        .map(|f| r.able_e_at_r[1][f] - r.able_e_at_r[0][f])
        .collect();
    let still: Vec<f64> = (0..4)
        .map(|f| r.able_e_at_r[1][f] - r.able_still_e_at_r[f])
        .collect();
    let ms = r.loss_moderate_severe;
    let mild: Vec<f64> = r.loss_mild.iter().map(|l| 15.0 - l.abs()).collect();
    let open: Vec<f64> = r
        .open_loop_peaks_hz
        .iter()
        .map(|p| band(*p, 3.0, 5.0))
        .collect();
    let welch = if r.nail_mild_minus_moderate_severe_hz > 0.0 {
        0.05 - r.nail_mild_vs_moderate_severe_p
    } else {
        -r.nail_mild_vs_moderate_severe_p.max(0.0) - f64::MIN_POSITIVE
    };
    vec![
        ("E@F peaked at resonance (E@F)", min(&peaked)),
        ("haptics raise E@R, 0.5-1.5 Hz (E@R)", min(&haptics)),
        ("still ball below moving (E@R)", min(&still)),
        (
            "mod-sev loss 1 Hz in [-10, 10] (%)",
            band(ms[0], -10.0, 10.0),
        ),
        ("mod-sev loss 1.5 Hz in [0, 25] (%)", band(ms[1], 0.0, 25.0)),
        (
            "mod-sev loss 2.5 Hz in [25, 60] (%)",
            band(ms[2], 25.0, 60.0),
        ),
        ("mild loss |x| <= 15 (%)", min(&mild)),
        (
            "nail nonparetic in [1.8, 2.3] (Hz)",
            band(r.nail_nonparetic_hz, 1.8, 2.3),
        ),
        (
            "nail mod-sev paretic 0.2 Hz below nonparetic (Hz)",
            r.nail_nonparetic_hz - 0.2 - r.nail_moderate_severe_paretic_hz,
        ),
        ("open-loop peak in [3, 5] (Hz)", min(&open)),
        ("mild nail above mod-sev, Welch p < 0.05 (p)", welch),
        (
            "mild nail paretic = nonparetic, paired p >= 0.05 (p)",
            r.nail_mild_paired_p - 0.05,
        ),
    ]
}
