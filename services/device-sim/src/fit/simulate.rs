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
}

enum Outcome {
    Stroke {
        energy: Option<f64>,
        spectrum: Option<dyad_assessment::Spectrum>,
    },
    Able(Option<f64>),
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
fn score(rec: &Recording, f0: f64, w: f64, method: Method) -> Option<dyad_assessment::Score> {
    let fx = rec.channel("fx")?;
    let fy = rec.channel("fy")?;
    let lifted = rec.channel("lifted");
    let input = Input {
        sample_rate_hz: rec.sample_rate_hz,
        fx,
        fy,
        lifted,
        green: None,
    };
    let s = dyad_assessment::score(&input, &Params::resonant(f0, w), method).ok()?;
    s.excluded.is_none().then_some(s)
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
        self.subjects.len() * 2 * LOADINGS.len() * STROKE_RESONANCES_HZ.len() * self.stroke_trials
            + self.able_people * 3 * STROKE_RESONANCES_HZ.len() * self.able_trials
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
                _ => {}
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

    fn run_one(&self, population: &Population, seed: u64, job: Job) -> Outcome {
        match job {
            Job::Stroke {
                who,
                arm,
                loading,
                resonance,
            } => {
                let f0 = STROKE_RESONANCES_HZ[resonance];
                let role = if arm == 0 {
                    ArmRole::Paretic
                } else {
                    ArmRole::Nonparetic
                };
                let s = spec(
                    population,
                    Group::Stroke,
                    self.subjects[who].ue_fma,
                    role,
                    f0,
                    false,
                    BallMotion::Moving,
                    LOADINGS[loading],
                    self.person_seed(true, who),
                    seed,
                );
                let sc = run_trial(&s)
                    .ok()
                    .and_then(|rec| score(&rec, f0, STROKE_WINDOW_HZ, Method::DynamicTasks));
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
                    .and_then(|rec| score(&rec, f0, ABLE_WINDOW_HZ, Method::Standard))
                    .and_then(|sc| sc.energy_at_resonance);
                Outcome::Able(e)
            }
        }
    }
}
