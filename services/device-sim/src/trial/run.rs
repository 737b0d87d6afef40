//! The run loop: [`TrialRun`] advances one recording period at a time (the physics substeps
//! inside), so the same loop serves `RunTrial` (a simulated or replay participant, as fast
//! as possible) and `Interact` (a device or person in the loop, in real time or lockstep).

use dyad_kit::Error;

use crate::SIMULATOR_VERSION;
use crate::assist::{AssistConfig, Controller, check_level};
use crate::calibration::calibrate_simulated;
use crate::human::SimulatedParticipant;
use crate::participant::{Observation, Participant};
use crate::robot::Robot;
use crate::trial::engine::Engine;
use crate::trial::recording::{Channel, Recording, Summary, TrialStatus};
use crate::trial::spec::{Setup, TrialSpec};

/// A trial being run, one recording period at a time.
#[derive(Debug, Clone)]
pub struct TrialRun {
    spec: TrialSpec,
    setup: Setup,
    engine: Engine,
    steps_per_sample: usize,
    dt: f64,
    total: usize,
    /// Recording periods done so far.
    k: usize,
    step_index: u64,
    channels: &'static [(&'static str, &'static str)],
    columns: Vec<Vec<f64>>,
    row: Vec<f64>,
    config_json: String,
    missed_inputs: u64,
    late_inputs: u64,
    /// Assist-as-needed controller, when on.
    assist: Option<Controller>,
    /// Sum of the assistance level in effect over the recorded periods (for its mean).
    assistance_sum: f64,
}

impl TrialRun {
    /// A trial at t = 0 for `spec` (validated here) with `setup`; `participant_model` goes
    /// into `config_json` (the participant's `describe()`).
    pub fn new(
        spec: &TrialSpec,
        setup: Setup,
        participant_model: serde_json::Value,
    ) -> Result<Self, Error> {
        let spec = spec.validated()?;
        if !(setup.loading_force_n.is_finite() && setup.loading_force_n >= 0.0) {
            return Err(Error::invalid(
                "loading_force_n",
                setup.loading_force_n,
                "must be finite and >= 0",
            ));
        }
        let c = &spec.conditions;
        let seed = spec.participant.seed;
        let rate = spec.physics_rate_hz;
        let (engine, task_config) = Engine::new(&spec, &setup)?;
        let fs = c.task.sample_rate_hz();
        let config_json = serde_json::to_string(&serde_json::json!({
            "simulator_version": SIMULATOR_VERSION,
            "task": c.task,
            "seed": seed,
            "spec": spec,
            "sample_rate_hz": fs,
            "setup": setup,
            "task_config": task_config,
            "participant_model": participant_model,
        }))
        .map_err(Error::internal)?;
        let total = spec.total_samples();
        let channels = c.task.channels();
        Ok(TrialRun {
            steps_per_sample: (rate / fs).round() as usize,
            dt: 1.0 / rate,
            total,
            k: 0,
            step_index: 0,
            columns: channels.iter().map(|_| Vec::with_capacity(total)).collect(),
            row: Vec::with_capacity(channels.len()),
            channels,
            config_json,
            engine,
            setup,
            spec,
            missed_inputs: 0,
            late_inputs: 0,
            assist: None,
            assistance_sum: 0.0,
        })
    }

    /// The haptic assistance level in effect (1: the task's haptics at full strength).
    pub fn assistance(&self) -> f64 {
        self.engine.assistance()
    }

    /// Sets the ball-in-bowl haptic assistance level from the next period on. Refused when
    /// the assist-as-needed controller sets it, for other tasks, and outside [0, 1].
    pub fn set_assistance(&mut self, level: f64) -> Result<(), Error> {
        let level = check_level(level)?;
        if self.assist.is_some() {
            return Err(Error::FailedPrecondition(
                "assistance: the assist-as-needed controller sets the level in this trial".into(),
            ));
        }
        if !self.engine.set_assistance(level) {
            return Err(Error::invalid(
                "assistance",
                level,
                "only ball-in-bowl has an assistance level",
            ));
        }
        Ok(())
    }

    /// Turns the assist-as-needed controller on (before the first period; ball-in-bowl with
    /// haptics on only): it sets the level from the streaming energy@resonance.
    pub fn enable_assist(&mut self, cfg: AssistConfig) -> Result<(), Error> {
        let c = &self.spec.conditions;
        if c.task != crate::domain::TaskKind::BallInBowl {
            return Err(Error::invalid(
                "assist",
                "present",
                "assist-as-needed drives the ball-in-bowl haptics only",
            ));
        }
        if !c.haptics {
            return Err(Error::invalid(
                "assist",
                "present",
                "assist-as-needed scales the haptic guidance: the trial needs haptics on",
            ));
        }
        if self.k > 0 {
            return Err(Error::FailedPrecondition(
                "assist: the controller starts with the trial".into(),
            ));
        }
        let ctl = Controller::new(cfg, self.spec.sample_rate_hz(), c.resonance_hz)?;
        self.engine.set_assistance(ctl.level());
        self.assist = Some(ctl);
        Ok(())
    }

