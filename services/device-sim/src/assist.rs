//! Assist-as-needed (thesis §3.6.3, Fig. 3.12): a controller that sets the ball-in-bowl haptic
//! assistance from the streaming energy@resonance of the participant's own force.
//!
//! The assistance is a level in [0, 1] that scales the rendered haptic cue (the 0.5 N force
//! towards the ball's side, [`crate::ball_in_bowl::Ball::haptic_force`]: what the person feels
//! of the ball, not a guiding force); 1 is the lab's "haptics on", 0 renders nothing. Every
//! recording period the controller feeds the period's sample (participant force fx, fy; valid
//! when the arm is lifted and the ball not green, the standard method's masks) to the
//! streaming QADR estimator ([`dyad_assessment::stream`], equal to the batch method on each
//! window). On each update with a metric `m` (excluded windows hold the level), with the
//! error `e = target - m` and the hop `dt`:
//!
//! `u = ff + kp e + I`, the level is `u` clamped to `[min_level, max_level]` and moved at most
//! `max_rate dt` from the last level; the integral `I` grows by `ki e dt` unless the level is
//! saturated in the direction of `e` (anti-windup by conditional integration), and is then
//! re-based so that `ff + kp e + I` equals the level applied (so neither the bounds nor the
//! rate limit wind it up). `ff` is the feed-forward: the level at which the person's static
//! map (energy@resonance at `min_level` and at `max_level`, measured in a calibration block,
//! [`StaticMap`]) reaches the target, by linear interpolation; without a map it is 0 and the
//! controller is the integral one of the first cut. No change within `deadband` of the target.
//! With `gain_per_map_range` the gains are per unit of the person's map: `ki` and `kp` are
//! divided by the map's slope (floored at [`MIN_MAP_SLOPE`]), so a person whose metric moves
//! a lot with the level gets a gentler controller than one whose metric barely moves, and
//! the loop (the window's lag included) behaves the same for both.
//!
//! So the assistance rises while energy@resonance is below the target and falls while above
//! it, bounded and rate-limited; every change is logged with its time, old and new level and
//! the metric that caused it.

use dyad_assessment::Params;
use dyad_assessment::stream::{Estimator, StreamConfig};
use dyad_kit::Error;
use serde::Serialize;

/// The controller's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AssistConfig {
    /// Target energy@resonance, in (0, 1).
    pub target: f64,
    /// Sliding window of the metric, s (rounded to whole samples).
    pub window_s: f64,
    /// Samples between metric updates (and control steps).
    pub hop_samples: usize,
    /// QADR window width w_f around the resonance, Hz (0.6 in the stroke study).
    pub window_hz: f64,
    /// Integral gain `ki`: level change per second per unit of metric error.
    pub gain_per_s: f64,
    /// Proportional gain `kp`: level per unit of metric error (0: integral only).
    pub proportional_gain: f64,
    /// The person's static map from a calibration block, for the feed-forward (and the first
    /// level, which is then the feed-forward's instead of `initial_level`).
    pub feedforward: Option<StaticMap>,
    /// Gains per unit of the map's range (a per-person gain schedule): with a map, `ki` and
    /// `kp` are divided by the map's slope, `|metric_at_max - metric_at_min| / (max_level -
    /// min_level)`, floored at [`MIN_MAP_SLOPE`], so that the loop gain (level change per
    /// second per metric error, times the person's metric change per level) is `ki` for
    /// everyone, whatever their range. Without a map it does nothing.
    pub gain_per_map_range: bool,
    /// Largest level change per second (the rate limit).
    pub max_rate_per_s: f64,
    /// Bounds of the level, within [0, 1].
    pub min_level: f64,
    pub max_level: f64,
    /// Level until the first full window.
    pub initial_level: f64,
    /// No change while |target - metric| is within this.
    pub deadband: f64,
    /// An online estimate of the local slope of the metric against the level, which then
    /// schedules the gains in place of the map's end-to-end slope ([`OnlineSlope`]; needs
    /// `feedforward`, its prior). `None`: the gains are fixed (the controller of session 8).
    pub online_slope: Option<OnlineSlope>,
}

impl Default for AssistConfig {
    fn default() -> Self {
        AssistConfig {
            target: 0.5,
            window_s: 5.0,
            hop_samples: 1,
            window_hz: 0.6,
            gain_per_s: 2.0,
            proportional_gain: 0.0,
            feedforward: None,
            gain_per_map_range: false,
            max_rate_per_s: 0.5,
            min_level: 0.0,
            max_level: 1.0,
            initial_level: 0.5,
            deadband: 0.0,
            online_slope: None,
        }
    }
}

