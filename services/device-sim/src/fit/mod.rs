//! Fitting the simulated population to the lab's recorded people (`dyad simulate fit`).
//!
//! What is fitted: the population's parameters that mean something (timing, lag,
//! bandwidth, noise, strength, and how each scales with UE-FMA, arm and loading; see
//! [`FITTED`]), never one number per condition. The other parameters keep their values.
//!
//! How: [`simulate::Design`] runs the lab's conditions with simulated people who have the
//! data's UE-FMA scores; [`stats::loss`] compares them with the recordings (group median and
//! IQR of energy@resonance per severity x arm x loading x resonance over 0.04 and 0.08, mean
//! normalized spectra per severity x arm x resonance over 10 % and their peak's position
//! over one bin, the able-bodied haptic and still-ball ratios over 20 %, each squared and
//! averaged per kind), and COBYLA (the `cobyla` crate: derivative-free, with bounds) searches
//! the fitted parameters, mapped to [0, 1] between their bounds. Every candidate is run on
//! the same simulated people and noise (common random numbers), so the search follows the
//! parameters, not the luck of the draw; the whole fit is deterministic given its seed.

pub mod data;
pub mod simulate;
pub mod stats;

use serde::Serialize;

use crate::human::{MODEL_VERSION, Population, PopulationParams};
use data::{LabData, Subject};
use simulate::Design;
use stats::{Comparison, Observed};

/// A fitted parameter: its name, how to read and write it, and its bounds.
pub struct Fitted {
    pub name: &'static str,
    pub get: fn(&PopulationParams) -> f64,
    pub set: fn(&mut PopulationParams, f64),
    pub lo: f64,
    pub hi: f64,
}

macro_rules! fitted {
    ($field:ident, $lo:expr, $hi:expr) => {
        Fitted {
            name: stringify!($field),
            get: |p| p.$field,
            set: |p, v| p.$field = v,
            lo: $lo,
            hi: $hi,
        }
    };
}

/// The parameters the fit estimates, with bounds that keep them physiological.
pub const FITTED: [Fitted; 21] = [
    fitted!(visual_delay_s, 0.12, 0.35),
    fitted!(prediction_fraction, 0.3, 1.0),
    fitted!(tempo_bias, 0.0, 0.3),
    fitted!(lock_gain_hz, 0.3, 3.0),
    fitted!(phase_diffusion_visual, 1.0, 30.0),
    fitted!(phase_diffusion_haptic, 0.1, 8.0),
    fitted!(haptic_bandwidth_hz, 1.0, 3.5),
    fitted!(cap_loss_at_full_impairment, 0.3, 1.5),
    fitted!(cap_loss_exponent, 0.8, 3.0),
    fitted!(load_impaired, 0.0, 2.0),
    fitted!(nonparetic_share, 0.0, 0.6),
    fitted!(ball_damping_per_cycle, 0.05, 0.6),
    fitted!(reach_frequency_hz, 0.6, 1.8),
    fitted!(noise_signal_fraction, 0.01, 0.2),
    fitted!(noise_floor_n, 0.01, 0.4),
    fitted!(settle_dwell_cycles, 0.2, 3.0),
    fitted!(motor_cutoff_ratio, 0.3, 2.0),
    fitted!(reach_smoothing_s, 0.0, 0.5),
    // v7: the person-to-person spread of strength and the settling push's shape.
    fitted!(strength_spread, 0.0, 0.8),
    fitted!(push_harmonic, 0.0, 1.5),
    fitted!(push_harmonic_corner_hz, 0.3, 3.0),
];

/// How a fit runs.
#[derive(Debug, Clone, Serialize)]
pub struct FitOptions {
    /// Seeds the simulated people and trials of every candidate.
    pub seed: u64,
    /// Objective evaluations COBYLA may spend.
    pub max_evaluations: usize,
    /// Simulated trials per person and condition while fitting.
    pub stroke_trials: usize,
    /// Simulated able-bodied people and attempts per condition.
    pub able_people: usize,
    pub able_trials: usize,
    /// Also fit to the thesis's trends this data does not measure (chapter 2's open-loop
    /// peak, chapter 3's percent loss: [`stats::trend_terms`]), so that a fit can hold the
    /// 30-seed sweep.
    pub trends: bool,
    /// Designs the objective averages over: the loss is the mean of the losses of designs
    /// seeded `seed`, `seed + 1`, ... (other simulated people and noise each), so that the
    /// search is not chasing one draw's noise. 1 is the single design of earlier fits, to
    /// the bit.
    pub seeds: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            seed: 1,
            max_evaluations: 150,
            stroke_trials: 2,
            able_people: 4,
            able_trials: 1,
            trends: false,
            seeds: 1,
        }
    }
}

