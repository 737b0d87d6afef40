//! What a run is: the regime, visibility, curriculum and every setting of a run.

use serde::{Deserialize, Serialize};

use crate::env::{EnvKind, LISTENER_VIEW};

/// Symbols of the speaker's alphabet; 0 is the null message.
pub const N_SYMBOLS: usize = 5;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Regime {
    CheapTalk,
    FixedPenalty,
    Curriculum,
    Situated,
    Upfront,
}

impl Regime {
    pub const ALL: [Regime; 5] = [
        Regime::CheapTalk,
        Regime::FixedPenalty,
        Regime::Curriculum,
        Regime::Situated,
        Regime::Upfront,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Regime::CheapTalk => "cheap-talk",
            Regime::FixedPenalty => "fixed-penalty",
            Regime::Curriculum => "curriculum",
            Regime::Situated => "situated",
            Regime::Upfront => "upfront",
        }
    }
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == s)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Visibility {
    None,
    Partial,
}

/// What a delivered null symbol is to a situated listener.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NullAnswer {
    /// A symbol of its own: the listener's input tells "the speaker answered null" from
    /// "nothing was delivered", so null can carry an answer for free (runs stored before
    /// the option; the other regimes, where a symbol arrives every step, always read it so).
    #[default]
    Word,
    /// No message: a null answer to an ask reaches the listener as the same input as a
    /// step without one, so only a non-null symbol informs and every informative answer is
    /// counted in `messages_per_episode`. Thesis section 4.5 calls symbol 0 the null
    /// message, and section 4.6.3's optima for a listener without memory (9 messages per
    /// episode with no view, 2 with partial visibility, counted as non-null messages)
    /// hold only if a null answer tells the listener nothing.
    Silence,
}

impl NullAnswer {
    pub fn name(self) -> &'static str {
        match self {
            NullAnswer::Word => "word",
            NullAnswer::Silence => "silence",
        }
    }
    pub fn from_name(s: &str) -> Option<Self> {
        [NullAnswer::Word, NullAnswer::Silence]
            .into_iter()
            .find(|n| n.name() == s)
    }
}

/// The penalty curriculum (section 4.5): a penalty per stage, and a stage advances once it
/// has lasted `min_steps` and the success rate over the metric window reaches `threshold`,
/// or once it has lasted `max_steps`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curriculum {
    pub penalties: Vec<f32>,
    pub threshold: f32,
    pub min_steps: u64,
    pub max_steps: u64,
}

impl Curriculum {
    /// The thesis's first mapping, m_p1 = {0: 0, 1: 0.01, 2: 0.02, ...}, continued to 0.1.
    pub fn gradual() -> Vec<f32> {
        (0..=10).map(|k| k as f32 * 0.01).collect()
    }
    /// The thesis's second mapping {0: 0, 1: 0.01, 2: 0.05, 3: 0.1, 4: 0.2, 5: 0.3}.
    pub fn steep() -> Vec<f32> {
        vec![0.0, 0.01, 0.05, 0.1, 0.2, 0.3]
    }
    /// The thesis's three progression thresholds.
    pub const THRESHOLDS: [f32; 3] = [0.92, 0.95, 0.97];
}

