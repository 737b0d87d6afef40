//! Training a speaker-listener pair: the regimes of thesis sections 4.4-4.5 and appendix C.2,
//! Q(lambda) over rollouts of many environments stepped together, and the metrics of
//! eqs. 4.1-4.3 over the last episodes of a run.
//!
//! Each update collects `rollout` steps from `n_envs` environments with both agents acting
//! epsilon-greedily, computes lambda-returns from the Q values seen while acting
//! ([`crate::qlambda::lambda_returns`]), and takes `epochs` passes of minibatch Adam steps
//! on the squared TD error (a fitted-Q variant of Q(lambda)); with `replay` the passes run
//! on stored rollouts, with `speaker_replay` the situated speaker's on stored decisions,
//! their targets recomputed from the networks as they are then.

mod config;
mod metrics;

pub use config::*;
pub use metrics::*;

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::agent::{HandNet, LstmNet, QNetwork, Sequences, TableNet};
use crate::env::{N_ACTIONS, SIZE, SPEAKER_VIEW, STAY, VecEnv};
use crate::qlambda::lambda_returns_cut;
use crate::rng::Rng;

// 2: an undelivered message is all zeros in the listener's input (1: the null symbol).
const CHECKPOINT_VERSION: u32 = 2;

/// A run's whole state between two updates (f32 values as their bit patterns, so a
/// round trip through JSON is exact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    version: u32,
    pub cfg: Config,
    speaker: Vec<u32>,
    listener: Vec<u32>,
    rng: u64,
    envs: Vec<EnvState>,
    slots: Vec<Slot>,
    history: Vec<Episode>,
    pub steps_done: u64,
    stage: usize,
    stage_steps: u64,
    curve: Vec<CurvePoint>,
    next_log: u64,
    upfront: (Vec<u32>, Vec<usize>, Vec<u32>),
    /// The target networks' parameters (empty without target networks).
    #[serde(default)]
    speaker_target: Vec<u32>,
    #[serde(default)]
    listener_target: Vec<u32>,
    /// The replayed rollouts (empty without replay).
    #[serde(default)]
    replay: Vec<Vec<u64>>,
    /// The situated speaker's replayed episodes of decisions (empty without).
    #[serde(default)]
    speaker_replay: Vec<Vec<u64>>,
    /// The memory listener's recurrent state per environment, and the state each replayed
    /// rollout started from (empty without memory).
    #[serde(default)]
    listener_state: Vec<u32>,
    #[serde(default)]
    replay_state: Vec<Vec<u32>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct EnvState {
    pos: (usize, usize),
    heading: usize,
    goal_index: usize,
    steps: u32,
    rng: u64,
}

/// Per-environment state the regimes need between steps.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Slot {
    /// Situated: the listener stayed on the previous step, so this step's message is delivered.
    asked: bool,
    messages: u32,
    received: Vec<(u8, u8)>,
    /// Upfront: the episode's message (a joint index over the tokens) and the speaker's
    /// observation when it chose it.
    upfront: Option<usize>,
    upfront_obs: Vec<f32>,
    /// Situated: the speaker's decisions of this episode, one per delivered message.
    #[serde(default)]
    asks: Vec<Ask>,
}

/// A situated speaker's decision: it speaks only when asked, so its Q(lambda) runs over
/// these decision points (a semi-Markov chain, discount gamma^k across the k steps between
/// two asks), not over every step, where its symbol is never delivered.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Ask {
    obs: Vec<f32>,
    symbol: usize,
    /// The episode step (0-based) at which the message was delivered.
    step: u32,
    /// max over symbols of the speaker's Q for `obs` when it spoke (the bootstrap of the
    /// previous decision).
    max_q: f32,
    /// The symbol was the greedy one (not an exploratory pick): Watkins's trace cut.
    #[serde(default = "yes")]
    greedy: bool,
    /// The world when it spoke ([`pack_state`]), for the speaker's decision replay.
    #[serde(default)]
    state: u64,
}

fn yes() -> bool {
    true
}

fn argmax(q: &[f32]) -> usize {
    (0..q.len()).fold(0, |b, a| if q[a] > q[b] { a } else { b })
}

fn epsilon_greedy(q: &[f32], eps: f32, rng: &mut Rng) -> usize {
    if rng.uniform() < eps {
        rng.below(q.len())
    } else {
        argmax(q)
    }
}

/// Trains a pair and reports progress through `progress(steps_done, steps_total)`; returns
/// early (with the metrics so far) when `cancel` returns true.
pub struct Trainer {
    pub cfg: Config,
    venv: VecEnv,
    speaker: Box<dyn QNetwork>,
    listener: Box<dyn QNetwork>,
    /// Target networks (with `cfg.target_every` > 0): copies of the agents' networks,
    /// refreshed every `target_every` steps, that give the bootstrap values max_a Q(s', a)
    /// of the targets; the networks themselves still choose the actions.
    speaker_target: Option<Box<dyn QNetwork>>,
    listener_target: Option<Box<dyn QNetwork>>,
    rng: Rng,
    slots: Vec<Slot>,
    history: VecDeque<Episode>,
    pub steps_done: u64,
    stage: usize,
    stage_steps: u64,
    curve: Vec<CurvePoint>,
    next_log: u64,
    upfront_buf: (Vec<f32>, Vec<usize>, Vec<f32>),
    /// When set, every step's (env, step in episode, listener action, delivered message).
    pub trace: Option<Vec<TraceStep>>,
    /// Experience replay (`cfg.replay` > 0): the last rollouts, each as one packed word per
    /// environment and step ([`pack_state`], [`pack_outcome`]), step-major, with the
    /// bootstrap step after the rollout's last.
    replay: VecDeque<Vec<u64>>,
    /// The situated speaker's decision replay (`cfg.speaker_replay` > 0): the last episodes'
    /// decisions, one word per delivered message ([`pack_decision`]) and a last word with
    /// the episode's end ([`pack_episode_end`]).
    speaker_replay: VecDeque<Vec<u64>>,
    /// The memory listener's recurrent state, `listener.state_size()` numbers per
    /// environment, zeroed at each episode's start (empty without memory).
    l_state: Vec<f32>,
    /// With memory and replay: the listener's state at the start of each stored rollout.
    replay_state: VecDeque<Vec<f32>>,
    /// Play (`greedy_action`): the memory listener's state in the played episode.
    play_state: Vec<f32>,
    /// Tests: the last fresh rollout as seen while acting (listener observations, actions,
    /// rewards, dones; speaker observations, actions, rewards).
    #[cfg(test)]
    last_rollout: Option<Replayed>,
}

/// What [`Trainer::evaluate_greedy`] measures.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct GreedyEval {
    pub episodes: usize,
    pub success: f64,
    pub mean_steps: f64,
    /// Listener actions: up, down, right, left, stay.
    pub actions: [u64; N_ACTIONS],
    /// Speaker symbols chosen, 0 = null.
    pub symbols: [u64; N_SYMBOLS],
}

/// One step as [`Trainer::trace`] records it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraceStep {
    pub env: usize,
    /// 1 for an episode's first step.
    pub step: u32,
    pub action: usize,
    pub delivered: Option<usize>,
}

impl Trainer {
    pub fn new(cfg: Config) -> Result<Self, String> {
        cfg.validate()?;
        let mut init = Rng::new(dyad_kit::rng::derive_seed(cfg.seed, 1));
        let (speaker, listener) = Self::networks(&cfg, &mut init);
        let (speaker_target, listener_target) = if cfg.target_every > 0 {
            let (mut s, mut l) = Self::networks(&cfg, &mut Rng::new(0));
            s.load(&speaker.save()).map_err(|e| e.to_string())?;
            l.load(&listener.save()).map_err(|e| e.to_string())?;
            (Some(s), Some(l))
        } else {
            (None, None)
        };
        let venv = VecEnv::new(cfg.env, cfg.n_envs, dyad_kit::rng::derive_seed(cfg.seed, 2));
        let l_state = vec![0.0; cfg.n_envs * listener.state_size()];
        Ok(Trainer {
            l_state,
            replay_state: VecDeque::new(),
            play_state: Vec::new(),
            slots: vec![Slot::default(); cfg.n_envs],
            rng: Rng::new(dyad_kit::rng::derive_seed(cfg.seed, 3)),
            next_log: cfg.log_every,
            cfg,
            venv,
            speaker,
            listener,
            speaker_target,
            listener_target,
            history: VecDeque::new(),
            steps_done: 0,
            stage: 0,
            stage_steps: 0,
            curve: Vec::new(),
            upfront_buf: (Vec::new(), Vec::new(), Vec::new()),
            trace: None,
            replay: VecDeque::new(),
            speaker_replay: VecDeque::new(),
            #[cfg(test)]
            last_rollout: None,
        })
    }

    /// The speaker's and the listener's networks (or tables) as `cfg` asks.
    fn networks(cfg: &Config, init: &mut Rng) -> (Box<dyn QNetwork>, Box<dyn QNetwork>) {
        let speaker: Box<dyn QNetwork> = if cfg.speaker_table {
            Box::new(TableNet::new(
                SPEAKER_VIEW,
                cfg.speaker_extra(),
                cfg.speaker_actions(),
            ))
        } else {
            Box::new(
                HandNet::speaker_with(
                    cfg.features,
                    cfg.hidden,
                    cfg.speaker_extra(),
                    cfg.speaker_actions(),
                    cfg.speaker_leak,
                    init,
                )
                .with_adam_eps(cfg.adam_eps),
            )
        };
        let listener_inputs = cfg.view_width() + cfg.message_width();
        let listener: Box<dyn QNetwork> = if cfg.listener_table {
            Box::new(TableNet::new(listener_inputs, 0, N_ACTIONS))
        } else if cfg.memory {
            Box::new(
                LstmNet::new(
                    listener_inputs,
                    cfg.features,
                    cfg.hidden,
                    cfg.hidden,
                    N_ACTIONS,
                    cfg.listener_leak,
                    init,
                )
                .with_adam_eps(cfg.adam_eps),
            )
        } else {
            Box::new(
                HandNet::listener_with(
                    listener_inputs,
                    if cfg.listener_gate {
                        cfg.message_width()
                    } else {
                        0
                    },
                    cfg.features,
                    cfg.hidden,
                    N_ACTIONS,
                    cfg.listener_leak,
                    init,
                )
                .with_adam_eps(cfg.adam_eps),
            )
        };
        (speaker, listener)
    }

