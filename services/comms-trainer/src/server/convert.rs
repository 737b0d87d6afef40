//! Protobuf <-> domain: a RunSpec to a validated trainer Config, rows and results to Runs.

use dyad_kit::Error;
use dyad_proto::comms::v1 as pb;

use crate::env::{EnvKind, SIZE};
use crate::store::RunRow;
use crate::train::{Config, Curriculum, Metrics, NullAnswer, Regime, RunResult, Visibility};

/// Checks a run or sweep id: 1-128 of letters, digits, '-', '_', '.', not starting with '.'
/// (it names a directory).
pub fn check_id(field: &str, id: &str) -> Result<(), Error> {
    let ok = !id.is_empty()
        && id.len() <= 128
        && !id.starts_with('.')
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("{id:?}"),
            "1-128 characters of letters, digits, '-', '_', '.', not starting with '.'",
        ))
    }
}

/// The trainer's settings for `spec` (defaults where unset), validated.
pub fn config_of(field: &str, spec: &pb::RunSpec) -> Result<Config, Error> {
    let env = EnvKind::from_name(&spec.env).ok_or_else(|| {
        Error::invalid(
            &format!("{field}.env"),
            format!("{:?}", spec.env),
            "must be tmaze, dead-ends or four-rooms",
        )
    })?;
    let regime = Regime::from_name(&spec.regime).ok_or_else(|| {
        Error::invalid(
            &format!("{field}.regime"),
            format!("{:?}", spec.regime),
            "must be cheap-talk, fixed-penalty, curriculum, situated or upfront",
        )
    })?;
    let visibility = match spec.visibility.as_str() {
        "none" => Visibility::None,
        "partial" => Visibility::Partial,
        v => {
            return Err(Error::invalid(
                &format!("{field}.visibility"),
                format!("{v:?}"),
                "must be none or partial",
            ));
        }
    };
    let mut c = Config::new(env, regime, visibility, spec.seed);
    c.memory = match (spec.memory_kind.as_str(), spec.memory) {
        ("", m) => m,
        ("lstm", _) => true,
        ("none", false) => false,
        (v, m) => {
            return Err(Error::invalid(
                &format!("{field}.memory_kind"),
                format!("{v:?}"),
                if m {
                    "must be lstm or empty when memory is set"
                } else {
                    "must be none, lstm or empty"
                },
            ));
        }
    };
    if spec.steps > 0 {
        c.steps = spec.steps;
    }
    if let Some(p) = spec.penalty {
        c.penalty = p;
    }
    if let Some(lr) = spec.lr {
        c.lr_listener = lr;
        c.lr_speaker = lr;
    }
    if let Some(lr) = spec.speaker_lr {
        c.lr_speaker = lr;
    }
    if let Some(f) = spec.features {
        c.features = f as usize;
    }
    if let Some(l) = spec.lambda {
        c.lambda = l;
    }
    if let Some(e) = spec.epsilon {
        c.epsilon = e;
    }
    if let Some(g) = spec.gamma {
        c.gamma = g;
    }
    c.curriculum.penalties = match spec.curriculum.as_str() {
        "" | "gradual" => Curriculum::gradual(),
        "steep" => Curriculum::steep(),
        v => {
            return Err(Error::invalid(
                &format!("{field}.curriculum"),
                format!("{v:?}"),
                "must be gradual or steep",
            ));
        }
    };
    if let Some(t) = spec.threshold {
        c.curriculum.threshold = t;
    }
    if let Some(k) = spec.upfront_tokens {
        c.upfront_tokens = k as usize;
    }
    if spec.envs > 0 {
        c.n_envs = spec.envs as usize;
    }
    if let Some(e) = spec.epsilon_start {
        c.epsilon_start = e;
    }
    if let Some(n) = spec.epsilon_decay_steps {
        c.epsilon_decay_steps = n;
    }
    if spec.log_every > 0 {
        c.log_every = spec.log_every;
    }
    c.oracle_speaker = spec.oracle_speaker;
    c.oracle_listener = spec.oracle_listener;
    c.speaker_table = spec.speaker_table;
    c.listener_table = spec.listener_table;
    if let Some(r) = spec.replay {
        c.replay = r as usize;
    }
    if let Some(l) = spec.leak {
        if !(l.is_finite() && (0.0..1.0).contains(&l)) {
            return Err(Error::invalid(
                &format!("{field}.leak"),
                format!("{l}"),
                "must be in [0, 1)",
            ));
        }
        c.speaker_leak = l;
        c.listener_leak = l;
    }
    if let Some(e) = spec.epochs {
        c.epochs = e as usize;
    }
    if let Some(m) = spec.minibatches {
        c.minibatches = m as usize;
    }
    if let Some(t) = spec.target_every {
        c.target_every = t;
    }
    if let Some(h) = spec.hidden {
        c.hidden = h as usize;
    }
    if let Some(r) = spec.speaker_replay {
        c.speaker_replay = r as usize;
    }
    if !spec.null_answer.is_empty() {
        let refuse = |why| {
            Error::invalid(
                &format!("{field}.null_answer"),
                format!("{:?}", spec.null_answer),
                why,
            )
        };
        c.null_answer = NullAnswer::from_name(&spec.null_answer)
            .ok_or_else(|| refuse("must be silence, word or empty"))?;
        if c.null_answer == NullAnswer::Silence && regime != Regime::Situated {
            return Err(refuse("silence is for the situated regime only"));
        }
    }
    c.validate()
        .map_err(|e| Error::InvalidArgument(format!("{field}: {e}")))?;
    Ok(c)
}

