//! The nail-and-hammer task (thesis §3.4; SPEC §1): one active nail at a time, at one of 11
//! angles from -50 to +50 degrees in 10 degree steps; 7 hits drive a nail home; a hit counts
//! only when the stroke is within 20 degrees of the nail's axis and faster than 0.1 m/s; the
//! active nail is rendered haptically. Trials 20 s, recorded at 50 Hz.
//!
//! Geometry (ours; the thesis gives none): the nails stand on an arc 0.12 m from the home
//! position, angle 0 straight ahead (+y), positive angles to +x; each nail's axis points
//! away from home, so the hammer (the end-effector) strikes outward along it. The nail is a
//! haptic wall across its axis at its head, 3 cm either side of the axis: pushing into it
//! meets a stiff 10 kN/m spring, as stiff as the table (a softer head, 1 kN/m, rings with the
//! 4 kg inertia at 2.5 Hz, inside the assessment's band, and would set the median frequency). Each hit drives the
//! head 1/7 of the nail's 2 cm length further out. A stroke counts once: the hammer must be
//! drawn back 1 cm behind the head before the next hit counts.

use serde::Serialize;

use crate::rng::{Rng, Stream};
use crate::robot::{Robot, RobotParams, X, Y};

/// Every constant of the task, recorded in `config_json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NailParams {
    /// Nail angles, degrees from straight ahead (SPEC §1: -50..+50 in 10 degree steps).
    pub angles_deg: Vec<f64>,
    /// Hits that drive a nail home (SPEC §1: 7).
    pub hits_per_nail: u32,
    /// A stroke counts when its direction is within this of the nail's axis, degrees (20).
    pub alignment_tolerance_deg: f64,
    /// ... and it is faster than this along the axis, m/s (0.1).
    pub min_speed_m_per_s: f64,
    /// Distance of a fresh nail's head from home, m.
    pub nail_distance_m: f64,
    /// Length of a nail, m: the head moves `length / hits_per_nail` per hit.
    pub nail_length_m: f64,
    /// Half-width of the haptic head across the axis, m.
    pub head_half_width_m: f64,
    /// Stiffness of the rendered head, N/m.
    pub head_stiffness_n_per_m: f64,
    /// Damping of the rendered head while pressed, N s/m.
    pub head_damping_n_s_per_m: f64,
}

impl Default for NailParams {
    fn default() -> Self {
        NailParams {
            angles_deg: (-5..=5).map(|k| f64::from(k) * 10.0).collect(),
            hits_per_nail: 7,
            alignment_tolerance_deg: 20.0,
            min_speed_m_per_s: 0.1,
            nail_distance_m: 0.12,
            nail_length_m: 0.02,
            head_half_width_m: 0.03,
            head_stiffness_n_per_m: 10_000.0,
            head_damping_n_s_per_m: 100.0,
        }
    }
}

/// Task configuration besides the seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NailConfig {
    pub nail: NailParams,
    pub robot: RobotParams,
    /// Downward shoulder-abduction load on z, N.
    pub loading_force_n: f64,
    pub physics_rate_hz: f64,
}

/// What the participant sees: the active nail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NailView {
    /// Counts the nails shown so far (0 for the first); changes when a new nail appears.
    pub nail_index: u32,
    pub angle_rad: f64,
    /// Unit vector along the nail, pointing away from home.
    pub axis: [f64; 2],
    /// Where the head is now, m.
    pub head: [f64; 2],
    pub hits_on_nail: u32,
}

/// The nail-and-hammer task engine.
#[derive(Debug, Clone)]
pub struct NailAndHammer {
    cfg: NailConfig,
    dt: f64,
    robot: Robot,
    rng: Rng,
    angle_index: usize,
    nail_index: u32,
    hits_on_nail: u32,
    nails_done: u32,
    hits: u32,
    /// Axial coordinate of the hand at the previous step, m.
    prev_axial: f64,
    /// Whether the hammer has been drawn back (1 cm behind the head) since the last hit: a
    /// stroke bouncing on the rendered head is one hit, not several.
    armed: bool,
    step_index: u64,
}

