//! Calibration procedures run before the tasks (SPEC §1; thesis §3.4, experimental setup):
//! the arm's weight, the maximum shoulder abduction force (against a stiff spring,
//! k = 1000 N/m, three tries, the highest z force kept; loading is a fraction of it), and
//! the reachable workspace ("clean the table": the hand sweeps the table and the area it
//! covers becomes the workspace; ball-in-bowl targets are then placed only inside it).
//!
//! The procedures run the robot model at 1 kHz with the simulated participant's arm; a lab
//! measurement can be passed in instead (`dyad.device.v1.Calibration`).

use serde::Serialize;

use crate::human::ArmParams;
use crate::rng::{Rng, Stream};
use crate::robot::{Robot, RobotParams, X, Y, Z};
pub use crate::workspace::{DEFAULT_CELL_M, MAX_CELLS_PER_SIDE, Workspace};

/// What the calibration procedures measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// Weight of the relaxed arm on the robot, N (mean downward load-cell force).
    pub arm_weight_n: f64,
    /// Maximum shoulder abduction force, N: the highest z force of the tries.
    pub max_abduction_force_n: f64,
    /// The peak z force of each try, N.
    pub abduction_tries_n: Vec<f64>,
    /// The reachable workspace.
    pub workspace: Workspace,
}

/// Constants of the procedures (SPEC §1).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcedureParams {
    /// Spring the robot renders on z while the participant pushes up, N/m.
    pub abduction_spring_n_per_m: f64,
    /// Number of abduction tries; the highest is kept.
    pub abduction_tries: usize,
    /// Seconds per abduction try (ramp up 1 s, hold 1 s, relax 1 s).
    pub abduction_try_s: f64,
    /// Seconds the relaxed arm rests on the robot for the weight; the first second is dropped.
    pub arm_weight_s: f64,
    /// Seconds of "clean the table".
    pub workspace_s: f64,
    /// Angular sectors of the polar hull that turns the swept path into an area.
    pub workspace_sectors: usize,
    /// Half-width of the grid around home, m.
    pub workspace_half_width_m: f64,
}

impl Default for ProcedureParams {
    fn default() -> Self {
        ProcedureParams {
            abduction_spring_n_per_m: 1000.0,
            abduction_tries: 3,
            abduction_try_s: 3.0,
            arm_weight_s: 3.0,
            workspace_s: 20.0,
            workspace_sectors: 36,
            workspace_half_width_m: 0.3,
        }
    }
}

const DT: f64 = 1e-3;

/// Runs the three procedures with a simulated arm `arm`; try-to-try variation is seeded.
pub fn calibrate_simulated(arm: &ArmParams, seed: u64) -> Calibration {
    let p = ProcedureParams::default();
    let mut rng = Rng::new(seed, Stream::Calibration);
    let arm_weight_n = measure_arm_weight(arm, &p, &mut rng);
    let abduction_tries_n = measure_abduction(arm, &p, &mut rng);
    let max_abduction_force_n = abduction_tries_n.iter().copied().fold(0.0, f64::max);
    let workspace = measure_workspace(arm, &p, &mut rng);
    Calibration {
        arm_weight_n,
        max_abduction_force_n,
        abduction_tries_n,
        workspace,
    }
}

/// The robot holds the relaxed arm with a spring at z = 0.05 m; the load cell reads the arm's
/// weight (plus motor noise) pushing down.
fn measure_arm_weight(arm: &ArmParams, p: &ProcedureParams, rng: &mut Rng) -> f64 {
    let mut robot = Robot::new(RobotParams::default(), [0.0, 0.0, 0.05]);
    let steps = (p.arm_weight_s / DT).round() as usize;
    let (mut sum, mut n) = (0.0, 0.0_f64);
    for k in 0..steps {
        let fz = -arm.arm_weight_n + arm.noise_floor_n * rng.normal();
        let s = robot.state();
        let hold = p.abduction_spring_n_per_m * (0.05 - s.position[Z]) - 60.0 * s.velocity[Z];
        robot.step([0.0, 0.0, fz + hold], DT);
        if k as f64 * DT >= 1.0 {
            sum += fz;
            n += 1.0;
        }
    }
    -sum / n.max(1.0)
}

/// Three tries against the stiff spring: ramp up to a try's peak (90-100 % of the arm's
/// maximum), hold, relax; the load cell's highest z force per try.
fn measure_abduction(arm: &ArmParams, p: &ProcedureParams, rng: &mut Rng) -> Vec<f64> {
    (0..p.abduction_tries)
        .map(|_| {
            let peak = arm.max_abduction_force_n * rng.range(0.9, 1.0);
            let mut robot = Robot::new(RobotParams::default(), [0.0, 0.0, 0.05]);
            let steps = (p.abduction_try_s / DT).round() as usize;
            let mut best: f64 = 0.0;
            for k in 0..steps {
                let t = k as f64 * DT;
                let level = if t < 1.0 {
                    t
                } else if t < 2.0 {
                    1.0
                } else {
                    (3.0 - t).max(0.0)
                };
                let fz = peak * level + arm.noise_floor_n * rng.normal();
                let s = robot.state();
                let spring =
                    p.abduction_spring_n_per_m * (0.05 - s.position[Z]) - 60.0 * s.velocity[Z];
                robot.step([0.0, 0.0, fz + spring], DT);
                best = best.max(fz);
            }
            best
        })
        .collect()
}

