//! Control-affine robot models the planner executes definitions on (thesis eq. 5.4,
//! `x_dot = g(x) + h(x) u`), discretized with one fixed step each.

use dyad_kit::{Error, Result};

/// Gravity, m/s^2.
pub const G: f64 = 9.81;

/// A model: its state and input sizes, step, the step's Jacobians, input bounds and which
/// state components form the task's state space (the ergodic dimensions).
#[derive(Debug, Clone, PartialEq)]
pub enum Model {
    DoubleIntegrator(DoubleIntegrator),
    CartPole(CartPole),
}

/// The 2-D end-effector as a double integrator: state `[x, y, x_dot, y_dot]` (m, m/s),
/// input `[x_ddot, y_ddot]` (m/s^2); the task space is `(x, y)`.
#[derive(Debug, Clone, PartialEq)]
pub struct DoubleIntegrator {
    /// Step, s.
    pub dt: f64,
    /// Largest acceleration per axis, m/s^2.
    pub max_accel: f64,
}

impl Default for DoubleIntegrator {
    fn default() -> Self {
        DoubleIntegrator {
            dt: 0.05,
            max_accel: 2.0,
        }
    }
}

/// The cart-pole of the lab study (thesis section 5.3.2): state
/// `[theta, theta_dot, x, x_dot]` with `theta = 0` upright and `pi` hanging at rest (rad,
/// rad/s, m, m/s); input the cart's acceleration (m/s^2). A point mass `m` at length `l` with
/// viscous damping `B` at the pivot:
/// `theta_ddot = (g sin(theta) - u cos(theta)) / l - B theta_dot / (m l^2)`.
/// The task space is `(theta, theta_dot)`.
#[derive(Debug, Clone, PartialEq)]
pub struct CartPole {
    pub dt: f64,
    /// Pendulum mass, kg.
    pub mass: f64,
    /// Pivot damping, N m s/rad.
    pub damping: f64,
    /// Pendulum length, m.
    pub length: f64,
    /// Largest cart acceleration, m/s^2.
    pub max_accel: f64,
}

impl Default for CartPole {
    fn default() -> Self {
        // The lab's values (issue 10): m 0.1, B 0.1, l 2 m, dt 0.01. The acceleration limit is
        // ours: at 5 m/s^2 (about g/2) one push cannot invert the pole, so inverting it takes
        // the energy pumping the study's participants had to learn.
        CartPole {
            dt: 0.01,
            mass: 0.1,
            damping: 0.1,
            length: 2.0,
            max_accel: 5.0,
        }
    }
}

/// Names the CLI and the gRPC API accept.
pub const MODEL_NAMES: [&str; 2] = ["double-integrator", "cart-pole"];

impl Model {
    pub fn from_name(name: &str) -> Result<Model> {
        match name {
            "double-integrator" => Ok(Model::DoubleIntegrator(DoubleIntegrator::default())),
            "cart-pole" => Ok(Model::CartPole(CartPole::default())),
            other => Err(Error::invalid(
                "model",
                format!("{other:?}"),
                "must be double-integrator or cart-pole",
            )),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Model::DoubleIntegrator(_) => MODEL_NAMES[0],
            Model::CartPole(_) => MODEL_NAMES[1],
        }
    }

    pub fn state_dim(&self) -> usize {
        4
    }

    pub fn input_dim(&self) -> usize {
        match self {
            Model::DoubleIntegrator(_) => 2,
            Model::CartPole(_) => 1,
        }
    }

    pub fn dt(&self) -> f64 {
        match self {
            Model::DoubleIntegrator(m) => m.dt,
            Model::CartPole(m) => m.dt,
        }
    }

    /// The largest magnitude of each input.
    pub fn max_input(&self) -> f64 {
        match self {
            Model::DoubleIntegrator(m) => m.max_accel,
            Model::CartPole(m) => m.max_accel,
        }
    }

