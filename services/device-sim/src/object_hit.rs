//! The object-hit task (Tyryshkin et al. 2014, KINARM; thesis §3.4; SPEC §1): both hands
//! hold paddles and hit balls that fall towards the participant. 300 balls come from 10 bins
//! (each bin once, in random order, per block of 10) over about 2 minutes; the release rate
//! rises from 0.5 to 4.5 balls/s (so 300 fit in 120 s; thesis §3.5.3: "from 0.5 Hz ... to
//! 3.5 Hz" of targets) and their speed from 10 to 50 cm/s; at most 16 are on screen (a
//! release waits while 16 are). A ball that touches a paddle is hit and leaves; the hand
//! feels a 50 ms force pulse along the ball's motion. Recorded at 200 Hz.
//!
//! Geometry (ours): balls appear at y = 0.30 m over x in [-0.25, 0.25] m and fall in -y; the
//! hands rest at x = +-0.1 m, y = 0.02 m; a ball below y = -0.05 m is missed. The tested arm
//! (`x`, `y`, `fx`, `fy` channels) is the trial's side; the other hand's channels are
//! prefixed `other_`.

use serde::Serialize;

use crate::rng::{Rng, Stream};
use crate::robot::{Robot, RobotParams, X, Y};

/// Constants of the task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectHitParams {
    pub balls_total: u32,
    pub bins: u32,
    /// Release rate at the start and at `ramp_s`, balls/s.
    pub rate_start_per_s: f64,
    pub rate_end_per_s: f64,
    /// Ball speed at the start and at `ramp_s`, m/s.
    pub speed_start_m_per_s: f64,
    pub speed_end_m_per_s: f64,
    /// Time over which rate and speed ramp, s.
    pub ramp_s: f64,
    pub max_on_screen: usize,
    /// Force pulse on contact: duration s, magnitude N.
    pub pulse_s: f64,
    pub pulse_n: f64,
    pub paddle_radius_m: f64,
    pub ball_radius_m: f64,
    pub field_x_m: [f64; 2],
    pub spawn_y_m: f64,
    pub paddle_y_m: f64,
    pub miss_y_m: f64,
    /// Home x of the right hand, m (the left hand's is its negative).
    pub right_home_x_m: f64,
}

impl Default for ObjectHitParams {
    fn default() -> Self {
        ObjectHitParams {
            balls_total: 300,
            bins: 10,
            rate_start_per_s: 0.5,
            rate_end_per_s: 4.5,
            speed_start_m_per_s: 0.10,
            speed_end_m_per_s: 0.50,
            ramp_s: 120.0,
            max_on_screen: 16,
            pulse_s: 0.05,
            pulse_n: 2.0,
            paddle_radius_m: 0.02,
            ball_radius_m: 0.01,
            field_x_m: [-0.25, 0.25],
            spawn_y_m: 0.30,
            paddle_y_m: 0.02,
            miss_y_m: -0.05,
            right_home_x_m: 0.1,
        }
    }
}

/// Task configuration besides the seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectHitConfig {
    pub task: ObjectHitParams,
    pub robot: RobotParams,
    /// Whether the tested arm is the right one (its home is then at +x).
    pub primary_is_right: bool,
    /// Whether the contact pulses are rendered.
    pub haptics: bool,
    pub loading_force_n: f64,
    pub physics_rate_hz: f64,
}

/// A ball on screen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FallingBall {
    pub position: [f64; 2],
    pub velocity: [f64; 2],
}

/// What the participant sees.
#[derive(Debug, Clone, Copy)]
pub struct ObjectHitView<'a> {
    pub balls: &'a [FallingBall],
    pub paddle_y_m: f64,
    pub paddle_radius_m: f64,
    /// Home x of the tested hand, m.
    pub primary_home_x_m: f64,
}

/// The object-hit task engine: two hands, the balls and the schedule.
#[derive(Debug, Clone)]
pub struct ObjectHit {
    cfg: ObjectHitConfig,
    dt: f64,
    primary: Robot,
    other: Robot,
    balls: Vec<FallingBall>,
    /// Release times and bins of every ball, in order.
    schedule: Vec<(f64, u32)>,
    released: usize,
    hits_primary: u32,
    hits_other: u32,
    misses: u32,
    /// Pulse on each hand: (force, ends at step).
    pulse_primary: ([f64; 2], u64),
    pulse_other: ([f64; 2], u64),
    step_index: u64,
}