/// The spec a config stands for, every field filled in (what the run actually uses).
pub fn spec_of(c: &Config) -> pb::RunSpec {
    pb::RunSpec {
        env: c.env.name().into(),
        regime: c.regime.name().into(),
        visibility: match c.visibility {
            Visibility::None => "none",
            Visibility::Partial => "partial",
        }
        .into(),
        memory: c.memory,
        memory_kind: if c.memory { "lstm" } else { "none" }.into(),
        seed: c.seed,
        steps: c.steps,
        penalty: Some(c.penalty),
        lr: Some(c.lr_listener),
        speaker_lr: Some(c.lr_speaker),
        features: Some(c.features as u32),
        lambda: Some(c.lambda),
        epsilon: Some(c.epsilon),
        gamma: Some(c.gamma),
        curriculum: if c.curriculum.penalties == Curriculum::steep() {
            "steep".into()
        } else {
            "gradual".into()
        },
        threshold: Some(c.curriculum.threshold),
        upfront_tokens: Some(c.upfront_tokens as u32),
        envs: c.n_envs as u32,
        epsilon_start: Some(c.epsilon_start),
        epsilon_decay_steps: Some(c.epsilon_decay_steps),
        oracle_speaker: c.oracle_speaker,
        oracle_listener: c.oracle_listener,
        speaker_table: c.speaker_table,
        listener_table: c.listener_table,
        log_every: c.log_every,
        replay: Some(c.replay as u32),
        leak: Some(c.speaker_leak),
        epochs: Some(c.epochs as u32),
        minibatches: Some(c.minibatches as u32),
        target_every: Some(c.target_every),
        hidden: Some(c.hidden as u32),
        speaker_replay: Some(c.speaker_replay as u32),
        null_answer: c.null_answer.name().into(),
    }
}

pub fn metrics_pb(m: &Metrics) -> pb::Metrics {
    pb::Metrics {
        mean_return: m.mean_return,
        reward_per_step: m.reward_per_step,
        sparsity: m.sparsity,
        messages_per_episode: m.messages_per_episode,
        message_entropy: m.message_entropy,
        episodes: m.episodes as u64,
    }
}

/// The curve and protocol of a result, as stored in a row's `result` column.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct StoredResult {
    pub curve: Vec<crate::train::CurvePoint>,
    pub protocol: Vec<[u64; crate::train::N_SYMBOLS]>,
}

impl StoredResult {
    pub fn of(r: &RunResult) -> StoredResult {
        StoredResult {
            curve: r.curve.clone(),
            protocol: r.protocol.clone(),
        }
    }
}

