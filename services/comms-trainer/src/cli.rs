//! `dyad comms ...`: local training runs on the same library code as the service.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::json;

use crate::env::{EnvKind, SIZE};
use crate::train::{Config, Curriculum, NullAnswer, Regime, RunResult, Trainer, Visibility};

#[derive(Debug, clap::Subcommand)]
// Parsed once per process; boxing the train arguments would only change the callers.
#[allow(clippy::large_enum_variant)]
pub enum Command {
    /// Train one speaker-listener pair locally; prints the final metrics as one JSON line.
    Train(TrainArgs),
    /// Continue a run from the checkpoint.json in its output directory.
    Resume(ResumeArgs),
    /// Play one episode in the listener's or the speaker's seat against a trained run's
    /// other agent, in the terminal: the grid is drawn after every step; type an arrow key
    /// (or w/s/d/a, or 0-4) and Enter; "." or "x" stays; q quits.
    Play(PlayArgs),
    /// A trainer worker: claims runs from the jobs service's store (SQLite, or PostgreSQL
    /// shared by several machines) and trains them, until SIGINT or SIGTERM.
    Worker(crate::worker::WorkerArgs),
    /// The sip-and-puff symbol learner's study (thesis 4.8): per simulated user, a 1D CNN
    /// and the DTW baseline on held-out trials and streaming detection; one JSON line.
    SipStudy(crate::sip::cli::SipStudyArgs),
}

/// Arguments of `dyad comms play`.
#[derive(Debug, Clone, clap::Args)]
pub struct PlayArgs {
    /// The trained run's --output directory (its checkpoint.json).
    #[arg(long, value_name = "DIR")]
    pub output: PathBuf,
    /// listener or speaker.
    #[arg(long, default_value = "listener")]
    pub seat: String,
    /// Seeds the goal.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Arguments of `dyad comms resume`.
#[derive(Debug, Clone, clap::Args)]
pub struct ResumeArgs {
    /// The run's --output directory.
    #[arg(long, value_name = "DIR")]
    pub output: PathBuf,
    /// Steps between checkpoints (default: as the run was started).
    #[arg(long, value_name = "N")]
    pub checkpoint_every: Option<u64>,
}

/// Which of the thesis's two curriculum mappings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CurriculumPreset {
    /// {0: 0, 1: 0.01, 2: 0.02, ...} to 0.1.
    Gradual,
    /// {0: 0, 1: 0.01, 2: 0.05, 3: 0.1, 4: 0.2, 5: 0.3}.
    Steep,
}

/// The listener's memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MemoryKind {
    None,
    Lstm,
}