    fn epsilon_from(&self, start: f32) -> f32 {
        let c = &self.cfg;
        if self.steps_done >= c.epsilon_decay_steps {
            return c.epsilon;
        }
        let f = self.steps_done as f32 / c.epsilon_decay_steps.max(1) as f32;
        start + (c.epsilon - start) * f
    }

    fn epsilon(&self) -> f32 {
        self.epsilon_from(self.cfg.epsilon_start)
    }

    fn speaker_epsilon(&self) -> f32 {
        self.epsilon_from(
            self.cfg
                .speaker_epsilon_start
                .unwrap_or(self.cfg.epsilon_start),
        )
    }

    /// The per-message penalty in force now.
    pub fn penalty(&self) -> f32 {
        match self.cfg.regime {
            Regime::FixedPenalty => self.cfg.penalty,
            Regime::Curriculum => {
                let p = &self.cfg.curriculum.penalties;
                p[self.stage.min(p.len() - 1)]
            }
            _ => 0.0,
        }
    }

    /// The curriculum stage reached.
    pub fn stage(&self) -> usize {
        self.stage
    }

    /// The metrics over the current window.
    pub fn metrics(&self) -> Metrics {
        metrics_of(self.history.iter())
    }

    fn speaker_obs(&self, out: &mut Vec<f32>, extra: &mut Vec<f32>) {
        out.resize(self.venv.len() * SPEAKER_VIEW, 0.0);
        extra.clear();
        for (i, e) in self.venv.envs.iter().enumerate() {
            e.speaker_view(&mut out[i * SPEAKER_VIEW..(i + 1) * SPEAKER_VIEW]);
            if self.cfg.regime == Regime::Situated {
                extra.push(if self.slots[i].asked { 1.0 } else { 0.0 });
            }
        }
    }

    /// The listener's input for env `i` given the symbol(s) it receives (joint index).
    fn listener_obs(&self, i: usize, message: Option<usize>, out: &mut Vec<f32>) {
        listener_input(&self.cfg, &self.venv.envs[i], message, out);
    }

    /// The maze the run trains in.
    pub fn venv_layout(&self) -> std::sync::Arc<crate::env::Layout> {
        self.venv.envs[0].layout.clone()
    }

    /// The trained speaker's greedy symbol (a joint index for upfront messages) for `env`;
    /// `asked`: the listener stayed on the previous step (the situated regime's input).
    /// An oracle speaker (the sanity check) sends 1 + a shortest-path action.
    pub fn greedy_message(&mut self, env: &crate::env::Env, asked: bool) -> usize {
        if self.cfg.oracle_speaker {
            return 1 + env.optimal_action();
        }
        let mut obs = vec![0.0; SPEAKER_VIEW];
        env.speaker_view(&mut obs);
        let extra: Vec<f32> = if self.cfg.regime == Regime::Situated {
            vec![f32::from(u8::from(asked))]
        } else {
            Vec::new()
        };
        argmax(&self.speaker.q_values(&obs, &extra, 1))
    }

    /// The trained listener's greedy action in `env` given the message it receives.
    /// An oracle listener (the sanity check) obeys: action m - 1 on m > 0, ahead otherwise.
    pub fn greedy_action(&mut self, env: &crate::env::Env, message: Option<usize>) -> usize {
        if self.cfg.oracle_listener {
            return message.map_or(0, |m| if m == 0 { 0 } else { (m - 1) % N_ACTIONS });
        }
        let mut obs = Vec::new();
        listener_input(&self.cfg, env, message, &mut obs);
        // A listener with memory carries its state through the played episode.
        let k = self.listener.state_size();
        if env.steps == 0 || self.play_state.len() != k {
            self.play_state = vec![0.0; k];
        }
        argmax(&self.listener.q_step(&obs, &[], 1, &mut self.play_state))
    }

    /// The listener's Q values (up, down, right, left, stay) in `env` given the message it
    /// receives: the diagnostic `examples/listener_probe.rs` prints them along the maze.
    pub fn listener_q(&mut self, env: &crate::env::Env, message: Option<usize>) -> Vec<f32> {
        let mut obs = Vec::new();
        listener_input(&self.cfg, env, message, &mut obs);
        self.listener.q_values(&obs, &[], 1)
    }

    /// Diagnostics: the share of dead units per hidden layer of the speaker and of the
    /// listener over `episodes` greedy episodes' worth of fresh random states (every
    /// cell, heading and goal the environments visit; messages: each symbol and none).
    pub fn dead_units(&mut self) -> (Vec<f32>, Vec<f32>) {
        let layout = self.venv.envs[0].layout.clone();
        let mut env = self.venv.envs[0].clone();
        let (mut s_obs, mut s_extra, mut l_obs) = (Vec::new(), Vec::new(), Vec::new());
        let (mut sb, mut lb) = (0, 0);
        let mut view = vec![0.0; SPEAKER_VIEW];
        for r in 0..SIZE {
            for c in 0..SIZE {
                if layout.wall[r][c] {
                    continue;
                }
                for h in 0..4 {
                    for g in 0..layout.goals.len() {
                        env.pos = (r, c);
                        env.heading = crate::env::Heading::from_index(h);
                        env.goal_index = g;
                        env.speaker_view(&mut view);
                        s_obs.extend_from_slice(&view);
                        s_extra.extend(std::iter::repeat_n(1.0, self.cfg.speaker_extra()));
                        sb += 1;
                    }
                    for m in std::iter::once(None).chain((0..N_SYMBOLS).map(Some)) {
                        listener_input(&self.cfg, &env, m, &mut l_obs);
                        lb += 1;
                    }
                }
            }
        }
        (
            self.speaker.dead_units(&s_obs, &s_extra, sb),
            self.listener.dead_units(&l_obs, &[], lb),
        )
    }

    /// Runs until `cfg.steps`, calling `hook` after each update; stops early when the hook
    /// returns `Ok(false)` (cancel) or an error (returned).
    pub fn run(
        &mut self,
        mut hook: impl FnMut(&Trainer) -> anyhow::Result<bool>,
    ) -> anyhow::Result<RunResult> {
        let started = std::time::Instant::now();
        while self.steps_done < self.cfg.steps {
            self.update();
            if !hook(self)? {
                break;
            }
        }
        Ok(self.result(started.elapsed().as_secs_f64()))
    }

    /// The run's metrics, curve and protocol as they stand.
    pub fn result(&self, seconds: f64) -> RunResult {
        let mut protocol = vec![[0u64; N_SYMBOLS]; SIZE * SIZE];
        for e in &self.history {
            for &(cell, s) in &e.received {
                protocol[cell as usize][s as usize % N_SYMBOLS] += 1;
            }
        }
        RunResult {
            metrics: self.metrics(),
            steps: self.steps_done,
            seconds,
            curve: self.curve.clone(),
            protocol,
            stage: self.stage,
        }
    }

    /// Everything needed to continue the run exactly: networks, optimizer moments, every
    /// generator, the environments mid-episode, the curriculum stage, the metric window.
    pub fn checkpoint(&self) -> Checkpoint {
        let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect();
        Checkpoint {
            version: CHECKPOINT_VERSION,
            cfg: self.cfg.clone(),
            speaker: bits(self.speaker.save()),
            listener: bits(self.listener.save()),
            rng: self.rng.state,
            envs: self
                .venv
                .envs
                .iter()
                .map(|e| EnvState {
                    pos: e.pos,
                    heading: e.heading.index(),
                    goal_index: e.goal_index,
                    steps: e.steps,
                    rng: e.rng.state,
                })
                .collect(),
            slots: self.slots.clone(),
            history: self.history.iter().cloned().collect(),
            steps_done: self.steps_done,
            stage: self.stage,
            stage_steps: self.stage_steps,
            curve: self.curve.clone(),
            next_log: self.next_log,
            upfront: (
                self.upfront_buf.0.iter().map(|x| x.to_bits()).collect(),
                self.upfront_buf.1.clone(),
                self.upfront_buf.2.iter().map(|x| x.to_bits()).collect(),
            ),
            speaker_target: self
                .speaker_target
                .as_ref()
                .map_or_else(Vec::new, |n| bits(n.save())),
            listener_target: self
                .listener_target
                .as_ref()
                .map_or_else(Vec::new, |n| bits(n.save())),
            replay: self.replay.iter().cloned().collect(),
            speaker_replay: self.speaker_replay.iter().cloned().collect(),
            listener_state: self.l_state.iter().map(|x| x.to_bits()).collect(),
            replay_state: self
                .replay_state
                .iter()
                .map(|v| v.iter().map(|x| x.to_bits()).collect())
                .collect(),
        }
    }