/// A stored row as a Run; `details` adds the curve and protocol.
pub fn run_pb(row: &RunRow, details: bool) -> Result<pb::Run, Error> {
    let cfg: Config = serde_json::from_str(&row.config).map_err(Error::internal)?;
    let metrics = match &row.metrics {
        Some(m) => Some(metrics_pb(
            &serde_json::from_str::<Metrics>(m).map_err(Error::internal)?,
        )),
        None => None,
    };
    let mut run = pb::Run {
        run_id: row.run_id.clone(),
        state: row.state.clone(),
        spec: Some(spec_of(&cfg)),
        sweep_id: row.sweep_id.clone().unwrap_or_default(),
        steps_done: row.steps_done,
        steps_total: row.steps_total,
        metrics,
        stage: row.stage,
        seconds: row.seconds,
        error: row.error.clone().unwrap_or_default(),
        curve: Vec::new(),
        protocol: Vec::new(),
    };
    if details && let Some(r) = &row.result {
        let r: StoredResult = serde_json::from_str(r).map_err(Error::internal)?;
        run.curve = r
            .curve
            .iter()
            .map(|p| pb::CurvePoint {
                steps: p.steps,
                stage: p.stage as u32,
                penalty: p.penalty,
                metrics: Some(metrics_pb(&p.metrics)),
            })
            .collect();
        run.protocol = r
            .protocol
            .iter()
            .enumerate()
            .filter(|(_, c)| c.iter().any(|&n| n > 0))
            .map(|(cell, c)| pb::ProtocolCell {
                row: (cell / SIZE) as u32,
                col: (cell % SIZE) as u32,
                counts: c.to_vec(),
            })
            .collect();
    }
    Ok(run)
}