/// What a fit found.
#[derive(Debug, Clone)]
pub struct FitResult {
    pub population: Population,
    pub loss: f64,
    pub start_loss: f64,
    pub evaluations: usize,
}

fn to_unit(p: &PopulationParams) -> Vec<f64> {
    FITTED
        .iter()
        .map(|f| (((f.get)(p) - f.lo) / (f.hi - f.lo)).clamp(0.0, 1.0))
        .collect()
}

fn from_unit(base: &PopulationParams, x: &[f64]) -> PopulationParams {
    let mut p = *base;
    for (f, u) in FITTED.iter().zip(x) {
        (f.set)(&mut p, f.lo + u.clamp(0.0, 1.0) * (f.hi - f.lo));
    }
    p
}

/// The design a fit simulates for `subjects`.
pub fn design(subjects: Vec<Subject>, o: &FitOptions) -> Design {
    Design {
        subjects,
        stroke_trials: o.stroke_trials,
        able_people: o.able_people,
        able_trials: o.able_trials,
        seed: o.seed,
        trends: o.trends,
    }
}

/// The designs a fit's objective averages over ([`FitOptions::seeds`]): the first is
/// [`design`]'s, the k-th seeded `seed + k`.
pub fn designs(subjects: &[Subject], o: &FitOptions) -> Vec<Design> {
    (0..o.seeds.max(1))
        .map(|k| {
            let mut one = o.clone();
            one.seed = o.seed.wrapping_add(k as u64);
            design(subjects.to_vec(), &one)
        })
        .collect()
}

/// The fit's objective for `population`: the mean over `designs` of [`stats::loss`] (one
/// design: its loss exactly).
pub fn objective(real: &Observed, designs: &[Design], population: &Population) -> f64 {
    let everyone = |_: &str| true;
    let losses: Vec<f64> = designs
        .iter()
        .map(|d| stats::loss(real, &d.run(population), &everyone))
        .collect();
    if losses.len() == 1 {
        losses[0]
    } else {
        stats::mean(&losses)
    }
}