/// The online estimate of the metric's local slope against the level: weighted least squares
/// of each update's energy@resonance `m` on `(1, L)`, with `L` the mean level over the
/// window's valid samples (the level the window's metric answers to, so the window's lag is
/// in the regressor, not in the slope), past updates weighted `exp(-age / forgetting_s)` (the
/// recursive least squares with exponential forgetting, solved from its 2 x 2 normal
/// equations each update), plus the calibration map as a prior that is not forgotten: its two
/// ends as pseudo-updates of weight `prior_s / 2` seconds of updates each. The gains are then
/// `ki / s` and `kp / s` with `s` the estimate's slope magnitude clamped to
/// `[slope_floor, slope_ceiling]` (a flat or noisy estimate cannot blow the gain up, nor a
/// steep one freeze it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OnlineSlope {
    /// Time constant of the forgetting, s.
    pub forgetting_s: f64,
    /// Weight of the calibration map, in seconds of updates.
    pub prior_s: f64,
    /// Bounds of the slope magnitude the gains are divided by, metric per unit level.
    pub slope_floor: f64,
    pub slope_ceiling: f64,
}

impl Default for OnlineSlope {
    fn default() -> Self {
        OnlineSlope {
            forgetting_s: 20.0,
            prior_s: 20.0,
            slope_floor: MIN_MAP_SLOPE,
            slope_ceiling: 1.0,
        }
    }
}

/// The flattest map slope (metric change per unit level) the gain schedule divides by: a
/// range of 0.05, the band's half-width, over the whole level range. A flatter map is within
/// the band's width of any target everywhere, and dividing by its slope (noise, mostly)
/// would only make the level chase that noise.
pub const MIN_MAP_SLOPE: f64 = 0.05;

/// A person's energy@resonance at the lowest and highest assistance level (`min_level`,
/// `max_level`), measured over the controller's window in a calibration block: the static map
/// the feed-forward interpolates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StaticMap {
    pub metric_at_min: f64,
    pub metric_at_max: f64,
}

impl StaticMap {
    /// The level in `[lo, hi]` at which the linear map reaches `target`: `hi` when the target
    /// is above both ends' metric (or the map is flat and below it), `lo` when below both.
    pub fn level_for(&self, target: f64, lo: f64, hi: f64) -> f64 {
        let (a, b) = (self.metric_at_min, self.metric_at_max);
        if (b - a).abs() < 1e-9 {
            return if target > a { hi } else { lo };
        }
        (lo + (target - a) / (b - a) * (hi - lo)).clamp(lo, hi)
    }

    /// The map's slope, metric per unit level over `[lo, hi]`, in magnitude, floored at
    /// [`MIN_MAP_SLOPE`] (the gain schedule's divisor).
    pub fn slope(&self, lo: f64, hi: f64) -> f64 {
        let span = (hi - lo).max(1e-9);
        ((self.metric_at_max - self.metric_at_min).abs() / span).max(MIN_MAP_SLOPE)
    }
}

impl AssistConfig {
    /// Checks the settings, naming the `assist.` field of a bad value.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |field: &str, v: f64, why: &str| {
            Err(Error::invalid(&format!("assist.{field}"), v, why))
        };
        if !(self.target > 0.0 && self.target < 1.0) {
            return bad(
                "target",
                self.target,
                "must be in (0, 1): energy@resonance lies in [0, 1]",
            );
        }
        if !(self.window_s.is_finite() && self.window_s > 0.0 && self.window_s <= 600.0) {
            return bad("window_s", self.window_s, "must be in (0, 600] s");
        }
        if !(self.gain_per_s.is_finite() && self.gain_per_s > 0.0) {
            return bad("gain_per_s", self.gain_per_s, "must be finite and > 0");
        }
        if !(self.proportional_gain.is_finite() && self.proportional_gain >= 0.0) {
            return bad(
                "proportional_gain",
                self.proportional_gain,
                "must be finite and >= 0",
            );
        }
        if let Some(m) = self.feedforward {
            for (field, v) in [
                ("feedforward.metric_at_min", m.metric_at_min),
                ("feedforward.metric_at_max", m.metric_at_max),
            ] {
                if !(0.0..=1.0).contains(&v) {
                    return bad(
                        field,
                        v,
                        "must be in [0, 1]: energy@resonance lies in [0, 1]",
                    );
                }
            }
        }
        if !(self.max_rate_per_s.is_finite() && self.max_rate_per_s > 0.0) {
            return bad(
                "max_rate_per_s",
                self.max_rate_per_s,
                "must be finite and > 0",
            );
        }
        if !(0.0..=1.0).contains(&self.min_level) {
            return bad("min_level", self.min_level, "must be in [0, 1]");
        }
        if !(self.min_level..=1.0).contains(&self.max_level) {
            return bad("max_level", self.max_level, "must be in [min_level, 1]");
        }
        if !(self.min_level..=self.max_level).contains(&self.initial_level) {
            return bad(
                "initial_level",
                self.initial_level,
                "must be in [min_level, max_level]",
            );
        }
        if !(0.0..0.5).contains(&self.deadband) {
            return bad("deadband", self.deadband, "must be in [0, 0.5)");
        }
        if let Some(o) = self.online_slope {
            if self.feedforward.is_none() {
                return Err(Error::invalid(
                    "assist.online_slope",
                    "set",
                    "needs feedforward: the calibration map is the estimate's prior",
                ));
            }
            for (field, v) in [
                ("online_slope.forgetting_s", o.forgetting_s),
                ("online_slope.prior_s", o.prior_s),
                ("online_slope.slope_floor", o.slope_floor),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return bad(field, v, "must be finite and > 0");
                }
            }
            if !(o.slope_ceiling.is_finite() && o.slope_ceiling >= o.slope_floor) {
                return bad(
                    "online_slope.slope_ceiling",
                    o.slope_ceiling,
                    "must be finite and >= slope_floor",
                );
            }
        }
        if self.hop_samples == 0 {
            return Err(Error::invalid(
                "assist.hop_samples",
                0,
                "must be at least 1",
            ));
        }
        Ok(())
    }
}

