//! What a trial produces: the channels, the summary and the whole recording.

use serde::Serialize;

use crate::participant::HandForces;
use crate::trial::spec::TrialSpec;

/// One named channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub name: &'static str,
    pub unit: &'static str,
    pub values: Vec<f64>,
}

/// Whether a recording ran to its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialStatus {
    /// Every sample was recorded.
    Complete,
    /// The trial stopped early (the client left, or sent something invalid); the recording
    /// holds the samples up to then and must not be stored as a complete trial.
    Aborted,
}

/// Outcome of a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The task's score: targets collected, nail hits, objects hit.
    pub score: u32,
    /// Seconds with the arm lifted, counted over the recorded samples (so it agrees with the
    /// `lifted` channel the assessment masks with).
    pub lifted_s: f64,
    /// Seconds with the ball green, counted over the recorded samples.
    pub green_s: f64,
    pub status: TrialStatus,
    /// Samples recorded and samples the trial was to have.
    pub samples: usize,
    pub total_samples: usize,
    /// Real-time Interact: periods that ran on the held force because no input had arrived,
    /// and inputs that arrived after their period had passed (applied to the next one).
    pub missed_inputs: u64,
    pub late_inputs: u64,
    /// Why the trial was aborted, if it was.
    pub abort_reason: Option<String>,
    /// Time-averaged haptic assistance level over the recorded samples (ball-in-bowl: 1 with
    /// haptics on at full level, 0 with haptics off).
    pub mean_assistance: f64,
    /// The assist-as-needed controller's record (settings, every level change), when it ran.
    pub assist: Option<crate::assist::AssistLog>,
}

/// A whole recording of one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The trial as run (validated, defaults filled in).
    pub spec: TrialSpec,
    pub sample_rate_hz: f64,
    pub physics_rate_hz: f64,
    /// In the order of the task's channel list, all of the same length.
    pub channels: Vec<Channel>,
    pub summary: Summary,
    /// The full configuration (version, seed, conditions, every model parameter) as JSON.
    pub config_json: String,
}

impl Recording {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.channels.first().map_or(0, |c| c.values.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values of channel `name`, if present.
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        self.channels
            .iter()
            .find(|c| c.name == name)
            .map(|c| c.values.as_slice())
    }

    /// The forces of every sample, as a replay participant plays them back.
    pub fn forces(&self) -> Vec<HandForces> {
        let col = |n: &str| {
            self.channel(n)
                .map(<[f64]>::to_vec)
                .unwrap_or_else(|| vec![0.0; self.len()])
        };
        let (fx, fy, fz, ox, oy) = (
            col("fx"),
            col("fy"),
            col("fz"),
            col("other_fx"),
            col("other_fy"),
        );
        (0..self.len())
            .map(|k| HandForces {
                primary: [fx[k], fy[k], fz[k]],
                other: [ox[k], oy[k]],
            })
            .collect()
    }
}
