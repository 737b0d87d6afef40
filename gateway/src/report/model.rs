//! The report as data: a pure function from what records holds (a participant, their
//! sessions, each session's trials with the latest `standard` score and, for included trials,
//! the unit-energy spectrum) to the [`Report`] that is written as JSON and rendered as HTML.

use std::collections::BTreeMap;

use dyad_proto::common::v1::{ArmRole, BallMotion, Group, Side, Task};
use dyad_proto::names::Named;
use dyad_proto::records::v1 as rpb;
use dyad_proto::study::DEFAULT_WINDOW_HZ;
use serde::Serialize;

use super::spectrum::{self, Inclusion, Spectrum};

/// The scoring method a report reads.
pub const METHOD: &str = "standard";

/// One stored trial with what the report needs of its scoring.
#[derive(Debug, Clone, Default)]
pub struct TrialInput {
    /// The trial as records lists it (without samples).
    pub trial: rpb::Trial,
    /// Its latest `standard` score, if scored.
    pub score: Option<rpb::Score>,
    /// Its unit-energy spectrum, for included trials (absent when it could not be computed).
    pub spectrum: Option<Spectrum>,
}

/// One stored session and its trials.
#[derive(Debug, Clone, Default)]
pub struct SessionInput {
    pub session: rpb::Session,
    pub trials: Vec<TrialInput>,
}

/// Everything one report is built from.
#[derive(Debug, Clone, Default)]
pub struct ReportInput {
    pub participant: rpb::Participant,
    /// The latest clinical assessment, if any.
    pub assessment: Option<rpb::ClinicalAssessment>,
    pub sessions: Vec<SessionInput>,
}

/// Which report this is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scope {
    Session,
    Participant,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParticipantInfo {
    pub participant_id: String,
    /// The pseudonymous code (never a name).
    pub code: String,
    pub group: &'static str,
    pub affected_side: &'static str,
    pub ue_fma_total: Option<u32>,
    pub ue_fma_arm: Option<u32>,
    pub assessed_on: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SessionInfo {
    pub session_id: String,
    pub protocol: String,
    pub status: String,
    pub created_at: String,
    pub trials: usize,
}

/// How many trials are in each state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    pub trials: usize,
    /// Recorded to the end (status "completed").
    pub completed: usize,
    pub scored: usize,
    /// Completed, scored, and excluded neither by the scorer nor by a person.
    pub included: usize,
    pub excluded: usize,
    /// Completed but without a `standard` score yet.
    pub unscored: usize,
}

/// A trial's conditions as the report groups them.
#[derive(Debug, Clone, PartialEq, PartialOrd, Serialize)]
pub struct Condition {
    pub task: &'static str,
    /// Ball-in-bowl only.
    pub resonance_hz: Option<f64>,
    /// "paretic", "nonparetic", "unaffected", or the side when the role is unspecified.
    pub arm: &'static str,
    pub side: &'static str,
    pub loading_fraction: f64,
    pub haptics: bool,
    pub ball: &'static str,
}

impl Condition {
    fn of(t: &rpb::Trial) -> Condition {
        let c = t.conditions.unwrap_or_default();
        let task = Task::try_from(c.task).unwrap_or(Task::Unspecified);
        let role = ArmRole::try_from(c.arm_role).unwrap_or(ArmRole::Unspecified);
        let side = Side::name_of(c.side);
        Condition {
            task: task.name(),
            resonance_hz: (task == Task::BallInBowl).then_some(c.resonance_hz),
            arm: if role == ArmRole::Unspecified {
                side
            } else {
                role.name()
            },
            side,
            loading_fraction: c.loading_fraction,
            haptics: c.haptics,
            ball: if task == Task::BallInBowl {
                BallMotion::name_of(c.ball)
            } else {
                "-"
            },
        }
    }

    /// A total order for grouping (resonances and loadings are finite stored values).
    fn key(&self) -> String {
        format!(
            "{}|{:012.6}|{}|{}|{:08.4}|{}|{}",
            self.task,
            self.resonance_hz.unwrap_or(-1.0),
            self.arm,
            self.side,
            self.loading_fraction,
            self.haptics,
            self.ball
        )
    }

    /// Short label of everything but the task and resonance, for legends.
    pub fn label(&self) -> String {
        let mut s = format!("{} arm", self.arm);
        if self.arm != self.side && self.side != dyad_proto::names::UNSPECIFIED {
            s.push_str(&format!(" ({})", self.side));
        }
        s.push_str(&format!(", loading {:.0} %", self.loading_fraction * 100.0));
        if self.task == Task::BallInBowl.name() {
            s.push_str(if self.haptics {
                ", haptics on"
            } else {
                ", haptics off"
            });
            s.push_str(&format!(", ball {}", self.ball));
        }
        s
    }
}

