//! `dyad-device-sim`: the device simulator (SPEC §1; thesis chapters 2 and 3).
//!
//! It stands in for the ACT-3D robot (a HapticMASTER admittance robot with a load cell) and
//! renders the virtual dynamic tasks: ball-in-bowl, nail-and-hammer, object hit, the
//! open-loop test, and the calibration procedures.
//!
//! Domain code is pure and deterministic given a seed, with no gRPC in it. Its modules, from
//! the bottom up (each imports only modules above it in this list):
//! - [`domain`]: the task, side, arm role, group and ball motion, with their display names
//!   from `dyad_proto::names`; [`channels`]: each task's recording channels;
//! - [`rng`], [`robot`]: the seeded generator, the admittance model and the haptic table;
//! - [`workspace`]: the reachable area on the table where targets go;
//! - [`ball_in_bowl`], [`nail_and_hammer`], [`object_hit`], [`open_loop`]: the task engines;
//! - [`participant`]: the [`Participant`] trait, what a participant senses, the replay;
//! - [`human`]: the simulated human operator and its parameters;
//! - [`calibration`]: arm weight, maximum abduction, reachable workspace;
//! - [`cohort`]: a study population like the thesis's;
//! - [`assist`]: assist-as-needed, the haptic level from the streaming QADR metric;
//! - [`trial`]: trial specification, validation, the period-by-period run loop, recordings.
//!
//! [`server`] maps the `dyad.device.v1` protobuf API onto it (`RunTrial`, `RunReplay`,
//! `Interact`, `Calibrate`); [`cli`] is `dyad simulate`.

pub mod assist;
pub mod ball_in_bowl;
pub mod calibration;
pub mod channels;
pub mod cli;
pub mod cohort;
pub mod domain;
pub mod fit;
pub mod human;
pub mod nail_and_hammer;
pub mod object_hit;
pub mod open_loop;
pub mod participant;
pub mod rng;
pub mod robot;
pub mod server;
pub mod trial;
pub mod workspace;

pub use human::{ArmParams, PersonTraits, SimulatedParticipant};
pub use participant::{HandForces, Observation, Participant, ReplayParticipant};
pub use server::{interact, serve};
pub use trial::{
    ArmRole, BallMotion, CHANNELS, Channel, Conditions, Group, ParticipantSpec, Recording, Setup,
    Side, Summary, TaskKind, TrialRun, TrialSpec, TrialStatus, run_ball_in_bowl, run_trial,
    run_with,
};

/// Name and version of the simulator, stored with every recording.
pub const SIMULATOR_VERSION: &str = concat!("dyad-device-sim ", env!("CARGO_PKG_VERSION"));