    /// Rebuilds a trainer from a checkpoint; refuses one that does not fit its own config.
    pub fn from_checkpoint(ck: Checkpoint) -> anyhow::Result<Self> {
        anyhow::ensure!(
            ck.version == CHECKPOINT_VERSION,
            "checkpoint version {} is not {CHECKPOINT_VERSION}",
            ck.version
        );
        let mut t = Trainer::new(ck.cfg).map_err(|e| anyhow::anyhow!("checkpoint config: {e}"))?;
        let floats = |v: &[u32]| v.iter().map(|&b| f32::from_bits(b)).collect::<Vec<f32>>();
        t.speaker.load(&floats(&ck.speaker))?;
        t.listener.load(&floats(&ck.listener))?;
        if let (Some(s), Some(l)) = (&mut t.speaker_target, &mut t.listener_target) {
            s.load(&floats(&ck.speaker_target))?;
            l.load(&floats(&ck.listener_target))?;
        }
        anyhow::ensure!(
            ck.envs.len() == t.venv.len() && ck.slots.len() == t.venv.len(),
            "checkpoint holds {} environments, its config {}",
            ck.envs.len(),
            t.venv.len()
        );
        for (e, s) in t.venv.envs.iter_mut().zip(&ck.envs) {
            anyhow::ensure!(
                s.goal_index < e.layout.goals.len()
                    && s.pos.0 < SIZE
                    && s.pos.1 < SIZE
                    && s.heading < 4,
                "checkpoint environment state out of range"
            );
            e.pos = s.pos;
            e.heading = crate::env::Heading::from_index(s.heading);
            e.goal_index = s.goal_index;
            e.steps = s.steps;
            e.rng.state = s.rng;
        }
        t.rng.state = ck.rng;
        t.slots = ck.slots;
        t.history = ck.history.into();
        t.steps_done = ck.steps_done;
        t.stage = ck.stage;
        t.stage_steps = ck.stage_steps;
        t.curve = ck.curve;
        t.next_log = ck.next_log;
        t.upfront_buf = (floats(&ck.upfront.0), ck.upfront.1, floats(&ck.upfront.2));
        anyhow::ensure!(
            ck.replay.len() <= t.cfg.replay
                && ck
                    .replay
                    .iter()
                    .all(|r| r.len() == (t.cfg.rollout + 1) * t.cfg.n_envs),
            "checkpoint replay does not fit its config"
        );
        t.replay = ck.replay.into();
        anyhow::ensure!(
            ck.speaker_replay.len() <= t.cfg.speaker_replay
                && ck.speaker_replay.iter().all(|e| e.len() >= 2),
            "checkpoint speaker replay does not fit its config"
        );
        t.speaker_replay = ck.speaker_replay.into();
        let k = t.listener.state_size() * t.venv.len();
        let memory_replay = if k > 0 { t.replay.len() } else { 0 };
        anyhow::ensure!(
            (k == 0 || ck.listener_state.len() == k)
                && ck.replay_state.len() == memory_replay
                && ck.replay_state.iter().all(|v| v.len() == k),
            "checkpoint listener state does not fit its config"
        );
        if k > 0 {
            t.l_state = floats(&ck.listener_state);
        }
        t.replay_state = ck.replay_state.iter().map(|v| floats(v)).collect();
        Ok(t)
    }