/// One change of the level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Change {
    /// Trial time of the change, s (the end of the sample period whose update caused it).
    pub t_s: f64,
    pub old: f64,
    pub new: f64,
    /// The energy@resonance that caused it.
    pub metric: f64,
}

/// What a trial with the controller on carries in its record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AssistLog {
    pub config: AssistConfig,
    /// Every level change, in order.
    pub changes: Vec<Change>,
    /// Time-averaged level over the recorded samples.
    pub mean_level: f64,
    /// Metric updates (time s, energy@resonance; excluded windows left out) and the share of
    /// them within 0.05 of the target.
    pub updates: usize,
    pub share_within_0_05: f64,
    /// The online slope estimate at the end of the trial (with `online_slope`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_slope: Option<f64>,
}

/// The running sums of [`OnlineSlope`]'s weighted least squares: weight, `w L`, `w L^2`, `w m`,
/// `w L m`.
type Sums = [f64; 5];

fn add_point(s: &mut Sums, w: f64, l: f64, m: f64) {
    s[0] += w;
    s[1] += w * l;
    s[2] += w * l * l;
    s[3] += w * m;
    s[4] += w * l * m;
}

/// The online slope estimate of one trial.
#[derive(Debug, Clone)]
struct SlopeEstimate {
    cfg: OnlineSlope,
    /// Per-update forgetting factor, `exp(-hop / forgetting_s)`.
    decay: f64,
    /// The map's pseudo-updates (never forgotten) and the forgotten sums of the updates.
    prior: Sums,
    sums: Sums,
    /// (level, valid) of the window's samples, oldest first.
    window: std::collections::VecDeque<(f64, bool)>,
    window_samples: usize,
    /// The current estimate: metric per unit level, signed.
    slope: f64,
}

impl SlopeEstimate {
    fn new(cfg: OnlineSlope, map: StaticMap, lo: f64, hi: f64, hop_s: f64, window: usize) -> Self {
        let mut prior = [0.0; 5];
        let w = 0.5 * cfg.prior_s / hop_s;
        add_point(&mut prior, w, lo, map.metric_at_min);
        add_point(&mut prior, w, hi, map.metric_at_max);
        let mut e = SlopeEstimate {
            cfg,
            decay: (-hop_s / cfg.forgetting_s).exp(),
            prior,
            sums: [0.0; 5],
            window: std::collections::VecDeque::with_capacity(window + 1),
            window_samples: window,
            slope: 0.0,
        };
        e.slope = e.solve().unwrap_or(0.0);
        e
    }

    /// Records the level a sample was recorded at.
    fn sample(&mut self, level: f64, valid: bool) {
        self.window.push_back((level, valid));
        if self.window.len() > self.window_samples {
            self.window.pop_front();
        }
    }

    /// The slope of the weighted least-squares line; `None` when the levels seen do not
    /// determine it (a zero-width level range).
    fn solve(&self) -> Option<f64> {
        let s: Vec<f64> = (0..5).map(|i| self.prior[i] + self.sums[i]).collect();
        let det = s[0] * s[2] - s[1] * s[1];
        if det <= 1e-12 * s[0] * s[0] {
            return None;
        }
        Some((s[0] * s[4] - s[1] * s[3]) / det)
    }