    /// The assist-as-needed controller, when on.
    pub fn assist(&self) -> Option<&Controller> {
        self.assist.as_ref()
    }

    pub fn spec(&self) -> &TrialSpec {
        &self.spec
    }

    pub fn setup(&self) -> &Setup {
        &self.setup
    }

    pub fn config_json(&self) -> &str {
        &self.config_json
    }

    pub fn channels(&self) -> &'static [(&'static str, &'static str)] {
        self.channels
    }

    /// Samples recorded so far, and in all.
    pub fn samples(&self) -> usize {
        self.k
    }

    pub fn total_samples(&self) -> usize {
        self.total
    }

    pub fn is_done(&self) -> bool {
        self.k >= self.total
    }

    /// Time of the current state, s (from the step count, so it does not drift).
    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.dt
    }

    /// The robot's state now.
    pub fn robot(&self) -> &Robot {
        self.engine.robot()
    }

    /// The haptic force the task renders now (x, y), N.
    pub fn haptic_force(&self) -> [f64; 2] {
        self.engine.haptic_force()
    }

    /// The last recorded row, in channel order (empty before the first period).
    pub fn last_row(&self) -> &[f64] {
        &self.row
    }

    /// Counts a real-time period that ran on the held force, or an input that came late.
    pub fn count_missed_input(&mut self) {
        self.missed_inputs += 1;
    }

    pub fn count_late_input(&mut self) {
        self.late_inputs += 1;
    }

    /// What the participant senses now.
    pub fn observation(&self) -> Observation<'_> {
        self.engine.observation(
            self.k,
            self.dt,
            self.time(),
            // The participant feels the haptic cue only while some of it is rendered.
            self.spec.conditions.haptics && self.engine.assistance() > 0.0,
            self.engine.assistance(),
            self.setup.loading_force_n,
        )
    }

    /// Advances one recording period: the participant is asked for a force at every physics
    /// step; the sample records the state at the period's start and the first step's force.
    /// `z`, when given, overrides the robot's height at every step (a device reporting its
    /// own measured height). Non-finite forces are refused before anything changes.
    pub fn advance(
        &mut self,
        participant: &mut dyn Participant,
        z: Option<f64>,
    ) -> Result<(), Error> {
        if self.is_done() {
            return Err(Error::FailedPrecondition(format!(
                "the trial is complete ({} samples); no more input is taken",
                self.total
            )));
        }
        if let Some(z) = z
            && !(z.is_finite() && z.abs() <= 1.0)
        {
            return Err(Error::invalid(
                "z",
                z,
                "must be finite, within 1 m of the table",
            ));
        }
        let t0 = self.k as f64 / self.spec.sample_rate_hz();
        for s in 0..self.steps_per_sample {
            if let Some(z) = z {
                self.engine.robot_mut().set_z(z);
            }
            let obs = self.observation();
            let force = participant.force(&obs);
            if !force.is_finite() {
                return Err(Error::invalid(
                    "force",
                    format!("{:?} {:?}", force.primary, force.other),
                    "must be finite",
                ));
            }
            if s == 0 {
                let mut row = std::mem::take(&mut self.row);
                self.engine.row(t0, &force, &mut row);
                self.row = row;
            }
            self.engine.step(&force);
            self.step_index += 1;
        }
        for (col, v) in self.columns.iter_mut().zip(&self.row) {
            col.push(*v);
        }
        self.k += 1;
        self.assistance_sum += if self.spec.conditions.haptics {
            self.engine.assistance()
        } else {
            0.0
        };
        self.control();
        Ok(())
    }

    /// Feeds the period's recorded sample to the assist-as-needed controller and applies the
    /// level it sets from the next period on.
    fn control(&mut self) {
        let Some(ctl) = self.assist.as_mut() else {
            return;
        };
        // Every task's row starts t, x, y, z, fx, fy and ends score, lifted, green.
        let r = &self.row;
        let (Some(fx), Some(fy), [.., lifted, green]) = (r.get(4), r.get(5), r.as_slice()) else {
            return;
        };
        let valid = *lifted == 1.0 && *green == 0.0;
        let t = self.k as f64 / self.spec.sample_rate_hz();
        if let Some(c) = ctl.observe(t, *fx, *fy, valid) {
            self.engine.set_assistance(c.new);
        }
    }

    /// The recording so far: complete when every sample was recorded, aborted otherwise
    /// (with `reason`).
    pub fn finish(self, reason: Option<String>) -> Result<Recording, Error> {
        if let Some(i) = self
            .columns
            .iter()
            .position(|c| c.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::internal(format!(
                "non-finite value in channel {}",
                self.channels.get(i).map_or("?", |c| c.0)
            )));
        }
        let fs = self.spec.sample_rate_hz();
        let count = |name: &str| {
            self.channels
                .iter()
                .position(|(n, _)| *n == name)
                .map_or(0.0, |i| {
                    self.columns[i].iter().filter(|v| **v > 0.5).count() as f64 / fs
                })
        };
        let status = if self.k >= self.total && reason.is_none() {
            TrialStatus::Complete
        } else {
            TrialStatus::Aborted
        };
        let abort_reason = match status {
            TrialStatus::Complete => None,
            TrialStatus::Aborted => Some(reason.unwrap_or_else(|| "stopped early".to_string())),
        };
        let summary = Summary {
            score: self.engine.score(),
            lifted_s: count("lifted"),
            green_s: count("green"),
            status,
            samples: self.k,
            total_samples: self.total,
            missed_inputs: self.missed_inputs,
            late_inputs: self.late_inputs,
            abort_reason,
            mean_assistance: if self.k == 0 {
                0.0
            } else {
                self.assistance_sum / self.k as f64
            },
            assist: self.assist.as_ref().map(|c| {
                c.log(if self.k == 0 {
                    0.0
                } else {
                    self.assistance_sum / self.k as f64
                })
            }),
        };
        let channels = self
            .channels
            .iter()
            .zip(self.columns)
            .map(|(&(name, unit), values)| Channel { name, unit, values })
            .collect();
        Ok(Recording {
            physics_rate_hz: self.spec.physics_rate_hz,
            sample_rate_hz: fs,
            spec: self.spec,
            channels,
            summary,
            config_json: self.config_json,
        })
    }
}