/// Fits the population to `data`, starting from `start`. `progress` sees every evaluation
/// (its number and loss).
pub fn fit(
    data: &LabData,
    start: &Population,
    o: &FitOptions,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<FitResult, String> {
    if o.max_evaluations < FITTED.len() + 2 {
        return Err(format!(
            "max evaluations {}: COBYLA needs at least {}",
            o.max_evaluations,
            FITTED.len() + 2
        ));
    }
    if o.stroke_trials == 0 {
        return Err("stroke trials per condition: must be at least 1".into());
    }
    if o.seeds == 0 {
        return Err("seeds: must be at least 1".into());
    }
    let real = Observed::from_lab(data);
    let ds = designs(&data.subjects(), o);
    let base = start.params;
    let evaluate = |x: &[f64]| {
        let mut pop = start.clone();
        pop.params = from_unit(&base, x);
        objective(&real, &ds, &pop)
    };
    let x0 = to_unit(&base);
    let start_loss = evaluate(&x0);
    let count = std::cell::Cell::new(0usize);
    let best = std::cell::RefCell::new((start_loss, x0.clone()));
    let progress = std::cell::RefCell::new(progress);
    let objective = |x: &[f64], _: &mut ()| {
        let l = evaluate(x);
        count.set(count.get() + 1);
        let mut b = best.borrow_mut();
        if l < b.0 {
            *b = (l, x.to_vec());
        }
        (progress.borrow_mut())(count.get(), l);
        l
    };
    let bounds = vec![(0.0, 1.0); FITTED.len()];
    let no_constraints: &[fn(&[f64], &mut ()) -> f64] = &[];
    // Whatever COBYLA reports (it may stop on its evaluation budget), the best candidate it
    // evaluated is the answer.
    let _ = cobyla::minimize(
        objective,
        &x0,
        &bounds,
        no_constraints,
        (),
        o.max_evaluations,
        cobyla::RhoBeg::All(0.15),
        Some(cobyla::StopTols {
            xtol_rel: 1e-3,
            ..Default::default()
        }),
    );
    let (loss, x) = best.into_inner();
    let mut population = start.clone();
    population.model = MODEL_VERSION.into();
    population.params = from_unit(&base, &x);
    Ok(FitResult {
        population,
        loss,
        start_loss,
        evaluations: count.get() + 1,
    })
}

/// Simulates the data's design with `population` on fresh seeds (`seed`, with
/// `stroke_trials` per condition) and compares it with the recordings.
pub fn compare(data: &LabData, population: &Population, o: &FitOptions) -> Comparison {
    compare_with_trends(data, population, o).0
}

/// The simulated trends beyond the data (a design run with `trends`).
#[derive(Debug, Clone, Serialize)]
pub struct Trends {
    /// Chapter 2's open-loop peak per simulated able-bodied person, Hz.
    pub open_loop_peaks_hz: Vec<f64>,
    /// Chapter 3's median percent loss at 1, 1.5, 2.5 Hz (haptics on).
    pub loss_moderate_severe: [f64; 3],
    pub loss_mild: [f64; 3],
    /// Their loss term ([`stats::trend_terms`]).
    pub loss_term: f64,
}

impl Trends {
    pub fn of(sim: &Observed) -> Trends {
        let loss = |mild: bool| std::array::from_fn(|r| stats::percent_loss_median(sim, mild, r));
        Trends {
            open_loop_peaks_hz: sim.open_loop_peaks_hz.clone(),
            loss_moderate_severe: loss(false),
            loss_mild: loss(true),
            loss_term: stats::trend_terms(sim),
        }
    }
}

/// [`compare`], and the design's trends (run when `o.trends`).
pub fn compare_with_trends(
    data: &LabData,
    population: &Population,
    o: &FitOptions,
) -> (Comparison, Trends) {
    let real = Observed::from_lab(data);
    let sim = design(data.subjects(), o).run(population);
    (Comparison::new(&real, &sim, &|_| true), Trends::of(&sim))
}

/// One fold of leave-one-person-out: the error on the person left out.
#[derive(Debug, Clone, Serialize)]
pub struct HeldOut {
    pub subject: String,
    pub ue_fma: u32,
    /// |simulated - real| median energy@resonance per arm x resonance (both loadings) of
    /// the person left out, and their median.
    pub group_errors: Vec<f64>,
    pub median_error: f64,
    /// The fold's fitted parameters.
    pub params: PopulationParams,
}

/// Leave-one-person-out: for each stroke survivor, fit on the others (from `start`), then
/// simulate that person (their UE-FMA, fresh seeds from `check`) and compare with their own
/// recordings.
pub fn leave_one_out(
    data: &LabData,
    start: &Population,
    o: &FitOptions,
    check: &FitOptions,
    progress: &mut dyn FnMut(&str, usize, f64),
) -> Result<Vec<HeldOut>, String> {
    let mut out = Vec::new();
    for s in data.subjects() {
        let train = data.filter_subjects(|c| c != s.code);
        let fold = fit(&train, start, o, &mut |i, l| progress(&s.code, i, l))?;
        let one = data.filter_subjects(|c| c == s.code);
        let real = Observed::from_lab(&one);
        let sim = design(vec![s.clone()], check).run(&fold.population);
        let mut errs = Vec::new();
        for arm in 0..2 {
            for r in 0..data::STROKE_RESONANCES_HZ.len() {
                let re = real.group_energies(s.mild(), arm, None, r, &|_| true);
                let se = sim.group_energies(s.mild(), arm, None, r, &|_| true);
                if !re.is_empty() {
                    errs.push((stats::quantile(&se, 0.5) - stats::quantile(&re, 0.5)).abs());
                }
            }
        }
        out.push(HeldOut {
            subject: s.code.clone(),
            ue_fma: s.ue_fma,
            median_error: stats::quantile(&errs, 0.5),
            group_errors: errs,
            params: fold.population.params,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_objective_averages_over_designs_seeded_one_after_the_other() {
        let subjects = vec![Subject {
            code: "S".into(),
            ue_fma: 40,
        }];
        let one = FitOptions::default();
        let ds = designs(&subjects, &one);
        // One seed: the single design of earlier fits, seeded as before.
        assert_eq!(ds.len(), 1);
        assert_eq!(ds[0].seed, one.seed);
        let d = design(subjects.clone(), &one);
        assert_eq!(
            (ds[0].stroke_trials, ds[0].able_people, ds[0].trends),
            (d.stroke_trials, d.able_people, d.trends)
        );
        let three = FitOptions {
            seed: 7,
            seeds: 3,
            ..FitOptions::default()
        };
        let seeds: Vec<u64> = designs(&subjects, &three).iter().map(|d| d.seed).collect();
        assert_eq!(seeds, vec![7, 8, 9]);
    }

    #[test]
    fn the_unit_map_round_trips_inside_the_bounds() {
        let p = PopulationParams::thesis_tuned();
        let back = from_unit(&p, &to_unit(&p));
        for f in &FITTED {
            let (a, b) = ((f.get)(&p), (f.get)(&back));
            assert!(
                (a.clamp(f.lo, f.hi) - b).abs() < 1e-12,
                "{}: {a} -> {b}",
                f.name
            );
            assert!(f.lo < f.hi, "{}", f.name);
        }
    }
}