/// Arguments of `dyad comms train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    #[arg(long, value_enum)]
    pub env: EnvKind,
    #[arg(long, value_enum)]
    pub regime: Regime,
    /// Per non-null message penalty of the fixed-penalty regime.
    #[arg(long, value_name = "X")]
    pub penalty: Option<f32>,
    /// What the listener sees: nothing, or the 3 pixels ahead.
    #[arg(long, value_enum)]
    pub visibility: Visibility,
    /// The listener with memory: `--memory` or `--memory lstm` (an LSTM between its
    /// encoder and its head, its state carried over an episode's steps), `--memory none`
    /// (the default: feed-forward).
    #[arg(long, value_enum, num_args = 0..=1, default_missing_value = "lstm", value_name = "KIND")]
    pub memory: Option<MemoryKind>,
    #[arg(long)]
    pub seed: u64,
    /// Environment steps in total (default: enough to converge on the T-maze).
    #[arg(long, value_name = "N")]
    pub steps: Option<u64>,
    /// Directory for config.json, metrics.json, curve.csv and protocol.csv.
    #[arg(long, value_name = "DIR")]
    pub output: Option<PathBuf>,
    /// Adam learning rate of both agents.
    #[arg(long)]
    pub lr: Option<f32>,
    /// Adam learning rate of the speaker alone (overrides --lr for it).
    #[arg(long)]
    pub speaker_lr: Option<f32>,
    /// Size of the representation s (8 or 16 in the thesis).
    #[arg(long)]
    pub features: Option<usize>,
    /// Environments stepped together.
    #[arg(long)]
    pub envs: Option<usize>,
    /// Tokens of the upfront message (1-3).
    #[arg(long)]
    pub upfront_tokens: Option<usize>,
    /// Penalty mapping of the curriculum.
    #[arg(long, value_enum, default_value_t = CurriculumPreset::Gradual)]
    pub curriculum: CurriculumPreset,
    /// Success rate that advances a curriculum stage (0.92, 0.95 or 0.97 in the thesis).
    #[arg(long)]
    pub threshold: Option<f32>,
    /// Final exploration rate (0.01 in the thesis).
    #[arg(long)]
    pub epsilon: Option<f32>,
    /// Exploration rate at the start, decaying linearly to --epsilon.
    #[arg(long)]
    pub epsilon_start: Option<f32>,
    /// Discount factor (0.99 in the thesis).
    #[arg(long)]
    pub gamma: Option<f32>,
    /// Replace the listener by one that obeys messages (a sanity check of the speaker alone).
    #[arg(long)]
    pub oracle_listener: bool,
    /// The speaker's exploration rate at the start (default: --epsilon-start).
    #[arg(long)]
    pub speaker_epsilon_start: Option<f32>,
    /// Steps over which exploration decays to --epsilon.
    #[arg(long, value_name = "N")]
    pub epsilon_decay: Option<u64>,
    /// Steps collected per environment between updates.
    #[arg(long, value_name = "N")]
    pub rollout: Option<usize>,
    /// Replace the speaker by an oracle (a sanity check of the listener alone).
    #[arg(long)]
    pub oracle_speaker: bool,
    /// Diagnostic: the speaker as a lookup table instead of a network.
    #[arg(long)]
    pub speaker_table: bool,
    /// Diagnostic: the listener as a lookup table instead of a network.
    #[arg(long)]
    pub listener_table: bool,
    /// Step size of the lookup tables.
    #[arg(long)]
    pub table_lr: Option<f32>,
    /// After training, play N episodes greedily (no exploration) and add what happened
    /// to the JSON line as "greedy".
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub greedy_eval: usize,
    /// Experience replay: keep the last N rollouts and train each pass on one of them,
    /// its lambda-returns recomputed from the current networks (0: off).
    #[arg(long, value_name = "N")]
    pub replay: Option<usize>,
    /// The situated speaker's decision replay: keep the decisions of the last N episodes
    /// and train on minibatches of them, their targets recomputed (0: off).
    #[arg(long, value_name = "N")]
    pub speaker_replay: Option<usize>,
    /// Situated: what a delivered null symbol is to the listener: silence (the same input
    /// as no message; the situated default) or word (a symbol of its own).
    #[arg(long, value_enum, value_name = "KIND")]
    pub null_answer: Option<NullAnswer>,
    /// Training passes per rollout (each on a replayed rollout with --replay).
    #[arg(long, value_name = "N")]
    pub epochs: Option<usize>,
    /// Minibatches per pass.
    #[arg(long, value_name = "N")]
    pub minibatches: Option<usize>,
    /// Target networks for the bootstrap values, refreshed every N steps (0: none).
    #[arg(long, value_name = "N")]
    pub target_every: Option<u64>,
    /// Width of the fully connected head's hidden layer.
    #[arg(long, value_name = "N")]
    pub hidden: Option<usize>,
    /// Slope below 0 of both agents' ReLUs (leaky ReLU; 0: plain).
    #[arg(long, value_name = "X")]
    pub leak: Option<f32>,
    /// With --output, write DIR/checkpoint.json every N steps (0: never).
    #[arg(long, value_name = "N", default_value_t = 50_000)]
    pub checkpoint_every: u64,
}

impl TrainArgs {
    pub fn config(&self) -> Config {
        let mut c = Config::new(self.env, self.regime, self.visibility, self.seed);
        c.memory = self.memory == Some(MemoryKind::Lstm);
        if let Some(s) = self.steps {
            c.steps = s;
        }
        if let Some(p) = self.penalty {
            c.penalty = p;
        }
        if let Some(lr) = self.lr {
            c.lr_speaker = lr;
            c.lr_listener = lr;
        }
        if let Some(lr) = self.speaker_lr {
            c.lr_speaker = lr;
        }
        if let Some(f) = self.features {
            c.features = f;
        }
        if let Some(n) = self.envs {
            c.n_envs = n;
        }
        if let Some(k) = self.upfront_tokens {
            c.upfront_tokens = k;
        }
        c.curriculum.penalties = match self.curriculum {
            CurriculumPreset::Gradual => Curriculum::gradual(),
            CurriculumPreset::Steep => Curriculum::steep(),
        };
        if let Some(e) = self.epsilon {
            c.epsilon = e;
        }
        if let Some(e) = self.epsilon_start {
            c.epsilon_start = e;
        }
        if let Some(n) = self.epsilon_decay {
            c.epsilon_decay_steps = n;
        }
        if let Some(n) = self.rollout {
            c.rollout = n;
        }
        if let Some(g) = self.gamma {
            c.gamma = g;
        }
        c.oracle_speaker = self.oracle_speaker;
        c.oracle_listener = self.oracle_listener;
        c.speaker_epsilon_start = self.speaker_epsilon_start;
        c.speaker_table = self.speaker_table;
        c.listener_table = self.listener_table;
        if let Some(a) = self.table_lr {
            c.table_lr = a;
        }
        if let Some(t) = self.threshold {
            c.curriculum.threshold = t;
        }
        if let Some(r) = self.replay {
            c.replay = r;
        }
        if let Some(r) = self.speaker_replay {
            c.speaker_replay = r;
        }
        if let Some(n) = self.null_answer {
            c.null_answer = n;
        }
        if let Some(e) = self.epochs {
            c.epochs = e;
        }
        if let Some(m) = self.minibatches {
            c.minibatches = m;
        }
        if let Some(t) = self.target_every {
            c.target_every = t;
        }
        if let Some(h) = self.hidden {
            c.hidden = h;
        }
        if let Some(l) = self.leak {
            c.speaker_leak = l;
            c.listener_leak = l;
        }
        c
    }
}

