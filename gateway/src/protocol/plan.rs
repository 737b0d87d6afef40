//! A visit of a protocol expanded, given a seed, into the ordered steps a session runs.
//!
//! The expansion is a pure function of (protocol, visit, seed, the participant's arms), and
//! the plan is stored with the session, so a session's order can always be read back and
//! reproduced. Recorded trials are numbered 0, 1, ... in the visit (their ids derive from the
//! session id and that ordinal); training attempts and breaks are steps without a trial.

use dyad_kit::rng::{SplitMix64, derive_seed};
use dyad_proto::common::v1::{self as cpb, ArmRole, BallMotion, Side, Task};
use serde::{Deserialize, Serialize};

use super::{Arms, Block, NOMINAL_RESONANCE_HZ, Protocol, StepSpec, Visit};

/// Seed stream of the starting arm: one draw per participant seed, the same on every visit,
/// so both visits of the stroke study start with the same arm.
const ARM_STREAM: u64 = 0x0a12_57a7;

/// A trial's conditions as the plan stores them (proto enum values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Conditions {
    pub task: i32,
    pub resonance_hz: f64,
    pub haptics: bool,
    pub ball: i32,
    pub side: i32,
    pub arm_role: i32,
    pub loading_fraction: f64,
    pub duration_s: f64,
}

impl Conditions {
    pub fn to_proto(self) -> cpb::TrialConditions {
        cpb::TrialConditions {
            task: self.task,
            resonance_hz: self.resonance_hz,
            haptics: self.haptics,
            ball: self.ball,
            side: self.side,
            arm_role: self.arm_role,
            loading_fraction: self.loading_fraction,
            duration_s: self.duration_s,
        }
    }
}

/// A block's assist-as-needed settings (thesis 3.6.3), as the plan stores them: the device
/// simulator's `AssistConfig`, passed into each haptic ball-in-bowl trial of the block.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Assist {
    pub target: f64,
    pub window_s: f64,
    pub hop_samples: u32,
    pub window_hz: f64,
    pub gain_per_s: f64,
    /// 0 (integral only) in plans stored before the field existed.
    #[serde(default)]
    pub proportional_gain: f64,
    pub max_rate_per_s: f64,
    pub min_level: Option<f64>,
    pub max_level: Option<f64>,
    pub initial_level: Option<f64>,
    pub deadband: f64,
}

impl Assist {
    pub fn to_proto(self) -> dyad_proto::device::v1::AssistConfig {
        dyad_proto::device::v1::AssistConfig {
            target: self.target,
            window_s: self.window_s,
            hop_samples: self.hop_samples,
            window_hz: self.window_hz,
            gain_per_s: self.gain_per_s,
            proportional_gain: self.proportional_gain,
            // A protocol cannot know a person's calibration map, so neither the feed-forward
            // nor the gain schedule that divides by its slope applies.
            feedforward: None,
            gain_per_map_range: false,
            max_rate_per_s: self.max_rate_per_s,
            min_level: self.min_level,
            max_level: self.max_level,
            initial_level: self.initial_level,
            deadband: self.deadband,
        }
    }
}

/// One step of a session's plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Step {
    /// Calibrate one arm (measure names as the protocol spells them).
    Calibration {
        side: i32,
        arm_role: i32,
        measures: Vec<String>,
    },
    /// A practice attempt, not recorded as data.
    Training {
        attempt: u32,
        conditions: Conditions,
    },
    /// A recorded trial; `no_resonance` when it has no task frequency to score at.
    Trial {
        ordinal: u32,
        conditions: Conditions,
        no_resonance: bool,
        /// Assist-as-needed for this trial (haptic ball-in-bowl trials of a block with
        /// `[visit.step.assist]`); absent in plans stored before the option existed.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        assist: Option<Assist>,
    },
    /// A rest after `after_trials` recorded trials.
    Break { after_trials: u32, minutes: f64 },
}

/// The arms a visit uses, in the order it uses them.
fn visit_arms(visit: &Visit, seed: u64, arms: [(Side, ArmRole); 2]) -> Vec<(Side, ArmRole)> {
    let start = SplitMix64::new(derive_seed(seed, ARM_STREAM)).below(2) as usize;
    let first = arms[start];
    let second = arms[1 - start];
    match visit.arms {
        Arms::OneRandom => vec![first],
        Arms::Both | Arms::BothRandomStart => vec![first, second],
    }
}

