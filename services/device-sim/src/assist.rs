//! Assist-as-needed (thesis §3.6.3, Fig. 3.12): a controller that sets the ball-in-bowl haptic
//! assistance from the streaming energy@resonance of the participant's own force.
//!
//! The assistance is a level in [0, 1] that scales the rendered haptic guidance (the 0.5 N
//! force towards the ball's side, [`crate::ball_in_bowl::Ball::haptic_force`]); 1 is the
//! lab's "haptics on", 0 renders nothing. Every recording period the controller feeds the
//! period's sample (participant force fx, fy; valid when the arm is lifted and the ball not
//! green, the standard method's masks) to the streaming QADR estimator
//! ([`dyad_assessment::stream`], equal to the batch method on each window). On each update
//! with a metric (excluded windows hold the level):
//!
//! `level += clamp(gain * (target - metric) * hop_s, -max_rate * hop_s, max_rate * hop_s)`,
//! then clamped to `[min_level, max_level]`, unchanged within `deadband` of the target.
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
    /// Level change per second per unit of metric error.
    pub gain_per_s: f64,
    /// Largest level change per second (the rate limit).
    pub max_rate_per_s: f64,
    /// Bounds of the level, within [0, 1].
    pub min_level: f64,
    pub max_level: f64,
    /// Level until the first full window.
    pub initial_level: f64,
    /// No change while |target - metric| is within this.
    pub deadband: f64,
}

impl Default for AssistConfig {
    fn default() -> Self {
        AssistConfig {
            target: 0.5,
            window_s: 5.0,
            hop_samples: 1,
            window_hz: 0.6,
            gain_per_s: 2.0,
            max_rate_per_s: 0.5,
            min_level: 0.0,
            max_level: 1.0,
            initial_level: 0.5,
            deadband: 0.0,
        }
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
}

/// The assist-as-needed controller of one trial.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: AssistConfig,
    estimator: Estimator,
    fs: f64,
    level: f64,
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
        Ok(Controller {
            level: cfg.initial_level,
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

    /// Takes one recorded sample (its forces, finite, and whether it is valid) and returns the
    /// change it caused, if any. `t_s` is the end of the sample's period.
    pub fn observe(&mut self, t_s: f64, fx: f64, fy: f64, valid: bool) -> Option<Change> {
        let u = self.estimator.push(fx, fy, valid)?;
        if u.excluded.is_some() {
            return None;
        }
        let metric = u.energy_at_resonance?;
        self.metrics.push((t_s, metric));
        let err = self.cfg.target - metric;
        if err.abs() <= self.cfg.deadband {
            return None;
        }
        let hop_s = self.cfg.hop_samples as f64 / self.fs;
        let limit = self.cfg.max_rate_per_s * hop_s;
        let step = (self.cfg.gain_per_s * err * hop_s).clamp(-limit, limit);
        let new = (self.level + step).clamp(self.cfg.min_level, self.cfg.max_level);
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
    fn bad_settings_are_refused_by_name() {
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
                    hop_samples: 0,
                    ..Default::default()
                },
                "assist.hop_samples = 0",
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