    /// Takes an update's metric against the window's mean level over its valid samples.
    fn update(&mut self, metric: f64) {
        let (sum, n) = self
            .window
            .iter()
            .filter(|(_, v)| *v)
            .fold((0.0, 0usize), |(s, n), (l, _)| (s + l, n + 1));
        if n == 0 {
            return;
        }
        for v in &mut self.sums {
            *v *= self.decay;
        }
        add_point(&mut self.sums, 1.0, sum / n as f64, metric);
        if let Some(b) = self.solve() {
            self.slope = b;
        }
    }

    /// The divisor of the gains.
    fn gain_divisor(&self) -> f64 {
        self.slope
            .abs()
            .clamp(self.cfg.slope_floor, self.cfg.slope_ceiling)
    }
}

/// The assist-as-needed controller of one trial.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: AssistConfig,
    estimator: Estimator,
    fs: f64,
    level: f64,
    /// The integral term `I`.
    integral: f64,
    /// The feed-forward level `ff`.
    feedforward: f64,
    /// `ki` and `kp` as applied: the settings', divided by the map's slope when
    /// `gain_per_map_range` is set and a map is given.
    ki: f64,
    kp: f64,
    /// The online slope estimate, with `online_slope`.
    slope: Option<SlopeEstimate>,
    changes: Vec<Change>,
    /// (time s, energy@resonance) of every update with a metric.
    metrics: Vec<(f64, f64)>,
}

impl Controller {
    /// A controller for a task at `resonance_hz` recorded at `sample_rate_hz`. Refuses a
    /// window shorter than one period of the resonance and a target outside (0, 1).
    pub fn new(cfg: AssistConfig, sample_rate_hz: f64, resonance_hz: f64) -> Result<Self, Error> {
        cfg.validate()?;
        let window_samples = (cfg.window_s * sample_rate_hz).round() as usize;
        let stream = StreamConfig {
            sample_rate_hz,
            window_samples,
            hop_samples: cfg.hop_samples,
            params: Params::resonant(resonance_hz, cfg.window_hz),
        };
        let estimator = Estimator::new(stream).map_err(|e| match e {
            Error::InvalidArgument(m) if m.starts_with("window_samples") => {
                Error::InvalidArgument(format!(
                    "assist.window_s = {}: {}",
                    cfg.window_s,
                    m.split_once(": ").map_or(m.as_str(), |x| x.1)
                ))
            }
            Error::InvalidArgument(m) => Error::InvalidArgument(format!("assist.{m}")),
            other => other,
        })?;
        let feedforward = cfg.feedforward.map_or(0.0, |m| {
            m.level_for(cfg.target, cfg.min_level, cfg.max_level)
        });
        let level = if cfg.feedforward.is_some() {
            feedforward
        } else {
            cfg.initial_level
        };
        let slope = match (cfg.online_slope, cfg.feedforward) {
            (Some(o), Some(m)) => Some(SlopeEstimate::new(
                o,
                m,
                cfg.min_level,
                cfg.max_level,
                cfg.hop_samples as f64 / sample_rate_hz,
                window_samples,
            )),
            _ => None,
        };
        let scale = match (&slope, cfg.feedforward) {
            (Some(e), _) => 1.0 / e.gain_divisor(),
            (None, Some(m)) if cfg.gain_per_map_range => {
                1.0 / m.slope(cfg.min_level, cfg.max_level)
            }
            _ => 1.0,
        };
        Ok(Controller {
            level,
            integral: level - feedforward,
            feedforward,
            ki: cfg.gain_per_s * scale,
            kp: cfg.proportional_gain * scale,
            slope,
            cfg,
            estimator,
            fs: sample_rate_hz,
            changes: Vec::new(),
            metrics: Vec::new(),
        })
    }

    /// The level in effect now.
    pub fn level(&self) -> f64 {
        self.level
    }

    pub fn config(&self) -> &AssistConfig {
        &self.cfg
    }

    /// The integral and proportional gains as applied (after the gain schedule).
    pub fn gains(&self) -> (f64, f64) {
        (self.ki, self.kp)
    }

    /// The online slope estimate now (metric per unit level, signed), with `online_slope`.
    pub fn slope_estimate(&self) -> Option<f64> {
        self.slope.as_ref().map(|e| e.slope)
    }

