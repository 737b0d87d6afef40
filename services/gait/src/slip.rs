//! The spring-loaded inverted pendulum hopper of thesis section 6.3: a point mass on a
//! massless spring leg, state x = [x_m, ẋ_m, z_m, ż_m, x_t] (mass position and velocity,
//! toe position), control u = [u_stance, u_flight] (leg thrust in stance, toe velocity in
//! flight), with the analytic guard: touchdown when the toe reaches the ground
//! (z_m² + (x_m - x_t)² ≤ L0² with z_m falling), liftoff when the leg is back at its rest
//! length L0 while extending.
//!
//! Training data come from a Raibert-style hopping controller (foot placement for speed,
//! thrust for apex energy) with a changing commanded speed; NCD on the sampled states is
//! then checked against the guard's mode, sample by sample. Built here: the simulation, the
//! controller and the comparison; the MPC on the learned per-mode models is in
//! [`crate::slip_mpc`].

use crate::ncd::Series;

/// Physical constants (per unit mass).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipParams {
    /// Leg rest length (m).
    pub rest_length: f64,
    /// Spring stiffness per unit mass (N/m/kg).
    pub stiffness: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
}

impl Default for SlipParams {
    fn default() -> Self {
        SlipParams {
            rest_length: 1.4,
            stiffness: 250.0,
            gravity: 9.81,
        }
    }
}

/// Hybrid mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Toe off the ground.
    Flight,
    /// Toe pinned to the ground.
    Stance,
}

/// The hopper's state and mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slip {
    /// [x_m, ẋ_m, z_m, ż_m, x_t].
    pub x: [f64; 5],
    /// Current mode (from the guard).
    pub mode: Mode,
}

impl Slip {
    /// At rest in the air at height `z` (flight), toe under the mass.
    pub fn dropped(z: f64) -> Slip {
        Slip {
            x: [0.0, 0.0, z, 0.0, 0.0],
            mode: Mode::Flight,
        }
    }

    fn derivative(&self, p: &SlipParams, u: [f64; 2], x: &[f64; 5]) -> [f64; 5] {
        match self.mode {
            Mode::Flight => [x[1], 0.0, x[3], -p.gravity, u[1]],
            Mode::Stance => {
                let dx = x[0] - x[4];
                let l = (dx * dx + x[2] * x[2]).sqrt().max(1e-6);
                // Spring plus thrust along the leg, away from the toe.
                let f = p.stiffness * (p.rest_length - l) + u[0];
                [x[1], f * dx / l, x[3], f * x[2] / l - p.gravity, 0.0]
            }
        }
    }

    /// One RK4 step of `dt` seconds, then the guard.
    pub fn step(&mut self, p: &SlipParams, u: [f64; 2], dt: f64) {
        let x = self.x;
        let add = |a: &[f64; 5], b: &[f64; 5], h: f64| -> [f64; 5] {
            std::array::from_fn(|i| a[i] + h * b[i])
        };
        let k1 = self.derivative(p, u, &x);
        let k2 = self.derivative(p, u, &add(&x, &k1, dt / 2.0));
        let k3 = self.derivative(p, u, &add(&x, &k2, dt / 2.0));
        let k4 = self.derivative(p, u, &add(&x, &k3, dt));
        self.x =
            std::array::from_fn(|i| x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        let dx = self.x[0] - self.x[4];
        let l2 = dx * dx + self.x[2] * self.x[2];
        let l0 = p.rest_length;
        match self.mode {
            Mode::Flight if l2 <= l0 * l0 && self.x[3] < 0.0 => self.mode = Mode::Stance,
            Mode::Stance if l2 >= l0 * l0 => {
                // Extending past the rest length: the leg leaves the ground.
                let radial = dx * self.x[1] + self.x[2] * self.x[3];
                if radial > 0.0 {
                    self.mode = Mode::Flight;
                }
            }
            _ => {}
        }
    }
}

/// A Raibert-style controller: in flight the toe moves to the neutral point plus a speed
/// correction; in stance the leg thrusts while extending to restore the energy of a hop with
/// apex `apex_z` at the commanded speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Raibert {
    /// Commanded forward speed (m/s).
    pub speed: f64,
    /// Apex height (m).
    pub apex_z: f64,
    /// Expected stance duration (s) for the neutral point.
    pub stance_s: f64,
    /// Foot-placement gain on the speed error (s).
    pub gain: f64,
}

impl Raibert {
    /// The control for state `s`.
    pub fn control(&self, p: &SlipParams, s: &Slip) -> [f64; 2] {
        let x = &s.x;
        match s.mode {
            Mode::Flight => {
                let target = x[0] + x[1] * self.stance_s / 2.0 + self.gain * (x[1] - self.speed);
                let target = target.clamp(x[0] - 0.6 * p.rest_length, x[0] + 0.6 * p.rest_length);
                [0.0, (20.0 * (target - x[4])).clamp(-8.0, 8.0)]
            }
            Mode::Stance => {
                let dx = x[0] - x[4];
                let l = (dx * dx + x[2] * x[2]).sqrt();
                let radial = (dx * x[1] + x[2] * x[3]) / l.max(1e-6);
                let e = 0.5 * (x[1] * x[1] + x[3] * x[3])
                    + p.gravity * x[2]
                    + 0.5 * p.stiffness * (p.rest_length - l).powi(2);
                let e_des = p.gravity * self.apex_z + 0.5 * self.speed * self.speed;
                let thrust = if radial > 0.0 {
                    (4.0 * (e_des - e)).clamp(0.0, 60.0)
                } else {
                    0.0
                };
                [thrust, 0.0]
            }
        }
    }
}