/// The request's spec as JSON, kept in the row as it was asked for.
pub fn spec_json(s: &pb::RunSpec) -> String {
    serde_json::json!({
        "env": s.env, "regime": s.regime, "visibility": s.visibility, "memory": s.memory,
        "seed": s.seed, "steps": s.steps, "penalty": s.penalty, "lr": s.lr,
        "speaker_lr": s.speaker_lr, "features": s.features, "lambda": s.lambda,
        "epsilon": s.epsilon, "gamma": s.gamma, "curriculum": s.curriculum,
        "threshold": s.threshold, "upfront_tokens": s.upfront_tokens, "envs": s.envs,
        "epsilon_start": s.epsilon_start, "epsilon_decay_steps": s.epsilon_decay_steps,
        "oracle_speaker": s.oracle_speaker, "oracle_listener": s.oracle_listener,
        "speaker_table": s.speaker_table, "listener_table": s.listener_table,
        "log_every": s.log_every, "replay": s.replay, "leak": s.leak, "epochs": s.epochs,
        "minibatches": s.minibatches, "target_every": s.target_every, "hidden": s.hidden,
        "speaker_replay": s.speaker_replay, "memory_kind": s.memory_kind,
        "null_answer": s.null_answer,
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> pb::RunSpec {
        pb::RunSpec {
            env: "tmaze".into(),
            regime: "situated".into(),
            visibility: "partial".into(),
            seed: 1,
            ..Default::default()
        }
    }

    #[test]
    fn bad_specs_are_refused_by_field() {
        assert!(config_of("spec", &spec()).is_ok());
        type Edit = fn(&mut pb::RunSpec);
        let cases: [(Edit, &str); 17] = [
            (
                |s| s.null_answer = "quiet".into(),
                "spec.null_answer = \"quiet\"",
            ),
            (
                |s| {
                    s.regime = "cheap-talk".into();
                    s.null_answer = "silence".into();
                },
                "spec.null_answer = \"silence\"",
            ),
            (
                |s| s.memory_kind = "gru".into(),
                "spec.memory_kind = \"gru\"",
            ),
            (
                |s| {
                    s.memory = true;
                    s.memory_kind = "none".into();
                },
                "spec.memory_kind = \"none\"",
            ),
            (
                |s| {
                    s.memory_kind = "lstm".into();
                    s.target_every = Some(1000);
                },
                "memory (the LSTM listener) does not combine with target_every",
            ),
            (|s| s.env = "maze".into(), "spec.env = \"maze\""),
            (|s| s.regime = "chatty".into(), "spec.regime = \"chatty\""),
            (|s| s.visibility = "full".into(), "spec.visibility"),
            (
                |s| s.lambda = Some(1.5),
                "lambda must be in [0, 1], got 1.5",
            ),
            (|s| s.epsilon = Some(-0.1), "epsilon must be in [0, 1]"),
            (|s| s.gamma = Some(f32::NAN), "gamma"),
            (|s| s.curriculum = "fast".into(), "spec.curriculum"),
            (|s| s.upfront_tokens = Some(4), "upfront_tokens"),
            (
                |s| s.lambda = Some(-0.5),
                "lambda must be in [0, 1], got -0.5",
            ),
            (
                |s| s.epsilon = Some(2.0),
                "epsilon must be in [0, 1], got 2",
            ),
            (|s| s.envs = 5000, "n_envs must be in 1..=4096, got 5000"),
            (
                |s| s.speaker_replay = Some(2_000_000),
                "speaker_replay must be in 1..=1000000, got 2000000",
            ),
        ];
        for (edit, want) in cases {
            let mut s = spec();
            edit(&mut s);
            let e = config_of("spec", &s).unwrap_err();
            assert_eq!(e.code(), tonic::Code::InvalidArgument);
            assert!(e.to_string().contains(want), "{e} lacks {want}");
        }
        // Memory by either field, and the stored spec keeps it.
        for edit in [(|s: &mut pb::RunSpec| s.memory = true) as Edit, |s| {
            s.memory_kind = "lstm".into()
        }] {
            let mut s = spec();
            edit(&mut s);
            let c = config_of("spec", &s).unwrap();
            assert!(c.memory);
            assert_eq!(spec_of(&c).memory_kind, "lstm");
            let json: serde_json::Value = serde_json::from_str(&spec_json(&s)).unwrap();
            assert!(
                json["memory"] == true || json["memory_kind"] == "lstm",
                "{json}"
            );
        }
        assert!(!config_of("spec", &spec()).unwrap().memory);
        assert!(check_id("run_id", "a-b_c.1").is_ok());
        for bad in ["", ".hidden", "a/b", &"x".repeat(129)] {
            assert!(check_id("run_id", bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_spec_round_trips_through_its_config() {
        let mut s = spec();
        s.lr = Some(3e-4);
        s.steps = 5000;
        s.speaker_replay = Some(300);
        let c = config_of("spec", &s).unwrap();
        assert_eq!(c.speaker_replay, 300);
        let full = spec_of(&c);
        assert_eq!(full.lr, Some(3e-4));
        assert_eq!(full.steps, 5000);
        assert_eq!(full.speaker_replay, Some(300));
        assert_eq!(config_of("spec", &full).unwrap(), c);
        // The request as asked for keeps every field it set.
        let j: serde_json::Value = serde_json::from_str(&spec_json(&s)).unwrap();
        assert_eq!(j["speaker_replay"], 300);
        assert_eq!(j["steps"], 5000);
        // Absent, the condition's default: on for the situated regime (either visibility),
        // off for the others.
        let mut blind = spec();
        blind.visibility = "none".into();
        assert_eq!(config_of("spec", &blind).unwrap().speaker_replay, 2000);
        assert_eq!(config_of("spec", &spec()).unwrap().speaker_replay, 2000);
        let mut cheap = spec();
        cheap.regime = "cheap-talk".into();
        assert_eq!(config_of("spec", &cheap).unwrap().speaker_replay, 0);
        // And the step budget: situated 2M steps with a view, 4M without, the others 1M.
        assert_eq!(config_of("spec", &spec()).unwrap().steps, 2_000_000);
        assert_eq!(config_of("spec", &blind).unwrap().steps, 4_000_000);
        assert_eq!(config_of("spec", &cheap).unwrap().steps, 1_000_000);
        // A null answer: silence for the situated regime, a word for the others; "word"
        // asked for explicitly round-trips.
        assert_eq!(
            config_of("spec", &spec()).unwrap().null_answer,
            NullAnswer::Silence
        );
        assert_eq!(
            config_of("spec", &cheap).unwrap().null_answer,
            NullAnswer::Word
        );
        let mut word = spec();
        word.null_answer = "word".into();
        let c = config_of("spec", &word).unwrap();
        assert_eq!(c.null_answer, NullAnswer::Word);
        assert_eq!(spec_of(&c).null_answer, "word");
        assert_eq!(config_of("spec", &spec_of(&c)).unwrap(), c);
    }
}