impl ObjectHit {
    pub fn new(cfg: ObjectHitConfig, seed: u64) -> Self {
        let mut rng = Rng::new(seed, Stream::Schedule);
        let p = &cfg.task;
        let home = if cfg.primary_is_right {
            p.right_home_x_m
        } else {
            -p.right_home_x_m
        };
        let mut schedule = Vec::with_capacity(p.balls_total as usize);
        let mut block: Vec<u32> = Vec::new();
        for i in 0..p.balls_total {
            if block.is_empty() {
                block = (0..p.bins.max(1)).collect();
                // Fisher-Yates with the task's own stream.
                for k in (1..block.len()).rev() {
                    let j = ((rng.uniform() * (k + 1) as f64) as usize).min(k);
                    block.swap(k, j);
                }
            }
            let bin = block.pop().unwrap_or(0);
            schedule.push((release_time(p, f64::from(i)), bin));
        }
        ObjectHit {
            dt: 1.0 / cfg.physics_rate_hz,
            primary: Robot::new(cfg.robot.clone(), [home, p.paddle_y_m, 0.0]),
            other: Robot::new(cfg.robot.clone(), [-home, p.paddle_y_m, 0.0]),
            cfg,
            balls: Vec::new(),
            schedule,
            released: 0,
            hits_primary: 0,
            hits_other: 0,
            misses: 0,
            pulse_primary: ([0.0; 2], 0),
            pulse_other: ([0.0; 2], 0),
            step_index: 0,
        }
    }

    pub fn config(&self) -> &ObjectHitConfig {
        &self.cfg
    }

    pub fn robot(&self) -> &Robot {
        &self.primary
    }

    pub fn robot_mut(&mut self) -> &mut Robot {
        &mut self.primary
    }

    pub fn other_robot(&self) -> &Robot {
        &self.other
    }

    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.dt
    }

    pub fn hits(&self) -> (u32, u32) {
        (self.hits_primary, self.hits_other)
    }

    pub fn misses(&self) -> u32 {
        self.misses
    }

    pub fn released(&self) -> usize {
        self.released
    }

    pub fn on_screen(&self) -> usize {
        self.balls.len()
    }

    pub fn view(&self) -> ObjectHitView<'_> {
        let p = &self.cfg.task;
        ObjectHitView {
            balls: &self.balls,
            paddle_y_m: p.paddle_y_m,
            paddle_radius_m: p.paddle_radius_m,
            primary_home_x_m: if self.cfg.primary_is_right {
                p.right_home_x_m
            } else {
                -p.right_home_x_m
            },
        }
    }

    /// Haptic pulse on the tested hand and on the other one now, N.
    pub fn haptic_forces(&self) -> ([f64; 2], [f64; 2]) {
        let on = |(f, until): ([f64; 2], u64)| if self.step_index < until { f } else { [0.0; 2] };
        (on(self.pulse_primary), on(self.pulse_other))
    }

    /// Advances one physics step with both hands' forces.
    pub fn step(&mut self, primary_force: [f64; 3], other_force: [f64; 2]) {
        let (hp, ho) = self.haptic_forces();
        self.primary.step(
            [
                primary_force[0] + hp[0],
                primary_force[1] + hp[1],
                primary_force[2] - self.cfg.loading_force_n,
            ],
            self.dt,
        );
        self.other.step(
            [other_force[0] + ho[0], other_force[1] + ho[1], 0.0],
            self.dt,
        );
        self.step_index += 1;
        let t = self.time();
        let p = self.cfg.task.clone();
        // Releases due now, while fewer than the maximum are on screen.
        while let Some(&(due, bin)) = self.schedule.get(self.released) {
            if due > t || self.balls.len() >= p.max_on_screen {
                break;
            }
            let width = (p.field_x_m[1] - p.field_x_m[0]) / f64::from(p.bins.max(1));
            let x = p.field_x_m[0] + (f64::from(bin) + 0.5) * width;
            let frac = (t / p.ramp_s).clamp(0.0, 1.0);
            let speed =
                p.speed_start_m_per_s + (p.speed_end_m_per_s - p.speed_start_m_per_s) * frac;
            self.balls.push(FallingBall {
                position: [x, p.spawn_y_m],
                velocity: [0.0, -speed],
            });
            self.released += 1;
        }
        let reach = p.paddle_radius_m + p.ball_radius_m;
        let hand = |r: &Robot| [r.state().position[X], r.state().position[Y]];
        let (a, b) = (hand(&self.primary), hand(&self.other));
        let pulse_until = self.step_index + (p.pulse_s / self.dt).round() as u64;
        let mut kept = Vec::with_capacity(self.balls.len());
        for mut ball in std::mem::take(&mut self.balls) {
            ball.position[0] += ball.velocity[0] * self.dt;
            ball.position[1] += ball.velocity[1] * self.dt;
            let dist = |h: [f64; 2]| (ball.position[0] - h[0]).hypot(ball.position[1] - h[1]);
            let speed = ball.velocity[0].hypot(ball.velocity[1]).max(1e-12);
            let push = if self.cfg.haptics {
                [
                    p.pulse_n * ball.velocity[0] / speed,
                    p.pulse_n * ball.velocity[1] / speed,
                ]
            } else {
                [0.0; 2]
            };
            if dist(a) <= reach {
                self.hits_primary += 1;
                self.pulse_primary = (push, pulse_until);
            } else if dist(b) <= reach {
                self.hits_other += 1;
                self.pulse_other = (push, pulse_until);
            } else if ball.position[1] < p.miss_y_m {
                self.misses += 1;
            } else {
                kept.push(ball);
            }
        }
        self.balls = kept;
    }

    /// Position and velocity of the other hand (x, y).
    pub fn other_state(&self) -> ([f64; 2], [f64; 2]) {
        let s = self.other.state();
        (
            [s.position[X], s.position[Y]],
            [s.velocity[X], s.velocity[Y]],
        )
    }
}