/// A recorded hopping run: the states sampled at `rate_hz` and the guard's mode of each.
#[derive(Debug, Clone, PartialEq)]
pub struct SlipRun {
    /// Channels x_m, xd_m, z_m, zd_m, x_t.
    pub series: Series,
    /// The analytic guard's mode at each sample.
    pub modes: Vec<Mode>,
}

/// Hops for `duration_s` under the Raibert controller, the commanded speed stepping through
/// `speeds` in equal parts, integrated at 1 ms and sampled at `rate_hz` (a divisor of 1000).
pub fn simulate(p: &SlipParams, speeds: &[f64], duration_s: f64, rate_hz: f64) -> SlipRun {
    // Gains found by a sweep at 0.4 m/s commanded (0.1-0.3 s, stance factor 0.6-1.8): the
    // neutral point needs 1.5 times the spring's half period, since the leg is compressed
    // for longer than a free spring would be under gravity.
    simulate_tuned(p, speeds, duration_s, rate_hz, 0.2, 1.5)
}

/// [`simulate`] with a foot-placement gain and a factor on the neutral-point stance time.
pub fn simulate_tuned(
    p: &SlipParams,
    speeds: &[f64],
    duration_s: f64,
    rate_hz: f64,
    gain: f64,
    stance_factor: f64,
) -> SlipRun {
    let dt = 1e-3;
    let every = (1.0 / (rate_hz * dt)).round().max(1.0) as usize;
    let steps = (duration_s / dt).round() as usize;
    let mut s = Slip::dropped(1.8);
    let mut ch: Vec<Vec<f64>> = (0..5).map(|_| Vec::new()).collect();
    let mut modes = Vec::new();
    for k in 0..steps {
        if k % every == 0 {
            for (c, v) in ch.iter_mut().zip(s.x) {
                c.push(v);
            }
            modes.push(s.mode);
        }
        let part = (k * speeds.len().max(1)) / steps.max(1);
        let ctl = Raibert {
            speed: speeds.get(part).copied().unwrap_or(0.0),
            apex_z: 1.6,
            stance_s: stance_factor * std::f64::consts::PI / p.stiffness.sqrt(),
            gain,
        };
        let u = ctl.control(p, &s);
        s.step(p, u, dt);
    }
    SlipRun {
        series: Series {
            rate_hz,
            names: ["x_m", "xd_m", "z_m", "zd_m", "x_t"]
                .iter()
                .map(|n| n.to_string())
                .collect(),
            channels: ch,
        },
        modes,
    }
}

/// The fraction of samples where NCD's modes, each mapped to the guard mode it overlaps
/// most, agree with the guard.
pub fn agreement(ncd_modes: &[usize], guard: &[Mode]) -> f64 {
    let count = ncd_modes.iter().max().map_or(0, |m| m + 1);
    let mut votes = vec![[0usize; 2]; count];
    for (&m, &g) in ncd_modes.iter().zip(guard) {
        votes[m][usize::from(g == Mode::Stance)] += 1;
    }
    let agree: usize = votes.iter().map(|v| v[0].max(v[1])).sum();
    agree as f64 / ncd_modes.len().max(1) as f64
}

/// The run's states without the absolute forward position, which grows without bound and
/// makes every window look new to the clusterer: [ẋ_m, z_m, ż_m, x_t - x_m]. The dynamics are
/// translation invariant, so nothing about the modes is lost.
pub fn relative_series(run: &SlipRun) -> Series {
    let c = &run.series.channels;
    let toe: Vec<f64> = c[4].iter().zip(&c[0]).map(|(t, m)| t - m).collect();
    Series {
        rate_hz: run.series.rate_hz,
        names: ["xd_m", "z_m", "zd_m", "toe_rel"]
            .iter()
            .map(|n| n.to_string())
            .collect(),
        channels: vec![c[1].clone(), c[2].clone(), c[3].clone(), toe],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hops_forward_with_both_modes() {
        let p = SlipParams::default();
        let run = simulate(&p, &[0.4], 10.0, 500.0);
        let stance = run.modes.iter().filter(|m| **m == Mode::Stance).count();
        let frac = stance as f64 / run.modes.len() as f64;
        assert!((0.15..0.7).contains(&frac), "stance fraction {frac}");
        // Upright: the mass stays above half the leg; it moves forward near 0.4 m/s.
        assert!(run.series.channels[2].iter().all(|z| *z > 0.7));
        let x = &run.series.channels[0];
        let v = (x[x.len() - 1] - x[2500]) / 5.0;
        println!("mean speed {v:.3} m/s");
        assert!((0.36..0.44).contains(&v), "mean speed {v}");
    }

    #[test]
    fn flight_is_ballistic() {
        let p = SlipParams::default();
        let mut s = Slip::dropped(3.0);
        s.x[1] = 0.5;
        for _ in 0..100 {
            s.step(&p, [0.0, 0.0], 1e-3);
        }
        assert!((s.x[2] - (3.0 - 0.5 * 9.81 * 0.01)).abs() < 1e-9);
        assert!((s.x[0] - 0.05).abs() < 1e-12);
    }

    #[test]
    fn agreement_maps_modes_by_majority() {
        let g = [Mode::Flight, Mode::Flight, Mode::Stance, Mode::Stance];
        assert_eq!(agreement(&[1, 1, 0, 0], &g), 1.0);
        assert_eq!(agreement(&[1, 0, 0, 0], &g), 0.75);
    }
}
