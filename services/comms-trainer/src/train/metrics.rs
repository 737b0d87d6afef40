//! The metrics of a run (thesis eqs. 4.1-4.3), its learning curve and its result.

use serde::{Deserialize, Serialize};

use super::config::N_SYMBOLS;

/// One finished episode, as the metrics need it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Episode {
    pub(crate) reached: bool,
    pub(crate) steps: u32,
    pub(crate) optimal: u32,
    /// Non-null messages the listener received.
    pub(crate) messages: u32,
    /// (board cell, symbol) of every message the listener received, null included.
    pub(crate) received: Vec<(u8, u8)>,
}

/// Metrics over the last `window` episodes (eqs. 4.1-4.3).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Share of episodes that reached the goal before the timeout (eq. 4.1).
    pub mean_return: f64,
    /// Mean of s_opt / s_i, 0 for failed episodes (eq. 4.2, normalised per episode).
    pub reward_per_step: f64,
    /// Mean of -ln m_i, an episode without non-null messages counting as m_i = 1 (eq. 4.3).
    pub sparsity: f64,
    /// Mean number of non-null messages the listener received per episode.
    pub messages_per_episode: f64,
    /// Entropy (bits) of the symbols the listener received, null included.
    pub message_entropy: f64,
    pub episodes: usize,
}

pub(crate) fn metrics_of<'a>(eps: impl Iterator<Item = &'a Episode>) -> Metrics {
    let mut m = Metrics::default();
    let mut counts = [0u64; N_SYMBOLS];
    for e in eps {
        m.episodes += 1;
        if e.reached {
            m.mean_return += 1.0;
            m.reward_per_step += e.optimal as f64 / e.steps as f64;
        }
        m.sparsity -= (e.messages.max(1) as f64).ln();
        m.messages_per_episode += e.messages as f64;
        for &(_, s) in &e.received {
            counts[s as usize % N_SYMBOLS] += 1;
        }
    }
    let n = m.episodes.max(1) as f64;
    m.mean_return /= n;
    m.reward_per_step /= n;
    m.sparsity /= n;
    m.messages_per_episode /= n;
    let total: u64 = counts.iter().sum();
    m.message_entropy = counts
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = c as f64 / total as f64;
            -p * p.log2()
        })
        .sum::<f64>()
        + 0.0; // an empty sum is -0.0: no symbols print as 0
    m
}

/// A point of the learning curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub steps: u64,
    pub stage: usize,
    pub penalty: f32,
    #[serde(flatten)]
    pub metrics: Metrics,
}

/// What a run returns.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub metrics: Metrics,
    pub steps: u64,
    pub seconds: f64,
    pub curve: Vec<CurvePoint>,
    /// counts[cell][symbol]: messages the listener received at each board cell (row-major
    /// 9x9) over the metric window, the learned protocol as a message-by-position table.
    pub protocol: Vec<[u64; N_SYMBOLS]>,
    pub stage: usize,
}