    /// The state components that form the task space, in order.
    pub fn task_components(&self) -> &'static [usize] {
        &[0, 1]
    }

    /// Names of the state components, for CSV headers.
    pub fn state_names(&self) -> &'static [&'static str] {
        match self {
            Model::DoubleIntegrator(_) => &["x", "y", "x_dot", "y_dot"],
            Model::CartPole(_) => &["theta", "theta_dot", "x", "x_dot"],
        }
    }

    pub fn input_names(&self) -> &'static [&'static str] {
        match self {
            Model::DoubleIntegrator(_) => &["x_ddot", "y_ddot"],
            Model::CartPole(_) => &["cart_accel"],
        }
    }

    /// One step from `x` under `u` into `out`, and, when given, the step's Jacobians
    /// `a = d out / d x` (4 x 4, row-major) and `b = d out / d u` (4 x m).
    pub fn step(
        &self,
        x: &[f64],
        u: &[f64],
        out: &mut [f64],
        jac: Option<(&mut [f64], &mut [f64])>,
    ) {
        match self {
            Model::DoubleIntegrator(m) => {
                // Exact discretization under a constant acceleration over the step.
                let (dt, h) = (m.dt, 0.5 * m.dt * m.dt);
                out[0] = x[0] + dt * x[2] + h * u[0];
                out[1] = x[1] + dt * x[3] + h * u[1];
                out[2] = x[2] + dt * u[0];
                out[3] = x[3] + dt * u[1];
                if let Some((a, b)) = jac {
                    a.fill(0.0);
                    b.fill(0.0);
                    for i in 0..4 {
                        a[i * 4 + i] = 1.0;
                    }
                    a[2] = dt;
                    a[4 + 3] = dt;
                    b[0] = h;
                    b[2 + 1] = h;
                    b[2 * 2] = dt;
                    b[3 * 2 + 1] = dt;
                }
            }
            Model::CartPole(m) => {
                // Semi-implicit Euler: velocities first, positions with the new velocities;
                // it keeps the undamped pendulum's energy bounded at dt = 0.01.
                let dt = m.dt;
                let c_damp = m.damping / (m.mass * m.length * m.length);
                let (s, c) = x[0].sin_cos();
                let acc = (G * s - u[0] * c) / m.length - c_damp * x[1];
                let w = x[1] + dt * acc;
                let v = x[3] + dt * u[0];
                out[1] = w;
                out[0] = x[0] + dt * w;
                out[3] = v;
                out[2] = x[2] + dt * v;
                if let Some((a, b)) = jac {
                    a.fill(0.0);
                    let dacc_dth = (G * c + u[0] * s) / m.length;
                    // row theta_dot
                    a[4] = dt * dacc_dth;
                    a[4 + 1] = 1.0 - dt * c_damp;
                    // row theta = theta + dt * w
                    a[0] = 1.0 + dt * a[4];
                    a[1] = dt * a[4 + 1];
                    // row x_dot, row x
                    a[3 * 4 + 3] = 1.0;
                    a[2 * 4 + 2] = 1.0;
                    a[2 * 4 + 3] = dt;
                    let dacc_du = -c / m.length;
                    b[1] = dt * dacc_du;
                    b[0] = dt * b[1];
                    b[3] = dt;
                    b[2] = dt * dt;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobians_match_finite_differences() {
        for model in [
            Model::from_name("double-integrator").unwrap(),
            Model::from_name("cart-pole").unwrap(),
        ] {
            let m = model.input_dim();
            let x = [0.7, -0.4, 0.3, 0.2];
            let u = vec![0.9; m];
            let mut a = [0.0; 16];
            let mut b = vec![0.0; 4 * m];
            let mut out = [0.0; 4];
            model.step(&x, &u, &mut out, Some((&mut a, &mut b)));
            let h = 1e-7;
            for j in 0..4 {
                let (mut xp, mut xm) = (x, x);
                xp[j] += h;
                xm[j] -= h;
                let (mut op, mut om) = ([0.0; 4], [0.0; 4]);
                model.step(&xp, &u, &mut op, None);
                model.step(&xm, &u, &mut om, None);
                for i in 0..4 {
                    let fd = (op[i] - om[i]) / (2.0 * h);
                    assert!(
                        (fd - a[i * 4 + j]).abs() < 1e-6,
                        "{} a[{i}][{j}]",
                        model.name()
                    );
                }
            }
            for j in 0..m {
                let (mut up, mut um) = (u.clone(), u.clone());
                up[j] += h;
                um[j] -= h;
                let (mut op, mut om) = ([0.0; 4], [0.0; 4]);
                model.step(&x, &up, &mut op, None);
                model.step(&x, &um, &mut om, None);
                for i in 0..4 {
                    let fd = (op[i] - om[i]) / (2.0 * h);
                    assert!(
                        (fd - b[i * m + j]).abs() < 1e-6,
                        "{} b[{i}][{j}]",
                        model.name()
                    );
                }
            }
        }
    }

    #[test]
    fn unknown_models_are_refused() {
        let e = Model::from_name("unicycle").unwrap_err();
        assert_eq!(
            e.to_string(),
            "model = \"unicycle\": must be double-integrator or cart-pole"
        );
    }
}
