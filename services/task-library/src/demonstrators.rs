//! Simulated demonstrators, so the studies need no person: cart-pole users who try to invert
//! the pole by pumping energy with reaction delay and motor noise (and sometimes fail), and
//! keyboard-like end-effector demonstrations for reaching around an obstacle and for cleaning
//! a table around an object.
//!
//! Everything is deterministic given a seed.

use dyad_kit::rng::SplitMix64;

use crate::coefficients::Trajectory;
use crate::models::{CartPole, G, Model};

/// Gaussian draws for the simulations (Box-Muller on SplitMix64).
#[derive(Debug, Clone)]
pub struct Noise(SplitMix64);

impl Noise {
    pub fn new(seed: u64) -> Noise {
        Noise(SplitMix64::new(seed))
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    pub fn gauss(&mut self) -> f64 {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The cart-pole inverted region (SPEC section 5): `|theta| < 0.4` rad, `|theta_dot| < 0.75`.
pub fn inverted(theta: f64, theta_dot: f64) -> bool {
    let th =
        (theta + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    th.abs() < 0.4 && theta_dot.abs() < 0.75
}

/// Seconds a full-state cart-pole trajectory (`[theta, theta_dot, x, x_dot]` rows) spends
/// inverted, by the sample intervals that start inverted.
pub fn time_inverted(times: &[f64], states: &[f64]) -> f64 {
    (0..times.len().saturating_sub(1))
        .filter(|&j| inverted(states[j * 4], states[j * 4 + 1]))
        .map(|j| times[j + 1] - times[j])
        .sum()
}

/// The traits of one simulated cart-pole user.
#[derive(Debug, Clone, PartialEq)]
pub struct CartPoleUser {
    /// Reaction delay, s.
    pub delay: f64,
    /// Standard deviation of the motor noise on the commanded acceleration, m/s^2.
    pub motor_noise: f64,
    /// The user's habitual misjudgment of the energy to pump to, relative to the upright's
    /// (in units of `g l`): 0 is just enough, > 0 over-pumps, < 0 under-pumps.
    pub energy_error: f64,
    /// How much the misjudgment varies from attempt to attempt (same units): a novice's
    /// attempts fail both ways, some never getting high and some swinging over the top.
    pub energy_spread: f64,
    /// Balancing gains (1/s^2, 1/s) and how much they vary from attempt to attempt.
    pub kp: f64,
    pub kd: f64,
    pub gain_spread: f64,
}

impl CartPoleUser {
    /// A novice of skill `0..1` (1 nearest to an expert), drawn from `noise`.
    pub fn novice(skill: f64, noise: &mut Noise) -> CartPoleUser {
        let s = skill.clamp(0.0, 1.0);
        CartPoleUser {
            delay: 0.30 - 0.12 * s + 0.03 * noise.gauss(),
            motor_noise: 3.0 - 1.5 * s,
            energy_error: 0.5 * (0.5 - 0.3 * s) * noise.gauss(),
            energy_spread: 0.5 - 0.3 * s,
            kp: 5.0 + 2.0 * noise.gauss(),
            kd: 2.5 + 0.8 * noise.gauss(),
            gain_spread: 0.6 - 0.3 * s,
        }
    }

    /// The expert of the thesis's figure 5.2: little delay and noise.
    pub fn expert() -> CartPoleUser {
        CartPoleUser {
            delay: 0.04,
            motor_noise: 0.1,
            energy_error: 0.0,
            energy_spread: 0.0,
            kp: 8.0,
            kd: 4.0,
            gain_spread: 0.05,
        }
    }

    /// One attempt of `seconds` from the pole hanging at rest; `practice` (0 early, 1 late)
    /// lowers the noise as the user learns. The trajectory has the full state.
    pub fn attempt(
        &self,
        model: &CartPole,
        seconds: f64,
        practice: f64,
        noise: &mut Noise,
    ) -> Trajectory {
        let cp = Model::CartPole(model.clone());
        let dt = model.dt;
        let steps = (seconds / dt).round() as usize;
        let lag = ((self.delay.max(0.0)) / dt).round() as usize;
        let fatigue = 1.0 + 0.8 * (1.0 - practice.clamp(0.0, 1.0));
        let kp = self.kp * (1.0 + self.gain_spread * fatigue * noise.gauss()).max(0.2);
        let kd = self.kd * (1.0 + self.gain_spread * fatigue * noise.gauss()).max(0.2);
        // This attempt's misjudgment: the habit plus an error of either sign, larger early.
        let target =
            (self.energy_error + self.energy_spread * fatigue * noise.gauss()) * G * model.length;
        let l = model.length;
        let mut x = vec![std::f64::consts::PI - 0.05 * noise.gauss(), 0.0, 0.0, 0.0];
        let mut times = Vec::with_capacity(steps + 1);
        let mut states = Vec::with_capacity(4 * (steps + 1));
        let mut motor = 0.0;
        let mut next = [0.0; 4];
        for j in 0..=steps {
            times.push(j as f64 * dt);
            states.extend_from_slice(&x);
            if j == steps {
                break;
            }
            // The user acts on what they saw `delay` ago.
            let seen = &states[j.saturating_sub(lag) * 4..j.saturating_sub(lag) * 4 + 4];
            let th = (seen[0] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            let w = seen[1];
            let energy = 0.5 * l * l * w * w - G * l * (1.0 - th.cos());
            let mut u = if th.abs() < 0.5 && w.abs() < 1.8 {
                // Catch and balance: ask for theta_ddot = -kp theta - kd theta_dot.
                (G * th.sin() + l * (kp * th + kd * w)) / th.cos().max(0.3)
            } else {
                // Pump: dE/dt = -l u theta_dot cos(theta), so push against theta_dot cos(theta)
                // until the energy reaches the user's (mis-judged) target.
                let push = -(target - energy) * w * th.cos();
                2.0 * push
            };
            // Motor noise: a first-order low-passed Gaussian (about 0.1 s).
            motor += (dt / 0.1) * (-motor + self.motor_noise * fatigue * noise.gauss() * 3.0);
            u += motor;
            u = u.clamp(-model.max_accel, model.max_accel);
            cp.step(&x, &[u], &mut next, None);
            x.copy_from_slice(&next);
            // A user whose pole spins past the screen's speed range stops and lets it settle.
            x[1] = x[1].clamp(-6.5, 6.5);
        }
        // Theta folded into [-pi, pi) as the lab recorded it.
        for j in 0..times.len() {
            let th = states[j * 4];
            states[j * 4] = (th + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
        }
        Trajectory {
            dims: 4,
            times,
            states,
        }
    }
}

/// A cart-pole participant's demonstrations, chosen as in the thesis (section 5.3.2): the
/// best attempts of the last set as positives, failed attempts of the first set as negatives.
#[derive(Debug, Clone)]
pub struct CartPoleDemos {
    pub positives: Vec<Trajectory>,
    pub negatives: Vec<Trajectory>,
}

/// Attempts per set, as in the lab (thesis section 5.3.2).
const ATTEMPTS_PER_SET: usize = 30;

/// `count` positive and `count` negative 30-second demonstrations of a novice of the given
/// skill. A positive must reach the inverted region at least once; a negative never does.
/// Fewer are returned when the user produced fewer of a kind in a set.
pub fn cartpole_participant(skill: f64, count: usize, seed: u64) -> CartPoleDemos {
    let mut noise = Noise::new(seed);
    let user = CartPoleUser::novice(skill, &mut noise);
    let model = CartPole::default();
    let mut late: Vec<(f64, Trajectory)> = (0..ATTEMPTS_PER_SET)
        .map(|_| {
            let t = user.attempt(&model, 30.0, 1.0, &mut noise);
            (time_inverted(&t.times, &t.states), t)
        })
        .filter(|(s, _)| *s > 0.0)
        .collect();
    late.sort_by(|a, b| b.0.total_cmp(&a.0));
    let positives = late.into_iter().take(count).map(|p| p.1).collect();
    let negatives = (0..ATTEMPTS_PER_SET)
        .map(|_| user.attempt(&model, 30.0, 0.0, &mut noise))
        .filter(|t| time_inverted(&t.times, &t.states) == 0.0)
        .take(count)
        .collect();
    CartPoleDemos {
        positives,
        negatives,
    }
}

/// The table of the end-effector tasks: `[0, 1] x [0, 1]` m.
pub const TABLE: (f64, f64) = (0.0, 1.0);

/// Keyboard teleoperation: eight arrow directions at a fixed speed, the key chosen toward a
/// goal and re-chosen after a human decision interval, sometimes wrongly.
#[derive(Debug, Clone)]
struct Keyboard {
    speed: f64,
    dt: f64,
    key: (f64, f64),
    hold: f64,
}

impl Keyboard {
    fn new() -> Keyboard {
        Keyboard {
            speed: 0.15,
            dt: 0.05,
            key: (0.0, 0.0),
            hold: 0.0,
        }
    }

    /// Moves `p` one step toward `goal` (within `tol` it releases the keys).
    fn step(&mut self, p: &mut [f64; 2], goal: [f64; 2], tol: f64, noise: &mut Noise) {
        self.hold -= self.dt;
        if self.hold <= 0.0 {
            let (dx, dy) = (goal[0] - p[0], goal[1] - p[1]);
            let sgn = |v: f64| if v.abs() < tol { 0.0 } else { v.signum() };
            self.key = (sgn(dx), sgn(dy));
            if noise.unit() < 0.08 {
                // A wrong key now and then.
                self.key = (
                    (noise.unit() * 3.0).floor() - 1.0,
                    (noise.unit() * 3.0).floor() - 1.0,
                );
            }
            self.hold = noise.uniform(0.15, 0.4);
        }
        let norm = self.key.0.hypot(self.key.1).max(1.0);
        for (i, k) in [self.key.0, self.key.1].into_iter().enumerate() {
            p[i] = (p[i] + self.speed * self.dt * k / norm + 0.002 * noise.gauss())
                .clamp(TABLE.0, TABLE.1);
        }
    }
}

fn record(times: &mut Vec<f64>, states: &mut Vec<f64>, t: f64, p: [f64; 2]) {
    times.push(t);
    states.extend_from_slice(&p);
}

/// The reaching scene: start region, obstacle and target (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachScene {
    pub obstacle: [f64; 2],
    pub obstacle_radius: f64,
    pub target: [f64; 2],
    pub target_radius: f64,
}

impl Default for ReachScene {
    fn default() -> Self {
        ReachScene {
            obstacle: [0.5, 0.5],
            obstacle_radius: 0.12,
            target: [0.82, 0.82],
            target_radius: 0.06,
        }
    }
}

/// A positive reaching demonstration (10-15 s, 2-D positions): around the obstacle by one
/// side to the target, then holding there.
pub fn reach_positive(scene: &ReachScene, noise: &mut Noise) -> Trajectory {
    let seconds = noise.uniform(10.0, 15.0);
    let mut kb = Keyboard::new();
    let mut p = [noise.uniform(0.05, 0.3), noise.uniform(0.05, 0.3)];
    let via = if noise.unit() < 0.5 {
        [0.8, 0.2]
    } else {
        [0.2, 0.8]
    };
    let mut reached_via = false;
    let (mut times, mut states) = (Vec::new(), Vec::new());
    let mut t = 0.0;
    while t <= seconds {
        record(&mut times, &mut states, t, p);
        if (p[0] - via[0]).hypot(p[1] - via[1]) < 0.08 {
            reached_via = true;
        }
        let goal = if reached_via { scene.target } else { via };
        kb.step(&mut p, goal, 0.03, noise);
        t += kb.dt;
    }
    Trajectory {
        dims: 2,
        times,
        states,
    }
}

/// A negative reaching demonstration (10-15 s): circling the obstacle without reaching the
/// target, as the thesis describes one.
pub fn reach_negative(scene: &ReachScene, noise: &mut Noise) -> Trajectory {
    let seconds = noise.uniform(10.0, 15.0);
    let mut kb = Keyboard::new();
    let o = scene.obstacle;
    let mut p = [
        o[0] + noise.uniform(-0.1, 0.1),
        o[1] + noise.uniform(-0.1, 0.1),
    ];
    let r = scene.obstacle_radius * noise.uniform(0.5, 1.2);
    let (mut times, mut states) = (Vec::new(), Vec::new());
    let mut t = 0.0;
    let mut angle = noise.uniform(0.0, std::f64::consts::TAU);
    while t <= seconds {
        record(&mut times, &mut states, t, p);
        angle += 0.6 * kb.dt;
        let goal = [o[0] + r * angle.cos(), o[1] + r * angle.sin()];
        kb.step(&mut p, goal, 0.02, noise);
        t += kb.dt;
    }
    Trajectory {
        dims: 2,
        times,
        states,
    }
}

/// The cleaning scene: an object on the table (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CleanScene {
    pub object: [f64; 2],
    pub object_radius: f64,
}

impl Default for CleanScene {
    fn default() -> Self {
        CleanScene {
            object: [0.5, 0.5],
            object_radius: 0.1,
        }
    }
}

/// A positive cleaning demonstration (40-50 s) by the thesis's one expert participant (chapter
/// 1's contributions: the arm tasks use "data from one expert participant"), cleaning around the object
/// (section 5.4.3): back-and-forth rows over the table, one along each row of the 5 x 5 grid
/// the success is measured on; on the row that would cross the object the user steers around
/// it along its outline, on one side of it, 4-9 cm off its edge, so the table next to the object
/// gets wiped too, and after the last row around its other side. The demonstration ends there
/// (or at 50 s). Wrong keys
/// (the keyboard's 8 %) can still push the wipe toward the object.
///
/// (Until 2026-12-15 19:00 the wipe had six rows and ended at a drawn time of 40-50 s, before
/// the top row was wiped, and one detour in ten was cut onto the object. Before that the
/// positives wiped straight over the object on half the rows near it.)
pub fn clean_positive(scene: &CleanScene, noise: &mut Noise) -> Trajectory {
    let seconds = 50.0;
    let rows = 5;
    let o = scene.object;
    let mut waypoints = Vec::new();
    // A half circle around the object at `rr` on the `up` side, from `dir`'s side to the other,
    // in nine keyboard waypoints.
    let half_circle = |waypoints: &mut Vec<[f64; 2]>, rr: f64, up: f64, dir: f64| {
        for q in 0..=8 {
            let ang = std::f64::consts::PI * q as f64 / 8.0;
            waypoints.push([o[0] - dir * rr * ang.cos(), o[1] + up * rr * ang.sin()]);
        }
    };
    let mut detoured = 1.0;
    for r in 0..rows {
        let y = 0.1 + 0.8 * r as f64 / (rows - 1) as f64;
        let (a, b) = if r % 2 == 0 {
            (0.06, 0.94)
        } else {
            (0.94, 0.06)
        };
        waypoints.push([a, y]);
        let rr = scene.object_radius + noise.uniform(0.04, 0.09);
        if (y - o[1]).abs() < rr {
            // Around the object on one side.
            detoured = if noise.unit() < 0.5 { 1.0 } else { -1.0 };
            half_circle(&mut waypoints, rr, detoured, (b - a).signum());
        }
        waypoints.push([b, y]);
    }
    // Last, around the object's other side, from the right.
    let rr = scene.object_radius + noise.uniform(0.04, 0.09);
    half_circle(&mut waypoints, rr, -detoured, -1.0);
    let start = waypoints[0];
    wipe(start, &waypoints, seconds, false, noise)
}

/// A keyboard wipe from `start` through `waypoints` (each reached within 4 cm) for at most
/// `seconds`: once through them (ending at the last) or, `cyclic`, round them again until the
/// time is up.
fn wipe(
    start: [f64; 2],
    waypoints: &[[f64; 2]],
    seconds: f64,
    cyclic: bool,
    noise: &mut Noise,
) -> Trajectory {
    let mut kb = Keyboard::new();
    let mut p = start;
    let (mut times, mut states) = (Vec::new(), Vec::new());
    let mut t = 0.0;
    let mut w = 0;
    while t <= seconds && (cyclic || w < waypoints.len()) {
        record(&mut times, &mut states, t, p);
        let goal = waypoints[w % waypoints.len()];
        if (p[0] - goal[0]).hypot(p[1] - goal[1]) < 0.04 {
            w += 1;
        }
        kb.step(&mut p, goal, 0.02, noise);
        t += kb.dt;
    }
    Trajectory {
        dims: 2,
        times,
        states,
    }
}

/// A negative cleaning demonstration (18-25 s): what not to do, wiping the object (the thesis's
/// posneg definition "highlighting the region to avoid while still representing the rest of
/// the cleaning task", section 5.4.3): short strokes across the object in a new direction each
/// time, ending at most 7 cm past its edge, now and then a loop over it.
///
/// (Until 2026-12-15 19:00 the strokes reached 0.25-0.4 m to either side of the object, so
/// about half of a negative's time lay on the table that is to be cleaned, and posneg
/// definitions were negative over most of the cells next to the object.)
pub fn clean_negative(scene: &CleanScene, noise: &mut Noise) -> Trajectory {
    let seconds = noise.uniform(18.0, 25.0);
    let o = scene.object;
    let mut waypoints = Vec::new();
    let mut angle = noise.uniform(0.0, std::f64::consts::PI);
    for _ in 0..12 {
        // A stroke across the object: from one side of it to the other.
        let reach = scene.object_radius + noise.uniform(0.0, 0.07);
        let (dx, dy) = (reach * angle.cos(), reach * angle.sin());
        waypoints.push([o[0] - dx, o[1] - dy]);
        waypoints.push([o[0] + dx, o[1] + dy]);
        if noise.unit() < 0.4 {
            // A loop over the object.
            let r = scene.object_radius * noise.uniform(0.4, 1.0);
            let a0 = angle;
            for q in 1..=8 {
                let a = a0 + std::f64::consts::TAU * q as f64 / 8.0;
                waypoints.push([o[0] + r * a.cos(), o[1] + r * a.sin()]);
            }
        }
        angle += noise.uniform(0.5, 1.3);
    }
    let start = [
        o[0] + noise.uniform(-0.1, 0.1),
        o[1] + noise.uniform(-0.1, 0.1),
    ];
    wipe(start, &waypoints, seconds, true, noise)
}

/// Cleaning success (thesis section 5.3.2): 0 if the path comes within the object's radius,
/// else the fraction of the 5 x 5 grid cells of the table it visited.
pub fn cleaning_success(scene: &CleanScene, positions: &[[f64; 2]]) -> f64 {
    let hit = positions
        .iter()
        .any(|p| (p[0] - scene.object[0]).hypot(p[1] - scene.object[1]) < scene.object_radius);
    if hit {
        return 0.0;
    }
    let mut seen = [false; 25];
    for p in positions {
        let c = |v: f64| {
            ((v - TABLE.0) / (TABLE.1 - TABLE.0) * 5.0)
                .floor()
                .clamp(0.0, 4.0) as usize
        };
        seen[c(p[1]) * 5 + c(p[0])] = true;
    }
    seen.iter().filter(|s| **s).count() as f64 / 25.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_expert_inverts_the_pole_and_demos_are_deterministic() {
        let model = CartPole::default();
        let t = CartPoleUser::expert().attempt(&model, 30.0, 1.0, &mut Noise::new(1));
        let up = time_inverted(&t.times, &t.states);
        assert!(up > 10.0, "expert inverted for {up} s");
        let a = cartpole_participant(0.5, 3, 7);
        let b = cartpole_participant(0.5, 3, 7);
        assert_eq!(a.positives, b.positives);
        assert_eq!(a.negatives, b.negatives);
    }

    #[test]
    fn a_novices_energy_misjudgment_goes_both_ways() {
        // Thesis section 5.3.2: a novice's attempts misjudge the energy both ways: some pump
        // more than the upright needs (the pole has the energy to pass over the top), some
        // fail by too little (the pole never gets near the top). A fixed sign per person
        // (the demonstrators before 2026-12-15) gave only one of the two per person.
        let model = CartPole::default();
        let l = model.length;
        let mut noise = Noise::new(11);
        let user = CartPoleUser::novice(0.3, &mut noise);
        let (mut too_much, mut too_little) = (0, 0);
        for _ in 0..ATTEMPTS_PER_SET {
            let t = user.attempt(&model, 30.0, 0.0, &mut noise);
            let peak = t
                .states
                .chunks(4)
                .map(|x| 0.5 * l * l * x[1] * x[1] - G * l * (1.0 - x[0].cos()))
                .fold(f64::MIN, f64::max);
            if peak > 0.2 * G * l {
                too_much += 1;
            }
            if t.states.chunks(4).all(|x| x[0].abs() > 0.4) {
                too_little += 1;
            }
        }
        assert!(
            too_much >= 3 && too_little >= 3,
            "over-pumped {too_much}, never near the top {too_little}"
        );
    }

    #[test]
    fn a_negative_wipe_scrubs_the_object() {
        // What not to do when cleaning around an object: wiping the object itself, and not
        // the table that is to be cleaned.
        let s = CleanScene::default();
        let mut noise = Noise::new(5);
        for _ in 0..4 {
            let t = clean_negative(&s, &mut noise);
            assert!((18.0..=25.1).contains(&t.duration()));
            let d: Vec<f64> = t
                .states
                .chunks(2)
                .map(|p| (p[0] - s.object[0]).hypot(p[1] - s.object[1]))
                .collect();
            let on = d.iter().filter(|d| **d < s.object_radius).count();
            let away = d.iter().filter(|d| **d > 2.0 * s.object_radius).count();
            assert!(
                on * 2 > d.len(),
                "{on} of {} samples on the object",
                d.len()
            );
            assert!(away == 0, "{away} samples more than 0.2 m from the object");
        }
    }

    #[test]
    fn a_positive_wipe_cleans_the_table_around_the_object_close_to_its_edge() {
        // Thesis sections 5.3.1 and 5.4.3: a positive is an attempt that is at least somewhat
        // successful, here an expert's: the rows cover every cell of the 5 x 5 grid but the
        // object's, and the object's outline is traced near its edge.
        let s = CleanScene::default();
        let mut noise = Noise::new(3);
        let (mut total_on, mut total_ring) = (0, 0);
        for _ in 0..8 {
            let t = clean_positive(&s, &mut noise);
            assert!((40.0..=50.1).contains(&t.duration()), "{} s", t.duration());
            let pts: Vec<[f64; 2]> = t.states.chunks(2).map(|p| [p[0], p[1]]).collect();
            let d: Vec<f64> = pts
                .iter()
                .map(|p| (p[0] - s.object[0]).hypot(p[1] - s.object[1]))
                .collect();
            let on = d.iter().filter(|d| **d < s.object_radius).count();
            let ring = d
                .iter()
                .filter(|d| (s.object_radius..s.object_radius + 0.1).contains(*d))
                .count();
            // Well over two seconds of samples (20 a second) within 0.1 m of its edge.
            assert!(ring > 40, "{ring} samples near the object's edge");
            let cleared: Vec<[f64; 2]> = pts
                .iter()
                .zip(&d)
                .filter(|(_, d)| **d >= s.object_radius)
                .map(|(p, _)| *p)
                .collect();
            assert!(
                cleaning_success(&s, &cleared) >= 0.96,
                "cells wiped: {}",
                cleaning_success(&s, &cleared)
            );
            total_on += on;
            total_ring += ring;
        }
        assert!(
            total_on * 20 < total_ring,
            "{total_on} samples on the object, {total_ring} beside it"
        );
    }

    #[test]
    fn cleaning_success_counts_cells_and_fails_on_contact() {
        let s = CleanScene::default();
        assert_eq!(
            cleaning_success(&s, &[[0.05, 0.05], [0.95, 0.95]]),
            2.0 / 25.0
        );
        assert_eq!(cleaning_success(&s, &[[0.05, 0.05], [0.5, 0.52]]), 0.0);
    }
}