    /// Takes one recorded sample (its forces, finite, and whether it is valid) and returns the
    /// change it caused, if any. `t_s` is the end of the sample's period.
    pub fn observe(&mut self, t_s: f64, fx: f64, fy: f64, valid: bool) -> Option<Change> {
        if let Some(e) = &mut self.slope {
            e.sample(self.level, valid);
        }
        let u = self.estimator.push(fx, fy, valid)?;
        if u.excluded.is_some() {
            return None;
        }
        let metric = u.energy_at_resonance?;
        self.metrics.push((t_s, metric));
        if let Some(e) = &mut self.slope {
            e.update(metric);
            let scale = 1.0 / e.gain_divisor();
            self.ki = self.cfg.gain_per_s * scale;
            self.kp = self.cfg.proportional_gain * scale;
        }
        let err = self.cfg.target - metric;
        if err.abs() <= self.cfg.deadband {
            return None;
        }
        let hop_s = self.cfg.hop_samples as f64 / self.fs;
        let (lo, hi) = (self.cfg.min_level, self.cfg.max_level);
        let pd = self.feedforward + self.kp * err;
        // Conditional integration: not while the output is pinned at a bound that the error
        // pushes against.
        let pinned = (self.level >= hi && err > 0.0) || (self.level <= lo && err < 0.0);
        let integral = if pinned {
            self.integral
        } else {
            self.integral + self.ki * err * hop_s
        };
        let limit = self.cfg.max_rate_per_s * hop_s;
        let new = (pd + integral)
            .clamp(lo, hi)
            .clamp(self.level - limit, self.level + limit);
        // Re-base the integral on the level applied (back-calculation), so that the bounds
        // and the rate limit do not wind it up.
        self.integral = new - pd;
        if new == self.level {
            return None;
        }
        let c = Change {
            t_s,
            old: self.level,
            new,
            metric,
        };
        self.level = new;
        self.changes.push(c);
        Some(c)
    }

    /// Every change so far.
    pub fn changes(&self) -> &[Change] {
        &self.changes
    }

    /// The metric's timeline: (time s, energy@resonance) of every update with a metric.
    pub fn metrics(&self) -> &[(f64, f64)] {
        &self.metrics
    }

    /// The record of the trial, with the time-averaged level `mean_level` (the run loop
    /// averages the level over its samples).
    pub fn log(&self, mean_level: f64) -> AssistLog {
        let within = self
            .metrics
            .iter()
            .filter(|(_, m)| (m - self.cfg.target).abs() <= 0.05)
            .count();
        AssistLog {
            config: self.cfg,
            changes: self.changes.clone(),
            mean_level,
            updates: self.metrics.len(),
            share_within_0_05: if self.metrics.is_empty() {
                0.0
            } else {
                within as f64 / self.metrics.len() as f64
            },
            final_slope: self.slope_estimate(),
        }
    }
}

