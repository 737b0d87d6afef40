//! The lab's studies run with simulated people: the stroke study's ball-in-bowl conditions
//! (haptics off, ball moving, 2 arms x 2 loadings x 4 resonances) for people with the data's
//! UE-FMA scores, and the able-bodied study's conditions, scored as the lab scored them.
//!
//! Common random numbers: every person's traits and every trial's seed come from the design's
//! seed and the trial's place in the design only, never from the parameters, so two
//! candidate populations are compared on the same people and the same noise.

use dyad_assessment::spectrum::combine;
use dyad_assessment::{Input, Method, Params};
use dyad_kit::rng::derive_seed;

use crate::domain::{ArmRole, BallMotion, Group, Side, TaskKind};
use crate::fit::data::{AbleCondition, LOADINGS, SPECTRUM_BINS, STROKE_RESONANCES_HZ, Subject};
use crate::fit::stats::Observed;
use crate::human::Population;
use crate::trial::{Conditions, ParticipantSpec, Recording, TrialSpec, run_trial};

/// Window of the stroke study's energy@resonance (the data's README: w_f = 0.6 Hz).
pub const STROKE_WINDOW_HZ: f64 = 0.6;
/// Window of the able-bodied study (+-0.2 Hz).
pub const ABLE_WINDOW_HZ: f64 = dyad_proto::study::DEFAULT_WINDOW_HZ;
/// The resonances of chapter 3's percent loss (the thesis's stroke study, haptics on).
pub const CHAPTER3_RESONANCES_HZ: [f64; 3] = [1.0, 1.5, 2.5];

/// What to simulate.
#[derive(Debug, Clone)]
pub struct Design {
    /// The stroke survivors (code and UE-FMA).
    pub subjects: Vec<Subject>,
    /// Ball-in-bowl trials per person, arm, loading and resonance (the lab recorded 9).
    pub stroke_trials: usize,
    /// Simulated able-bodied people (the data has 4) and attempts per condition.
    pub able_people: usize,
    pub able_trials: usize,
    /// Seeds every person and trial (common random numbers across candidates).
    pub seed: u64,
    /// Also run what the thesis's trend sweep checks beyond this data (`docs/benchmarks.md`,
    /// "Calibration sweep"): chapter 2's open-loop test for every simulated able-bodied
    /// person, and chapter 3's haptics-on ball-in-bowl at 1, 1.5 and 2.5 Hz (one trial per
    /// arm and loading) for every stroke survivor, for its percent loss. These trials come
    /// after the others, whose seeds they leave as they were.
    pub trends: bool,
}

#[derive(Debug, Clone, Copy)]
enum Job {
    Stroke {
        who: usize,
        arm: usize,
        loading: usize,
        resonance: usize,
    },
    Able {
        who: usize,
        condition: AbleCondition,
        resonance: usize,
    },
    OpenLoop {
        who: usize,
    },
    Chapter3 {
        who: usize,
        arm: usize,
        loading: usize,
        resonance: usize,
    },
}

enum Outcome {
    Stroke {
        energy: Option<f64>,
        spectrum: Option<dyad_assessment::Spectrum>,
    },
    Able(Option<f64>),
    OpenLoop(Option<f64>),
    Chapter3(Option<dyad_assessment::Spectrum>),
}

/// Peak frequency of a recording's x force over (0.5, 10] Hz by a direct DFT at the
/// recording's own resolution (the assessment's band stops at 4 Hz; the open-loop ceiling
/// may lie above it); 0 for an empty recording.
pub fn peak_frequency(rec: &Recording) -> f64 {
    let fx = rec.channel("fx").unwrap_or_default();
    let n = fx.len();
    let fs = rec.sample_rate_hz;
    let m = fx.iter().sum::<f64>() / n as f64;
    let df = fs / n as f64;
    let (mut best, mut best_f) = (0.0, 0.0);
    let mut k = (0.5 / df).ceil() as usize;
    while k as f64 * df <= 10.0 {
        let (mut re, mut im) = (0.0, 0.0);
        let w = std::f64::consts::TAU * k as f64 / n as f64;
        for (j, v) in fx.iter().enumerate() {
            let ph = w * j as f64;
            re += (v - m) * ph.cos();
            im -= (v - m) * ph.sin();
        }
        let p = re * re + im * im;
        if p > best {
            best = p;
            best_f = k as f64 * df;
        }
        k += 1;
    }
    best_f
}

