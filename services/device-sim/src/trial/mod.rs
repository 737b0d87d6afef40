//! A trial: its specification (task, conditions, participant) and validation ([`spec`]), the
//! channels and the recording it produces ([`recording`], [`crate::channels`]), the task
//! engine behind one interface ([`engine`]), and the run loop that couples a participant to
//! the engine ([`run`]).
//!
//! The layers import downwards only: `spec` knows the domain words, the participant models
//! and calibration; `engine` the task engines; `run` the other three. The proto conversion
//! lives with the gRPC face, in `crate::server::convert`.
//!
//! Everything public is re-exported here, so `dyad_device_sim::trial::X` keeps naming it.

pub mod engine;
pub mod recording;
pub mod run;
pub mod spec;

#[cfg(test)]
mod tests;

pub use crate::channels::{CHANNELS, NAIL_CHANNELS, OBJECT_HIT_CHANNELS, OPEN_LOOP_CHANNELS};
pub use crate::domain::{
    ArmRole, BALL_IN_BOWL_SAMPLE_RATE_HZ, BallMotion, DEFAULT_DURATION_S, DEFAULT_PHYSICS_RATE_HZ,
    Group, MAX_DURATION_S, MAX_PHYSICS_RATE_HZ, Side, TaskKind,
};
pub use recording::{Channel, Recording, Summary, TrialStatus};
pub use run::{
    TrialRun, run_ball_in_bowl, run_trial, run_trial_with_assist, run_with, simulated_setup,
};
pub use spec::{Conditions, DEFAULT_MAX_ABDUCTION_FORCE_N, ParticipantSpec, Setup, TrialSpec};
