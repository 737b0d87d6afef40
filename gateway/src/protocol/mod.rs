//! Study protocols as data: TOML files validated at load, then expanded into a session plan.
//!
//! A protocol has one or more visits (the stroke study of thesis 3.4.3 has two); a visit is a
//! list of steps (calibration, training, blocks of trials) with the breaks it takes. Every
//! error a file has is reported with its line and reason, all of them at once where the file
//! parses (`line 12: resonances_hz[2] = 4.5: must be in (0, 4] Hz`).
//!
//! The shipped protocols (`protocols/*.toml` at the repository root) are embedded in the
//! binary and found by name; a user's file is sent as its text. [`plan`] expands a visit,
//! given a seed, into the ordered steps a session runs.

pub mod plan;

use std::fmt;

use dyad_proto::common::v1::{BallMotion, Group, Task};
use dyad_proto::names::Named;
use dyad_proto::study::{DEFAULT_WINDOW_HZ, MAX_RESONANCE_HZ};
use serde::Deserialize;
use toml::Spanned;

/// The shipped protocols: (name, TOML text).
pub const SHIPPED: [(&str, &str); 2] = [
    (
        "able-bodied-validation",
        include_str!("../../../protocols/able-bodied-validation.toml"),
    ),
    (
        "stroke-assessment",
        include_str!("../../../protocols/stroke-assessment.toml"),
    ),
];

/// Most trials one visit may plan (a long clinic day of 30-second attempts).
pub const MAX_TRIALS_PER_VISIT: u32 = 1000;
/// Longest a trial may last, s (the device simulator's own limit).
pub const MAX_DURATION_S: f64 = 600.0;
/// The bowl a trial without a task frequency runs with, Hz: the ball is still and nothing is
/// rendered, so the bowl's frequency does not reach the participant (thesis 2.2.5).
pub const NOMINAL_RESONANCE_HZ: f64 = 1.0;
/// Largest protocol file accepted, bytes.
pub const MAX_SOURCE_BYTES: usize = 64 * 1024;

/// One problem of a protocol file: the line it is on (1-based; 0 when it has none) and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub line: usize,
    pub reason: String,
}

/// Every problem found in a protocol file.
#[derive(Debug, Clone, PartialEq)]
pub struct ProtocolError {
    /// What was loaded: a shipped protocol's name or "protocol file".
    pub what: String,
    pub problems: Vec<Problem>,
}

impl fmt::Display for ProtocolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} is invalid: ", self.what)?;
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                write!(f, "; ")?;
            }
            if p.line > 0 {
                write!(f, "line {}: {}", p.line, p.reason)?;
            } else {
                write!(f, "{}", p.reason)?;
            }
        }
        Ok(())
    }
}

impl std::error::Error for ProtocolError {}

impl From<ProtocolError> for dyad_kit::Error {
    fn from(e: ProtocolError) -> Self {
        dyad_kit::Error::InvalidArgument(e.to_string())
    }
}

/// How a visit uses the participant's arms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arms {
    /// One arm, drawn from the seed (chapter 2: the tested arm was assigned at random).
    OneRandom,
    /// Both arms, mixed in the random order of each set.
    Both,
    /// Both arms one after the other in each block, the first drawn from the seed (chapter 3).
    BothRandomStart,
}

impl Arms {
    const NAMES: [(Arms, &'static str); 3] = [
        (Arms::OneRandom, "one-random"),
        (Arms::Both, "both"),
        (Arms::BothRandomStart, "both-random-start"),
    ];
}

/// A calibration measure (thesis 2.2.5, 3.4.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measure {
    ArmWeight,
    MaxAbduction,
    Workspace,
}

impl Measure {
    pub const NAMES: [(Measure, &'static str); 3] = [
        (Measure::ArmWeight, "arm-weight"),
        (Measure::MaxAbduction, "max-abduction"),
        (Measure::Workspace, "workspace"),
    ];

    pub fn name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(m, _)| *m == self)
            .map_or("", |(_, n)| n)
    }
}

/// One cell of a block: the conditions of a trial but its arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    pub ball: BallMotion,
    pub haptics: bool,
    pub loading_fraction: f64,
    /// The bowl's resonance; `None` for a trial with no task frequency (scored without one).
    pub resonance_hz: Option<f64>,
}