/// Runs `jobs` on every core (at most 8), keeping their order.
pub fn par_map<T: Send + Sync, R: Send>(jobs: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, 8);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<(usize, R)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(job) = jobs.get(i) else { break };
                        mine.push((i, f(job)));
                    }
                    mine
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_default())
            .collect()
    });
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, r)| r).collect()
}

#[allow(clippy::too_many_arguments)] // one trial's every condition, named at the call
fn spec(
    population: &Population,
    group: Group,
    ue_fma: u32,
    arm_role: ArmRole,
    resonance_hz: f64,
    haptics: bool,
    ball: BallMotion,
    loading_fraction: f64,
    person_seed: u64,
    seed: u64,
) -> TrialSpec {
    let mut s = TrialSpec::new(
        Conditions {
            task: TaskKind::BallInBowl,
            resonance_hz,
            haptics,
            ball,
            // The model is mirror-symmetric in ball-in-bowl: the side changes nothing.
            side: Side::Right,
            arm_role,
            loading_fraction,
            duration_s: 0.0,
        },
        ParticipantSpec {
            group,
            ue_fma,
            seed,
            person_seed: Some(person_seed),
        },
    );
    s.population = population.clone();
    s
}

/// Scores a recording as the lab's pipeline does (`dynamictasks`, x and y force, not-lifted
/// samples removed); `None` when the method excludes the trial.
/// With `green`, the recording's green-ball channel goes to the method too (as the thesis
/// cohort's checks score their trials).
fn score(
    rec: &Recording,
    f0: f64,
    w: f64,
    method: Method,
    green: bool,
) -> Option<dyad_assessment::Score> {
    let fx = rec.channel("fx")?;
    let fy = rec.channel("fy")?;
    let lifted = rec.channel("lifted");
    let input = Input {
        sample_rate_hz: rec.sample_rate_hz,
        fx,
        fy,
        lifted,
        green: if green { rec.channel("green") } else { None },
    };
    let s = dyad_assessment::score(&input, &Params::resonant(f0, w), method).ok()?;
    s.excluded.is_none().then_some(s)
}

/// Arm 0 is the paretic one, 1 the nonparetic.
fn role_of(arm: usize) -> ArmRole {
    if arm == 0 {
        ArmRole::Paretic
    } else {
        ArmRole::Nonparetic
    }
}

impl Design {
    fn jobs(&self) -> Vec<(u64, Job)> {
        let mut jobs = Vec::new();
        for who in 0..self.subjects.len() {
            for arm in 0..2 {
                for loading in 0..LOADINGS.len() {
                    for resonance in 0..STROKE_RESONANCES_HZ.len() {
                        for _ in 0..self.stroke_trials {
                            jobs.push(Job::Stroke {
                                who,
                                arm,
                                loading,
                                resonance,
                            });
                        }
                    }
                }
            }
        }
        for who in 0..self.able_people {
            for condition in [
                AbleCondition::HapticsOffMoving,
                AbleCondition::HapticsOnMoving,
                AbleCondition::HapticsOnStill,
            ] {
                for resonance in 0..STROKE_RESONANCES_HZ.len() {
                    for _ in 0..self.able_trials {
                        jobs.push(Job::Able {
                            who,
                            condition,
                            resonance,
                        });
                    }
                }
            }
        }
        if self.trends {
            for who in 0..self.able_people {
                jobs.push(Job::OpenLoop { who });
            }
            for who in 0..self.subjects.len() {
                for arm in 0..2 {
                    for loading in 0..LOADINGS.len() {
                        for resonance in 0..CHAPTER3_RESONANCES_HZ.len() {
                            jobs.push(Job::Chapter3 {
                                who,
                                arm,
                                loading,
                                resonance,
                            });
                        }
                    }
                }
            }
        }
        jobs.into_iter()
            .enumerate()
            .map(|(i, j)| (derive_seed(self.seed ^ 0x7717, i as u64), j))
            .collect()
    }