/// "Clean the table": the hand spirals out from home on the table towards the arm's reach
/// (forward and sideways up to the reach radius, towards the body up to 0.4 of it), the path
/// is binned into sectors around home and each sector is filled out to the farthest point
/// reached in it.
fn measure_workspace(arm: &ArmParams, p: &ProcedureParams, rng: &mut Rng) -> Workspace {
    let mut robot = Robot::new(RobotParams::default(), [0.0, 0.0, 0.0]);
    let steps = (p.workspace_s / DT).round() as usize;
    let sectors = p.workspace_sectors.max(4);
    let mut reach = vec![0.0f64; sectors];
    let tau = std::f64::consts::TAU;
    let reach_scale = rng.range(0.95, 1.0);
    for k in 0..steps {
        let t = k as f64 * DT;
        let angle = tau * 0.4 * t;
        let limit = arm.reach_radius_m * reach_scale * if angle.sin() < 0.0 { 0.4 } else { 1.0 };
        let r = limit * (t / (0.75 * p.workspace_s)).min(1.0);
        let goal = [r * angle.cos(), r * angle.sin()];
        let s = robot.state();
        let (kp, kd) = (4.0 * (tau * 2.0_f64).powi(2), 2.0 * 0.8 * tau * 2.0 * 4.0);
        let f = [
            kp * (goal[0] - s.position[X]) - kd * s.velocity[X],
            kp * (goal[1] - s.position[Y]) - kd * s.velocity[Y],
            0.0,
        ];
        robot.step(f, DT);
        let q = robot.state().position;
        let sector = (((q[Y].atan2(q[X]) + std::f64::consts::PI) / tau * sectors as f64) as usize)
            .min(sectors - 1);
        reach[sector] = reach[sector].max((q[X] * q[X] + q[Y] * q[Y]).sqrt());
    }
    let half = p.workspace_half_width_m;
    let n = ((2.0 * half) / DEFAULT_CELL_M).round() as u32;
    let mut covered = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let c = [
                -half + (f64::from(i) + 0.5) * DEFAULT_CELL_M,
                -half + (f64::from(j) + 0.5) * DEFAULT_CELL_M,
            ];
            let sector = (((c[1].atan2(c[0]) + std::f64::consts::PI) / tau * sectors as f64)
                as usize)
                .min(sectors - 1);
            if c[0].hypot(c[1]) <= reach[sector] {
                covered.push(j * n + i);
            }
        }
    }
    if covered.is_empty() {
        // The arm did not move at all: the cell at home is still reachable.
        covered.push((n / 2) * n + n / 2);
    }
    Workspace {
        cell_m: DEFAULT_CELL_M,
        origin_m: [-half, -half],
        nx: n,
        ny: n,
        covered,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::{ArmRole, Group};
    use crate::human::{PersonTraits, Profile};

    fn arm(group: Group, fma: u32, role: ArmRole) -> ArmParams {
        ArmParams::derive(&Profile {
            group,
            ue_fma: fma,
            arm_role: role,
            loading_fraction: 0.0,
            traits: PersonTraits::typical(),
        })
    }

    #[test]
    fn procedures_measure_the_arm() {
        let able = arm(Group::AbleBodied, 0, ArmRole::Unaffected);
        let c = calibrate_simulated(&able, 1);
        assert!(
            (c.arm_weight_n - able.arm_weight_n).abs() < 0.1,
            "{}",
            c.arm_weight_n
        );
        assert_eq!(c.abduction_tries_n.len(), 3);
        let best = c.abduction_tries_n.iter().copied().fold(0.0, f64::max);
        assert_eq!(c.max_abduction_force_n, best, "the highest try is kept");
        assert!(c.max_abduction_force_n > 0.85 * able.max_abduction_force_n);
        assert!(c.max_abduction_force_n < 1.05 * able.max_abduction_force_n);
        // The swept area is about the reach: forward half-disc plus a shallower back.
        let r = able.reach_radius_m;
        let area = c.workspace.area_m2();
        let expected = std::f64::consts::PI * r * r * (1.0 + 0.16) / 2.0;
        assert!(
            (area - expected).abs() < 0.3 * expected,
            "area {area} vs {expected}"
        );
        assert!(c.workspace.contains([0.0, 0.1]));
        assert!(!c.workspace.contains([0.0, 0.25]), "beyond the reach");
        // A severe paretic arm reaches less.
        let severe = calibrate_simulated(&arm(Group::Stroke, 10, ArmRole::Paretic), 1);
        assert!(severe.workspace.area_m2() < 0.6 * area);
        assert!(severe.max_abduction_force_n < c.max_abduction_force_n);
    }

    #[test]
    fn samples_stay_inside_the_workspace() {
        let c = calibrate_simulated(&arm(Group::Stroke, 30, ArmRole::Paretic), 4);
        let mut rng = Rng::new(2, Stream::Task);
        for _ in 0..2000 {
            let p = c.workspace.sample(&mut rng);
            assert!(c.workspace.contains(p), "{p:?}");
        }
    }
}
