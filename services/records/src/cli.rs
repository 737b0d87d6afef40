//! `dyad records ...`: the records store from the command line, opened directly (no service
//! running): CSV export of trials or scores, and erasure of one participant on request.
//! Both are audited like the RPCs, under `--actor` (a pseudonymous staff id, never a name).
//!
//! The lead wires [`Command`] as `dyad records` and calls [`run`].

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use dyad_kit::auth::{Caller, Role};

use crate::store::{ExportScope, ExportWhat, Store};

/// The records database's file name inside a data directory (as `dyad up` lays it out).
pub const DB_FILE: &str = "records.db";

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Export the trials or scores of a session or of a participant as CSV (header row, one
    /// row per trial or score).
    Export(ExportArgs),
    /// Erase every record of one participant (trials, samples, scores, calibrations,
    /// sessions, assessments); prints the rows removed per table as JSON.
    Erase(EraseArgs),
}

/// Which role's view an export gets.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ViewRole {
    Clinician,
    Researcher,
    Admin,
}

impl From<ViewRole> for Role {
    fn from(r: ViewRole) -> Role {
        match r {
            ViewRole::Clinician => Role::Clinician,
            ViewRole::Researcher => Role::Researcher,
            ViewRole::Admin => Role::Admin,
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The platform's data directory (holds records.db).
    #[arg(long)]
    pub data_dir: PathBuf,
    /// Export one session ...
    #[arg(
        long,
        required_unless_present = "participant",
        conflicts_with = "participant"
    )]
    pub session: Option<String>,
    /// ... or every session of one participant.
    #[arg(long)]
    pub participant: Option<String>,
    /// What to export.
    #[arg(long, value_parser = ["trials", "scores"])]
    pub what: String,
    /// Where to write the CSV; "-" is stdout. A file appears only once the export is
    /// complete (written beside it, then renamed).
    #[arg(long, default_value = "-")]
    pub output: PathBuf,
    /// The pseudonymous staff id the audit log records for this export.
    #[arg(long, default_value = "local-cli")]
    pub actor: String,
    /// The view exported: researcher gives the pseudonymous one (docs/records.md).
    #[arg(long, value_enum, default_value = "clinician")]
    pub role: ViewRole,
}

#[derive(Debug, clap::Args)]
pub struct EraseArgs {
    /// The platform's data directory (holds records.db).
    #[arg(long)]
    pub data_dir: PathBuf,
    /// The participant to erase.
    #[arg(long)]
    pub participant: String,
    /// The pseudonymous id of the administrator erasing (recorded in the audit log).
    #[arg(long, default_value = "local-cli")]
    pub actor: String,
}

/// Runs one `dyad records` command.
pub async fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Export(a) => export(a).await,
        Command::Erase(a) => erase(a).await,
    }
}

async fn open(data_dir: &Path) -> anyhow::Result<Store> {
    let path = data_dir.join(DB_FILE);
    anyhow::ensure!(
        path.exists(),
        "no records database at {} (is --data-dir the platform's data directory?)",
        path.display()
    );
    Store::open(&path).await
}

async fn export(a: ExportArgs) -> anyhow::Result<()> {
    let store = open(&a.data_dir).await?;
    let caller = Caller {
        actor: a.actor.clone(),
        role: a.role.into(),
    };
    dyad_kit::validate::client_id("--actor", &caller.actor)?;
    let scope = match (&a.session, &a.participant) {
        (Some(s), None) => ExportScope::Session(s),
        (None, Some(p)) => ExportScope::Participant(p),
        _ => anyhow::bail!("give exactly one of --session and --participant"),
    };
    let what = ExportWhat::parse("--what", &a.what)?;
    let pseudonymous = crate::view::pseudonymous(&caller);
    let mut chunks = store.export_csv(&caller, scope, what, pseudonymous).await?;

    let to_stdout = a.output.as_os_str() == "-";
    let partial = a.output.with_extension("csv.partial");
    let mut out: Box<dyn Write> = if to_stdout {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(std::io::BufWriter::new(
            std::fs::File::create(&partial)
                .with_context(|| format!("cannot create {}", partial.display()))?,
        ))
    };
    let written = async {
        while let Some(chunk) = chunks.recv().await {
            out.write_all(&chunk?)?;
        }
        out.flush()?;
        anyhow::Ok(())
    }
    .await;
    drop(out);
    store.close().await;
    if to_stdout {
        return written;
    }
    match written {
        Ok(()) => std::fs::rename(&partial, &a.output)
            .with_context(|| format!("cannot write {}", a.output.display())),
        Err(e) => {
            // Nothing half-written is left where the export was asked for.
            let _ = std::fs::remove_file(&partial);
            Err(e)
        }
    }
}

async fn erase(a: EraseArgs) -> anyhow::Result<()> {
    println!("{}", erase_json(&a).await?);
    Ok(())
}

/// Erases the participant from the records database in the data directory; what was erased
/// as one JSON object (`participant_id`, `erased_at`, `rows_erased` per table).
pub async fn erase_json(a: &EraseArgs) -> anyhow::Result<serde_json::Value> {
    let store = open(&a.data_dir).await?;
    let caller = Caller {
        actor: a.actor.clone(),
        role: Role::Admin,
    };
    dyad_kit::validate::client_id("--actor", &caller.actor)?;
    let erased = store.erase_participant(&caller, &a.participant).await;
    store.close().await;
    let erased = erased?;
    let rows: serde_json::Map<String, serde_json::Value> = erased
        .rows_erased
        .iter()
        .map(|(t, n)| ((*t).to_string(), (*n).into()))
        .collect();
    Ok(serde_json::json!({
        "participant_id": erased.participant_id,
        "erased_at": erased.erased_at,
        "rows_erased": rows,
    }))
}