    /// Seed of the traits of stroke survivor `who` (or able-bodied person `who`).
    fn person_seed(&self, stroke: bool, who: usize) -> u64 {
        derive_seed(self.seed, (who as u64) + if stroke { 1000 } else { 0 })
    }

    /// Number of trials the design runs.
    pub fn trials(&self) -> usize {
        let trends = if self.trends {
            self.able_people
                + self.subjects.len() * 2 * LOADINGS.len() * CHAPTER3_RESONANCES_HZ.len()
        } else {
            0
        };
        self.subjects.len() * 2 * LOADINGS.len() * STROKE_RESONANCES_HZ.len() * self.stroke_trials
            + self.able_people * 3 * STROKE_RESONANCES_HZ.len() * self.able_trials
            + trends
    }

    /// Runs the design with `population`, on every core.
    pub fn run(&self, population: &Population) -> Observed {
        let jobs = self.jobs();
        let outcomes = par_map(&jobs, |(seed, job)| self.run_one(population, *seed, *job));
        let mut o = Observed {
            subjects: self.subjects.clone(),
            ..Default::default()
        };
        let mut spectra: std::collections::BTreeMap<_, Vec<dyad_assessment::Spectrum>> =
            Default::default();
        // Chapter 3's spectra per (person, resonance, arm), both loadings.
        let mut chapter3: std::collections::BTreeMap<_, Vec<dyad_assessment::Spectrum>> =
            Default::default();
        for ((_, job), out) in jobs.iter().zip(outcomes) {
            match (job, out) {
                (
                    Job::Stroke {
                        who,
                        arm,
                        loading,
                        resonance,
                    },
                    Outcome::Stroke { energy, spectrum },
                ) => {
                    let key = (self.subjects[*who].code.clone(), *arm, *loading, *resonance);
                    if let Some(e) = energy.filter(|e| *e > 0.0) {
                        o.energies.entry(key.clone()).or_default().push(e);
                    }
                    if let Some(s) = spectrum {
                        spectra.entry(key).or_default().push(s);
                    }
                }
                (
                    Job::Able {
                        condition,
                        resonance,
                        ..
                    },
                    Outcome::Able(Some(e)),
                ) => o.able.entry((*condition, *resonance)).or_default().push(e),
                (Job::OpenLoop { .. }, Outcome::OpenLoop(Some(p))) => o.open_loop_peaks_hz.push(p),
                (
                    Job::Chapter3 {
                        who,
                        arm,
                        resonance,
                        ..
                    },
                    Outcome::Chapter3(Some(s)),
                ) => chapter3
                    .entry((*who, *resonance, *arm))
                    .or_default()
                    .push(s),
                _ => {}
            }
        }
        // Percent loss per person and resonance, as chapter 3 computes it: the paretic arm's
        // energy within the window of its pooled spectrum (both loadings) against the
        // nonparetic arm's, (np - p) / np x 100.
        for who in 0..self.subjects.len() {
            for (r, f0) in CHAPTER3_RESONANCES_HZ.iter().enumerate() {
                let energy = |arm: usize| {
                    chapter3
                        .get(&(who, r, arm))
                        .and_then(|l| combine("spectra", l).ok())
                        .map(|s| s.energy_within(*f0, STROKE_WINDOW_HZ))
                };
                if let (Some(p), Some(np)) = (energy(0), energy(1))
                    && np > 0.0
                {
                    o.percent_loss
                        .insert((self.subjects[who].code.clone(), r), (np - p) / np * 100.0);
                }
            }
        }
        for (key, list) in spectra {
            // The person's aggregate spectrum of a condition: amplitudes added and
            // renormalized, as the lab's code combines spectra.
            if let Ok(c) = combine("spectra", &list)
                && c.amplitude.len() == SPECTRUM_BINS
            {
                let mut a = [0.0; SPECTRUM_BINS];
                a.copy_from_slice(&c.amplitude);
                o.spectra.insert(key, a);
            }
        }
        o
    }

