//! `dyad demo`: a whole clinic session for a simulated participant over the real platform.

use std::io::Write;
use std::path::PathBuf;

use dyad_kit::auth::{Role, bearer_request};
use dyad_kit::tokens::Secret;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{ArmRole, Group, Side};
use dyad_proto::names::Named;

use crate::platform;

/// The demo's log file, in its data directory.
pub const LOG_FILE: &str = "dyad.log";

/// What the demo runs.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub data_dir: PathBuf,
    /// Pseudonymous code of the simulated participant.
    pub participant_code: String,
    pub group: Group,
    /// UE-FMA total for stroke survivors (0-66).
    pub ue_fma: u32,
    pub repetitions: u32,
    pub seed: u64,
    pub haptics: bool,
}

/// File (in the data directory) of the clinician token the demo creates and calls with.
pub const DEMO_TOKEN_FILE: &str = "demo-clinician.token";

/// The demo's clinician token (label `demo-clinician`), created on first use.
pub fn demo_token(data_dir: &std::path::Path) -> anyhow::Result<(PathBuf, Secret)> {
    Ok(dyad_kit::tokens::local_token(
        data_dir,
        DEMO_TOKEN_FILE,
        Role::Clinician,
        "demo-clinician",
    )?)
}

/// An arm as the table shows it: its side, and its role when it has one ("left (paretic)").
/// The enrolment of a simulated participant: right-handed, 58 years old; a stroke survivor
/// is affected on the left, 4 years since the stroke, with upper-extremity FMA `fma`.
pub fn simulated_enrolment(
    participant_id: &str,
    code: &str,
    group: Group,
    fma: u32,
) -> pb::EnrolParticipantRequest {
    let stroke = group == Group::Stroke;
    pb::EnrolParticipantRequest {
        participant_id: participant_id.to_string(),
        code: code.to_string(),
        group: group as i32,
        age: 58,
        sex: String::new(),
        dominant_hand: Side::Right as i32,
        affected_side: if stroke {
            Side::Left as i32
        } else {
            Side::Unspecified as i32
        },
        years_since_stroke: if stroke { 4.0 } else { 0.0 },
        ue_fma_total: if stroke { fma } else { 0 },
    }
}

fn arm_label(side: i32, role: i32) -> String {
    match ArmRole::try_from(role) {
        Ok(ArmRole::Unaffected) => Side::name_of(side).to_string(),
        _ => format!("{} ({})", Side::name_of(side), ArmRole::name_of(role)),
    }
}

/// Writes the session table: trial, arm, resonance, energy@resonance (the QADR score) and
/// the task's own score (targets collected).
pub fn write_table(out: &mut impl Write, s: &pb::SessionSummary) -> std::io::Result<()> {
    writeln!(
        out,
        "{:<22} {:<16} {:>12} {:>17} {:>10}  note",
        "trial", "arm", "resonance_hz", "energy@resonance", "task_score"
    )?;
    for t in &s.trials {
        let arm = arm_label(t.side, t.arm_role);
        let note = if t.excluded {
            format!("excluded: {}", t.exclusion_reason)
        } else {
            String::new()
        };
        writeln!(
            out,
            "{:<22} {:<16} {:>12.2} {:>17.4} {:>10}  {note}",
            t.trial_id, arm, t.resonance_hz, t.energy_at_resonance, t.targets_collected
        )?;
    }
    write_condition_means(out, s)
}

/// Writes the mean energy@resonance of the scored trials per resonance and arm: the
/// comparison a researcher looks for first (peaks at resonance, paretic vs nonparetic).
pub fn write_condition_means(out: &mut impl Write, s: &pb::SessionSummary) -> std::io::Result<()> {
    let mut resonances: Vec<f64> = s.trials.iter().map(|t| t.resonance_hz).collect();
    resonances.sort_by(f64::total_cmp);
    resonances.dedup();
    let arms = [Side::Left, Side::Right];
    writeln!(out, "\nmean energy@resonance (scored trials)")?;
    write!(out, "{:>12}", "resonance_hz")?;
    for side in arms {
        write!(out, " {:>16}", side.name())?;
    }
    writeln!(out)?;
    for f in resonances {
        write!(out, "{f:>12.2}")?;
        for side in arms {
            let e: Vec<f64> = s
                .trials
                .iter()
                .filter(|t| t.resonance_hz == f && t.side == side as i32 && !t.excluded)
                .map(|t| t.energy_at_resonance)
                .collect();
            if e.is_empty() {
                write!(out, " {:>16}", "-")?;
            } else {
                let mean = e.iter().sum::<f64>() / e.len() as f64;
                write!(out, " {:>11.4} (n={})", mean, e.len())?;
            }
        }
        writeln!(out)?;
    }
    Ok(())
}