/// When ball `i` (0-based) is due: the time at which the linearly rising rate has released
/// `i + 0.5` balls, solving `r0 t + (r1 - r0) t^2 / (2 T) = n`.
fn release_time(p: &ObjectHitParams, i: f64) -> f64 {
    let n = i + 0.5;
    let (r0, r1, t) = (p.rate_start_per_s, p.rate_end_per_s, p.ramp_s);
    let a = (r1 - r0) / (2.0 * t);
    if a.abs() < 1e-12 {
        return n / r0.max(1e-9);
    }
    let root = (-r0 + (r0 * r0 + 4.0 * a * n).max(0.0).sqrt()) / (2.0 * a);
    if root <= t {
        root
    } else {
        // Past the ramp the rate stays at its end value.
        let at_end = r0 * t + a * t * t;
        t + (n - at_end) / r1.max(1e-9)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ObjectHitConfig {
        ObjectHitConfig {
            task: ObjectHitParams::default(),
            robot: RobotParams::default(),
            primary_is_right: true,
            haptics: true,
            loading_force_n: 0.0,
            physics_rate_hz: 1000.0,
        }
    }

    /// Forces that hold both hands at their homes: a PD (400 N/m, 80 N s/m) on x and y.
    fn hold_at_home(t: &ObjectHit) -> ([f64; 3], [f64; 2]) {
        let p = &t.cfg.task;
        let home = |right: bool| {
            let x = if right {
                p.right_home_x_m
            } else {
                -p.right_home_x_m
            };
            [x, p.paddle_y_m]
        };
        let pd = |home: [f64; 2], pos: [f64; 2], vel: [f64; 2]| {
            [
                400.0 * (home[0] - pos[0]) - 80.0 * vel[0],
                400.0 * (home[1] - pos[1]) - 80.0 * vel[1],
            ]
        };
        let s = t.robot().state();
        let primary = pd(
            home(t.cfg.primary_is_right),
            [s.position[X], s.position[Y]],
            [s.velocity[X], s.velocity[Y]],
        );
        let (op, ov) = t.other_state();
        let other = pd(home(!t.cfg.primary_is_right), op, ov);
        ([primary[0], primary[1], 0.0], other)
    }

    #[test]
    fn three_hundred_balls_from_ten_bins_in_about_two_minutes() {
        let t = ObjectHit::new(cfg(), 1);
        assert_eq!(t.schedule.len(), 300);
        let last = t.schedule.last().map(|s| s.0).unwrap_or(0.0);
        assert!((110.0..=120.0).contains(&last), "last release {last}");
        for block in t.schedule.chunks(10) {
            let mut bins: Vec<u32> = block.iter().map(|b| b.1).collect();
            bins.sort_unstable();
            assert_eq!(bins, (0..10).collect::<Vec<_>>(), "each bin once per block");
        }
        let gaps: Vec<f64> = t.schedule.windows(2).map(|w| w[1].0 - w[0].0).collect();
        assert!(
            gaps[0] > 1.5 && gaps[gaps.len() - 1] < 0.25,
            "the pace rises"
        );
    }

    #[test]
    fn balls_fall_at_most_sixteen_at_a_time_and_a_paddle_hit_pulses_50_ms() {
        let mut t = ObjectHit::new(cfg(), 2);
        let mut max_on = 0;
        // Steps (the step count after the call) at which each hand hit a ball, and at which
        // each hand's pulse was on.
        let (mut hit_steps, mut other_hit_steps) = (Vec::new(), Vec::new());
        let (mut pulse_on, mut other_pulse_on) = (Vec::new(), Vec::new());
        // Hands held at home (a stiff hold, so a pulse's push does not carry them away): the
        // balls in their bins are hit, the rest missed.
        for step in 1..=130_000u64 {
            let before = t.hits();
            let (primary, other) = hold_at_home(&t);
            t.step(primary, other);
            max_on = max_on.max(t.on_screen());
            let after = t.hits();
            if after.0 > before.0 {
                hit_steps.push(step);
            }
            if after.1 > before.1 {
                other_hit_steps.push(step);
            }
            let (hp, ho) = t.haptic_forces();
            for (force, on) in [(hp, &mut pulse_on), (ho, &mut other_pulse_on)] {
                if force != [0.0; 2] {
                    // 2 N along the ball's motion, straight down the screen.
                    assert_eq!(force, [0.0, -2.0], "step {step}");
                    on.push(step);
                }
            }
        }
        assert!((2..=16).contains(&max_on), "max on screen {max_on}");
        assert_eq!(t.released(), 300);
        let (hp, ho) = t.hits();
        assert_eq!(hp + ho + t.misses() + t.on_screen() as u32, 300);
        assert!(hp > 0 && ho > 0);
        assert_eq!(hit_steps.len(), hp as usize);
        assert_eq!(other_hit_steps.len(), ho as usize);
        // Every hit starts a pulse of exactly 50 steps (50 ms at 1 kHz), and the pulse is on
        // at no other time: the on-steps are exactly the union of the hits' 50-step spans.
        for (hits, on) in [(&hit_steps, &pulse_on), (&other_hit_steps, &other_pulse_on)] {
            let mut expected: Vec<u64> = hits.iter().flat_map(|&s| s..s + 50).collect();
            expected.sort_unstable();
            expected.dedup();
            assert_eq!(on, &expected);
            // Many separate pulses, not one long one.
            let pulses = on.windows(2).filter(|w| w[1] != w[0] + 1).count() + 1;
            assert!(pulses >= 10, "{pulses} pulses");
        }
    }

    #[test]
    fn no_pulses_without_haptics() {
        let mut c = cfg();
        c.haptics = false;
        let mut t = ObjectHit::new(c, 2);
        for _ in 0..60_000 {
            let (primary, other) = hold_at_home(&t);
            t.step(primary, other);
            assert_eq!(t.haptic_forces(), ([0.0; 2], [0.0; 2]));
        }
        assert!(t.hits().0 > 0 && t.hits().1 > 0, "balls were hit");
    }

    #[test]
    fn a_release_waits_while_sixteen_balls_are_on_screen() {
        // Slow balls (7 s to fall past the paddles) at the rising rate pile up: the screen
        // fills to the maximum, releases that fall due meanwhile wait, and every ball still
        // comes in the end.
        let mut c = cfg();
        c.task.speed_start_m_per_s = 0.05;
        c.task.speed_end_m_per_s = 0.05;
        let mut t = ObjectHit::new(c, 4);
        let (mut max_on, mut deferred_steps) = (0, 0);
        for _ in 0..200_000 {
            let released = t.released();
            let full = t.on_screen() == 16;
            let (primary, other) = hold_at_home(&t);
            t.step(primary, other);
            max_on = max_on.max(t.on_screen());
            let due = t
                .schedule
                .get(t.released())
                .is_some_and(|s| s.0 <= t.time());
            if full && t.on_screen() == 16 && due {
                assert_eq!(
                    t.released(),
                    released,
                    "nothing released onto a full screen"
                );
                deferred_steps += 1;
            }
        }
        assert_eq!(max_on, 16, "the screen fills to its maximum and no further");
        assert!(
            deferred_steps > 1000,
            "releases waited for {deferred_steps} steps"
        );
        assert_eq!(t.released(), 300);
        let (hp, ho) = t.hits();
        assert_eq!(hp + ho + t.misses(), 300, "every ball hit or missed");
    }
}