/// Checks a level a client sets (`Interact`'s `assistance`), naming the field.
pub fn check_level(level: f64) -> Result<f64, Error> {
    if !(0.0..=1.0).contains(&level) {
        return Err(Error::invalid("assistance", level, "must be in [0, 1]"));
    }
    Ok(level)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(t: f64, f: f64) -> f64 {
        (std::f64::consts::TAU * f * t).sin()
    }

    fn test_map(metric_at_min: f64, metric_at_max: f64) -> StaticMap {
        StaticMap {
            metric_at_min,
            metric_at_max,
        }
    }

    #[test]
    fn raises_below_target_lowers_above_bounded_and_rate_limited() {
        let fs = 20.0;
        let cfg = AssistConfig {
            target: 0.6,
            ..AssistConfig::default()
        };
        // Off-resonance motion (1 Hz at a 2.5 Hz bowl): metric ~0, so the level rises at
        // the rate limit until the bound.
        let mut c = Controller::new(cfg, fs, 2.5).unwrap();
        for i in 0..400 {
            let t = (i + 1) as f64 / fs;
            c.observe(t, tone(t, 1.0), 0.3 * tone(t, 1.0), true);
        }
        let ch = c.changes();
        assert!(!ch.is_empty());
        for w in ch {
            assert!(w.new > w.old && w.metric < 0.6);
            assert!(w.new - w.old <= 0.5 / fs + 1e-15, "{w:?}");
        }
        assert_eq!(c.level(), 1.0);
        // Motion at resonance: metric ~1, the level falls to the lower bound.
        let mut c = Controller::new(cfg, fs, 2.5).unwrap();
        for i in 0..400 {
            let t = (i + 1) as f64 / fs;
            c.observe(t, tone(t, 2.5), tone(t, 2.5), true);
        }
        assert!(c.changes().iter().all(|w| w.new < w.old && w.metric > 0.6));
        assert_eq!(c.level(), 0.0);
        // Nothing changes before the first full window (5 s = 100 samples), nor while the
        // arm rests (excluded windows).
        assert!(c.changes()[0].t_s >= 5.0);
        let mut c = Controller::new(cfg, fs, 2.5).unwrap();
        for i in 0..400 {
            let t = (i + 1) as f64 / fs;
            assert!(c.observe(t, tone(t, 1.0), 0.0, false).is_none());
        }
        assert_eq!(c.level(), 0.5);
    }

    #[test]
    fn feed_forward_starts_at_the_map_and_the_bounds_do_not_wind_up() {
        let fs = 20.0;
        // The map: 0.2 at level 0, 0.6 at level 1; target 0.5 is three quarters of the way.
        let map = StaticMap {
            metric_at_min: 0.2,
            metric_at_max: 0.6,
        };
        assert_eq!(map.level_for(0.5, 0.0, 1.0), 0.75);
        assert_eq!(map.level_for(0.9, 0.0, 1.0), 1.0);
        assert_eq!(map.level_for(0.1, 0.2, 0.8), 0.2);
        let cfg = AssistConfig {
            target: 0.5,
            feedforward: Some(map),
            ..AssistConfig::default()
        };
        let mut c = Controller::new(cfg, fs, 2.5).unwrap();
        assert_eq!(c.level(), 0.75, "the feed-forward, not initial_level");
        let with_kp = AssistConfig {
            proportional_gain: 1.0,
            ..cfg
        };
        assert_eq!(Controller::new(with_kp, fs, 2.5).unwrap().level(), 0.75);
        // 20 s off resonance (metric ~0): the level rises to the bound and stays pinned there.
        let mut i = 0;
        while i < 400 {
            i += 1;
            let t = i as f64 / fs;
            c.observe(t, tone(t, 1.0), 0.3 * tone(t, 1.0), true);
        }
        assert_eq!(c.level(), 1.0);
        // Then at resonance: the level leaves the bound at the first update whose metric is
        // above the target (an integrator wound up over 15 s pinned would hold it at 1 for
        // a while longer).
        let pinned_changes = c.changes().len();
        let mut first_above = None;
        while i < 800 {
            i += 1;
            let t = i as f64 / fs;
            let change = c.observe(t, tone(t, 2.5), tone(t, 2.5), true);
            let &(_, m) = c.metrics().last().unwrap();
            if m > 0.5 && first_above.is_none() {
                first_above = Some(t);
                let ch = change.expect("a change at the first metric above the target");
                assert!(ch.new < 1.0 && ch.old == 1.0, "{ch:?}");
            }
        }
        assert!(first_above.is_some());
        assert!(c.changes().len() > pinned_changes);
        assert_eq!(c.level(), 0.0);
    }

    #[test]
    fn the_gain_schedule_divides_the_gains_by_the_persons_map_slope() {
        let fs = 20.0;
        let map = |a: f64, b: f64| StaticMap {
            metric_at_min: a,
            metric_at_max: b,
        };
        let cfg = |m: Option<StaticMap>, on: bool| AssistConfig {
            target: 0.4,
            gain_per_s: 0.2,
            proportional_gain: 0.1,
            feedforward: m,
            gain_per_map_range: on,
            ..AssistConfig::default()
        };
        let gains = |c: AssistConfig| Controller::new(c, fs, 1.5).unwrap().gains();
        // Off, or on without a map: the settings' gains.
        assert_eq!(gains(cfg(Some(map(0.2, 0.6)), false)), (0.2, 0.1));
        assert_eq!(gains(cfg(None, true)), (0.2, 0.1));
        // On: divided by |range| / (max_level - min_level).
        let (ki, kp) = gains(cfg(Some(map(0.2, 0.6)), true));
        assert!((ki - 0.2 / 0.4).abs() < 1e-12 && (kp - 0.1 / 0.4).abs() < 1e-12);
        let (ki, _) = gains(cfg(Some(map(0.5, 0.4)), true));
        assert!(
            (ki - 0.2 / 0.1).abs() < 1e-12,
            "a falling map by its magnitude: {ki}"
        );
        // Over a narrower level range the same metric range is a steeper slope.
        let narrow = AssistConfig {
            min_level: 0.2,
            max_level: 0.6,
            initial_level: 0.4,
            ..cfg(Some(map(0.2, 0.6)), true)
        };
        assert!((gains(narrow).0 - 0.2 / 1.0).abs() < 1e-12);
        // A map flatter than the floor: divided by MIN_MAP_SLOPE, not by its own slope.
        let (ki, _) = gains(cfg(Some(map(0.30, 0.31)), true));
        assert!((ki - 0.2 / MIN_MAP_SLOPE).abs() < 1e-12, "{ki}");
        // And the loop uses them: the first update's level is ff + (kp + ki hop) e, with the
        // scheduled gains (motion off resonance: metric ~0, error ~0.4; no rate limit).
        let fast = AssistConfig {
            max_rate_per_s: 100.0,
            ..cfg(Some(map(0.2, 0.6)), true)
        };
        let mut c = Controller::new(fast, fs, 1.5).unwrap();
        let ff = c.level();
        assert!((ff - 0.5).abs() < 1e-12);
        let (ki, kp) = c.gains();
        let mut first = None;
        for i in 0..200 {
            let t = (i + 1) as f64 / fs;
            if let Some(ch) = c.observe(t, tone(t, 0.7), 0.3 * tone(t, 0.7), true) {
                first = Some(ch);
                break;
            }
        }
        let ch = first.expect("a change after the first window");
        let e = 0.4 - ch.metric;
        assert!(e > 0.3, "{ch:?}");
        let want = (ff + kp * e + ki * e / fs).clamp(0.0, 1.0);
        assert!((ch.new - want).abs() < 1e-12, "{ch:?} want {want}");
    }

    #[test]
    fn the_online_slope_is_the_forgetting_weighted_least_squares_with_the_map_as_prior() {
        // Window of 4 samples, hop 0.05 s, forgetting 0.5 s (factor exp(-0.1) per update), the
        // map (0, 0.3) and (1, 0.5) as 0.2 s of updates (weight 2 at each end). Expected values
        // from numpy: np.polyfit over the map's two points (weight 2) and each update's
        // (window mean level, metric) weighted exp(-0.1)^age, w = sqrt(weights).
        let cfg = OnlineSlope {
            forgetting_s: 0.5,
            prior_s: 0.2,
            slope_floor: 0.05,
            slope_ceiling: 1.0,
        };
        let map = test_map(0.3, 0.5);
        let mut e = SlopeEstimate::new(cfg, map, 0.0, 1.0, 0.05, 4);
        assert!(
            (e.slope - 0.2).abs() < 1e-12,
            "the prior alone: the map's line"
        );
        let levels = [0.5, 0.5, 0.6, 0.7, 0.8, 0.6, 0.4, 0.4, 0.5, 0.9];
        let metrics = [0.60, 0.62, 0.58, 0.50, 0.45, 0.47, 0.55];
        for (k, l) in levels.iter().enumerate() {
            e.sample(*l, true);
            if k >= 3 {
                e.update(metrics[k - 3]);
            }
        }
        assert!(
            (e.slope - 0.227_847_310_580_551_27).abs() < 1e-12,
            "{}",
            e.slope
        );
        // An invalid sample leaves the window's mean level to the valid ones; a window with
        // none leaves the estimate alone.
        let mut f = SlopeEstimate::new(cfg, map, 0.0, 1.0, 0.05, 2);
        f.sample(0.9, false);
        f.sample(0.9, false);
        f.update(0.1);
        assert!((f.slope - 0.2).abs() < 1e-12);
        // The divisor is clamped to [floor, ceiling].
        f.slope = -0.01;
        assert_eq!(f.gain_divisor(), 0.05);
        f.slope = -3.0;
        assert_eq!(f.gain_divisor(), 1.0);
    }

    #[test]
    fn the_online_slope_schedules_the_gains_each_update() {
        let fs = 20.0;
        let map = test_map(0.2, 0.6);
        let base = AssistConfig {
            target: 0.4,
            gain_per_s: 0.2,
            feedforward: Some(map),
            ..AssistConfig::default()
        };
        let on = AssistConfig {
            online_slope: Some(OnlineSlope::default()),
            ..base
        };
        // Before any update the estimate is the map's slope, so the gains are the static
        // schedule's.
        let c = Controller::new(on, fs, 1.5).unwrap();
        assert!((c.slope_estimate().unwrap() - 0.4).abs() < 1e-12);
        assert!((c.gains().0 - 0.2 / 0.4).abs() < 1e-12);
        assert_eq!(
            Controller::new(base, fs, 1.5).unwrap().slope_estimate(),
            None
        );
        // Off resonance the metric (~0) lies far below the map's line: every change is made
        // with ki / clamp(|slope|) of the estimate at that update.
        let mut c = Controller::new(on, fs, 1.5).unwrap();
        let mut checked = 0;
        for i in 0..400 {
            let t = (i + 1) as f64 / fs;
            let before = c.level();
            let (ki, _) = c.gains();
            if let Some(ch) = c.observe(t, tone(t, 0.7), 0.3 * tone(t, 0.7), true) {
                let b = c.slope_estimate().unwrap();
                let (ki_now, _) = c.gains();
                assert!((ki_now - 0.2 / b.abs().clamp(MIN_MAP_SLOPE, 1.0)).abs() < 1e-12);
                assert!(checked > 0 || (ki - 0.5).abs() < 1e-12);
                let want = (before + ki_now * (0.4 - ch.metric) / fs)
                    .clamp(before - 0.5 / fs, before + 0.5 / fs);
                assert!((ch.new - want.clamp(0.0, 1.0)).abs() < 1e-12, "{ch:?}");
                checked += 1;
            }
        }
        assert!(checked > 20, "{checked}");
        // The level rose to 1 while the metric stayed near 0, far below the map's line there:
        // the line through the map's ends and those updates is flatter than the map's.
        let b = c.slope_estimate().unwrap();
        assert!(b < 0.4 - 0.05, "{b}");
        assert_eq!(c.log(0.5).final_slope, Some(b));
    }

    #[test]
    fn bad_settings_are_refused_by_name() {
        let with_slope = |o: OnlineSlope| AssistConfig {
            feedforward: Some(test_map(0.2, 0.6)),
            online_slope: Some(o),
            ..Default::default()
        };
        let cases = [
            (
                AssistConfig {
                    target: 0.0,
                    ..Default::default()
                },
                "assist.target = 0",
            ),
            (
                AssistConfig {
                    target: 1.0,
                    ..Default::default()
                },
                "assist.target = 1",
            ),
            (
                AssistConfig {
                    target: f64::NAN,
                    ..Default::default()
                },
                "assist.target = NaN",
            ),
            (
                AssistConfig {
                    max_level: 1.5,
                    ..Default::default()
                },
                "assist.max_level = 1.5",
            ),
            (
                AssistConfig {
                    initial_level: 0.9,
                    max_level: 0.8,
                    ..Default::default()
                },
                "assist.initial_level = 0.9",
            ),
            (
                AssistConfig {
                    max_rate_per_s: 0.0,
                    ..Default::default()
                },
                "assist.max_rate_per_s = 0",
            ),
            (
                AssistConfig {
                    proportional_gain: -1.0,
                    ..Default::default()
                },
                "assist.proportional_gain = -1",
            ),
            (
                AssistConfig {
                    feedforward: Some(StaticMap {
                        metric_at_min: 0.2,
                        metric_at_max: f64::NAN,
                    }),
                    ..Default::default()
                },
                "assist.feedforward.metric_at_max = NaN",
            ),
            (
                AssistConfig {
                    hop_samples: 0,
                    ..Default::default()
                },
                "assist.hop_samples = 0",
            ),
            (
                AssistConfig {
                    online_slope: Some(OnlineSlope::default()),
                    ..Default::default()
                },
                "assist.online_slope = set: needs feedforward",
            ),
            (
                with_slope(OnlineSlope {
                    forgetting_s: 0.0,
                    ..OnlineSlope::default()
                }),
                "assist.online_slope.forgetting_s = 0",
            ),
            (
                with_slope(OnlineSlope {
                    prior_s: f64::INFINITY,
                    ..OnlineSlope::default()
                }),
                "assist.online_slope.prior_s = inf",
            ),
            (
                with_slope(OnlineSlope {
                    slope_floor: -0.1,
                    ..OnlineSlope::default()
                }),
                "assist.online_slope.slope_floor = -0.1",
            ),
            (
                with_slope(OnlineSlope {
                    slope_floor: 0.2,
                    slope_ceiling: 0.1,
                    ..OnlineSlope::default()
                }),
                "assist.online_slope.slope_ceiling = 0.1",
            ),
        ];
        for (cfg, needle) in cases {
            let e = Controller::new(cfg, 20.0, 1.5).unwrap_err();
            assert!(matches!(e, Error::InvalidArgument(_)));
            assert!(e.to_string().starts_with(needle), "{e}");
        }
        // A window shorter than one period of the task frequency (0.5 Hz: 2 s).
        let e = Controller::new(
            AssistConfig {
                window_s: 1.5,
                ..Default::default()
            },
            20.0,
            0.5,
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("assist.window_s = 1.5"), "{e}");
        assert!(e.to_string().contains("one period"), "{e}");
        assert!(check_level(1.01).is_err() && check_level(-0.1).is_err());
        assert!(check_level(f64::NAN).is_err());
    }
}