/// A block of recorded trials: every cell `sets x per_set` times per arm.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    pub task: Task,
    pub duration_s: f64,
    pub sets: u32,
    pub per_set: u32,
    pub cells: Vec<Cell>,
    /// Assist-as-needed for the block's haptic trials (ball-in-bowl only).
    pub assist: Option<plan::Assist>,
}

/// One step of a visit as the file lists it.
#[derive(Debug, Clone, PartialEq)]
pub enum StepSpec {
    Calibration {
        measures: Vec<Measure>,
    },
    /// Practice attempts: run on the device, not recorded as data.
    Training {
        task: Task,
        attempts: u32,
        resonance_hz: f64,
        duration_s: f64,
    },
    Trials(Block),
}

/// One visit (one session) of a protocol.
#[derive(Debug, Clone, PartialEq)]
pub struct Visit {
    /// The session's time limit, minutes.
    pub max_minutes: f64,
    pub arms: Arms,
    /// Breaks after this many recorded trials of the visit, ascending.
    pub breaks_after: Vec<u32>,
    pub break_minutes: f64,
    pub steps: Vec<StepSpec>,
}

impl Visit {
    /// Recorded trials per arm the visit plans.
    pub fn trials_per_arm(&self) -> u32 {
        self.steps
            .iter()
            .map(|s| match s {
                StepSpec::Trials(b) => b.sets * b.per_set * b.cells.len() as u32,
                _ => 0,
            })
            .sum()
    }

    /// Arms the visit tests.
    pub fn arm_count(&self) -> u32 {
        match self.arms {
            Arms::OneRandom => 1,
            Arms::Both | Arms::BothRandomStart => 2,
        }
    }

    /// Recorded trials the visit plans in all.
    pub fn trials(&self) -> u32 {
        self.trials_per_arm() * self.arm_count()
    }
}

/// A validated protocol.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    pub name: String,
    pub title: String,
    /// The group the protocol is for, when it is for one.
    pub group: Option<Group>,
    pub window_hz: f64,
    pub visits: Vec<Visit>,
    /// The file's text, stored with each session so its plan can be reproduced.
    pub source: String,
}

impl Protocol {
    /// A shipped protocol by name.
    pub fn shipped(name: &str) -> Option<Result<Protocol, ProtocolError>> {
        SHIPPED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(n, text)| Protocol::parse(text, &format!("protocol {n}")))
    }

    /// Names of the shipped protocols.
    pub fn shipped_names() -> Vec<&'static str> {
        SHIPPED.iter().map(|(n, _)| *n).collect()
    }

    /// Parses and validates a protocol file's text; `what` names it in errors.
    pub fn parse(text: &str, what: &str) -> Result<Protocol, ProtocolError> {
        let fail = |problems| ProtocolError {
            what: what.into(),
            problems,
        };
        if text.len() > MAX_SOURCE_BYTES {
            return Err(fail(vec![Problem {
                line: 0,
                reason: format!(
                    "the file has {} bytes, at most {MAX_SOURCE_BYTES}",
                    text.len()
                ),
            }]));
        }
        let raw: RawProtocol = match toml::from_str(text) {
            Ok(r) => r,
            Err(e) => {
                let line = e.span().map_or(0, |s| line_of(text, s.start));
                // toml's message ends with the offending excerpt; its first line is the reason.
                let reason = e
                    .message()
                    .lines()
                    .next()
                    .unwrap_or("not a valid TOML protocol")
                    .to_string();
                return Err(fail(vec![Problem { line, reason }]));
            }
        };
        let mut v = Validator {
            text,
            problems: Vec::new(),
        };
        let p = v.protocol(raw);
        if v.problems.is_empty() {
            Ok(Protocol {
                source: text.to_string(),
                ..p
            })
        } else {
            v.problems.sort_by_key(|p| p.line);
            Err(fail(v.problems))
        }
    }
}

/// The 1-based line of byte `offset` in `text`.
fn line_of(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end]
        .iter()
        .filter(|b| **b == b'\n')
        .count()
        + 1
}