fn trial_conditions(b: &Block, cell: &super::Cell, (side, role): (Side, ArmRole)) -> Conditions {
    Conditions {
        task: b.task as i32,
        resonance_hz: if b.task == Task::BallInBowl {
            cell.resonance_hz.unwrap_or(NOMINAL_RESONANCE_HZ)
        } else {
            0.0
        },
        haptics: cell.haptics,
        ball: cell.ball as i32,
        side: side as i32,
        arm_role: role as i32,
        loading_fraction: cell.loading_fraction,
        duration_s: b.duration_s,
    }
}

/// Expands visit `visit` (1-based) of `protocol` for a participant with these two arms.
/// `None` when the protocol has no such visit.
pub fn expand(
    protocol: &Protocol,
    visit: u32,
    seed: u64,
    arms: [(Side, ArmRole); 2],
) -> Option<Vec<Step>> {
    let v = protocol.visits.get((visit as usize).checked_sub(1)?)?;
    let used = visit_arms(v, seed, arms);
    // The order's own stream, distinct per visit.
    let mut rng = SplitMix64::new(derive_seed(seed, u64::from(visit)));
    let mut steps = Vec::new();
    let mut ordinal = 0u32;
    let mut breaks = v.breaks_after.iter().peekable();
    for spec in &v.steps {
        match spec {
            StepSpec::Calibration { measures } => {
                for (side, role) in &used {
                    steps.push(Step::Calibration {
                        side: *side as i32,
                        arm_role: *role as i32,
                        measures: measures.iter().map(|m| m.name().to_string()).collect(),
                    });
                }
            }
            StepSpec::Training {
                task,
                attempts,
                resonance_hz,
                duration_s,
            } => {
                for attempt in 0..*attempts {
                    let (side, role) = used[attempt as usize % used.len()];
                    steps.push(Step::Training {
                        attempt,
                        conditions: Conditions {
                            task: *task as i32,
                            resonance_hz: if *task == Task::BallInBowl {
                                *resonance_hz
                            } else {
                                0.0
                            },
                            haptics: *task == Task::BallInBowl,
                            ball: if *task == Task::BallInBowl {
                                BallMotion::Moving as i32
                            } else {
                                BallMotion::Unspecified as i32
                            },
                            side: side as i32,
                            arm_role: role as i32,
                            loading_fraction: 0.0,
                            duration_s: *duration_s,
                        },
                    });
                }
            }
            StepSpec::Trials(b) => {
                let arm_groups: Vec<Vec<(Side, ArmRole)>> = match v.arms {
                    Arms::BothRandomStart => used.iter().map(|a| vec![*a]).collect(),
                    Arms::OneRandom | Arms::Both => vec![used.clone()],
                };
                for _ in 0..b.sets {
                    for group in &arm_groups {
                        let mut set = Vec::new();
                        for arm in group {
                            for cell in &b.cells {
                                for _ in 0..b.per_set {
                                    set.push((trial_conditions(b, cell, *arm), cell.resonance_hz));
                                }
                            }
                        }
                        // Random order within the set (learning and fatigue, thesis 2.2.5).
                        rng.shuffle(&mut set);
                        for (conditions, resonance) in set {
                            steps.push(Step::Trial {
                                ordinal,
                                conditions,
                                no_resonance: b.task != Task::BallInBowl || resonance.is_none(),
                                // The assistance scales the rendered haptics: none to scale
                                // without them.
                                assist: b.assist.filter(|_| conditions.haptics),
                            });
                            ordinal += 1;
                            if breaks.next_if(|after| **after == ordinal).is_some() {
                                steps.push(Step::Break {
                                    after_trials: ordinal,
                                    minutes: v.break_minutes,
                                });
                            }
                        }
                    }
                }
            }
        }
    }
    Some(steps)
}

/// Recorded trials of a plan.
pub fn trial_count(steps: &[Step]) -> u32 {
    steps
        .iter()
        .filter(|s| matches!(s, Step::Trial { .. }))
        .count() as u32
}
