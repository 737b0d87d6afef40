//! The simulated ACT-3D robot: a HapticMASTER admittance robot with a load cell (SPEC §1).
//!
//! Admittance model per axis, `m a + b v = F`, where `F` is the sum of the participant's force
//! (measured by the load cell), the haptic force the task renders, the shoulder-abduction
//! loading and, on z, the contact force of the haptic table at z = 0. Integrated with
//! semi-implicit (symplectic) Euler at the physics rate, which is stable for this first-order
//! damped inertia and for the stiff table spring at 1 kHz (omega dt = 0.05 << 2).

use serde::Serialize;

/// Axis indices of the robot's state arrays.
pub const X: usize = 0;
/// See [`X`].
pub const Y: usize = 1;
/// See [`X`].
pub const Z: usize = 2;

/// Mechanical parameters of the simulated robot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotParams {
    /// Rendered inertia per axis in kg: the lab's code set the HapticMASTER to 4.0 kg (SPEC §1).
    pub mass_kg: f64,
    /// Rendered viscous damping per axis in N s/m. The lab's value is not documented; 3 N s/m
    /// gives a velocity time constant m/b of 1.3 s, slower than any task rhythm (>= 0.5 Hz), so
    /// it stops slow drift without shaping the dynamic motion the assessment measures.
    pub damping_n_s_per_m: f64,
    /// Stiffness of the rendered haptic table (z = 0) in N/m: typical for a HapticMASTER wall;
    /// a 14 N load (35 % of a 40 N maximum) sinks it 1.4 mm.
    pub table_stiffness_n_per_m: f64,
    /// Damping of the table contact in N s/m (about 0.7 of critical with 4 kg and 10 kN/m), so
    /// the arm comes to rest on the table instead of bouncing.
    pub table_damping_n_s_per_m: f64,
    /// Height above the table in m above which the arm counts as lifted (SPEC §1: +0.01 m).
    pub lift_threshold_m: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        RobotParams {
            mass_kg: 4.0,
            damping_n_s_per_m: 3.0,
            table_stiffness_n_per_m: 10_000.0,
            table_damping_n_s_per_m: 280.0,
            lift_threshold_m: 0.01,
        }
    }
}

/// Position (m) and velocity (m/s) of the end-effector; z = 0 is the table surface.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
}

/// The robot: parameters and state.
#[derive(Debug, Clone)]
pub struct Robot {
    params: RobotParams,
    state: RobotState,
}

impl Robot {
    /// A robot at rest at `position` (the trial's home position is on the table, z = 0).
    pub fn new(params: RobotParams, position: [f64; 3]) -> Self {
        Robot {
            params,
            state: RobotState {
                position,
                velocity: [0.0; 3],
            },
        }
    }

    pub fn params(&self) -> &RobotParams {
        &self.params
    }

    pub fn state(&self) -> &RobotState {
        &self.state
    }

    /// Sets the height to `z` m at rest on z: a device in the loop that reports its own
    /// measured height (`Interact`'s `z`) overrides the simulated z axis this way.
    pub fn set_z(&mut self, z: f64) {
        self.state.position[Z] = z;
        self.state.velocity[Z] = 0.0;
    }

    /// Whether the arm is lifted above the table (SPEC §1: z > +0.01 m).
    pub fn lifted(&self) -> bool {
        self.state.position[Z] > self.params.lift_threshold_m
    }

    /// Upward contact force of the table in N: a unilateral spring-damper that only pushes,
    /// and only while the end-effector is below z = 0, so the robot cannot go through it.
    pub fn table_force(&self) -> f64 {
        let z = self.state.position[Z];
        if z >= 0.0 {
            return 0.0;
        }
        let vz = self.state.velocity[Z];
        (-self.params.table_stiffness_n_per_m * z - self.params.table_damping_n_s_per_m * vz)
            .max(0.0)
    }

    /// Acceleration in m/s^2 under the external force `force` (participant + haptic + loading,
    /// in N) in the current state, table contact included: `a = (F - b v) / m`.
    pub fn acceleration(&self, force: [f64; 3]) -> [f64; 3] {
        let p = &self.params;
        let mut a = [0.0; 3];
        for (axis, acc) in a.iter_mut().enumerate() {
            let mut f = force[axis] - p.damping_n_s_per_m * self.state.velocity[axis];
            if axis == Z {
                f += self.table_force();
            }
            *acc = f / p.mass_kg;
        }
        a
    }

    /// Advances the robot by `dt` seconds under `force`; returns the acceleration applied over
    /// the step (the bowl's acceleration the ball-in-bowl task feeds to the ball).
    pub fn step(&mut self, force: [f64; 3], dt: f64) -> [f64; 3] {
        let a = self.acceleration(force);
        for (axis, acc) in a.iter().enumerate() {
            // Semi-implicit Euler: velocity first, then position with the new velocity.
            self.state.velocity[axis] += acc * dt;
            self.state.position[axis] += self.state.velocity[axis] * dt;
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_force_reaches_terminal_velocity_f_over_b() {
        let mut r = Robot::new(RobotParams::default(), [0.0, 0.0, 0.05]);
        let dt = 1e-3;
        // 10 s is about 7.5 time constants m/b = 1.33 s.
        for _ in 0..10_000 {
            r.step([1.5, -0.3, 0.0], dt);
        }
        let v = r.state().velocity;
        assert!((v[X] - 1.5 / 3.0).abs() < 1e-3, "vx {}", v[X]);
        assert!((v[Y] + 0.3 / 3.0).abs() < 1e-3, "vy {}", v[Y]);
        assert!(v[Z].abs() < 1e-12);
    }

    #[test]
    fn table_holds_a_downward_load_and_is_not_lifted() {
        let mut r = Robot::new(RobotParams::default(), [0.0, 0.0, 0.0]);
        for _ in 0..5_000 {
            r.step([0.0, 0.0, -14.0], 1e-3);
        }
        let z = r.state().position[Z];
        // Static sink F / k = 1.4 mm, and never through the table by more than that.
        assert!((z + 14.0 / 10_000.0).abs() < 1e-5, "z {z}");
        assert!(!r.lifted());
        assert!((r.table_force() - 14.0).abs() < 0.01);
    }

    #[test]
    fn lifted_only_above_one_centimetre() {
        let mut r = Robot::new(RobotParams::default(), [0.0, 0.0, 0.0099]);
        assert!(!r.lifted());
        r = Robot::new(RobotParams::default(), [0.0, 0.0, 0.0101]);
        assert!(r.lifted());
    }
}