    /// One ball-in-bowl trial of stroke survivor `who` with `arm` at `loading` (indices),
    /// scored: the data's study (haptics off, scored as the lab's `dynamictasks` pipeline) or
    /// chapter 3's (haptics on, the standard method with the green-ball channel, as the
    /// calibration sweep scores it).
    fn stroke_trial(
        &self,
        population: &Population,
        seed: u64,
        (who, arm, loading): (usize, usize, usize),
        f0: f64,
        haptics: bool,
    ) -> Option<dyad_assessment::Score> {
        let s = spec(
            population,
            Group::Stroke,
            self.subjects[who].ue_fma,
            role_of(arm),
            f0,
            haptics,
            BallMotion::Moving,
            LOADINGS[loading],
            self.person_seed(true, who),
            seed,
        );
        let method = if haptics {
            Method::Standard
        } else {
            Method::DynamicTasks
        };
        run_trial(&s)
            .ok()
            .and_then(|rec| score(&rec, f0, STROKE_WINDOW_HZ, method, haptics))
    }

    fn run_one(&self, population: &Population, seed: u64, job: Job) -> Outcome {
        match job {
            Job::Stroke {
                who,
                arm,
                loading,
                resonance,
            } => {
                let f0 = STROKE_RESONANCES_HZ[resonance];
                let sc = self.stroke_trial(population, seed, (who, arm, loading), f0, false);
                match sc {
                    Some(sc) => Outcome::Stroke {
                        energy: sc.energy_at_resonance,
                        spectrum: Some(sc.spectrum),
                    },
                    None => Outcome::Stroke {
                        energy: None,
                        spectrum: None,
                    },
                }
            }
            Job::Able {
                who,
                condition,
                resonance,
            } => {
                let f0 = STROKE_RESONANCES_HZ[resonance];
                let (haptics, ball) = match condition {
                    AbleCondition::HapticsOffMoving => (false, BallMotion::Moving),
                    AbleCondition::HapticsOnMoving => (true, BallMotion::Moving),
                    AbleCondition::HapticsOnStill => (true, BallMotion::Still),
                    AbleCondition::HapticsOffStill => (false, BallMotion::Still),
                };
                let s = spec(
                    population,
                    Group::AbleBodied,
                    dyad_proto::study::MAX_UE_FMA,
                    ArmRole::Unaffected,
                    f0,
                    haptics,
                    ball,
                    0.0,
                    self.person_seed(false, who),
                    seed,
                );
                let e = run_trial(&s)
                    .ok()
                    .and_then(|rec| score(&rec, f0, ABLE_WINDOW_HZ, Method::Standard, false))
                    .and_then(|sc| sc.energy_at_resonance);
                Outcome::Able(e)
            }
            Job::OpenLoop { who } => {
                let mut s = spec(
                    population,
                    Group::AbleBodied,
                    dyad_proto::study::MAX_UE_FMA,
                    ArmRole::Unaffected,
                    0.0,
                    false,
                    BallMotion::Moving,
                    0.0,
                    self.person_seed(false, who),
                    seed,
                );
                s.conditions.task = TaskKind::OpenLoop;
                Outcome::OpenLoop(run_trial(&s).ok().map(|rec| peak_frequency(&rec)))
            }
            Job::Chapter3 {
                who,
                arm,
                loading,
                resonance,
            } => {
                let f0 = CHAPTER3_RESONANCES_HZ[resonance];
                let sc = self.stroke_trial(population, seed, (who, arm, loading), f0, true);
                Outcome::Chapter3(sc.map(|sc| sc.spectrum))
            }
        }
    }
}