impl NailAndHammer {
    /// A trial at t = 0: the arm at home on the table, the first nail drawn.
    pub fn new(cfg: NailConfig, seed: u64) -> Self {
        let mut rng = Rng::new(seed, Stream::Task);
        let n = cfg.nail.angles_deg.len().max(1);
        let angle_index = ((rng.uniform() * n as f64) as usize).min(n - 1);
        NailAndHammer {
            dt: 1.0 / cfg.physics_rate_hz,
            robot: Robot::new(cfg.robot.clone(), [0.0, 0.0, 0.0]),
            cfg,
            rng,
            angle_index,
            nail_index: 0,
            hits_on_nail: 0,
            nails_done: 0,
            hits: 0,
            prev_axial: 0.0,
            armed: true,
            step_index: 0,
        }
    }

    pub fn config(&self) -> &NailConfig {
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

    /// Total hits (the score).
    pub fn hits(&self) -> u32 {
        self.hits
    }

    pub fn nails_done(&self) -> u32 {
        self.nails_done
    }

    fn angle_rad(&self) -> f64 {
        self.cfg
            .nail
            .angles_deg
            .get(self.angle_index)
            .copied()
            .unwrap_or(0.0)
            .to_radians()
    }

    /// The active nail.
    pub fn view(&self) -> NailView {
        let a = self.angle_rad();
        let axis = [a.sin(), a.cos()];
        let p = &self.cfg.nail;
        let depth =
            p.nail_length_m * f64::from(self.hits_on_nail) / f64::from(p.hits_per_nail.max(1));
        let d = p.nail_distance_m + depth;
        NailView {
            nail_index: self.nail_index,
            angle_rad: a,
            axis,
            head: [d * axis[0], d * axis[1]],
            hits_on_nail: self.hits_on_nail,
        }
    }

    /// Axial and lateral coordinates of the hand relative to the active nail's axis, and the
    /// head's axial coordinate.
    fn frame(&self) -> (f64, f64, f64, [f64; 2]) {
        let v = self.view();
        let s = self.robot.state();
        let axial = s.position[X] * v.axis[0] + s.position[Y] * v.axis[1];
        let lateral = -s.position[X] * v.axis[1] + s.position[Y] * v.axis[0];
        let head = v.head[0] * v.axis[0] + v.head[1] * v.axis[1];
        (axial, lateral, head, v.axis)
    }

    /// The haptic force of the nail head on the hand now, N (x, y).
    pub fn haptic_force(&self) -> [f64; 2] {
        let (axial, lateral, head, axis) = self.frame();
        let p = &self.cfg.nail;
        if axial <= head || lateral.abs() > p.head_half_width_m {
            return [0.0, 0.0];
        }
        let s = self.robot.state();
        let v_axial = s.velocity[X] * axis[0] + s.velocity[Y] * axis[1];
        let push = (p.head_stiffness_n_per_m * (axial - head)
            + p.head_damping_n_s_per_m * v_axial.max(0.0))
        .max(0.0);
        [-push * axis[0], -push * axis[1]]
    }

    /// Advances one physics step with the participant's force (x, y, z, N).
    pub fn step(&mut self, participant_force: [f64; 3]) {
        let haptic = self.haptic_force();
        let force = [
            participant_force[0] + haptic[0],
            participant_force[1] + haptic[1],
            participant_force[2] - self.cfg.loading_force_n,
        ];
        self.robot.step(force, self.dt);
        self.step_index += 1;
        let (axial, lateral, head, axis) = self.frame();
        let p = self.cfg.nail.clone();
        // A hit: the hand crosses the head going outward, on the head, fast and aligned.
        if axial < head - 0.01 {
            self.armed = true;
        }
        if self.armed
            && self.prev_axial < head
            && axial >= head
            && lateral.abs() <= p.head_half_width_m
        {
            self.armed = false;
            let s = self.robot.state();
            let (vx, vy) = (s.velocity[X], s.velocity[Y]);
            let v_axial = vx * axis[0] + vy * axis[1];
            let speed = vx.hypot(vy);
            let aligned = speed > 0.0
                && (v_axial / speed).clamp(-1.0, 1.0).acos()
                    <= p.alignment_tolerance_deg.to_radians();
            if aligned && v_axial > p.min_speed_m_per_s {
                self.hits += 1;
                self.hits_on_nail += 1;
                if self.hits_on_nail >= p.hits_per_nail {
                    self.next_nail();
                }
            }
        }
        self.prev_axial = self.frame().0;
    }

    /// A fresh nail at another of the angles, drawn uniformly.
    fn next_nail(&mut self) {
        self.nails_done += 1;
        self.nail_index += 1;
        self.hits_on_nail = 0;
        let n = self.cfg.nail.angles_deg.len();
        if n > 1 {
            let k = ((self.rng.uniform() * (n - 1) as f64) as usize).min(n - 2);
            self.angle_index = if k >= self.angle_index { k + 1 } else { k };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task() -> NailAndHammer {
        NailAndHammer::new(
            NailConfig {
                nail: NailParams::default(),
                robot: RobotParams::default(),
                loading_force_n: 0.0,
                physics_rate_hz: 1000.0,
            },
            3,
        )
    }

    /// Drives the hand with a PD to `goal` for `steps` steps.
    fn drive(t: &mut NailAndHammer, goal: [f64; 2], steps: usize) {
        for _ in 0..steps {
            let s = *t.robot().state();
            t.step([
                600.0 * (goal[0] - s.position[X]) - 60.0 * s.velocity[X],
                600.0 * (goal[1] - s.position[Y]) - 60.0 * s.velocity[Y],
                0.0,
            ]);
        }
    }

    #[test]
    fn eleven_angles_and_seven_aligned_fast_strokes_drive_a_nail_home() {
        assert_eq!(NailParams::default().angles_deg.len(), 11);
        assert_eq!(NailParams::default().angles_deg[0], -50.0);
        let mut t = task();
        let first = t.view();
        for k in 0..7 {
            let v = t.view();
            assert_eq!(v.hits_on_nail, k);
            drive(&mut t, [v.axis[0] * 0.05, v.axis[1] * 0.05], 400);
            drive(
                &mut t,
                [v.head[0] + v.axis[0] * 0.02, v.head[1] + v.axis[1] * 0.02],
                400,
            );
        }
        assert_eq!(t.hits(), 7);
        assert_eq!(t.nails_done(), 1);
        let next = t.view();
        assert_eq!(next.nail_index, 1);
        assert_ne!(
            next.angle_rad, first.angle_rad,
            "a new nail at another angle"
        );
        assert_eq!(next.hits_on_nail, 0);
    }

    #[test]
    fn slow_or_misaligned_strokes_do_not_count_and_the_head_pushes_back() {
        let mut t = task();
        let v = t.view();
        // Creep onto the head slowly: no hit, and the wall pushes back along the axis.
        drive(
            &mut t,
            [v.head[0] - v.axis[0] * 0.015, v.head[1] - v.axis[1] * 0.015],
            1500,
        );
        for _ in 0..4000 {
            let s = *t.robot().state();
            let goal = [v.head[0] + v.axis[0] * 0.01, v.head[1] + v.axis[1] * 0.01];
            t.step([
                100.0 * (goal[0] - s.position[X]) - 60.0 * s.velocity[X],
                100.0 * (goal[1] - s.position[Y]) - 60.0 * s.velocity[Y],
                0.0,
            ]);
        }
        assert_eq!(t.hits(), 0);
        let h = t.haptic_force();
        assert!(
            h[0] * v.axis[0] + h[1] * v.axis[1] < 0.0,
            "pushes back: {h:?}"
        );
        // A fast stroke at 45 degrees to the axis misses.
        let mut t = task();
        let v = t.view();
        let side = [v.axis[1], -v.axis[0]];
        let start = [
            v.head[0] - 0.04 * (v.axis[0] + side[0]),
            v.head[1] - 0.04 * (v.axis[1] + side[1]),
        ];
        drive(&mut t, start, 800);
        drive(
            &mut t,
            [
                v.head[0] + 0.03 * (v.axis[0] + side[0]),
                v.head[1] + 0.03 * (v.axis[1] + side[1]),
            ],
            400,
        );
        assert_eq!(t.hits(), 0);
    }
}
