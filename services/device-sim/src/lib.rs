//! `dyad-device-sim`: the device simulator (SPEC §1; thesis chapters 2 and 3).
//!
//! It stands in for the ACT-3D robot (a HapticMASTER admittance robot with a load cell) and
//! renders the virtual dynamic tasks. This first cut builds the ball-in-bowl task with a
//! simulated participant; nail-and-hammer, object hit, open loop, calibration and the
//! device-in-the-loop stream answer UNIMPLEMENTED.
//!
//! Domain code is pure and deterministic given a seed, with no gRPC in it:
//! - [`robot`]: the admittance model and the haptic table;
//! - [`ball_in_bowl`]: the ball, targets, haptic force and the task engine;
//! - [`participant`]: the [`Participant`] trait and the simulated human operator;
//! - [`trial`]: trial specification, validation, the run loop and the recording.
//!
//! [`server`] maps the `dyad.device.v1` protobuf API onto it.
//!
//! Entry points: [`run_trial`] (what the server and the gateway's CLI call) and [`serve`].

pub mod ball_in_bowl;
pub mod participant;
pub mod rng;
pub mod robot;
pub mod server;
pub mod trial;

pub use participant::{Observation, Participant, ParticipantParams, SimulatedParticipant};
pub use server::serve;
pub use trial::{
    ArmRole, BallMotion, CHANNELS, Channel, Conditions, Group, ParticipantSpec, Recording, Side,
    Summary, TrialSpec, run_ball_in_bowl, run_trial,
};

/// Name and version of the simulator, stored with every recording.
pub const SIMULATOR_VERSION: &str = concat!("dyad-device-sim ", env!("CARGO_PKG_VERSION"));