/// One row of the trial table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialRow {
    pub session_id: String,
    pub trial_id: String,
    pub ordinal: u32,
    pub condition: Condition,
    pub status: String,
    /// The task's own score (targets collected, nails completed).
    pub task_score: u32,
    pub energy_at_resonance: Option<f64>,
    pub median_frequency_hz: Option<f64>,
    pub valid_seconds: Option<f64>,
    pub included: bool,
    /// Why the trial is not included (`None` when included).
    pub exclusion: Option<String>,
}

/// Per-condition statistics: energy@resonance by arm, loading and frequency (ball-in-bowl),
/// median frequency (every task).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConditionSummary {
    pub condition: Condition,
    pub trials: usize,
    pub included: usize,
    /// Median and mean of the included trials' energy@resonance (ball-in-bowl).
    pub energy_at_resonance_median: Option<f64>,
    pub energy_at_resonance_mean: Option<f64>,
    /// Energy@resonance of the condition's aggregate spectrum.
    pub energy_at_resonance_aggregate: Option<f64>,
    /// Median of the included trials' median frequencies.
    pub median_frequency_median_hz: Option<f64>,
    /// The aggregate (combined, renormalized) spectrum of the included trials with spectra.
    pub spectrum: Option<Spectrum>,
    /// Included trials whose spectrum went into `spectrum`.
    pub spectrum_trials: usize,
}

/// Percent loss in function at one resonance (stroke participants, ball-in-bowl).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PercentLossRow {
    pub resonance_hz: f64,
    pub paretic_trials: usize,
    pub nonparetic_trials: usize,
    pub energy_at_resonance_paretic: Option<f64>,
    pub energy_at_resonance_nonparetic: Option<f64>,
    pub percent_loss: Option<f64>,
    /// Why the loss could not be computed, when it could not.
    pub note: Option<String>,
}

/// The inclusion check at one resonance.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InclusionRow {
    pub resonance_hz: f64,
    /// The arm whose spectrum is checked: "nonparetic" (stroke) or "unaffected".
    pub reference_arm: &'static str,
    pub trials: usize,
    pub check: Option<Inclusion>,
    pub note: Option<String>,
}

/// Median frequency by arm and loading for nail-and-hammer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MedianFrequencyRow {
    pub arm: &'static str,
    pub side: &'static str,
    pub loading_fraction: f64,
    pub trials: usize,
    pub median_hz: Option<f64>,
    /// Each included trial's median frequency, in trial order.
    pub values_hz: Vec<f64>,
}

/// A trial left out of the analysis, with the reason.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExcludedRow {
    pub session_id: String,
    pub trial_id: String,
    pub ordinal: u32,
    pub condition: Condition,
    pub reason: String,
}

/// A session or participant report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub scope: Scope,
    /// Gateway version that built the report.
    pub generated_by: String,
    pub method: &'static str,
    /// The window w_f of energy@resonance, from the scores' parameters.
    pub window_hz: f64,
    pub participant: ParticipantInfo,
    pub sessions: Vec<SessionInfo>,
    pub counts: Counts,
    pub trials: Vec<TrialRow>,
    pub conditions: Vec<ConditionSummary>,
    pub percent_loss: Vec<PercentLossRow>,
    pub median_frequency: Vec<MedianFrequencyRow>,
    pub inclusion: Vec<InclusionRow>,
    pub excluded: Vec<ExcludedRow>,
    /// Anything the reader should know about how the report was built.
    pub notes: Vec<String>,
}

/// The median of `v` (the mean of the two middle values for an even count); `None` if empty.
pub fn median(v: &[f64]) -> Option<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    })
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// A score's metric by JSON key, when it is a finite number.
fn metric(score: &rpb::Score, key: &str) -> Option<f64> {
    let m: serde_json::Value = serde_json::from_str(&score.metrics_json).ok()?;
    m.get(key)?.as_f64().filter(|x| x.is_finite())
}

/// The window w_f a score was computed with, from its parameters.
fn window_of(score: &rpb::Score) -> Option<f64> {
    let p: serde_json::Value = serde_json::from_str(&score.parameters_json).ok()?;
    p.get("window_hz")?.as_f64().filter(|w| *w > 0.0)
}