/// Every setting of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Config {
    pub env: EnvKind,
    pub regime: Regime,
    pub visibility: Visibility,
    /// The listener with memory: an LSTM of `hidden` units between its encoder and its
    /// head, its state carried across an episode's steps (false: feed-forward).
    pub memory: bool,
    pub seed: u64,
    /// Environment steps in total (summed over the parallel environments).
    pub steps: u64,
    /// Per non-null message, charged to the speaker (fixed-penalty regime).
    pub penalty: f32,
    pub curriculum: Curriculum,
    /// Tokens of the upfront message (1-3, appendix C.2).
    pub upfront_tokens: usize,
    pub gamma: f32,
    pub lambda: f32,
    /// Exploration decays linearly from `epsilon_start` to `epsilon` over
    /// `epsilon_decay_steps`, then stays at `epsilon` (0.01 in the thesis).
    pub epsilon: f32,
    pub epsilon_start: f32,
    pub epsilon_decay_steps: u64,
    pub lr_speaker: f32,
    pub lr_listener: f32,
    /// Size of the representation s (8 or 16 in the thesis).
    pub features: usize,
    /// Width of the fully connected head's hidden layer.
    pub hidden: usize,
    pub n_envs: usize,
    pub rollout: usize,
    pub epochs: usize,
    pub minibatches: usize,
    /// Episodes the final metrics average over (1000 in the thesis).
    pub window: usize,
    /// Steps between learning-curve points.
    pub log_every: u64,
    /// Sanity check of the listener alone: the speaker is replaced by an oracle whose
    /// message is 1 + a shortest-path action.
    #[serde(default)]
    pub oracle_speaker: bool,
    /// Sanity check of the speaker alone: the listener is replaced by one that takes
    /// action m - 1 on message m > 0 and moves ahead on the null message.
    #[serde(default)]
    pub oracle_listener: bool,
    /// The speaker's own starting exploration rate (None: `epsilon_start`); both decay
    /// over `epsilon_decay_steps` to `epsilon`.
    #[serde(default)]
    pub speaker_epsilon_start: Option<f32>,
    /// Diagnostics: replace the speaker's or the listener's network by a lookup table
    /// over its (binary) inputs, learning at `table_lr`.
    #[serde(default)]
    pub speaker_table: bool,
    #[serde(default)]
    pub listener_table: bool,
    #[serde(default = "default_table_lr")]
    pub table_lr: f32,
    /// Watkins's Q(lambda): cut the trace after an exploratory action, so the targets are
    /// the greedy policy's returns (false: Peng's, never cut; runs stored before it).
    #[serde(default)]
    pub watkins: bool,
    /// Slope below 0 of the listener network's ReLUs (0: plain ReLU; runs stored before it).
    #[serde(default)]
    pub listener_leak: f32,
    /// Slope below 0 of the speaker network's ReLUs (0: plain ReLU; runs stored before it).
    #[serde(default)]
    pub speaker_leak: f32,
    /// The value of the received symbol's one-hot input (1: runs stored before it).
    #[serde(default = "one")]
    pub message_scale: f32,
    /// The listener's head gated by the message (per-message head weights over the view's
    /// representation) instead of the message concatenated to it (false: runs stored
    /// before it).
    #[serde(default)]
    pub listener_gate: bool,
    /// Adam's epsilon of both networks (1e-8: runs stored before it).
    #[serde(default = "adam_eps")]
    pub adam_eps: f32,
    /// Target networks for the bootstrap values, copied from the agents' networks every
    /// this many steps (0: none, the acting networks bootstrap; runs stored before it).
    #[serde(default)]
    pub target_every: u64,
    /// Experience replay (neural fitted Q): the last `replay` rollouts are kept (as the
    /// worlds' states, actions and outcomes), and each of the `epochs` passes of an update
    /// trains on one of them drawn at random, its observations rebuilt and its
    /// lambda-returns recomputed from the current networks (or the target networks). The
    /// situated and upfront speakers' decisions are not replayed here (the situated
    /// speaker's: `speaker_replay`). 0: off, every pass on the
    /// fresh rollout with the targets seen while acting (runs stored before it).
    #[serde(default)]
    pub replay: usize,
    /// The situated speaker's decision replay: the decisions (delivered messages) of the
    /// last `speaker_replay` episodes are kept, and each update trains the speaker on
    /// `epochs` minibatches of whole stored episodes, their targets recomputed from the
    /// speaker as it is then. 0: off, each decision trained on in the `epochs` passes after
    /// its episode ends and dropped (runs stored before it). Only the situated regime uses it.
    #[serde(default)]
    pub speaker_replay: usize,
    /// Situated only: what a delivered null symbol is to the listener (`NullAnswer`);
    /// `Silence` by default for the situated regime, `Word` otherwise and for runs stored
    /// before the option.
    #[serde(default)]
    pub null_answer: NullAnswer,
}