/// Starts the platform, enrols the participant, runs the session through the gateway's
/// clinic API and prints progress and the table to stdout.
pub async fn run(opts: DemoOptions) -> anyhow::Result<pb::SessionSummary> {
    let cfg = platform::Config::loopback(&opts.data_dir).with_tokens()?;
    let (token_file, token) = demo_token(&opts.data_dir)?;
    let p = platform::start(cfg).await?;
    eprintln!(
        "clinic page {} while the demo runs (token in {})",
        p.page_url(),
        token_file.display()
    );
    let result = drive(&p, &opts, &token).await;
    if result.is_ok() {
        eprintln!(
            "the demo called the platform with the clinician token in {}",
            token_file.display()
        );
    }
    let stopped = p.stop().await;
    let summary = result?;
    stopped?;
    Ok(summary)
}

async fn drive(
    p: &platform::Platform,
    opts: &DemoOptions,
    token: &Secret,
) -> anyhow::Result<pb::SessionSummary> {
    let mut clinic = pb::clinic_client::ClinicClient::connect(p.url("gateway")).await?;
    let participant_id = format!("demo-{}", opts.participant_code);
    let request = simulated_enrolment(
        &participant_id,
        &opts.participant_code,
        opts.group,
        opts.ue_fma,
    );
    let enrol = clinic
        .enrol_participant(bearer_request(token, request))
        .await?
        .into_inner();
    let mut stdout = std::io::stdout();
    writeln!(
        stdout,
        "participant {participant_id} ({}){}",
        if opts.group == Group::Stroke {
            format!("{}, UE-FMA {}", opts.group.name(), opts.ue_fma)
        } else {
            opts.group.name().to_string()
        },
        if enrol.created {
            ", enrolled now"
        } else {
            ", already enrolled"
        }
    )?;
    let mut events = clinic
        .run_session(bearer_request(
            token,
            pb::RunSessionRequest {
                session_id: String::new(),
                participant_id,
                repetitions: opts.repetitions,
                resonances_hz: vec![],
                seed: opts.seed,
                window_hz: 0.0,
                haptics: opts.haptics,
                ..Default::default()
            },
        ))
        .await?
        .into_inner();
    stdout.flush()?;
    let mut bar: Option<dyad_kit::progress::Bar> = None;
    while let Some(ev) = events.message().await? {
        match ev.event {
            Some(pb::session_event::Event::TrialStored(t)) => {
                let bar = bar.get_or_insert_with(|| {
                    dyad_kit::progress::Bar::new(u64::from(ev.total), "trials")
                });
                let note = format!(
                    "{} ({} arm, {:.2} Hz)",
                    t.trial_id,
                    Side::name_of(t.side),
                    t.resonance_hz
                );
                if bar.is_drawn() {
                    bar.set(u64::from(ev.done), &note);
                } else {
                    // Off a terminal, one line per trial, for scripts that follow it.
                    writeln!(stdout, "[{:>2}/{}] stored trial {note}", ev.done, ev.total)?;
                    stdout.flush()?;
                }
            }
            Some(pb::session_event::Event::Summary(s)) => {
                if let Some(b) = bar.as_mut() {
                    b.finish();
                }
                writeln!(
                    stdout,
                    "\nsession {} {}: {} trials",
                    s.session_id,
                    s.status,
                    s.trials.len()
                )?;
                write_table(&mut stdout, &s)?;
                writeln!(stdout, "records: {}", p.records_db.display())?;
                return Ok(s);
            }
            // The demo block has no calibration, training or breaks to show.
            Some(
                pb::session_event::Event::StepDone(_) | pb::session_event::Event::StateChanged(_),
            )
            | None => {}
        }
    }
    anyhow::bail!("the gateway ended the session stream without a summary")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(id: &str, side: Side, f: f64, e: f64, excluded: bool) -> pb::TrialRow {
        pb::TrialRow {
            trial_id: id.into(),
            side: side as i32,
            arm_role: ArmRole::Unaffected as i32,
            resonance_hz: f,
            energy_at_resonance: e,
            excluded,
            ..Default::default()
        }
    }

    #[test]
    fn table_and_condition_means() {
        let s = pb::SessionSummary {
            session_id: "S".into(),
            trials: vec![
                row("S-t000", Side::Left, 1.0, 0.2, false),
                row("S-t001", Side::Left, 1.0, 0.4, false),
                row("S-t002", Side::Right, 1.0, 0.9, true),
                row("S-t003", Side::Right, 2.5, 0.1, false),
            ],
            ..Default::default()
        };
        let mut out = Vec::new();
        write_table(&mut out, &s).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("excluded: "), "{text}");
        let means: Vec<&str> = text
            .lines()
            .skip_while(|l| !l.starts_with("mean"))
            .collect();
        // Excluded trials do not count; a condition with none scored shows "-".
        assert!(
            means[2].contains("0.3000 (n=2)") && means[2].trim_end().ends_with('-'),
            "{}",
            means[2]
        );
        assert!(means[3].contains("0.1000 (n=1)"), "{}", means[3]);
    }
}