/// Why a trial is not included, or `None` when it is.
fn exclusion(t: &TrialInput) -> Option<String> {
    if t.trial.status != "completed" {
        return Some(format!("recording {}", t.trial.status));
    }
    if t.trial.excluded {
        return Some(format!("excluded by staff: {}", t.trial.exclusion_reason));
    }
    match &t.score {
        None => Some("not scored yet".into()),
        Some(s) if s.excluded => Some(format!("excluded by the scorer: {}", s.exclusion_reason)),
        Some(_) => None,
    }
}

fn participant_info(input: &ReportInput) -> ParticipantInfo {
    let p = &input.participant;
    let a = input.assessment.as_ref();
    ParticipantInfo {
        participant_id: p.participant_id.clone(),
        code: p.code.clone(),
        group: Group::name_of(p.group),
        affected_side: Side::name_of(p.affected_side),
        ue_fma_total: a.map(|a| a.ue_fma_total),
        ue_fma_arm: a.map(|a| a.ue_fma_arm).filter(|v| *v > 0),
        assessed_on: a.map(|a| a.assessed_on.clone()),
    }
}

/// Builds the report. `scope` says whether it describes one session or a participant's
/// sessions; the computation is the same over whatever sessions `input` holds.
pub fn build(scope: Scope, input: &ReportInput) -> Report {
    let mut notes = Vec::new();
    let all: Vec<(&SessionInput, &TrialInput)> = input
        .sessions
        .iter()
        .flat_map(|s| s.trials.iter().map(move |t| (s, t)))
        .collect();

    // The window: every score of the report should share one; the first one found is used
    // for the aggregate metrics, and a mixture is reported.
    let windows: Vec<f64> = all
        .iter()
        .filter_map(|(_, t)| t.score.as_ref().and_then(window_of))
        .collect();
    let window_hz = windows.first().copied().unwrap_or(DEFAULT_WINDOW_HZ);
    if windows.iter().any(|w| (w - window_hz).abs() > 1e-12) {
        notes.push(format!(
            "scores were computed with different windows; aggregate energies use w_f = {window_hz} Hz"
        ));
    }

    let mut counts = Counts::default();
    let mut rows = Vec::with_capacity(all.len());
    let mut excluded = Vec::new();
    for (s, t) in &all {
        let cond = Condition::of(&t.trial);
        let why = exclusion(t);
        counts.trials += 1;
        if t.trial.status == "completed" {
            counts.completed += 1;
            if t.score.is_none() {
                counts.unscored += 1;
            }
        }
        if t.score.is_some() {
            counts.scored += 1;
        }
        let ok = why.is_none();
        if ok {
            counts.included += 1;
        } else {
            counts.excluded += 1;
        }
        let score = t.score.as_ref().filter(|_| ok);
        if let Some(reason) = &why {
            excluded.push(ExcludedRow {
                session_id: s.session.session_id.clone(),
                trial_id: t.trial.trial_id.clone(),
                ordinal: t.trial.ordinal,
                condition: cond.clone(),
                reason: reason.clone(),
            });
        }
        rows.push(TrialRow {
            session_id: s.session.session_id.clone(),
            trial_id: t.trial.trial_id.clone(),
            ordinal: t.trial.ordinal,
            status: t.trial.status.clone(),
            task_score: t.trial.task_score,
            energy_at_resonance: score
                .filter(|_| cond.resonance_hz.is_some())
                .map(|s| s.energy_at_resonance),
            median_frequency_hz: score.and_then(|s| metric(s, "median_frequency")),
            valid_seconds: t.score.as_ref().map(|s| s.valid_seconds),
            included: ok,
            exclusion: why,
            condition: cond,
        });
    }
    let conditions = condition_summaries(&rows, &all, window_hz, &mut notes);
    let percent_loss = percent_losses(&rows, &all, window_hz);
    let inclusion = inclusions(input, &rows, &all, window_hz);
    let median_frequency = median_frequencies(&rows);

    Report {
        scope,
        generated_by: format!("dyad-gateway {}", crate::VERSION),
        method: METHOD,
        window_hz,
        participant: participant_info(input),
        sessions: input
            .sessions
            .iter()
            .map(|s| SessionInfo {
                session_id: s.session.session_id.clone(),
                protocol: s.session.protocol.clone(),
                status: s.session.status.clone(),
                created_at: s.session.created_at.clone(),
                trials: s.trials.len(),
            })
            .collect(),
        counts,
        trials: rows,
        conditions,
        percent_loss,
        median_frequency,
        inclusion,
        excluded,
        notes,
    }
}