fn adam_eps() -> f32 {
    1e-8
}

fn one() -> f32 {
    1.0
}

fn default_table_lr() -> f32 {
    0.1
}

impl Config {
    /// The trainer's defaults (session 8 of issue 9, `docs/comms.md`): leaky ReLUs (0.1) in
    /// both networks, experience replay of the last 200 rollouts with 4 passes per rollout,
    /// gamma 0.9, Adam lr 3e-4, exploration 1.0 -> 0.01 over 300k steps, 1M steps. With
    /// them cheap talk converges on the T-maze and situated pairs for some seeds only
    /// (`docs/comms-results.md`); `--steps` and the rest override them.
    ///
    /// The situated regime (sessions 9 and 11) also replays the speaker's decisions
    /// (`speaker_replay` 2000 episodes) and trains longer, 2M steps with partial visibility
    /// and 4M with none: its pairs find their protocol later than cheap-talk pairs, many
    /// after 1M steps (without a view, after 1.2-2.3M). T-maze, partial visibility, with the
    /// replay: 5 of 10 seeds ended at a success rate >= 0.95 at 1M steps, 9 of 10 at 2M
    /// (the same runs continued); no visibility: 2 of 5 at 2M, 5 of 5 at 4M
    /// (`docs/comms-results.md`, session 11). Since session 12 a situated listener reads a
    /// null answer as no message (`null_answer` silence, `NullAnswer`).
    pub fn new(env: EnvKind, regime: Regime, visibility: Visibility, seed: u64) -> Self {
        let situated = regime == Regime::Situated;
        Config {
            env,
            regime,
            visibility,
            memory: false,
            seed,
            steps: match (situated, visibility) {
                (true, Visibility::None) => 4_000_000,
                (true, Visibility::Partial) => 2_000_000,
                (false, _) => 1_000_000,
            },
            penalty: 0.05,
            curriculum: Curriculum {
                penalties: Curriculum::gradual(),
                threshold: 0.95,
                min_steps: 20_000,
                max_steps: 100_000,
            },
            upfront_tokens: 1,
            gamma: 0.9,
            lambda: 0.9,
            epsilon: 0.01,
            epsilon_start: 1.0,
            epsilon_decay_steps: 300_000,
            lr_speaker: 3e-4,
            lr_listener: 3e-4,
            features: 16,
            hidden: 32,
            n_envs: 32,
            rollout: 8,
            epochs: 4,
            minibatches: 4,
            window: 1000,
            log_every: 10_000,
            oracle_speaker: false,
            speaker_epsilon_start: None,
            oracle_listener: false,
            speaker_table: false,
            listener_table: false,
            table_lr: default_table_lr(),
            watkins: false,
            listener_leak: 0.1,
            speaker_leak: 0.1,
            message_scale: 1.0,
            listener_gate: false,
            adam_eps: adam_eps(),
            target_every: 0,
            replay: 200,
            speaker_replay: if situated { 2000 } else { 0 },
            null_answer: if situated {
                NullAnswer::Silence
            } else {
                NullAnswer::Word
            },
        }
    }