// ---- the file as written ----

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProtocol {
    name: Spanned<String>,
    #[serde(default)]
    title: String,
    group: Option<Spanned<String>>,
    window_hz: Option<Spanned<f64>>,
    #[serde(default)]
    visit: Vec<Spanned<RawVisit>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVisit {
    max_minutes: Option<Spanned<f64>>,
    arms: Spanned<String>,
    #[serde(default)]
    breaks_after: Vec<Spanned<i64>>,
    break_minutes: Option<Spanned<f64>>,
    #[serde(default)]
    step: Vec<Spanned<RawStep>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStep {
    kind: Spanned<String>,
    measure: Option<Vec<Spanned<String>>>,
    task: Option<Spanned<String>>,
    attempts: Option<Spanned<i64>>,
    resonance_hz: Option<Spanned<f64>>,
    duration_s: Option<Spanned<f64>>,
    resonances_hz: Option<Spanned<Vec<Spanned<f64>>>>,
    sets: Option<Spanned<i64>>,
    per_set: Option<Spanned<i64>>,
    conditions: Option<Vec<Spanned<RawCondition>>>,
    assist: Option<Spanned<RawAssist>>,
}

/// `[visit.step.assist]`: the device simulator's AssistConfig fields; unset means its default.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAssist {
    target: Option<Spanned<f64>>,
    window_s: Option<Spanned<f64>>,
    hop_samples: Option<Spanned<i64>>,
    window_hz: Option<Spanned<f64>>,
    gain_per_s: Option<Spanned<f64>>,
    proportional_gain: Option<Spanned<f64>>,
    max_rate_per_s: Option<Spanned<f64>>,
    min_level: Option<Spanned<f64>>,
    max_level: Option<Spanned<f64>>,
    initial_level: Option<Spanned<f64>>,
    deadband: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCondition {
    ball: Option<Spanned<String>>,
    haptics: Option<bool>,
    loading: Option<Spanned<f64>>,
    resonances_hz: Option<Spanned<Vec<Spanned<f64>>>>,
}

struct Validator<'a> {
    text: &'a str,
    problems: Vec<Problem>,
}

impl Validator<'_> {
    fn line<T>(&self, s: &Spanned<T>) -> usize {
        line_of(self.text, s.span().start)
    }

    fn problem<T>(&mut self, at: &Spanned<T>, reason: String) {
        let line = self.line(at);
        self.problems.push(Problem { line, reason });
    }

    /// A number in `[lo, hi]` (or `(lo, hi]` when `open_low`), else a problem; `field` names it.
    fn range(&mut self, v: &Spanned<f64>, field: &str, lo: f64, hi: f64, open_low: bool) -> f64 {
        let x = *v.get_ref();
        let ok = x.is_finite() && x <= hi && if open_low { x > lo } else { x >= lo };
        if !ok {
            let (l, r) = if open_low { ("(", "]") } else { ("[", "]") };
            self.problem(v, format!("{field} = {x}: must be in {l}{lo}, {hi}{r}"));
        }
        x
    }

    fn count(&mut self, v: &Spanned<i64>, field: &str, lo: i64, hi: i64) -> u32 {
        let x = *v.get_ref();
        if !(lo..=hi).contains(&x) {
            self.problem(v, format!("{field} = {x}: must be {lo}-{hi}"));
            return lo as u32;
        }
        x as u32
    }

    fn named<T: Named + PartialEq>(&mut self, v: &Spanned<String>, field: &str) -> Option<T> {
        let found = T::from_name(v.get_ref());
        if found.is_none() {
            let names: Vec<&str> = T::NAMES.iter().map(|(_, n)| *n).collect();
            self.problem(
                v,
                format!(
                    "{field} = {:?}: must be one of {}",
                    v.get_ref(),
                    names.join(", ")
                ),
            );
        }
        found
    }

    fn protocol(&mut self, r: RawProtocol) -> Protocol {
        let name = r.name.get_ref().clone();
        if dyad_kit::validate::client_id("name", &name).is_err() {
            self.problem(
                &r.name,
                format!("name = {name:?}: must be 1-64 characters of [A-Za-z0-9._-]"),
            );
        }
        let group = r
            .group
            .as_ref()
            .and_then(|g| self.named::<Group>(g, "group"));
        let window_hz = r.window_hz.as_ref().map_or(DEFAULT_WINDOW_HZ, |w| {
            self.range(w, "window_hz", 0.0, MAX_RESONANCE_HZ, true)
        });
        if r.visit.is_empty() {
            self.problems.push(Problem {
                line: 0,
                reason: "the protocol has no [[visit]]".into(),
            });
        }
        let visits = r
            .visit
            .iter()
            .enumerate()
            .map(|(i, v)| self.visit(i + 1, v))
            .collect();
        Protocol {
            name,
            title: r.title,
            group,
            window_hz,
            visits,
            source: String::new(),
        }
    }

    fn visit(&mut self, n: usize, rv: &Spanned<RawVisit>) -> Visit {
        let v = rv.get_ref();
        let max_minutes = v.max_minutes.as_ref().map_or(180.0, |m| {
            self.range(m, "max_minutes", 0.0, 24.0 * 60.0, true)
        });
        let arms = Arms::NAMES
            .iter()
            .find(|(_, name)| name == v.arms.get_ref())
            .map(|(a, _)| *a);
        let arms = arms.unwrap_or_else(|| {
            let names: Vec<&str> = Arms::NAMES.iter().map(|(_, n)| *n).collect();
            self.problem(
                &v.arms,
                format!(
                    "arms = {:?}: must be one of {}",
                    v.arms.get_ref(),
                    names.join(", ")
                ),
            );
            Arms::Both
        });
        let break_minutes = v
            .break_minutes
            .as_ref()
            .map_or(5.0, |m| self.range(m, "break_minutes", 0.0, 120.0, false));
        if v.step.is_empty() {
            self.problem(rv, format!("visit {n} has no [[visit.step]]"));
        }
        let steps: Vec<StepSpec> = v.step.iter().filter_map(|s| self.step(s)).collect();
        let mut visit = Visit {
            max_minutes,
            arms,
            breaks_after: Vec::new(),
            break_minutes,
            steps,
        };
        let total = visit.trials();
        if total > MAX_TRIALS_PER_VISIT {
            self.problem(
                rv,
                format!("visit {n} plans {total} trials, at most {MAX_TRIALS_PER_VISIT}"),
            );
        }
        let mut last = 0;
        for (i, b) in v.breaks_after.iter().enumerate() {
            let after = *b.get_ref();
            if after <= last || after >= i64::from(total) {
                self.problem(
                    b,
                    format!(
                        "breaks_after[{i}] = {after}: must be ascending and inside the visit's {total} trials"
                    ),
                );
            } else {
                visit.breaks_after.push(after as u32);
            }
            last = last.max(after);
        }
        visit
    }

    fn step(&mut self, rs: &Spanned<RawStep>) -> Option<StepSpec> {
        let s = rs.get_ref();
        // Fields a kind does not take are refused, so a misplaced key is not silently ignored.
        let given: [(&str, bool); 10] = [
            ("measure", s.measure.is_some()),
            ("task", s.task.is_some()),
            ("attempts", s.attempts.is_some()),
            ("resonance_hz", s.resonance_hz.is_some()),
            ("duration_s", s.duration_s.is_some()),
            ("resonances_hz", s.resonances_hz.is_some()),
            ("sets", s.sets.is_some()),
            ("per_set", s.per_set.is_some()),
            ("conditions", s.conditions.is_some()),
            ("assist", s.assist.is_some()),
        ];
        let kind = s.kind.get_ref().as_str();
        let takes: &[&str] = match kind {
            "calibration" => &["measure"],
            "training" => &["task", "attempts", "resonance_hz", "duration_s"],
            "trials" => &[
                "task",
                "duration_s",
                "resonances_hz",
                "sets",
                "per_set",
                "conditions",
                "assist",
            ],
            other => {
                self.problem(
                    &s.kind,
                    format!("kind = {other:?}: must be one of calibration, training, trials"),
                );
                return None;
            }
        };
        for (field, present) in given {
            if present && !takes.contains(&field) {
                self.problem(rs, format!("a {kind} step takes no {field}"));
            }
        }
        match kind {
            "calibration" => {
                let mut measures = Vec::new();
                for m in s.measure.iter().flatten() {
                    match Measure::NAMES.iter().find(|(_, n)| n == m.get_ref()) {
                        Some((x, _)) => measures.push(*x),
                        None => self.problem(
                            m,
                            format!(
                                "measure {:?}: must be one of arm-weight, max-abduction, workspace",
                                m.get_ref()
                            ),
                        ),
                    }
                }
                if measures.is_empty() && s.measure.as_ref().is_none_or(|m| m.is_empty()) {
                    self.problem(rs, "a calibration step needs measure = [...]".into());
                }
                Some(StepSpec::Calibration { measures })
            }
            "training" => {
                let task = self.task(rs, s.task.as_ref())?;
                let attempts = s
                    .attempts
                    .as_ref()
                    .map_or(10, |a| self.count(a, "attempts", 1, 100));
                let resonance_hz = s.resonance_hz.as_ref().map_or(NOMINAL_RESONANCE_HZ, |f| {
                    self.range(f, "resonance_hz", 0.0, MAX_RESONANCE_HZ, true)
                });
                let duration_s = self.duration(s.duration_s.as_ref(), task);
                Some(StepSpec::Training {
                    task,
                    attempts,
                    resonance_hz,
                    duration_s,
                })
            }
            _ => self.block(rs).map(StepSpec::Trials),
        }
    }

    fn task(&mut self, rs: &Spanned<RawStep>, task: Option<&Spanned<String>>) -> Option<Task> {
        let Some(t) = task else {
            self.problem(rs, "the step needs task = \"...\"".into());
            return None;
        };
        let task = self.named::<Task>(t, "task")?;
        if task == Task::ObjectHit {
            // Bimanual: a session's trials run one arm at a time.
            self.problem(
                t,
                "task = \"object-hit\": bimanual tasks are not run in sessions".into(),
            );
            return None;
        }
        Some(task)
    }

    fn duration(&mut self, d: Option<&Spanned<f64>>, task: Task) -> f64 {
        d.map_or(default_duration_s(task), |d| {
            self.range(d, "duration_s", 0.0, MAX_DURATION_S, true)
        })
    }

    fn resonances(&mut self, list: &Spanned<Vec<Spanned<f64>>>, field: &str) -> Vec<f64> {
        list.get_ref()
            .iter()
            .enumerate()
            .map(|(i, f)| self.range(f, &format!("{field}[{i}]"), 0.0, MAX_RESONANCE_HZ, true))
            .collect()
    }

    fn block(&mut self, rs: &Spanned<RawStep>) -> Option<Block> {
        let s = rs.get_ref();
        let task = self.task(rs, s.task.as_ref())?;
        let duration_s = self.duration(s.duration_s.as_ref(), task);
        let sets = s.sets.as_ref().map_or(1, |n| self.count(n, "sets", 1, 20));
        let per_set = s
            .per_set
            .as_ref()
            .map_or(1, |n| self.count(n, "per_set", 1, 50));
        let ball_in_bowl = task == Task::BallInBowl;
        let step_resonances = s
            .resonances_hz
            .as_ref()
            .map(|r| self.resonances(r, "resonances_hz"));
        if let (Some(r), false) = (&s.resonances_hz, ball_in_bowl) {
            self.problem(
                r,
                format!(
                    "resonances_hz: only ball-in-bowl has a resonance, not {}",
                    task.name()
                ),
            );
        }
        let raw_conditions: Vec<Option<&Spanned<RawCondition>>> = match &s.conditions {
            Some(c) if c.is_empty() => {
                self.problem(rs, "conditions = []: list at least one condition".into());
                return None;
            }
            Some(c) => c.iter().map(Some).collect(),
            None => vec![None],
        };
        let mut cells = Vec::new();
        for rc in raw_conditions {
            let c = rc.map(Spanned::get_ref);
            let ball = match c.and_then(|c| c.ball.as_ref()) {
                Some(b) if ball_in_bowl => self
                    .named::<BallMotion>(b, "ball")
                    .unwrap_or(BallMotion::Moving),
                Some(b) => {
                    self.problem(b, format!("ball: {} has no ball", task.name()));
                    BallMotion::Unspecified
                }
                None if ball_in_bowl => BallMotion::Moving,
                None => BallMotion::Unspecified,
            };
            let haptics = c.and_then(|c| c.haptics).unwrap_or(ball_in_bowl);
            let loading_fraction = c.and_then(|c| c.loading.as_ref()).map_or(0.0, |l| {
                // The simulator's range: a fraction of the measured maximum abduction.
                let x = *l.get_ref();
                if !(x.is_finite() && (0.0..1.0).contains(&x)) {
                    self.problem(l, format!("loading = {x}: must be in [0, 1)"));
                }
                x
            });
            let resonances = match c.and_then(|c| c.resonances_hz.as_ref()) {
                Some(r) if !ball_in_bowl => {
                    self.problem(
                        r,
                        format!(
                            "resonances_hz: only ball-in-bowl has a resonance, not {}",
                            task.name()
                        ),
                    );
                    vec![None]
                }
                Some(r) => {
                    let list = self.resonances(r, "resonances_hz");
                    if list.is_empty() {
                        // No notion of task frequency (thesis 2.2.5: still ball, no haptics).
                        vec![None]
                    } else {
                        list.into_iter().map(Some).collect()
                    }
                }
                None if ball_in_bowl => match &step_resonances {
                    Some(list) if !list.is_empty() => list.iter().copied().map(Some).collect(),
                    _ => {
                        let line = rc.map_or_else(|| self.line(rs), |c| self.line(c));
                        self.problems.push(Problem {
                            line,
                            reason:
                                "ball-in-bowl needs resonances_hz (on the step or the condition)"
                                    .into(),
                        });
                        vec![None]
                    }
                },
                None => vec![None],
            };
            for resonance_hz in resonances {
                cells.push(Cell {
                    ball,
                    haptics,
                    loading_fraction,
                    resonance_hz,
                });
            }
        }
        let assist = s.assist.as_ref().and_then(|a| {
            if !ball_in_bowl {
                self.problem(
                    a,
                    format!(
                        "assist: only ball-in-bowl has haptics to assist, not {}",
                        task.name()
                    ),
                );
                return None;
            }
            if !cells.iter().any(|c| c.haptics) {
                self.problem(
                    a,
                    "assist: the block has no condition with haptics to assist".into(),
                );
            }
            Some(self.assist(a))
        });
        Some(Block {
            task,
            duration_s,
            sets,
            per_set,
            cells,
            assist,
        })
    }

    /// The assist settings, each in the device simulator's range (0 or unset: its default).
    fn assist(&mut self, ra: &Spanned<RawAssist>) -> plan::Assist {
        let a = ra.get_ref();
        let target = match &a.target {
            Some(t) => {
                let x = *t.get_ref();
                if !(x.is_finite() && x > 0.0 && x < 1.0) {
                    self.problem(t, format!("assist.target = {x}: must be in (0, 1)"));
                }
                x
            }
            None => {
                self.problem(
                    ra,
                    "assist needs target = (0, 1), the energy@resonance to reach".into(),
                );
                0.5
            }
        };
        let mut opt = |v: &Option<Spanned<f64>>, field: &str, hi: f64| {
            v.as_ref().map_or(0.0, |v| {
                self.range(v, &format!("assist.{field}"), 0.0, hi, false)
            })
        };
        let window_s = opt(&a.window_s, "window_s", 60.0);
        let window_hz = opt(&a.window_hz, "window_hz", MAX_RESONANCE_HZ);
        let gain_per_s = opt(&a.gain_per_s, "gain_per_s", 100.0);
        let proportional_gain = opt(&a.proportional_gain, "proportional_gain", 100.0);
        let max_rate_per_s = opt(&a.max_rate_per_s, "max_rate_per_s", 10.0);
        let deadband = opt(&a.deadband, "deadband", 0.5);
        let mut level = |v: &Option<Spanned<f64>>, field: &str| {
            v.as_ref()
                .map(|v| self.range(v, &format!("assist.{field}"), 0.0, 1.0, false))
        };
        let min_level = level(&a.min_level, "min_level");
        let max_level = level(&a.max_level, "max_level");
        let initial_level = level(&a.initial_level, "initial_level");
        if let (Some(lo), Some(hi), Some(at)) = (min_level, max_level, a.max_level.as_ref())
            && lo > hi
        {
            self.problem(
                at,
                format!("assist.max_level = {hi}: below min_level = {lo}"),
            );
        }
        let hop_samples = a
            .hop_samples
            .as_ref()
            .map_or(0, |h| self.count(h, "assist.hop_samples", 0, 1000));
        plan::Assist {
            target,
            window_s,
            hop_samples,
            window_hz,
            gain_per_s,
            proportional_gain,
            max_rate_per_s,
            min_level,
            max_level,
            initial_level,
            deadband,
        }
    }
}

/// A trial's default length, s (thesis 3.4.3: 30 s ball-in-bowl, 20 s nail-and-hammer;
/// 2.2.5: 10-second open-loop efforts).
fn default_duration_s(task: Task) -> f64 {
    match task {
        Task::NailAndHammer => 20.0,
        Task::OpenLoop => 10.0,
        _ => 30.0,
    }
}

#[cfg(test)]
mod tests;