/// Indices of rows (and of `all`, in the same order) grouped by condition, in condition order.
fn groups(rows: &[TrialRow], keep: impl Fn(&TrialRow) -> bool) -> Vec<(&Condition, Vec<usize>)> {
    let mut by: BTreeMap<String, (&Condition, Vec<usize>)> = BTreeMap::new();
    for (i, r) in rows.iter().enumerate().filter(|(_, r)| keep(r)) {
        by.entry(r.condition.key())
            .or_insert_with(|| (&r.condition, Vec::new()))
            .1
            .push(i);
    }
    by.into_values().collect()
}

fn included_spectra<'a>(
    idx: &[usize],
    rows: &[TrialRow],
    all: &'a [(&SessionInput, &TrialInput)],
) -> Vec<&'a Spectrum> {
    idx.iter()
        .filter(|&&i| rows[i].included)
        .filter_map(|&i| all[i].1.spectrum.as_ref())
        .collect()
}

fn condition_summaries(
    rows: &[TrialRow],
    all: &[(&SessionInput, &TrialInput)],
    window_hz: f64,
    notes: &mut Vec<String>,
) -> Vec<ConditionSummary> {
    groups(rows, |_| true)
        .into_iter()
        .map(|(cond, idx)| {
            let inc: Vec<usize> = idx.iter().copied().filter(|&i| rows[i].included).collect();
            let eor: Vec<f64> = inc
                .iter()
                .filter_map(|&i| rows[i].energy_at_resonance)
                .collect();
            let mf: Vec<f64> = inc
                .iter()
                .filter_map(|&i| rows[i].median_frequency_hz)
                .collect();
            let spectra = included_spectra(&idx, rows, all);
            let spectrum = spectrum::combine(&spectra);
            if spectrum.is_none() && !spectra.is_empty() {
                notes.push(format!(
                    "{} {}: the trials' spectra have different grids and were not combined",
                    cond.task,
                    cond.label()
                ));
            }
            ConditionSummary {
                condition: cond.clone(),
                trials: idx.len(),
                included: inc.len(),
                energy_at_resonance_median: median(&eor),
                energy_at_resonance_mean: mean(&eor),
                energy_at_resonance_aggregate: match (&spectrum, cond.resonance_hz) {
                    (Some(s), Some(f0)) => Some(s.energy_within(f0, window_hz)),
                    _ => None,
                },
                median_frequency_median_hz: median(&mf),
                spectrum_trials: if spectrum.is_some() { spectra.len() } else { 0 },
                spectrum,
            }
        })
        .collect()
}

/// Ball-in-bowl resonances present, ascending.
fn resonances(rows: &[TrialRow]) -> Vec<f64> {
    let mut r: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.condition.resonance_hz)
        .collect();
    r.sort_by(f64::total_cmp);
    r.dedup();
    r
}

/// The included spectra of one arm at one resonance, grouped by loading level.
fn arm_levels<'a>(
    rows: &[TrialRow],
    all: &'a [(&SessionInput, &TrialInput)],
    f0: f64,
    arm: &str,
) -> (usize, Vec<Vec<&'a Spectrum>>) {
    let idx = groups(rows, |r| {
        r.condition.resonance_hz == Some(f0) && r.condition.arm == arm
    });
    let mut by_level: BTreeMap<String, Vec<&Spectrum>> = BTreeMap::new();
    let mut n = 0;
    for (cond, i) in &idx {
        let s = included_spectra(i, rows, all);
        n += s.len();
        by_level
            .entry(format!("{:08.4}", cond.loading_fraction))
            .or_default()
            .extend(s);
    }
    (n, by_level.into_values().collect())
}

fn percent_losses(
    rows: &[TrialRow],
    all: &[(&SessionInput, &TrialInput)],
    window_hz: f64,
) -> Vec<PercentLossRow> {
    let paretic = ArmRole::Paretic.name();
    let nonparetic = ArmRole::Nonparetic.name();
    if !rows.iter().any(|r| r.condition.arm == paretic) {
        return Vec::new();
    }
    resonances(rows)
        .into_iter()
        .map(|f0| {
            let (np_n, np_levels) = arm_levels(rows, all, f0, nonparetic);
            let (p_n, p_levels) = arm_levels(rows, all, f0, paretic);
            let np = spectrum::combine_levels(&np_levels);
            let p = spectrum::combine_levels(&p_levels);
            let mut row = PercentLossRow {
                resonance_hz: f0,
                paretic_trials: p_n,
                nonparetic_trials: np_n,
                energy_at_resonance_paretic: None,
                energy_at_resonance_nonparetic: None,
                percent_loss: None,
                note: None,
            };
            match (p, np) {
                (Some(p), Some(np)) => {
                    let l = spectrum::percent_loss(&p, &np, f0, window_hz);
                    row.energy_at_resonance_paretic = Some(l.energy_at_resonance_paretic);
                    row.energy_at_resonance_nonparetic = Some(l.energy_at_resonance_nonparetic);
                    row.percent_loss = l.percent_loss;
                    if l.percent_loss.is_none() {
                        row.note = Some("no nonparetic energy at resonance".into());
                    }
                }
                _ => {
                    row.note =
                        Some("needs included trials with spectra on both arms (of one grid)".into())
                }
            }
            row
        })
        .collect()
}

