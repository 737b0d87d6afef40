//! What the operator's body does between the task behaviour and the robot: the feedback
//! delay line of what was seen or felt, and the motor output (strength limits,
//! signal-dependent noise, the low-pass).

use crate::human::params::ArmParams;
use crate::rng::Rng;
use crate::robot::{X, Y, Z};

/// What the participant saw of the ball at one step, kept for the feedback delay.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Percept {
    pub(super) theta: [f64; 2],
    pub(super) omega: [f64; 2],
    pub(super) green: bool,
}

/// A fixed-capacity ring buffer: `delayed(n)` is what was pushed n steps ago (or the oldest,
/// before n steps have passed: the scene is taken as unchanged before the trial started).
#[derive(Debug, Clone)]
pub(super) struct DelayLine {
    buf: Vec<Percept>,
    head: usize,
    len: usize,
}

impl DelayLine {
    pub(super) fn new(max_delay_steps: usize) -> Self {
        DelayLine {
            buf: vec![Percept::default(); max_delay_steps + 1],
            head: 0,
            len: 0,
        }
    }

    pub(super) fn push(&mut self, p: Percept) {
        self.head = (self.head + 1) % self.buf.len();
        self.buf[self.head] = p;
        self.len = (self.len + 1).min(self.buf.len());
    }

    pub(super) fn delayed(&self, steps: usize) -> Percept {
        let n = self.buf.len();
        let back = steps.min(self.len.saturating_sub(1)) % n;
        self.buf[(self.head + n - back) % n]
    }
}

/// Strength limits, signal-dependent noise and the motor low-pass of one hand.
#[derive(Debug, Clone)]
pub(super) struct Motor {
    alpha: f64,
    noise_gain: f64,
    output: [f64; 3],
}

impl Motor {
    pub(super) fn new(p: &ArmParams, dt: f64) -> Self {
        let alpha = 1.0 - (-std::f64::consts::TAU * p.motor_cutoff_hz * dt).exp();
        // A first-order filter y += alpha (x - y) fed white noise of variance s^2 has
        // stationary variance s^2 alpha / (2 - alpha): scale so the output noise is s.
        Motor {
            alpha,
            noise_gain: ((2.0 - alpha) / alpha).sqrt(),
            output: [0.0; 3],
        }
    }

    pub(super) fn drive(
        &mut self,
        p: &ArmParams,
        rng: &mut Rng,
        mut command: [f64; 3],
    ) -> [f64; 3] {
        // No overflow is possible at these magnitudes, so skip hypot's care (and cost).
        let planar = (command[X] * command[X] + command[Y] * command[Y]).sqrt();
        if planar > p.max_planar_force_n {
            let s = p.max_planar_force_n / planar;
            command[X] *= s;
            command[Y] *= s;
        }
        command[Z] = command[Z].clamp(-p.max_abduction_force_n, p.max_abduction_force_n);
        for (axis, c) in command.iter().enumerate() {
            let sd = p.noise_floor_n + p.noise_signal_fraction * c.abs();
            let noisy = c + sd * self.noise_gain * rng.normal();
            self.output[axis] += self.alpha * (noisy - self.output[axis]);
        }
        self.output
    }
}

/// Wraps an angle to [-pi, pi] (`round` is much cheaper than `rem_euclid` per step).
pub(super) fn wrap(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    a - tau * (a / tau).round()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_line_returns_what_was_seen_n_steps_ago() {
        let mut d = DelayLine::new(3);
        let percept = |v: f64| Percept {
            theta: [v, 0.0],
            omega: [0.0; 2],
            green: false,
        };
        d.push(percept(1.0));
        assert_eq!(d.delayed(3).theta[0], 1.0, "oldest before the buffer fills");
        for v in 2..=10 {
            d.push(percept(f64::from(v)));
        }
        assert_eq!(d.delayed(0).theta[0], 10.0);
        assert_eq!(d.delayed(3).theta[0], 7.0);
        assert_eq!(d.delayed(9).theta[0], 7.0, "clamped to the capacity");
    }
}