    /// Writes the checkpoint to `path` atomically (a temporary file, then a rename), so a
    /// kill at any moment leaves either the old checkpoint or the new one.
    pub fn save_checkpoint(&self, path: &std::path::Path) -> anyhow::Result<()> {
        use std::io::Write as _;
        // Written whole to a temporary file, synced, then renamed over the old one: a
        // crash at any point leaves the previous checkpoint or the new one, never a part.
        let tmp = path.with_extension("tmp");
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&serde_json::to_vec(&self.checkpoint())?)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        Ok(())
    }

    pub fn load_checkpoint(path: &std::path::Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path)?;
        let ck: Checkpoint = serde_json::from_slice(&bytes)?;
        Self::from_checkpoint(ck)
    }

    /// Greedy play (no exploration, no learning) of `episodes` episodes in fresh
    /// environments: the share that reach the goal, mean steps, and how often the listener
    /// took each action and the speaker sent each symbol (delivered or not).
    pub fn evaluate_greedy(&mut self, episodes: usize, seed: u64) -> GreedyEval {
        let n = self.venv.len();
        let mut venv = VecEnv::new(self.cfg.env, n, seed);
        let saved = std::mem::replace(&mut self.venv, venv.clone());
        let saved_slots = std::mem::replace(&mut self.slots, vec![Slot::default(); n]);
        let mut ev = GreedyEval::default();
        let sa = self.speaker.n_actions();
        let (mut obs, mut extra) = (Vec::new(), Vec::new());
        let k = self.listener.state_size();
        let mut l_state = vec![0.0; n * k];
        let mut finished = 0;
        while finished < episodes {
            self.speaker_obs(&mut obs, &mut extra);
            let q = self.speaker.q_values(&obs, &extra, n);
            let mut l_obs = Vec::new();
            let mut delivered = vec![None; n];
            for (i, d) in delivered.iter_mut().enumerate() {
                // An oracle speaker plays as it does in training, not the untrained network.
                let m = if self.cfg.oracle_speaker {
                    1 + self.venv.envs[i].optimal_action()
                } else {
                    argmax(&q[i * sa..(i + 1) * sa])
                };
                ev.symbols[m % N_SYMBOLS] += 1;
                *d = match self.cfg.regime {
                    Regime::Situated => self.slots[i].asked.then_some(m),
                    Regime::Upfront => Some(*self.slots[i].upfront.get_or_insert(m)),
                    _ => Some(m),
                };
                self.listener_obs(i, *d, &mut l_obs);
            }
            let ql = self.listener.q_step(&l_obs, &[], n, &mut l_state);
            for i in 0..n {
                let a = if self.cfg.oracle_listener {
                    delivered[i].map_or(0, |m| if m == 0 { 0 } else { (m - 1) % N_ACTIONS })
                } else {
                    argmax(&ql[i * N_ACTIONS..(i + 1) * N_ACTIONS])
                };
                ev.actions[a] += 1;
                let out = self.venv.envs[i].step(a);
                self.slots[i].asked = a == STAY;
                if out.done {
                    if finished < episodes {
                        finished += 1;
                        ev.episodes += 1;
                        ev.success += f64::from(u8::from(out.reached));
                        ev.mean_steps += f64::from(self.venv.envs[i].steps);
                    }
                    self.slots[i] = Slot::default();
                    self.venv.envs[i].reset();
                    l_state[i * k..(i + 1) * k]
                        .iter_mut()
                        .for_each(|x| *x = 0.0);
                }
            }
        }
        venv = std::mem::replace(&mut self.venv, saved);
        drop(venv);
        self.slots = saved_slots;
        let e = ev.episodes.max(1) as f64;
        ev.success /= e;
        ev.mean_steps /= e;
        ev
    }

    /// One rollout of `rollout` steps in every environment, then the learning step.
    fn update(&mut self) {
        let n = self.venv.len();
        let t_len = self.cfg.rollout;
        let regime = self.cfg.regime;
        let eps = self.epsilon();
        let eps_s = self.speaker_epsilon();
        let penalty = self.penalty();
        let sa = self.speaker.n_actions();
        let lw = self.cfg.view_width() + self.cfg.message_width();
        let se = self.cfg.speaker_extra();

        // Buffers over the rollout, step-major: [t][env].
        let mut s_obs = Vec::with_capacity((t_len + 1) * n * SPEAKER_VIEW);
        let mut s_extra = Vec::new();
        // The bootstrap values' Q: the target networks' if any, else the acting ones'.
        let mut s_qt = Vec::new();
        let mut l_qt = Vec::new();
        let mut s_act = Vec::new();
        let mut s_rew = Vec::new();
        let mut l_obs = Vec::new();
        let mut l_q = Vec::new();
        let mut l_act = Vec::new();
        let mut l_rew = Vec::new();
        let mut dones = Vec::new();
        // Whether each step's action (symbol) was the greedy one, for Watkins's cut.
        let mut l_greedy = Vec::new();
        let mut s_greedy = Vec::new();

        let mut obs = Vec::new();
        let mut extra = Vec::new();
        // Replay: each step's world state, delivered message and outcome, packed.
        let mut packed: Vec<u64> = Vec::new();
        // The memory listener's state when the rollout starts (replay and training start
        // its sequences there).
        let l_state0 = self.l_state.clone();
        let lk = self.listener.state_size();
        for t in 0..=t_len {
            // The speaker's turn (its Q values on the last pass only bootstrap).
            self.speaker_obs(&mut obs, &mut extra);
            let q = self.speaker.q_values(&obs, &extra, n);
            let mut delivered = vec![None; n];
            let mut chosen = vec![0usize; n];
            for i in 0..n {
                let a = if self.cfg.oracle_speaker {
                    1 + self.venv.envs[i].optimal_action()
                } else {
                    epsilon_greedy(&q[i * sa..(i + 1) * sa], eps_s, &mut self.rng)
                };
                chosen[i] = a;
                delivered[i] = match regime {
                    Regime::Situated => self.slots[i].asked.then_some(a),
                    Regime::Upfront => {
                        let slot = &mut self.slots[i];
                        if slot.upfront.is_none() && t < t_len {
                            slot.upfront = Some(a);
                            slot.upfront_obs =
                                obs[i * SPEAKER_VIEW..(i + 1) * SPEAKER_VIEW].to_vec();
                        }
                        slot.upfront
                    }
                    _ => Some(a),
                };
            }
            let qt = match &mut self.speaker_target {
                Some(tn) => tn.q_values(&obs, &extra, n),
                None => q.clone(),
            };
            s_qt.extend_from_slice(&qt);
            if self.cfg.replay > 0 {
                for (i, e) in self.venv.envs.iter().enumerate() {
                    packed.push(pack_state(e, self.slots[i].asked, delivered[i]));
                }
            }
            // The listener's turn.
            let start = l_obs.len();
            for (i, &d) in delivered.iter().enumerate() {
                self.listener_obs(i, d, &mut l_obs);
            }
            // The bootstrap step is the next rollout's first: its state update is not kept.
            let ql = if t < t_len {
                self.listener
                    .q_step(&l_obs[start..], &[], n, &mut self.l_state)
            } else {
                let mut scratch = self.l_state.clone();
                self.listener.q_step(&l_obs[start..], &[], n, &mut scratch)
            };
            l_q.extend_from_slice(&ql);
            match &mut self.listener_target {
                Some(tn) => l_qt.extend(tn.q_values(&l_obs[start..], &[], n)),
                None => l_qt.extend_from_slice(&ql),
            }
            if t == t_len {
                break;
            }
            s_obs.extend_from_slice(&obs);
            s_extra.extend_from_slice(&extra);
            for i in 0..n {
                let a = if self.cfg.oracle_listener {
                    delivered[i].map_or(0, |m| if m == 0 { 0 } else { (m - 1) % N_ACTIONS })
                } else {
                    epsilon_greedy(&ql[i * N_ACTIONS..(i + 1) * N_ACTIONS], eps, &mut self.rng)
                };
                let qi = &ql[i * N_ACTIONS..(i + 1) * N_ACTIONS];
                l_greedy.push(self.cfg.oracle_listener || qi[a] >= qi[argmax(qi)]);
                let qs = &q[i * sa..(i + 1) * sa];
                let s_is_greedy = self.cfg.oracle_speaker || qs[chosen[i]] >= qs[argmax(qs)];
                s_greedy.push(s_is_greedy);
                let env = &mut self.venv.envs[i];
                let cell = (env.pos.0 * SIZE + env.pos.1) as u8;
                let before = pack_state(env, true, delivered[i]);
                let out = env.step(a);
                if let Some(tr) = &mut self.trace {
                    tr.push(TraceStep {
                        env: i,
                        step: env.steps,
                        action: a,
                        delivered: delivered[i],
                    });
                }
                let r = if out.reached { 1.0 } else { 0.0 };
                let slot = &mut self.slots[i];
                let mut rs = r;
                let mut nonnull = 0u64;
                if let Some(m) = delivered[i] {
                    // Upfront: the episode's one message counts once, at its first step.
                    let counts = regime != Regime::Upfront || env.steps == 1;
                    if counts {
                        let tokens = if regime == Regime::Upfront {
                            self.cfg.upfront_tokens
                        } else {
                            1
                        };
                        let mut mm = m;
                        for _ in 0..tokens {
                            let s = mm % N_SYMBOLS;
                            mm /= N_SYMBOLS;
                            slot.received.push((cell, s as u8));
                            if s != 0 {
                                slot.messages += 1;
                                nonnull += 1;
                                rs -= penalty;
                            }
                        }
                    }
                }
                if regime == Regime::Situated && delivered[i].is_some() {
                    let qi = &qt[i * sa..(i + 1) * sa];
                    slot.asks.push(Ask {
                        obs: obs[i * SPEAKER_VIEW..(i + 1) * SPEAKER_VIEW].to_vec(),
                        symbol: chosen[i],
                        step: env.steps - 1,
                        max_q: qi.iter().copied().fold(f32::MIN, f32::max),
                        greedy: s_is_greedy,
                        state: before,
                    });
                }
                if self.cfg.replay > 0 {
                    packed[t * n + i] |= pack_outcome(
                        a,
                        chosen[i],
                        out.reached,
                        out.done,
                        *l_greedy.last().unwrap_or(&true),
                        s_is_greedy,
                        nonnull,
                    );
                }
                s_act.push(chosen[i]);
                s_rew.push(rs);
                l_act.push(a);
                l_rew.push(r);
                dones.push(out.done);
                slot.asked = a == STAY;
                if out.done {
                    let ep = Episode {
                        reached: out.reached,
                        steps: env.steps,
                        optimal: env.optimal_steps(),
                        messages: slot.messages,
                        received: std::mem::take(&mut slot.received),
                    };
                    if regime == Regime::Upfront {
                        // The upfront speaker makes one decision per episode; its target is
                        // the episode's discounted return (no bootstrap after the end).
                        if let Some(m) = slot.upfront.take() {
                            let g = r * self.cfg.gamma.powi(env.steps as i32 - 1);
                            self.upfront_buf.0.extend_from_slice(&slot.upfront_obs);
                            self.upfront_buf.1.push(m);
                            self.upfront_buf.2.push(g);
                        }
                    }
                    if regime == Regime::Situated && !slot.asks.is_empty() {
                        let asks = std::mem::take(&mut slot.asks);
                        if self.cfg.speaker_replay > 0 {
                            // Kept for replay; trained on below with targets from the
                            // speaker as it is then.
                            let mut words: Vec<u64> = asks
                                .iter()
                                .map(|a| pack_decision(a.state, a.symbol, a.step, a.greedy))
                                .collect();
                            words.push(pack_episode_end(env.steps, out.reached));
                            self.speaker_replay.push_back(words);
                            while self.speaker_replay.len() > self.cfg.speaker_replay {
                                self.speaker_replay.pop_front();
                            }
                        } else {
                            let steps: Vec<u32> = asks.iter().map(|a| a.step).collect();
                            let max_q: Vec<f32> = asks.iter().map(|a| a.max_q).collect();
                            let greedy: Vec<bool> = asks.iter().map(|a| a.greedy).collect();
                            let g = decision_returns(
                                &steps,
                                &max_q,
                                &greedy,
                                env.steps,
                                out.reached,
                                self.cfg.gamma,
                                self.cfg.lambda,
                                self.cfg.watkins,
                            );
                            for (a, g) in asks.into_iter().zip(g) {
                                self.upfront_buf.0.extend_from_slice(&a.obs);
                                self.upfront_buf.1.push(a.symbol);
                                self.upfront_buf.2.push(g);
                            }
                        }
                    }
                    *slot = Slot::default();
                    env.reset();
                    self.l_state[i * lk..(i + 1) * lk]
                        .iter_mut()
                        .for_each(|x| *x = 0.0);
                    self.history.push_back(ep);
                    if self.history.len() > self.cfg.window {
                        self.history.pop_front();
                    }
                }
            }
        }
        self.steps_done += (t_len * n) as u64;
        self.stage_steps += (t_len * n) as u64;

        let lr_l = if self.cfg.listener_table {
            self.cfg.table_lr
        } else {
            self.cfg.lr_listener
        };
        let lr_s = if self.cfg.speaker_table {
            self.cfg.table_lr
        } else {
            self.cfg.lr_speaker
        };
        // The speaker learns from every step, except in the situated and upfront regimes
        // (their decisions, below).
        let per_step_speaker = regime != Regime::Upfront && regime != Regime::Situated;
        let samples = t_len * n;
        let mut order: Vec<usize> = (0..samples).collect();
        let watkins = self.cfg.watkins;
        let (gamma, lambda) = (self.cfg.gamma, self.cfg.lambda);
        let rt = |q: &[f32], acts: usize, rew: &[f32], dones: &[bool], greedy: &[bool]| {
            rollout_targets(
                q, acts, rew, dones, greedy, t_len, n, gamma, lambda, watkins,
            )
        };
        drop(l_q);
        #[cfg(test)]
        {
            self.last_rollout = Some(Replayed {
                l_obs: l_obs.clone(),
                s_obs: s_obs.clone(),
                s_extra: s_extra.clone(),
                l_act: l_act.clone(),
                s_act: s_act.clone(),
                l_rew: l_rew.clone(),
                s_rew: s_rew.clone(),
                dones: dones.clone(),
                l_greedy: l_greedy.clone(),
                s_greedy: s_greedy.clone(),
            });
        }
        if self.cfg.replay > 0 {
            // Neural fitted Q: each pass trains on a stored rollout (the fresh one among
            // them), its targets recomputed from the networks as they are now.
            self.replay.push_back(packed);
            if lk > 0 {
                self.replay_state.push_back(l_state0.clone());
            }
            while self.replay.len() > self.cfg.replay {
                self.replay.pop_front();
                self.replay_state.pop_front();
            }
            for _ in 0..self.cfg.epochs {
                let k = self.rng.below(self.replay.len());
                let r = self.unpack_rollout(k, penalty);
                if lk > 0 {
                    // The memory listener: its sequences from the stored state, the
                    // targets from its Q values along them, trained through time.
                    let state0 = self.replay_state[k].clone();
                    let resets = sequence_resets(&r.dones, t_len, n);
                    let q = self.listener.q_sequence(Sequences {
                        obs: &r.l_obs,
                        steps: t_len + 1,
                        batch: n,
                        state0: &state0,
                        reset: &resets,
                    });
                    let g = rt(&q, N_ACTIONS, &r.l_rew, &r.dones, &r.l_greedy);
                    self.train_listener_sequences(&r.l_obs, &state0, &r.dones, &r.l_act, &g, lr_l);
                } else {
                    let q = match &mut self.listener_target {
                        Some(tn) => tn.q_values(&r.l_obs, &[], (t_len + 1) * n),
                        None => self.listener.q_values(&r.l_obs, &[], (t_len + 1) * n),
                    };
                    let g = rt(&q, N_ACTIONS, &r.l_rew, &r.dones, &r.l_greedy);
                    shuffle(&mut order, &mut self.rng);
                    train_minibatches(
                        self.listener.as_mut(),
                        &order,
                        self.cfg.minibatches,
                        &r.l_obs,
                        lw,
                        &[],
                        0,
                        &r.l_act,
                        &g,
                        lr_l,
                    );
                }
                if per_step_speaker {
                    let q = match &mut self.speaker_target {
                        Some(tn) => tn.q_values(&r.s_obs, &r.s_extra, (t_len + 1) * n),
                        None => self.speaker.q_values(&r.s_obs, &r.s_extra, (t_len + 1) * n),
                    };
                    let g = rt(&q, sa, &r.s_rew, &r.dones, &r.s_greedy);
                    shuffle(&mut order, &mut self.rng);
                    train_minibatches(
                        self.speaker.as_mut(),
                        &order,
                        self.cfg.minibatches,
                        &r.s_obs,
                        SPEAKER_VIEW,
                        &r.s_extra,
                        se,
                        &r.s_act,
                        &g,
                        lr_s,
                    );
                }
            }
        } else {
            // Lambda-returns per environment, then minibatch training.
            let l_targets = rt(&l_qt, N_ACTIONS, &l_rew, &dones, &l_greedy);
            for _ in 0..self.cfg.epochs {
                if lk > 0 {
                    self.train_listener_sequences(
                        &l_obs, &l_state0, &dones, &l_act, &l_targets, lr_l,
                    );
                    continue;
                }
                shuffle(&mut order, &mut self.rng);
                train_minibatches(
                    self.listener.as_mut(),
                    &order,
                    self.cfg.minibatches,
                    &l_obs,
                    lw,
                    &[],
                    0,
                    &l_act,
                    &l_targets,
                    lr_l,
                );
            }
            if per_step_speaker {
                let s_targets = rt(&s_qt, sa, &s_rew, &dones, &s_greedy);
                for _ in 0..self.cfg.epochs {
                    shuffle(&mut order, &mut self.rng);
                    train_minibatches(
                        self.speaker.as_mut(),
                        &order,
                        self.cfg.minibatches,
                        &s_obs,
                        SPEAKER_VIEW,
                        &s_extra,
                        se,
                        &s_act,
                        &s_targets,
                        lr_s,
                    );
                }
            }
        }
        if regime == Regime::Situated && self.cfg.speaker_replay > 0 {
            self.train_speaker_replay(lr_s);
        } else if !per_step_speaker {
            // Train on the decisions of the episodes that ended, once at least one
            // minibatch's worth has come (the situated speaker's "asked" input is 1 on each).
            if self.upfront_buf.1.len() >= n {
                let (o, a, g) = std::mem::take(&mut self.upfront_buf);
                let m = a.len();
                let ones = vec![1.0; m * se];
                let mut order: Vec<usize> = (0..m).collect();
                for _ in 0..self.cfg.epochs {
                    shuffle(&mut order, &mut self.rng);
                    train_minibatches(
                        self.speaker.as_mut(),
                        &order,
                        1,
                        &o,
                        SPEAKER_VIEW,
                        &ones,
                        se,
                        &a,
                        &g,
                        lr_s,
                    );
                }
            }
        }
        // Refresh the target networks every `target_every` steps.
        let te = self.cfg.target_every;
        if te > 0 && self.steps_done / te != (self.steps_done - (t_len * n) as u64) / te {
            // Each target is built as a copy of its network, so the shapes match; were they
            // ever not to, training goes on without that target rather than stopping.
            if let Some(tn) = &mut self.speaker_target
                && tn.load(&self.speaker.save()).is_err()
            {
                self.speaker_target = None;
            }
            if let Some(tn) = &mut self.listener_target
                && tn.load(&self.listener.save()).is_err()
            {
                self.listener_target = None;
            }
        }

        // Curriculum progression.
        if regime == Regime::Curriculum {
            let c = &self.cfg.curriculum;
            let ready = self.stage_steps >= c.min_steps
                && self.history.len() >= self.cfg.window.min(100)
                && self.metrics().mean_return >= c.threshold as f64;
            if (ready || self.stage_steps >= c.max_steps) && self.stage + 1 < c.penalties.len() {
                self.stage += 1;
                self.stage_steps = 0;
            }
        }
        while self.steps_done >= self.next_log {
            self.curve.push(CurvePoint {
                steps: self.next_log,
                stage: self.stage,
                penalty: self.penalty(),
                metrics: self.metrics(),
            });
            self.next_log += self.cfg.log_every;
        }
    }
}

