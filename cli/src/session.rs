//! `dyad session run`: one visit of a study protocol for a (simulated) participant, through
//! the gateway of a local platform, with a progress bar on stderr and the session summary as
//! one JSON object on stdout. The same `--session` again resumes it.

use std::io::Write;
use std::path::{Path, PathBuf};

use dyad_kit::auth::{Role, bearer_request};
use dyad_kit::tokens::Secret;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::Group;
use dyad_proto::names::Named;

use crate::platform;

/// File (in the data directory) of the clinician token `dyad session` calls with.
pub const SESSION_TOKEN_FILE: &str = "session-clinician.token";

/// The `dyad session` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Run (or resume) one visit of a protocol for a simulated participant and print the
    /// session summary as JSON (session_id, status, planned, stored, report_html).
    Run(RunArgs),
}

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Data directory of the platform (records.db, gateway.db, reports/).
    #[arg(long, default_value = "dyad-data")]
    pub data_dir: PathBuf,
    /// A shipped protocol (able-bodied-validation, stroke-assessment) or a protocol file.
    #[arg(long)]
    pub protocol: String,
    /// Pseudonymous code of the participant (also their id); enrolled if new.
    #[arg(long)]
    pub participant: String,
    #[arg(long, value_parser = group_arg)]
    pub group: Group,
    /// UE-FMA total (0-66) of a stroke survivor.
    #[arg(long, default_value_t = 40,
        value_parser = clap::value_parser!(u32).range(0..=i64::from(dyad_proto::study::MAX_UE_FMA)))]
    pub fma: u32,
    /// Visit of the protocol, 1-based.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub visit: u32,
    /// Session id: a new one when absent; an existing one resumes.
    #[arg(long)]
    pub session: Option<String>,
    /// Seed of the simulated participant and of the trial order.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn group_arg(v: &str) -> Result<Group, String> {
    Group::from_name(v).ok_or_else(|| {
        let names: Vec<&str> = Group::NAMES.iter().map(|(_, n)| *n).collect();
        format!("must be one of {}", names.join(", "))
    })
}

/// Runs a `dyad session` command.
pub async fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Run(args) => {
            let out = run_visit(&args).await?;
            println!("{}", serde_json::to_string(&out)?);
            Ok(())
        }
    }
}

/// The protocol fields of a request: a shipped name, or a file's text.
fn protocol_fields(arg: &str) -> anyhow::Result<(String, String)> {
    if dyad_gateway::protocol::Protocol::shipped(arg).is_some() {
        return Ok((arg.to_string(), String::new()));
    }
    let path = Path::new(arg);
    if !path.exists() {
        anyhow::bail!(
            "--protocol {arg:?}: no shipped protocol of that name ({}) and no such file",
            dyad_gateway::protocol::Protocol::shipped_names().join(", ")
        );
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read protocol file {}: {e}", path.display()))?;
    Ok((String::new(), text))
}

/// Starts the platform, runs the visit, stops the platform; returns the JSON summary.
pub async fn run_visit(args: &RunArgs) -> anyhow::Result<serde_json::Value> {
    let (protocol, protocol_toml) = protocol_fields(&args.protocol)?;
    let cfg = platform::Config::loopback(&args.data_dir).with_tokens()?;
    let (_, token) = dyad_kit::tokens::local_token(
        &args.data_dir,
        SESSION_TOKEN_FILE,
        Role::Clinician,
        "session-clinician",
    )?;
    let p = platform::start(cfg).await?;
    let result = drive(&p, args, protocol, protocol_toml, &token).await;
    let stopped = p.stop().await;
    let summary = result?;
    stopped?;
    let report = dyad_gateway::report::report_path(&args.data_dir, &summary.session_id);
    Ok(serde_json::json!({
        "session_id": summary.session_id,
        "status": summary.status,
        "state": summary.state,
        "reason": summary.reason,
        "protocol": summary.protocol,
        "visit": summary.visit,
        "planned": summary.planned,
        "stored": summary.stored,
        "report_html": report.display().to_string(),
    }))
}

async fn drive(
    p: &platform::Platform,
    args: &RunArgs,
    protocol: String,
    protocol_toml: String,
    token: &Secret,
) -> anyhow::Result<pb::SessionSummary> {
    let mut clinic = pb::clinic_client::ClinicClient::connect(p.url("gateway")).await?;
    let enrol = crate::demo::simulated_enrolment(
        &args.participant,
        &args.participant,
        args.group,
        args.fma,
    );
    clinic
        .enrol_participant(bearer_request(token, enrol))
        .await?;
    // A new session's id: unique per run, so a crash can be resumed with --session.
    let session_id = args.session.clone().unwrap_or_else(|| {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        format!("S-{nanos:x}")
    });
    let mut events = clinic
        .run_session(bearer_request(
            token,
            pb::RunSessionRequest {
                session_id: session_id.clone(),
                participant_id: args.participant.clone(),
                seed: args.seed,
                protocol,
                protocol_toml,
                visit: args.visit,
                ..Default::default()
            },
        ))
        .await?
        .into_inner();
    let mut bar: Option<dyad_kit::progress::Bar> = None;
    let mut stderr = std::io::stderr();
    loop {
        let ev = match events.message().await {
            Ok(Some(ev)) => ev,
            Ok(None) => break,
            Err(status) => {
                if let Some(b) = bar.as_mut() {
                    b.finish();
                }
                // A pause or an abort: the summary says where it stopped and why.
                let s = clinic
                    .get_session_summary(bearer_request(
                        token,
                        pb::GetSessionSummaryRequest {
                            session_id: session_id.clone(),
                            include_plan: false,
                        },
                    ))
                    .await?
                    .into_inner();
                writeln!(stderr, "{}", status.message())?;
                return Ok(s);
            }
        };
        let bar =
            bar.get_or_insert_with(|| dyad_kit::progress::Bar::new(u64::from(ev.total), "trials"));
        match ev.event {
            Some(pb::session_event::Event::TrialStored(t)) => {
                bar.set(u64::from(ev.done), &t.trial_id);
            }
            Some(pb::session_event::Event::StateChanged(c)) => {
                bar.set(u64::from(ev.done), &c.state);
            }
            Some(pb::session_event::Event::StepDone(s)) => {
                let kind = s.step.map(|s| s.kind).unwrap_or_default();
                bar.set(u64::from(ev.done), &kind);
            }
            Some(pb::session_event::Event::Summary(s)) => {
                bar.finish();
                return Ok(s);
            }
            None => {}
        }
    }
    anyhow::bail!("the gateway ended the session stream without a summary")
}