fn inclusions(
    input: &ReportInput,
    rows: &[TrialRow],
    all: &[(&SessionInput, &TrialInput)],
    window_hz: f64,
) -> Vec<InclusionRow> {
    let stroke = input.participant.group == Group::Stroke as i32
        || rows
            .iter()
            .any(|r| r.condition.arm == ArmRole::Paretic.name());
    let reference = if stroke {
        ArmRole::Nonparetic.name()
    } else {
        ArmRole::Unaffected.name()
    };
    resonances(rows)
        .into_iter()
        .map(|f0| {
            // Able-bodied trials may carry no arm role: then every arm is the reference.
            let arm_of_any = !stroke
                && !rows
                    .iter()
                    .any(|r| r.condition.resonance_hz == Some(f0) && r.condition.arm == reference);
            let (n, levels) = if arm_of_any {
                let idx: Vec<usize> = (0..rows.len())
                    .filter(|&i| rows[i].condition.resonance_hz == Some(f0))
                    .collect();
                let s = included_spectra(&idx, rows, all);
                (s.len(), vec![s])
            } else {
                arm_levels(rows, all, f0, reference)
            };
            let check =
                spectrum::combine_levels(&levels).map(|s| spectrum::inclusion(&s, f0, window_hz));
            InclusionRow {
                resonance_hz: f0,
                reference_arm: if arm_of_any { "any" } else { reference },
                trials: n,
                note: check
                    .is_none()
                    .then(|| format!("no included {reference} trial with a spectrum")),
                check,
            }
        })
        .collect()
}