/// The simulated participant of `spec` and the setup its own (simulated) calibration gives.
pub fn simulated_setup(spec: &TrialSpec) -> Result<(SimulatedParticipant, Setup), Error> {
    let spec = spec.validated()?;
    let params = spec.participant_params();
    let other = spec.other_arm_params();
    // As if calibrated: the procedures run on the unloaded arm, and the loading is a fraction
    // of the participant's own measured maximum (SPEC §1).
    let mut unloaded = spec.clone();
    unloaded.conditions.loading_fraction = 0.0;
    let calibration = calibrate_simulated(&unloaded.participant_params(), spec.participant.seed);
    let setup = Setup::from_calibration(&spec, calibration);
    let participant =
        SimulatedParticipant::new(params, other, spec.participant.seed, spec.physics_rate_hz);
    Ok((participant, setup))
}

/// Runs a trial with the simulated participant the spec describes.
pub fn run_trial(spec: &TrialSpec) -> Result<Recording, Error> {
    let (mut participant, setup) = simulated_setup(spec)?;
    run_with(spec, setup, &mut participant)
}

/// Runs a ball-in-bowl trial (haptics on) with the simulated participant the spec describes
/// and the assist-as-needed controller setting the haptic level; the summary carries its log.
pub fn run_trial_with_assist(spec: &TrialSpec, assist: AssistConfig) -> Result<Recording, Error> {
    let (mut participant, setup) = simulated_setup(spec)?;
    let mut run = TrialRun::new(spec, setup, participant.describe())?;
    run.enable_assist(assist)?;
    while !run.is_done() {
        run.advance(&mut participant, None)?;
    }
    run.finish(None)
}

/// Runs a whole trial driven by any participant (simulated, replayed, ...).
pub fn run_with(
    spec: &TrialSpec,
    setup: Setup,
    participant: &mut dyn Participant,
) -> Result<Recording, Error> {
    let mut run = TrialRun::new(spec, setup, participant.describe())?;
    while !run.is_done() {
        run.advance(participant, None)?;
    }
    run.finish(None)
}

/// Runs a ball-in-bowl trial driven by any participant with the robot rendering
/// `loading_force_n` N downward on z and targets in the uncalibrated square (kept for
/// callers of the first cut).
pub fn run_ball_in_bowl(
    spec: &TrialSpec,
    participant: &mut dyn Participant,
    loading_force_n: f64,
) -> Result<Recording, Error> {
    let mut setup = Setup::uncalibrated(spec);
    setup.loading_force_n = loading_force_n;
    run_with(spec, setup, participant)
}