/// Runs a command; `train` prints its final metrics as one JSON line on stdout.
pub fn run(cmd: &Command) -> anyhow::Result<()> {
    match cmd {
        Command::Train(args) => {
            let summary = train(args)?;
            writeln!(std::io::stdout().lock(), "{summary}")?;
            Ok(())
        }
        Command::Resume(args) => {
            let summary = resume(args)?;
            writeln!(std::io::stdout().lock(), "{summary}")?;
            Ok(())
        }
        Command::Play(args) => {
            let stdin = std::io::stdin();
            let summary = play(args, &mut stdin.lock(), &mut std::io::stdout().lock())?;
            writeln!(std::io::stdout().lock(), "{summary}")?;
            Ok(())
        }
        Command::Worker(args) => crate::worker::main(args),
        Command::SipStudy(args) => crate::sip::cli::main(args),
    }
}

/// A typed line as a listener action (relative to the heading) or a speaker symbol: arrow
/// keys (their escape sequences), w/s/d/a, "." or "x" for stay, or the number itself.
pub fn parse_choice(line: &str) -> Option<usize> {
    let t = line.trim();
    match t {
        "\x1b[A" | "w" | "up" => Some(0),
        "\x1b[B" | "s" | "down" => Some(1),
        "\x1b[C" | "d" | "right" => Some(2),
        "\x1b[D" | "a" | "left" => Some(3),
        "." | "x" | "stay" => Some(4),
        _ => t.parse().ok(),
    }
}