/// Appends the listener's input: its view (if any), then the received symbol(s) one-hot.
/// No delivered message (situated, before asking) leaves the message part all zeros, so
/// that "nothing arrived" differs from the null symbol, unless `cfg.null_answer` is
/// `Silence` (the situated default), when a delivered null reads as nothing arrived too.
fn listener_input(cfg: &Config, env: &crate::env::Env, message: Option<usize>, out: &mut Vec<f32>) {
    let message = message.filter(|&m| {
        !(m == 0 && cfg.regime == Regime::Situated && cfg.null_answer == NullAnswer::Silence)
    });
    let vw = cfg.view_width();
    let start = out.len();
    out.resize(start + vw + cfg.message_width(), 0.0);
    if vw > 0 {
        env.listener_view(&mut out[start..start + vw]);
    }
    let tokens = if cfg.regime == Regime::Upfront {
        cfg.upfront_tokens
    } else {
        1
    };
    if let Some(mut m) = message {
        for k in 0..tokens {
            out[start + vw + k * N_SYMBOLS + m % N_SYMBOLS] = cfg.message_scale;
            m /= N_SYMBOLS;
        }
    }
}

/// Lambda-returns of a rollout of `t_len` steps in `n` environments (step-major), from the
/// Q values `q` of its `t_len + 1` steps (the last only bootstraps) over `acts` actions.
#[allow(clippy::too_many_arguments)]
fn rollout_targets(
    q: &[f32],
    acts: usize,
    rew: &[f32],
    dones: &[bool],
    greedy: &[bool],
    t_len: usize,
    n: usize,
    gamma: f32,
    lambda: f32,
    watkins: bool,
) -> Vec<f32> {
    let mut out = vec![0.0; t_len * n];
    for i in 0..n {
        let r: Vec<f32> = (0..t_len).map(|t| rew[t * n + i]).collect();
        let d: Vec<bool> = (0..t_len).map(|t| dones[t * n + i]).collect();
        let nm: Vec<f32> = (0..t_len)
            .map(|t| {
                let o = ((t + 1) * n + i) * acts;
                q[o..o + acts].iter().copied().fold(f32::MIN, f32::max)
            })
            .collect();
        // The action at step t + 1 (none after the rollout's last step).
        let ng: Vec<bool> = (0..t_len)
            .map(|t| t + 1 >= t_len || greedy[(t + 1) * n + i])
            .collect();
        let cut = watkins.then_some(&ng[..]);
        let disc = vec![gamma; t_len];
        let g = lambda_returns_cut(&r, &d, &nm, &disc, lambda, cut);
        for t in 0..t_len {
            out[t * n + i] = g[t];
        }
    }
    out
}

/// A stored step's world: the listener's cell and heading, the goal, whether the listener
/// asked on the previous step (situated) and the message delivered (none: 255), in the low
/// 32 bits of a replay word.
fn pack_state(e: &crate::env::Env, asked: bool, delivered: Option<usize>) -> u64 {
    let m = delivered.map_or(255, |m| m.min(254)) as u64;
    e.pos.0 as u64
        | (e.pos.1 as u64) << 4
        | (e.heading.index() as u64) << 8
        | (e.goal_index as u64 & 0x3f) << 10
        | u64::from(asked) << 16
        | m << 17
}

/// Puts `env` in the world of a packed state ([`pack_state`]): cell, heading, goal.
fn set_world(env: &mut crate::env::Env, w: u64) {
    env.pos = ((w & 0xf) as usize, ((w >> 4) & 0xf) as usize);
    env.heading = crate::env::Heading::from_index(((w >> 8) & 0x3) as usize);
    env.goal_index = (((w >> 10) & 0x3f) as usize).min(env.layout.goals.len() - 1);
}

/// What the step did, in the high 32 bits of a replay word.
fn pack_outcome(
    action: usize,
    symbol: usize,
    reached: bool,
    done: bool,
    l_greedy: bool,
    s_greedy: bool,
    nonnull: u64,
) -> u64 {
    ((action as u64 & 0x7)
        | (symbol as u64 & 0x7f) << 3
        | u64::from(reached) << 10
        | u64::from(done) << 11
        | u64::from(l_greedy) << 12
        | u64::from(s_greedy) << 13
        | nonnull.min(3) << 14)
        << 32
}

/// A stored rollout rebuilt for training: observations of its `t_len + 1` steps, and the
/// actions, rewards and flags of its `t_len` steps (step-major).
struct Replayed {
    l_obs: Vec<f32>,
    s_obs: Vec<f32>,
    s_extra: Vec<f32>,
    l_act: Vec<usize>,
    s_act: Vec<usize>,
    l_rew: Vec<f32>,
    s_rew: Vec<f32>,
    dones: Vec<bool>,
    l_greedy: Vec<bool>,
    s_greedy: Vec<bool>,
}