    /// Refuses settings outside their domain, naming the field and value.
    pub fn validate(&self) -> Result<(), String> {
        let unit = |name: &str, v: f32| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name} must be in [0, 1], got {v}"))
            }
        };
        unit("lambda", self.lambda)?;
        unit("gamma", self.gamma)?;
        unit("epsilon", self.epsilon)?;
        unit("epsilon_start", self.epsilon_start)?;
        if let Some(e) = self.speaker_epsilon_start {
            unit("speaker_epsilon_start", e)?;
        }
        unit("curriculum threshold", self.curriculum.threshold)?;
        for (name, v) in [
            ("speaker_leak", self.speaker_leak),
            ("listener_leak", self.listener_leak),
        ] {
            if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                return Err(format!("{name} must be in [0, 1), got {v}"));
            }
        }
        if self.memory {
            // The LSTM is the listener's (the speaker sees the whole maze: its view is
            // already the world's state).
            for (on, what) in [
                (self.listener_table, "listener_table"),
                (self.listener_gate, "listener_gate"),
                (self.target_every > 0, "target_every > 0"),
            ] {
                if on {
                    return Err(format!(
                        "memory (the LSTM listener) does not combine with {what}"
                    ));
                }
            }
        }
        if self.null_answer == NullAnswer::Silence && self.regime != Regime::Situated {
            return Err(format!(
                "null_answer silence is for the situated regime only, got regime {}",
                self.regime.name()
            ));
        }
        if !(self.penalty.is_finite() && self.penalty >= 0.0) {
            return Err(format!("penalty must be >= 0, got {}", self.penalty));
        }
        if self.curriculum.penalties.is_empty()
            || self
                .curriculum
                .penalties
                .iter()
                .any(|p| !(p.is_finite() && *p >= 0.0))
        {
            return Err("curriculum penalties must be a non-empty list of values >= 0".into());
        }
        if self.curriculum.min_steps > self.curriculum.max_steps {
            return Err(format!(
                "curriculum min_steps {} exceeds max_steps {}",
                self.curriculum.min_steps, self.curriculum.max_steps
            ));
        }
        if !(1..=3).contains(&self.upfront_tokens) {
            return Err(format!(
                "upfront_tokens must be 1, 2 or 3, got {}",
                self.upfront_tokens
            ));
        }
        for (name, v) in [
            ("lr_speaker", self.lr_speaker),
            ("lr_listener", self.lr_listener),
            ("table_lr", self.table_lr),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(format!("{name} must be in (0, 1], got {v}"));
            }
        }
        for (name, v, max) in [
            ("features", self.features, 256),
            ("hidden", self.hidden, 1024),
            ("n_envs", self.n_envs, 4096),
            ("rollout", self.rollout, 1000),
            ("epochs", self.epochs, 100),
            ("window", self.window, 1_000_000),
            ("replay", self.replay.max(1), 100_000),
            ("speaker_replay", self.speaker_replay.max(1), 1_000_000),
        ] {
            if v == 0 || v > max {
                return Err(format!("{name} must be in 1..={max}, got {v}"));
            }
        }
        if self.minibatches == 0 || self.minibatches > self.n_envs * self.rollout {
            return Err(format!(
                "minibatches must be in 1..={} (n_envs x rollout), got {}",
                self.n_envs * self.rollout,
                self.minibatches
            ));
        }
        if self.steps == 0 || self.steps > 10_000_000_000 {
            return Err(format!("steps must be in 1..=1e10, got {}", self.steps));
        }
        if self.log_every == 0 {
            return Err("log_every must be > 0".into());
        }
        Ok(())
    }

    pub(crate) fn speaker_actions(&self) -> usize {
        match self.regime {
            Regime::Upfront => N_SYMBOLS.pow(self.upfront_tokens as u32),
            _ => N_SYMBOLS,
        }
    }
    pub(crate) fn message_width(&self) -> usize {
        match self.regime {
            Regime::Upfront => N_SYMBOLS * self.upfront_tokens,
            _ => N_SYMBOLS,
        }
    }
    pub(crate) fn view_width(&self) -> usize {
        match self.visibility {
            Visibility::None => 0,
            Visibility::Partial => LISTENER_VIEW,
        }
    }
    pub(crate) fn speaker_extra(&self) -> usize {
        usize::from(self.regime == Regime::Situated)
    }
}