/// Plays one episode as `dyad comms play` does, reading choices from `input` and drawing
/// to `out`; returns a JSON summary (steps, reached).
pub fn play(
    args: &PlayArgs,
    input: &mut impl std::io::BufRead,
    out: &mut impl Write,
) -> anyhow::Result<serde_json::Value> {
    use crate::play::{Play, Seat};
    let seat = Seat::from_name(&args.seat)
        .ok_or_else(|| anyhow::anyhow!("seat = {:?}: must be listener or speaker", args.seat))?;
    let path = args.output.join("checkpoint.json");
    anyhow::ensure!(
        path.exists(),
        "no trained run to play against: {} does not exist",
        path.display()
    );
    let trainer =
        Trainer::load_checkpoint(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut p = Play::new(trainer, seat, args.seed);
    let mut o = p.observe();
    let prompt = match seat {
        Seat::Listener => "your move (arrow/w s d a, . to stay, q quits)",
        Seat::Speaker => "your symbol (0 null, 1-4; q quits)",
    };
    loop {
        writeln!(out, "\nstep {}", o.step)?;
        write!(out, "{}", o.board)?;
        match (seat, o.message) {
            (Seat::Listener, Some(m)) => writeln!(out, "the speaker says: {m}")?,
            (Seat::Listener, None) => writeln!(out, "no message (stay to ask)")?,
            (Seat::Speaker, _) => {
                if let Some(a) = o.listener_action {
                    writeln!(out, "the listener's last action: {a}")?;
                }
            }
        }
        if o.done {
            writeln!(
                out,
                "{}",
                if o.reached { "goal reached" } else { "timeout" }
            )?;
            break;
        }
        writeln!(out, "{prompt}")?;
        out.flush()?;
        let mut line = String::new();
        if input.read_line(&mut line)? == 0 || line.trim() == "q" {
            break;
        }
        let Some(c) = parse_choice(&line) else {
            writeln!(out, "not understood: {:?}", line.trim())?;
            continue;
        };
        match p.act(c) {
            Ok(next) => o = next,
            Err(e) => writeln!(out, "refused: {e}")?,
        }
    }
    Ok(json!({ "steps": o.step, "reached": o.reached, "done": o.done }))
}

/// Trains as `dyad comms train` does and returns the JSON summary it prints.
pub fn train(args: &TrainArgs) -> anyhow::Result<serde_json::Value> {
    let cfg = args.config();
    let trainer = Trainer::new(cfg).map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(dir) = &args.output {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(
            dir.join("checkpoint_every"),
            args.checkpoint_every.to_string(),
        )?;
    }
    drive(
        trainer,
        args.output.as_deref(),
        args.checkpoint_every,
        args.greedy_eval,
    )
}

/// Continues a run from `DIR/checkpoint.json`, as `dyad comms resume` does.
pub fn resume(args: &ResumeArgs) -> anyhow::Result<serde_json::Value> {
    let path = args.output.join("checkpoint.json");
    anyhow::ensure!(
        path.exists(),
        "no run to resume: {} does not exist",
        path.display()
    );
    let trainer =
        Trainer::load_checkpoint(&path).with_context(|| format!("reading {}", path.display()))?;
    let every = match args.checkpoint_every {
        Some(n) => n,
        None => std::fs::read_to_string(args.output.join("checkpoint_every"))
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(50_000),
    };
    drive(trainer, Some(&args.output), every, 0)
}

fn drive(
    mut trainer: Trainer,
    output: Option<&Path>,
    checkpoint_every: u64,
    greedy_eval: usize,
) -> anyhow::Result<serde_json::Value> {
    let bar = std::io::stderr().is_terminal();
    let mut last_pct = u64::MAX;
    let mut next_ck = match checkpoint_every {
        0 => u64::MAX,
        n => (trainer.steps_done / n + 1) * n,
    };
    let result = trainer.run(|t| {
        let (done, total) = (t.steps_done, t.cfg.steps);
        if let Some(dir) = output
            && done >= next_ck
            && done < total
        {
            t.save_checkpoint(&dir.join("checkpoint.json"))?;
            next_ck = (done / checkpoint_every + 1) * checkpoint_every;
        }
        let pct = done * 100 / total.max(1);
        if bar && pct != last_pct {
            last_pct = pct;
            let filled = (pct / 4).min(25) as usize;
            eprint!(
                "\r[{}{}] {pct:3}% {done}/{total} steps, return {:.2}",
                "#".repeat(filled),
                " ".repeat(25 - filled),
                t.metrics().mean_return
            );
        }
        Ok(true)
    })?;
    if bar {
        eprintln!();
    }
    if let Some(dir) = output {
        write_outputs(dir, &trainer.cfg, &result)?;
        trainer.save_checkpoint(&dir.join("checkpoint.json"))?;
    }
    let m = &result.metrics;
    let greedy =
        (greedy_eval > 0).then(|| trainer.evaluate_greedy(greedy_eval, trainer.cfg.seed ^ 0x5EED));
    let mut summary = json!({
        "mean_return": m.mean_return,
        "reward_per_step": m.reward_per_step,
        "sparsity": m.sparsity,
        "messages_per_episode": m.messages_per_episode,
        "message_entropy": m.message_entropy,
        "steps": result.steps,
        "seconds": result.seconds,
    });
    if let Some(g) = greedy {
        summary["greedy"] = serde_json::to_value(g)?;
    }
    Ok(summary)
}

fn write_outputs(dir: &Path, cfg: &Config, r: &RunResult) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let write = |name: &str, text: String| -> anyhow::Result<()> {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    };
    write("config.json", serde_json::to_string_pretty(cfg)?)?;
    write(
        "metrics.json",
        serde_json::to_string_pretty(&json!({
            "metrics": r.metrics, "steps": r.steps, "seconds": r.seconds, "stage": r.stage,
        }))?,
    )?;
    let mut curve = String::from(
        "steps,stage,penalty,mean_return,reward_per_step,sparsity,messages_per_episode,message_entropy,episodes\n",
    );
    for p in &r.curve {
        let m = &p.metrics;
        curve += &format!(
            "{},{},{},{},{},{},{},{},{}\n",
            p.steps,
            p.stage,
            p.penalty,
            m.mean_return,
            m.reward_per_step,
            m.sparsity,
            m.messages_per_episode,
            m.message_entropy,
            m.episodes
        );
    }
    write("curve.csv", curve)?;
    let mut proto = String::from("row,col,null,m1,m2,m3,m4\n");
    for (cell, counts) in r.protocol.iter().enumerate() {
        if counts.iter().any(|&c| c > 0) {
            proto += &format!(
                "{},{},{},{},{},{},{}\n",
                cell / SIZE,
                cell % SIZE,
                counts[0],
                counts[1],
                counts[2],
                counts[3],
                counts[4]
            );
        }
    }
    write("protocol.csv", proto)?;
    Ok(())
}