impl Trainer {
    /// Rebuilds the `k`-th stored rollout's observations from its packed states, charging
    /// each non-null message `penalty` (the one in force now).
    fn unpack_rollout(&self, k: usize, penalty: f32) -> Replayed {
        let words = &self.replay[k];
        let per_step_speaker =
            self.cfg.regime != Regime::Upfront && self.cfg.regime != Regime::Situated;
        let situated = self.cfg.regime == Regime::Situated;
        let mut env = self.venv.envs[0].clone();
        let steps = words.len();
        let mut r = Replayed {
            l_obs: Vec::with_capacity(steps * (self.cfg.view_width() + self.cfg.message_width())),
            s_obs: Vec::new(),
            s_extra: Vec::new(),
            l_act: Vec::with_capacity(steps),
            s_act: Vec::with_capacity(steps),
            l_rew: Vec::with_capacity(steps),
            s_rew: Vec::with_capacity(steps),
            dones: Vec::with_capacity(steps),
            l_greedy: Vec::with_capacity(steps),
            s_greedy: Vec::with_capacity(steps),
        };
        let boot = steps - self.venv.len();
        let mut view = vec![0.0; SPEAKER_VIEW];
        for (j, &w) in words.iter().enumerate() {
            set_world(&mut env, w);
            let m = ((w >> 17) & 0xff) as usize;
            listener_input(&self.cfg, &env, (m != 255).then_some(m), &mut r.l_obs);
            if per_step_speaker {
                env.speaker_view(&mut view);
                r.s_obs.extend_from_slice(&view);
                if situated {
                    r.s_extra.push(f32::from(u8::from((w >> 16) & 1 == 1)));
                }
            }
            if j >= boot {
                continue;
            }
            let o = w >> 32;
            let reached = (o >> 10) & 1 == 1;
            let rew = if reached { 1.0 } else { 0.0 };
            r.l_act.push((o & 0x7) as usize);
            r.s_act.push(((o >> 3) & 0x7f) as usize);
            r.l_rew.push(rew);
            r.s_rew.push(rew - penalty * ((o >> 14) & 0x3) as f32);
            r.dones.push((o >> 11) & 1 == 1);
            r.l_greedy.push((o >> 12) & 1 == 1);
            r.s_greedy.push((o >> 13) & 1 == 1);
        }
        r
    }
}

/// The situated speaker's Q(lambda) targets over one episode's decisions (a semi-Markov
/// chain: decision j bootstraps on decision j + 1's max Q, discounted by gamma to the power
/// of the steps between them; the last one gets the goal's reward of 1 discounted over the
/// steps to the episode's end at `end_steps`, 0 at a timeout). `steps[j]` is the 0-based
/// episode step of decision j, `max_q[j]` max over symbols of the speaker's Q there,
/// `greedy[j]` whether its symbol was the greedy one (Watkins's cut).
#[allow(clippy::too_many_arguments)]
fn decision_returns(
    steps: &[u32],
    max_q: &[f32],
    greedy: &[bool],
    end_steps: u32,
    reached: bool,
    gamma: f32,
    lambda: f32,
    watkins: bool,
) -> Vec<f32> {
    let k = steps.len();
    let (mut rew, mut dn) = (vec![0.0; k], vec![false; k]);
    let (mut nm, mut disc) = (vec![0.0; k], vec![gamma; k]);
    for j in 0..k {
        if j + 1 < k {
            nm[j] = max_q[j + 1];
            disc[j] = gamma.powi(steps[j + 1].saturating_sub(steps[j]) as i32);
        } else {
            dn[j] = true;
            if reached {
                rew[j] = gamma.powi(end_steps.saturating_sub(1 + steps[j]) as i32);
            }
        }
    }
    let ng: Vec<bool> = (0..k).map(|j| j + 1 >= k || greedy[j + 1]).collect();
    let cut = watkins.then_some(&ng[..]);
    lambda_returns_cut(&rew, &dn, &nm, &disc, lambda, cut)
}

/// A replayed situated decision: the world when the speaker spoke ([`pack_state`], low 32
/// bits), its symbol, the episode step and whether the symbol was the greedy one.
fn pack_decision(state: u64, symbol: usize, step: u32, greedy: bool) -> u64 {
    (state & 0xffff_ffff)
        | (symbol as u64 & 0xff) << 32
        | (u64::from(step) & 0xffff) << 40
        | u64::from(greedy) << 56
}

/// The last word of a replayed episode of decisions: its length in steps and whether it
/// reached the goal.
fn pack_episode_end(steps: u32, reached: bool) -> u64 {
    u64::from(steps) & 0xffff | u64::from(reached) << 16
}

impl Trainer {
    /// The situated speaker's decision replay: `epochs` minibatches, each of whole episodes
    /// drawn at random from the stored ones until it holds at least `n_envs` decisions,
    /// their observations rebuilt from the stored worlds and their targets recomputed from
    /// the speaker (or its target network) as it is now. Nothing until the store holds
    /// `n_envs` decisions.
    fn train_speaker_replay(&mut self, lr: f32) {
        let n = self.venv.len();
        let stored: usize = self.speaker_replay.iter().map(|e| e.len() - 1).sum();
        if stored < n {
            return;
        }
        let se = self.cfg.speaker_extra();
        let mut env = self.venv.envs[0].clone();
        let mut view = vec![0.0; SPEAKER_VIEW];
        for _ in 0..self.cfg.epochs {
            let (mut obs, mut acts, mut steps, mut greedy, mut ends) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
            while acts.len() < n {
                let e = &self.speaker_replay[self.rng.below(self.speaker_replay.len())];
                let (last, decisions) = e.split_last().unwrap_or((&0, &[]));
                ends.push((acts.len(), decisions.len(), *last));
                for &w in decisions {
                    set_world(&mut env, w);
                    env.speaker_view(&mut view);
                    obs.extend_from_slice(&view);
                    acts.push(((w >> 32) & 0xff) as usize);
                    steps.push(((w >> 40) & 0xffff) as u32);
                    greedy.push((w >> 56) & 1 == 1);
                }
            }
            let m = acts.len();
            let ones = vec![1.0; m * se];
            let q = match &mut self.speaker_target {
                Some(tn) => tn.q_values(&obs, &ones, m),
                None => self.speaker.q_values(&obs, &ones, m),
            };
            let sa = self.speaker.n_actions();
            let max_q: Vec<f32> = (0..m)
                .map(|j| {
                    q[j * sa..(j + 1) * sa]
                        .iter()
                        .copied()
                        .fold(f32::MIN, f32::max)
                })
                .collect();
            let mut targets = vec![0.0; m];
            for &(start, len, last) in &ends {
                let r = start..start + len;
                let g = decision_returns(
                    &steps[r.clone()],
                    &max_q[r.clone()],
                    &greedy[r.clone()],
                    (last & 0xffff) as u32,
                    (last >> 16) & 1 == 1,
                    self.cfg.gamma,
                    self.cfg.lambda,
                    self.cfg.watkins,
                );
                targets[r].copy_from_slice(&g);
            }
            self.speaker
                .train_batch(&obs, &ones, m, &acts, &targets, lr);
        }
    }
}

/// Where a rollout's sequences restart from a zero state: step t + 1 of an environment
/// whose episode ended at step t (`dones` over `t_len` steps, the result over `t_len + 1`).
fn sequence_resets(dones: &[bool], t_len: usize, n: usize) -> Vec<bool> {
    let mut r = vec![false; (t_len + 1) * n];
    r[n..].copy_from_slice(&dones[..t_len * n]);
    r
}

impl Trainer {
    /// One pass of the memory listener over a rollout: the environments shuffled into
    /// `minibatches` groups, each group's sequences of the rollout's `rollout` steps
    /// (from `state0`, restarting after each episode's end) one Adam step through time.
    /// `obs` holds the rollout's steps and may hold its bootstrap step after them.
    fn train_listener_sequences(
        &mut self,
        obs: &[f32],
        state0: &[f32],
        dones: &[bool],
        actions: &[usize],
        targets: &[f32],
        lr: f32,
    ) {
        let (n, t_len) = (self.venv.len(), self.cfg.rollout);
        let lw = self.cfg.view_width() + self.cfg.message_width();
        let k = self.listener.state_size();
        let resets = sequence_resets(dones, t_len, n);
        let mut envs: Vec<usize> = (0..n).collect();
        shuffle(&mut envs, &mut self.rng);
        let size = n.div_ceil(self.cfg.minibatches.min(n)).max(1);
        for group in envs.chunks(size) {
            let b = group.len();
            let (mut o, mut s0, mut rs) = (Vec::new(), Vec::new(), Vec::new());
            let (mut a, mut g) = (Vec::new(), Vec::new());
            for &i in group {
                s0.extend_from_slice(&state0[i * k..(i + 1) * k]);
            }
            for t in 0..t_len {
                for &i in group {
                    let row = t * n + i;
                    o.extend_from_slice(&obs[row * lw..(row + 1) * lw]);
                    rs.push(resets[row]);
                    a.push(actions[row]);
                    g.push(targets[row]);
                }
            }
            let seq = Sequences {
                obs: &o,
                steps: t_len,
                batch: b,
                state0: &s0,
                reset: &rs,
            };
            self.listener.train_sequence(seq, &a, &g, lr);
        }
    }
}

fn shuffle(v: &mut [usize], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i + 1);
        v.swap(i, j);
    }
}

