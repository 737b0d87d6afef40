//! The open-loop test (thesis §2.2; SPEC §1): coupled to the robot, the participant moves
//! back and forth in the transverse plane as fast as they can with small amplitude, with no
//! task on screen: three 10 s efforts. Nothing is rendered; the recording gives the arm's
//! open-loop ceiling (3-5 Hz in able-bodied people, thesis Fig. 2.4).
//!
//! The efforts run back to back in one 30 s trial with an `effort` channel (1, 2, 3); the
//! lab's rests between efforts carry no motion the assessment uses. Recorded at 100 Hz (the
//! thesis does not give the rate; 100 Hz keeps 20 samples per cycle at 5 Hz).

use serde::Serialize;

use crate::robot::{Robot, RobotParams};

/// Constants of the test.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OpenLoopParams {
    /// Number of efforts (3).
    pub efforts: u32,
    /// Length of one effort, s (10).
    pub effort_s: f64,
}

impl Default for OpenLoopParams {
    fn default() -> Self {
        OpenLoopParams {
            efforts: 3,
            effort_s: 10.0,
        }
    }
}

/// Task configuration besides the seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OpenLoopConfig {
    pub test: OpenLoopParams,
    pub robot: RobotParams,
    pub loading_force_n: f64,
    pub physics_rate_hz: f64,
}

/// What the participant is told: which effort, and whether to move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenLoopView {
    /// 1-based effort number.
    pub effort: u32,
    /// Whether an effort is running (false after the last one).
    pub active: bool,
}

/// The open-loop test engine.
#[derive(Debug, Clone)]
pub struct OpenLoop {
    cfg: OpenLoopConfig,
    dt: f64,
    robot: Robot,
    step_index: u64,
}

impl OpenLoop {
    pub fn new(cfg: OpenLoopConfig) -> Self {
        OpenLoop {
            dt: 1.0 / cfg.physics_rate_hz,
            robot: Robot::new(cfg.robot.clone(), [0.0, 0.0, 0.0]),
            cfg,
            step_index: 0,
        }
    }

    pub fn config(&self) -> &OpenLoopConfig {
        &self.cfg
    }

    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    pub fn robot_mut(&mut self) -> &mut Robot {
        &mut self.robot
    }

    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.dt
    }

    pub fn view(&self) -> OpenLoopView {
        let p = &self.cfg.test;
        let k = (self.time() / p.effort_s.max(1e-9)).floor();
        let effort = (k as u32).saturating_add(1);
        OpenLoopView {
            effort: effort.min(p.efforts.max(1)),
            active: effort <= p.efforts,
        }
    }

    /// Advances one physics step with the participant's force (x, y, z, N).
    pub fn step(&mut self, participant_force: [f64; 3]) {
        let f = [
            participant_force[0],
            participant_force[1],
            participant_force[2] - self.cfg.loading_force_n,
        ];
        self.robot.step(f, self.dt);
        self.step_index += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_ten_second_efforts() {
        let mut t = OpenLoop::new(OpenLoopConfig {
            test: OpenLoopParams::default(),
            robot: RobotParams::default(),
            loading_force_n: 0.0,
            physics_rate_hz: 1000.0,
        });
        let mut seen = Vec::new();
        for _ in 0..31_000 {
            let v = t.view();
            if seen.last() != Some(&(v.effort, v.active)) {
                seen.push((v.effort, v.active));
            }
            t.step([0.0; 3]);
        }
        assert_eq!(seen, [(1, true), (2, true), (3, true), (3, false)]);
    }
}