fn median_frequencies(rows: &[TrialRow]) -> Vec<MedianFrequencyRow> {
    let nail = Task::NailAndHammer.name();
    let mut by: BTreeMap<String, MedianFrequencyRow> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.condition.task == nail) {
        let c = &r.condition;
        let e = by
            .entry(format!("{}|{}|{:08.4}", c.arm, c.side, c.loading_fraction))
            .or_insert_with(|| MedianFrequencyRow {
                arm: c.arm,
                side: c.side,
                loading_fraction: c.loading_fraction,
                trials: 0,
                median_hz: None,
                values_hz: Vec::new(),
            });
        e.trials += 1;
        if let (true, Some(m)) = (r.included, r.median_frequency_hz) {
            e.values_hz.push(m);
        }
    }
    by.into_values()
        .map(|mut r| {
            r.median_hz = median(&r.values_hz);
            r
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_proto::common::v1::TrialConditions;

    /// A unit-energy spectrum on the 30 s, 20 Hz grid (df = 1/30 Hz, 120 bins up to 4 Hz)
    /// with energy only in `weights` (bin index from 1, relative A^2).
    fn spec(weights: &[(usize, f64)]) -> Spectrum {
        let df = 1.0 / 30.0;
        let mut e = vec![0.0; 120];
        for &(k, w) in weights {
            e[k - 1] = w;
        }
        let total: f64 = e.iter().sum::<f64>() * df;
        Spectrum {
            frequencies: (1..=120).map(|k| k as f64 * df).collect(),
            amplitude: e.iter().map(|x| (x / total).sqrt()).collect(),
            bin_width_hz: df,
        }
    }

    struct T {
        task: Task,
        f0: f64,
        role: ArmRole,
        side: Side,
        loading: f64,
        status: &'static str,
        eor: Option<f64>,
        median_hz: Option<f64>,
        scorer_excluded: Option<&'static str>,
        spectrum: Option<Spectrum>,
    }

    fn ball(f0: f64, role: ArmRole, loading: f64, eor: f64) -> T {
        T {
            task: Task::BallInBowl,
            f0,
            role,
            side: if role == ArmRole::Paretic {
                Side::Left
            } else {
                Side::Right
            },
            loading,
            status: "completed",
            eor: Some(eor),
            median_hz: Some(1.0),
            scorer_excluded: None,
            spectrum: None,
        }
    }

    fn nail(role: ArmRole, median_hz: f64) -> T {
        T {
            task: Task::NailAndHammer,
            f0: 0.0,
            median_hz: Some(median_hz),
            eor: Some(0.0),
            ..ball(0.0, role, 0.0, 0.0)
        }
    }

    fn input(group: Group, trials: Vec<T>) -> ReportInput {
        let trials = trials
            .into_iter()
            .enumerate()
            .map(|(i, t)| {
                let id = format!("S1-t{i:03}");
                let score = t.eor.map(|e| rpb::Score {
                    score_id: format!("{id}-standard"),
                    trial_id: id.clone(),
                    method: METHOD.into(),
                    parameters_json: r#"{"window_hz":0.6}"#.into(),
                    energy_at_resonance: e,
                    excluded: t.scorer_excluded.is_some(),
                    exclusion_reason: t.scorer_excluded.unwrap_or("").into(),
                    metrics_json: serde_json::json!({
                        "median_frequency": if t.scorer_excluded.is_some() { None } else { t.median_hz },
                        "trial": {"targets_collected": 3},
                    })
                    .to_string(),
                    ..Default::default()
                });
                TrialInput {
                    trial: rpb::Trial {
                        trial_id: id,
                        session_id: "S1".into(),
                        ordinal: i as u32,
                        conditions: Some(TrialConditions {
                            task: t.task as i32,
                            resonance_hz: t.f0,
                            side: t.side as i32,
                            arm_role: t.role as i32,
                            loading_fraction: t.loading,
                            ball: BallMotion::Moving as i32,
                            ..Default::default()
                        }),
                        status: t.status.into(),
                        task_score: 3,
                        ..Default::default()
                    },
                    score,
                    spectrum: t.spectrum,
                }
            })
            .collect();
        ReportInput {
            participant: rpb::Participant {
                participant_id: "P1".into(),
                code: "S07".into(),
                group: group as i32,
                affected_side: Side::Left as i32,
                ..Default::default()
            },
            assessment: Some(rpb::ClinicalAssessment {
                ue_fma_total: 30,
                assessed_on: "2026-12-14".into(),
                ..Default::default()
            }),
            sessions: vec![SessionInput {
                session: rpb::Session {
                    session_id: "S1".into(),
                    participant_id: "P1".into(),
                    protocol: "stroke-assessment".into(),
                    status: "completed".into(),
                    created_at: String::new(),
                },
                trials,
            }],
        }
    }

    #[test]
    fn medians_of_odd_and_even_counts() {
        assert_eq!(median(&[0.9, 0.2, 0.4]), Some(0.4));
        assert_eq!(median(&[0.9, 0.2, 0.4, 0.1]), Some(0.30000000000000004));
        assert_eq!(median(&[]), None);
    }

    #[test]
    fn counts_and_exclusions_name_their_reasons() {
        let mut aborted = ball(1.0, ArmRole::Nonparetic, 0.0, 0.5);
        aborted.status = "aborted";
        aborted.eor = None;
        let mut unscored = ball(1.0, ArmRole::Nonparetic, 0.0, 0.5);
        unscored.eor = None;
        let mut short = ball(1.0, ArmRole::Nonparetic, 0.0, 0.0);
        short.scorer_excluded = Some("under 1.25 s of valid time (0.80 s)");
        let mut inp = input(
            Group::Stroke,
            vec![
                ball(1.0, ArmRole::Nonparetic, 0.0, 0.2),
                aborted,
                unscored,
                short,
                ball(1.0, ArmRole::Nonparetic, 0.0, 0.4),
                ball(1.0, ArmRole::Nonparetic, 0.0, 0.9),
            ],
        );
        // A person's exclusion of the recording.
        inp.sessions[0].trials[4].trial.excluded = true;
        inp.sessions[0].trials[4].trial.exclusion_reason = "participant coughed".into();
        let r = build(Scope::Session, &inp);
        assert_eq!(
            r.counts,
            Counts {
                trials: 6,
                completed: 5,
                scored: 4,
                included: 2,
                excluded: 4,
                unscored: 1,
            }
        );
        let reasons: Vec<(u32, &str)> = r
            .excluded
            .iter()
            .map(|e| (e.ordinal, e.reason.as_str()))
            .collect();
        assert_eq!(
            reasons,
            vec![
                (1, "recording aborted"),
                (2, "not scored yet"),
                (
                    3,
                    "excluded by the scorer: under 1.25 s of valid time (0.80 s)"
                ),
                (4, "excluded by staff: participant coughed"),
            ]
        );
        // One condition: the included trials 0 and 5 (E@R 0.2, 0.9): median = mean = 0.55.
        assert_eq!(r.conditions.len(), 1);
        let c = &r.conditions[0];
        assert_eq!((c.trials, c.included), (6, 2));
        assert!((c.energy_at_resonance_median.unwrap() - 0.55).abs() < 1e-12);
        assert!((c.energy_at_resonance_mean.unwrap() - 0.55).abs() < 1e-12);
        assert_eq!(r.window_hz, 0.6);
        assert!(!r.trials[3].included);
        assert_eq!(r.trials[3].energy_at_resonance, None);
        assert_eq!(r.trials[0].energy_at_resonance, Some(0.2));
    }

    #[test]
    fn conditions_split_by_arm_loading_and_frequency() {
        let r = build(
            Scope::Session,
            &input(
                Group::Stroke,
                vec![
                    ball(1.5, ArmRole::Paretic, 0.35, 0.1),
                    ball(1.5, ArmRole::Paretic, 0.0, 0.3),
                    ball(1.5, ArmRole::Paretic, 0.0, 0.5),
                    ball(2.5, ArmRole::Nonparetic, 0.0, 0.6),
                    ball(1.5, ArmRole::Nonparetic, 0.35, 0.7),
                ],
            ),
        );
        let got: Vec<(f64, &str, f64, usize, Option<f64>)> = r
            .conditions
            .iter()
            .map(|c| {
                (
                    c.condition.resonance_hz.unwrap(),
                    c.condition.arm,
                    c.condition.loading_fraction,
                    c.included,
                    c.energy_at_resonance_median,
                )
            })
            .collect();
        assert_eq!(
            got,
            vec![
                (1.5, "nonparetic", 0.35, 1, Some(0.7)),
                (1.5, "paretic", 0.0, 2, Some(0.4)),
                (1.5, "paretic", 0.35, 1, Some(0.1)),
                (2.5, "nonparetic", 0.0, 1, Some(0.6)),
            ]
        );
    }

    #[test]
    fn percent_loss_combines_loading_levels_then_compares_arms() {
        // Bin 45 is 1.5 Hz; bin 15 is 0.5 Hz (outside the 0.6 Hz window).
        let with = |mut t: T, s: Spectrum| {
            t.spectrum = Some(s);
            t
        };
        let r = build(
            Scope::Session,
            &input(
                Group::Stroke,
                vec![
                    // Nonparetic: all energy at resonance at both levels: E@R 1.
                    with(ball(1.5, ArmRole::Nonparetic, 0.0, 1.0), spec(&[(45, 1.0)])),
                    with(
                        ball(1.5, ArmRole::Nonparetic, 0.35, 1.0),
                        spec(&[(45, 1.0)]),
                    ),
                    // Paretic, unloaded: two trials, 50 % at resonance each.
                    with(
                        ball(1.5, ArmRole::Paretic, 0.0, 0.5),
                        spec(&[(45, 1.0), (15, 1.0)]),
                    ),
                    with(
                        ball(1.5, ArmRole::Paretic, 0.0, 0.5),
                        spec(&[(45, 1.0), (15, 1.0)]),
                    ),
                    // Paretic, loaded: one trial, 10 % at resonance.
                    with(
                        ball(1.5, ArmRole::Paretic, 0.35, 0.1),
                        spec(&[(45, 1.0), (15, 9.0)]),
                    ),
                ],
            ),
        );
        // Levels weigh equally: paretic E@R = (0.5 + 0.1) / 2 = 0.3; loss = (1 - 0.3)/1 = 70 %.
        assert_eq!(r.percent_loss.len(), 1);
        let p = &r.percent_loss[0];
        assert_eq!((p.paretic_trials, p.nonparetic_trials), (3, 2));
        assert!((p.energy_at_resonance_paretic.unwrap() - 0.3).abs() < 1e-12);
        assert!((p.energy_at_resonance_nonparetic.unwrap() - 1.0).abs() < 1e-12);
        assert!((p.percent_loss.unwrap() - 70.0).abs() < 1e-9);
        // The nonparetic peak sits at resonance: included.
        assert_eq!(r.inclusion.len(), 1);
        let i = r.inclusion[0].check.as_ref().unwrap();
        assert!(i.included, "{i:?}");
        assert_eq!(r.inclusion[0].reference_arm, "nonparetic");
        // The paretic unloaded condition's aggregate spectrum holds both trials.
        let c = r
            .conditions
            .iter()
            .find(|c| c.condition.arm == "paretic" && c.condition.loading_fraction == 0.0)
            .unwrap();
        assert_eq!(c.spectrum_trials, 2);
        assert!((c.energy_at_resonance_aggregate.unwrap() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_shifted_nonparetic_peak_fails_the_inclusion_check() {
        let mut t = ball(2.5, ArmRole::Nonparetic, 0.0, 0.1);
        // 2.0 Hz (bin 60): inside the search region, outside 2.5 +- 0.3.
        t.spectrum = Some(spec(&[(60, 1.0)]));
        let r = build(Scope::Session, &input(Group::Stroke, vec![t]));
        let i = r.inclusion[0].check.as_ref().unwrap();
        assert!(!i.included);
        assert!((i.peak_frequency_hz.unwrap() - 2.0).abs() < 1e-9);
        // No paretic trial: no percent loss row at all.
        assert!(r.percent_loss.is_empty());
    }

    #[test]
    fn nail_and_hammer_median_frequency_by_arm() {
        let mut excluded = nail(ArmRole::Paretic, 9.0);
        excluded.scorer_excluded = Some("constant force");
        let r = build(
            Scope::Session,
            &input(
                Group::Stroke,
                vec![
                    nail(ArmRole::Nonparetic, 2.1),
                    nail(ArmRole::Paretic, 1.6),
                    nail(ArmRole::Nonparetic, 1.9),
                    nail(ArmRole::Paretic, 1.8),
                    nail(ArmRole::Paretic, 1.7),
                    excluded,
                    nail(ArmRole::Nonparetic, 2.4),
                ],
            ),
        );
        let got: Vec<(&str, usize, Option<f64>)> = r
            .median_frequency
            .iter()
            .map(|m| (m.arm, m.trials, m.median_hz))
            .collect();
        assert_eq!(
            got,
            vec![("nonparetic", 3, Some(2.1)), ("paretic", 4, Some(1.7))]
        );
        // Nail-and-hammer has no resonance: no energy@resonance, no inclusion rows.
        assert!(r.trials.iter().all(|t| t.energy_at_resonance.is_none()));
        assert!(r.inclusion.is_empty());
        assert_eq!(r.trials[0].condition.ball, "-");
    }

    #[test]
    fn the_participant_report_covers_every_session() {
        let mut inp = input(Group::Stroke, vec![ball(1.0, ArmRole::Paretic, 0.0, 0.4)]);
        let mut second = inp.sessions[0].clone();
        second.session.session_id = "S2".into();
        second.trials[0].trial.session_id = "S2".into();
        second.trials[0].trial.trial_id = "S2-t000".into();
        second.trials[0].score.as_mut().unwrap().energy_at_resonance = 0.6;
        inp.sessions.push(second);
        let r = build(Scope::Participant, &inp);
        assert_eq!(r.sessions.len(), 2);
        assert_eq!(r.counts.trials, 2);
        assert!((r.conditions[0].energy_at_resonance_median.unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(r.participant.ue_fma_total, Some(30));
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["scope"], "participant");
        assert_eq!(v["participant"]["code"], "S07");
        assert_eq!(v["trials"][1]["session_id"], "S2");
    }

    #[test]
    fn the_html_is_one_self_contained_page_with_every_section() {
        let mut t = ball(1.5, ArmRole::Nonparetic, 0.0, 0.8);
        t.spectrum = Some(spec(&[(45, 4.0), (15, 1.0)]));
        let mut p = ball(1.5, ArmRole::Paretic, 0.0, 0.2);
        p.spectrum = Some(spec(&[(45, 1.0), (15, 4.0)]));
        let mut bad = ball(1.5, ArmRole::Paretic, 0.0, 0.0);
        bad.scorer_excluded = Some("under 1.25 s of valid time <script>");
        let r = build(
            Scope::Session,
            &input(Group::Stroke, vec![t, p, bad, nail(ArmRole::Paretic, 1.7)]),
        );
        let page = super::super::html::render(&r);
        for needle in [
            "<!DOCTYPE html>",
            "Inclusion check",
            "Percent loss in function",
            "Energy@resonance by arm, loading and frequency",
            "Aggregate spectra per condition",
            "Median frequency (nail-and-hammer)",
            "Excluded trials (1)",
            "<polyline",
            "stroke-dasharray",
            "75.0 %",
        ] {
            assert!(page.contains(needle), "missing {needle:?}");
        }
        // Nothing loaded from elsewhere, and reasons are escaped.
        assert!(!page.contains("<script"));
        assert!(page.contains("&lt;script&gt;"));
        for link in ["src=", "href=", "@import", "url("] {
            assert!(!page.contains(link), "{link}");
        }
    }
}