#[allow(clippy::too_many_arguments)]
fn train_minibatches(
    net: &mut dyn QNetwork,
    order: &[usize],
    minibatches: usize,
    obs: &[f32],
    obs_w: usize,
    extra: &[f32],
    extra_w: usize,
    actions: &[usize],
    targets: &[f32],
    lr: f32,
) {
    let size = order.len().div_ceil(minibatches);
    let mut o = Vec::with_capacity(size * obs_w);
    let mut e = Vec::with_capacity(size * extra_w);
    let mut a = Vec::with_capacity(size);
    let mut g = Vec::with_capacity(size);
    for chunk in order.chunks(size.max(1)) {
        o.clear();
        e.clear();
        a.clear();
        g.clear();
        for &k in chunk {
            o.extend_from_slice(&obs[k * obs_w..(k + 1) * obs_w]);
            e.extend_from_slice(&extra[k * extra_w..(k + 1) * extra_w]);
            a.push(actions[k]);
            g.push(targets[k]);
        }
        net.train_batch(&o, &e, chunk.len(), &a, &g, lr);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::EnvKind;

    #[test]
    fn metrics_follow_the_thesis_definitions() {
        let ep = |reached, steps, messages| Episode {
            reached,
            steps,
            optimal: 9,
            messages,
            received: vec![(0, 1); messages as usize],
        };
        let eps = [ep(true, 9, 2), ep(true, 18, 0), ep(false, 100, 9)];
        let m = metrics_of(eps.iter());
        assert!((m.mean_return - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.reward_per_step - (1.0 + 0.5) / 3.0).abs() < 1e-12);
        // -ln 2, -ln 1 (none counts as one), -ln 9.
        assert!((m.sparsity - (-(2f64.ln()) - 9f64.ln()) / 3.0).abs() < 1e-12);
        assert!((m.messages_per_episode - 11.0 / 3.0).abs() < 1e-12);
        assert_eq!(m.message_entropy, 0.0); // one symbol only
    }

    #[test]
    fn bad_settings_are_refused_by_name() {
        let base = Config::new(EnvKind::TMaze, Regime::Situated, Visibility::Partial, 1);
        let mut c = base.clone();
        c.lambda = 1.5;
        assert!(c.validate().unwrap_err().contains("lambda"));
        let mut c = base.clone();
        c.epsilon = -0.1;
        assert!(c.validate().unwrap_err().contains("epsilon"));
        let mut c = base.clone();
        c.upfront_tokens = 4;
        assert!(c.validate().unwrap_err().contains("upfront_tokens"));
        let mut c = base.clone();
        c.n_envs = 0;
        assert!(c.validate().unwrap_err().contains("n_envs"));
        assert!(base.validate().is_ok());
    }

    fn situated_pair_trainer(seed: u64) -> Trainer {
        let mut c = Config::new(EnvKind::TMaze, Regime::Situated, Visibility::Partial, seed);
        c.steps = 320;
        c.n_envs = 4;
        c.window = 50;
        Trainer::new(c).unwrap()
    }

    #[test]
    fn situated_messages_arrive_only_after_a_stay() {
        let mut t = situated_pair_trainer(4);
        t.trace = Some(Vec::new());
        t.run(|_| Ok(true)).unwrap();
        let trace = t.trace.take().unwrap();
        let mut last_action: Vec<Option<usize>> = vec![None; 4];
        let (mut asked, mut stays) = (0, 0);
        for s in &trace {
            let prev = if s.step == 1 {
                None
            } else {
                last_action[s.env]
            };
            // Delivered exactly when the previous step of the same episode was a stay.
            assert_eq!(
                s.delivered.is_some(),
                prev == Some(STAY),
                "{s:?} after {prev:?}"
            );
            asked += usize::from(s.delivered.is_some());
            stays += usize::from(s.action == STAY);
            last_action[s.env] = Some(s.action);
        }
        assert!(asked > 0 && stays > 0, "the check saw no solicitation");
        // Cheap talk delivers every step.
        let mut c = Config::new(EnvKind::TMaze, Regime::CheapTalk, Visibility::Partial, 4);
        c.steps = 64;
        c.n_envs = 4;
        let mut t = Trainer::new(c).unwrap();
        t.trace = Some(Vec::new());
        t.run(|_| Ok(true)).unwrap();
        assert!(t.trace.unwrap().iter().all(|s| s.delivered.is_some()));
    }

    #[test]
    fn a_situated_null_answer_reads_as_no_message_unless_it_is_a_word() {
        let c = Config::new(EnvKind::TMaze, Regime::Situated, Visibility::None, 1);
        assert_eq!(c.null_answer, NullAnswer::Silence);
        let env = VecEnv::new(EnvKind::TMaze, 1, 1).envs[0].clone();
        let obs = |cfg: &Config, m: Option<usize>| {
            let mut v = Vec::new();
            listener_input(cfg, &env, m, &mut v);
            v
        };
        // Silence: a delivered null is the all-zero input of a step without a message;
        // every other symbol is its one-hot.
        assert_eq!(obs(&c, Some(0)), vec![0.0; N_SYMBOLS]);
        assert_eq!(obs(&c, Some(0)), obs(&c, None));
        for m in 1..N_SYMBOLS {
            let mut want = vec![0.0; N_SYMBOLS];
            want[m] = 1.0;
            assert_eq!(obs(&c, Some(m)), want);
        }
        // With a view, the view is kept and only the message part is silent.
        let mut p = c.clone();
        p.visibility = Visibility::Partial;
        assert_eq!(obs(&p, Some(0)), obs(&p, None));
        assert_eq!(
            obs(&p, Some(0)).len(),
            crate::env::LISTENER_VIEW + N_SYMBOLS
        );
        // A word: the null symbol's one-hot, told from nothing.
        let mut w = c.clone();
        w.null_answer = NullAnswer::Word;
        assert_eq!(obs(&w, Some(0)), vec![1.0, 0.0, 0.0, 0.0, 0.0]);
        assert_ne!(obs(&w, Some(0)), obs(&w, None));
        // The other regimes deliver a symbol every step: null is a word there, and silence
        // is refused by name.
        let mut ct = Config::new(EnvKind::TMaze, Regime::CheapTalk, Visibility::None, 1);
        assert_eq!(ct.null_answer, NullAnswer::Word);
        assert_eq!(obs(&ct, Some(0)), vec![1.0, 0.0, 0.0, 0.0, 0.0]);
        ct.null_answer = NullAnswer::Silence;
        assert!(ct.validate().unwrap_err().contains("null_answer"));
        // A config stored before the option reads as a word (what it trained with).
        let mut j = serde_json::to_value(&c).unwrap();
        j.as_object_mut().unwrap().remove("null_answer");
        let old: Config = serde_json::from_value(j).unwrap();
        assert_eq!(old.null_answer, NullAnswer::Word);
        // A trained pair: the listener acts on a null answer as on no message at all.
        let mut t = situated_pair_trainer(5);
        t.run(|_| Ok(true)).unwrap();
        for e in &t.venv.envs.clone() {
            assert_eq!(t.greedy_action(e, Some(0)), t.greedy_action(e, None));
        }
    }

    #[test]
    fn greedy_evaluation_counts_whole_episodes_and_leaves_training_state_alone() {
        let mut t = situated_pair_trainer(6);
        let before = t.checkpoint();
        let ev = t.evaluate_greedy(3, 99);
        assert_eq!(ev.episodes, 3);
        assert!((0.0..=1.0).contains(&ev.success));
        assert!(ev.mean_steps >= 9.0 && ev.mean_steps <= f64::from(crate::env::TIMEOUT));
        // Every step the listener takes one action and the speaker chooses one symbol.
        let a: u64 = ev.actions.iter().sum();
        let s: u64 = ev.symbols.iter().sum();
        assert_eq!(a, s);
        assert!(a as f64 >= 3.0 * ev.mean_steps);
        assert_eq!(t.checkpoint(), before);
    }

    #[test]
    fn greedy_evaluation_plays_the_oracles_not_the_untrained_networks() {
        // An oracle speaker (1 + a shortest-path action) and an obeying listener solve the
        // T-maze in the optimum of 9 steps; the untrained networks in their place do not.
        let mut c = Config::new(EnvKind::TMaze, Regime::CheapTalk, Visibility::Partial, 3);
        c.n_envs = 4;
        c.oracle_speaker = true;
        c.oracle_listener = true;
        let ev = Trainer::new(c).unwrap().evaluate_greedy(8, 5);
        assert_eq!(ev.success, 1.0, "{ev:?}");
        assert_eq!(ev.mean_steps, 9.0, "{ev:?}");
        assert_eq!(ev.symbols[0], 0, "the oracle never sends null: {ev:?}");
    }

    #[test]
    fn runs_are_reproducible_by_seed() {
        let a = situated_pair_trainer(7).run(|_| Ok(true)).unwrap();
        let b = situated_pair_trainer(7).run(|_| Ok(true)).unwrap();
        assert_eq!(a.metrics, b.metrics);
        assert_eq!(a.curve, b.curve);
    }

    #[test]
    fn target_networks_change_the_targets_and_survive_a_resume() {
        let with_target = |seed| {
            let mut c = situated_pair_trainer(seed).cfg.clone();
            c.target_every = 64;
            Trainer::new(c).unwrap()
        };
        let mut t = with_target(9);
        let full = t.run(|_| Ok(true)).unwrap();
        // The bootstrap values come from the copy, so the networks learn differently.
        let mut p = situated_pair_trainer(9);
        p.run(|_| Ok(true)).unwrap();
        assert_ne!(p.checkpoint().listener, t.checkpoint().listener);
        // The copy is in the checkpoint: stopped after the 3rd update (between two
        // refreshes) and resumed, the run ends as the uninterrupted one.
        let (again, t, rest) = stop_and_resume(|| with_target(9), 3);
        assert_same_run(&again, &full);
        assert!(!t.checkpoint().listener_target.is_empty());
        assert_ne!(t.checkpoint().listener_target, t.checkpoint().listener);
        assert_same_run(&rest, &full);
    }

    #[test]
    fn replayed_rollouts_rebuild_what_was_seen_while_acting() {
        for regime in [
            Regime::CheapTalk,
            Regime::FixedPenalty,
            Regime::Situated,
            Regime::Upfront,
        ] {
            let mut c = Config::new(EnvKind::TMaze, regime, Visibility::Partial, 5);
            c.n_envs = 4;
            c.steps = 4 * 8 * 30;
            c.replay = 50;
            c.upfront_tokens = 2;
            let mut t = Trainer::new(c).unwrap();
            let mut checked = 0;
            t.run(|tr| {
                let fresh = tr.last_rollout.as_ref().unwrap();
                let k = tr.replay.len() - 1;
                let r = tr.unpack_rollout(k, tr.penalty());
                let rows = tr.cfg.rollout * tr.cfg.n_envs;
                let lw = tr.cfg.view_width() + tr.cfg.message_width();
                // The bootstrap step's listener input too (its message was drawn then).
                assert_eq!(r.l_obs, fresh.l_obs, "{regime:?}");
                assert_eq!(r.l_obs.len(), (rows + tr.cfg.n_envs) * lw);
                assert_eq!(r.l_act, fresh.l_act);
                assert_eq!(r.l_rew, fresh.l_rew);
                assert_eq!(r.dones, fresh.dones);
                assert_eq!(r.l_greedy, fresh.l_greedy);
                if regime == Regime::CheapTalk || regime == Regime::FixedPenalty {
                    assert_eq!(r.s_obs[..rows * SPEAKER_VIEW], fresh.s_obs[..]);
                    assert_eq!(r.s_act, fresh.s_act);
                    assert_eq!(r.s_rew, fresh.s_rew);
                    assert_eq!(r.s_greedy, fresh.s_greedy);
                }
                checked += 1;
                Ok(true)
            })
            .unwrap();
            assert_eq!(checked, 30);
            assert_eq!(t.replay.len(), 30);
        }
    }

    #[test]
    fn a_run_with_replay_resumes_exactly() {
        let cfg = || {
            let mut c = situated_pair_trainer(11).cfg.clone();
            c.regime = Regime::CheapTalk;
            c.null_answer = NullAnswer::Word;
            c.replay = 5;
            c
        };
        let (full, t, rest) = stop_and_resume(|| Trainer::new(cfg()).unwrap(), 7);
        assert_eq!(t.checkpoint().replay.len(), 5);
        assert_same_run(&rest, &full);
        // Replay changes the learning (more than the same run without it).
        let mut c = cfg();
        c.replay = 0;
        let mut plain = Trainer::new(c).unwrap();
        plain.run(|_| Ok(true)).unwrap();
        let mut with = Trainer::new(cfg()).unwrap();
        with.run(|_| Ok(true)).unwrap();
        assert_ne!(plain.checkpoint().listener, with.checkpoint().listener);
    }

    #[test]
    fn situated_decision_targets_match_a_hand_computed_episode() {
        // Decisions at steps 2 and 5 (0-based), the goal reached at the end of step 9:
        // the last decision earns 0.9^(9 - 1 - 5), the first bootstraps on the second's
        // max Q (0.5) and its return across the 3 steps between them.
        let g = decision_returns(
            &[2, 5],
            &[0.3, 0.5],
            &[true, true],
            9,
            true,
            0.9,
            0.9,
            false,
        );
        let last = 0.9f32.powi(3);
        assert!((g[1] - last).abs() < 1e-6, "{g:?}");
        let first = 0.9f32.powi(3) * (0.1 * 0.5 + 0.9 * last);
        assert!((g[0] - first).abs() < 1e-6, "{g:?}");
        // A timeout: no reward, the last decision's target is 0.
        let g = decision_returns(
            &[2, 5],
            &[0.3, 0.5],
            &[true, true],
            100,
            false,
            0.9,
            0.9,
            false,
        );
        assert_eq!(g[1], 0.0);
        // Watkins: an exploratory second symbol cuts the trace, the first bootstraps fully.
        let g = decision_returns(
            &[2, 5],
            &[0.3, 0.5],
            &[true, false],
            9,
            true,
            0.9,
            0.9,
            true,
        );
        assert!((g[0] - 0.9f32.powi(3) * 0.5).abs() < 1e-6, "{g:?}");
    }

    fn speaker_replay_cfg(seed: u64) -> Config {
        let mut c = situated_pair_trainer(seed).cfg.clone();
        c.steps = 4 * 8 * 200;
        c.speaker_replay = 40;
        c
    }

    #[test]
    fn replayed_decisions_rebuild_what_the_speaker_saw() {
        let mut t = Trainer::new(speaker_replay_cfg(3)).unwrap();
        let mut checked = 0;
        t.run(|tr| {
            let mut env = tr.venv.envs[0].clone();
            let mut view = vec![0.0; SPEAKER_VIEW];
            for slot in &tr.slots {
                for a in &slot.asks {
                    set_world(&mut env, a.state);
                    env.speaker_view(&mut view);
                    assert_eq!(view, a.obs);
                    let w = pack_decision(a.state, a.symbol, a.step, a.greedy);
                    assert_eq!(((w >> 32) & 0xff) as usize, a.symbol);
                    assert_eq!(((w >> 40) & 0xffff) as u32, a.step);
                    assert_eq!((w >> 56) & 1 == 1, a.greedy);
                    checked += 1;
                }
            }
            Ok(true)
        })
        .unwrap();
        assert!(checked > 0);
        // Whole episodes are kept, each ending with its end word, at most 40 of them.
        assert_eq!(t.speaker_replay.len(), 40);
        for e in &t.speaker_replay {
            let (last, decisions) = e.split_last().unwrap();
            assert!(!decisions.is_empty());
            let steps = (last & 0xffff) as u32;
            assert!((1..=100).contains(&steps));
            for w in decisions {
                assert!((((w >> 40) & 0xffff) as u32) < steps);
            }
        }
    }

    #[test]
    fn a_run_with_speaker_replay_resumes_exactly() {
        let (full, t, rest) = stop_and_resume(|| Trainer::new(speaker_replay_cfg(9)).unwrap(), 20);
        assert!(!t.checkpoint().speaker_replay.is_empty());
        assert_same_run(&rest, &full);
        // The decision replay changes the speaker's learning.
        let mut c = speaker_replay_cfg(9);
        c.speaker_replay = 0;
        let mut plain = Trainer::new(c).unwrap();
        plain.run(|_| Ok(true)).unwrap();
        let mut with = Trainer::new(speaker_replay_cfg(9)).unwrap();
        with.run(|_| Ok(true)).unwrap();
        assert_ne!(plain.checkpoint().speaker, with.checkpoint().speaker);
    }

    #[test]
    fn a_resumed_run_matches_an_uninterrupted_one() {
        // Stop after the 3rd update, save, rebuild from the file, finish.
        let (full, t, rest) = stop_and_resume(|| situated_pair_trainer(8), 3);
        assert_eq!(t.steps_done, 3 * 8 * 4);
        assert_same_run(&rest, &full);
    }

    /// Runs `make()`'s trainer to its end, and another of `make()` stopped after `after`
    /// updates, checkpointed to a file and resumed from it to the end: returns the
    /// uninterrupted result, the stopped trainer and the resumed run's result.
    fn stop_and_resume(
        make: impl Fn() -> Trainer,
        after: usize,
    ) -> (RunResult, Trainer, RunResult) {
        let full = make().run(|_| Ok(true)).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ck.json");
        let mut t = make();
        let mut updates = 0;
        t.run(|tr| {
            updates += 1;
            if updates == after {
                tr.save_checkpoint(&path)?;
                return Ok(false);
            }
            Ok(true)
        })
        .unwrap();
        let mut resumed = Trainer::load_checkpoint(&path).unwrap();
        assert_eq!(resumed.steps_done, t.steps_done);
        let rest = resumed.run(|_| Ok(true)).unwrap();
        (full, t, rest)
    }

    /// The same metrics, learning curve and protocol (the wall time aside).
    fn assert_same_run(a: &RunResult, b: &RunResult) {
        assert_eq!(a.metrics, b.metrics);
        assert_eq!(a.curve, b.curve);
        assert_eq!(a.protocol, b.protocol);
    }

    fn memory_cfg(seed: u64, replay: usize) -> Config {
        let mut c = situated_pair_trainer(seed).cfg.clone();
        c.env = EnvKind::DeadEnds;
        c.memory = true;
        c.replay = replay;
        c.steps = 640;
        c
    }

    /// The memory listener: its state is carried within an episode and zeroed at the next
    /// one's start, replay keeps the state each rollout started from, and a run stopped and
    /// resumed (state and stored states in the checkpoint) ends as the uninterrupted one,
    /// with and without replay; the memory changes the learning.
    #[test]
    fn a_run_with_memory_carries_its_state_and_resumes_exactly() {
        for replay in [0, 5] {
            let (full, t, rest) =
                stop_and_resume(|| Trainer::new(memory_cfg(4, replay)).unwrap(), 6);
            assert_same_run(&rest, &full);
            let k = t.listener.state_size();
            assert_eq!(k, 2 * t.cfg.hidden);
            assert_eq!(t.l_state.len(), t.cfg.n_envs * k);
            assert_eq!(t.replay_state.len(), t.replay.len());
            for (i, e) in t.venv.envs.iter().enumerate() {
                let s = &t.l_state[i * k..(i + 1) * k];
                // An environment at its episode's start has a zero state, one mid-episode
                // (it has seen a step) a state that is not.
                assert_eq!(s.iter().all(|&x| x == 0.0), e.steps == 0, "env {i}");
            }
        }
        let mut plain = memory_cfg(4, 5);
        plain.memory = false;
        let mut a = Trainer::new(plain).unwrap();
        a.run(|_| Ok(true)).unwrap();
        assert!(a.l_state.is_empty() && a.replay_state.is_empty());
        let mut b = Trainer::new(memory_cfg(4, 5)).unwrap();
        b.run(|_| Ok(true)).unwrap();
        // The carried state enters the Q values: the same input from a mid-episode state
        // and from a zero state (an episode's first step) gives other values.
        let k = b.listener.state_size();
        let i = (0..b.venv.len())
            .find(|&i| b.venv.envs[i].steps > 0)
            .unwrap();
        let mut obs = Vec::new();
        b.listener_obs(i, Some(1), &mut obs);
        let mut state = b.l_state[i * k..(i + 1) * k].to_vec();
        let carried = b.listener.q_step(&obs, &[], 1, &mut state);
        assert_ne!(carried, b.listener.q_values(&obs, &[], 1));
        // Greedy play of the memory pair runs whole episodes.
        let ev = b.evaluate_greedy(10, 3);
        assert_eq!(ev.episodes, 10);
    }
}
