//! `dyad token`: issue, list and revoke the bearer tokens of a data directory.

use std::path::PathBuf;

use clap::Subcommand;
use dyad_kit::auth::Role;

/// A role by name.
fn role_arg(v: &str) -> Result<Role, String> {
    Role::parse(v).ok_or_else(|| "must be clinician, researcher or admin".to_string())
}

#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Issue a token and print it once on stdout (only its SHA-256 is kept).
    Create {
        #[arg(long, env = "DYAD_DATA_DIR", default_value = "dyad-data")]
        data_dir: PathBuf,
        #[arg(long, value_parser = role_arg)]
        role: Role,
        /// Pseudonymous label written into audit logs as the actor (never a person's name);
        /// default `<role>-<id>`.
        #[arg(long)]
        name: Option<String>,
    },
    /// Make the data directory ready for services in separate processes or containers: the
    /// shared service token (`service.token`) and a first admin token (`local-admin.token`),
    /// each created only when missing. Prints the admin token's path.
    Init {
        #[arg(long, env = "DYAD_DATA_DIR", default_value = "dyad-data")]
        data_dir: PathBuf,
    },
    /// List the tokens (id, role, label, created), never the tokens themselves.
    List {
        #[arg(long, env = "DYAD_DATA_DIR", default_value = "dyad-data")]
        data_dir: PathBuf,
    },
    /// Revoke a token by its id (as `list` shows it); running services refuse it at once.
    Revoke {
        #[arg(long, env = "DYAD_DATA_DIR", default_value = "dyad-data")]
        data_dir: PathBuf,
        id: String,
    },
}

pub fn run(cmd: &TokenCommand) -> anyhow::Result<()> {
    match cmd {
        TokenCommand::Create {
            data_dir,
            role,
            name,
        } => {
            std::fs::create_dir_all(data_dir).map_err(|e| {
                anyhow::anyhow!("cannot create data dir {}: {e}", data_dir.display())
            })?;
            let label = match name {
                Some(n) => n.clone(),
                None => format!(
                    "{}-{}",
                    role.as_str(),
                    &dyad_kit::tokens::Secret::generate().expose()[5..13]
                ),
            };
            let (secret, entry) = dyad_kit::tokens::create(data_dir, *role, &label)?;
            println!("{}", secret.expose());
            eprintln!(
                "token {} for {} ({}) added to {}; it is shown only now",
                entry.id,
                entry.label,
                role.as_str(),
                data_dir.join(dyad_kit::tokens::TOKENS_FILE).display()
            );
            Ok(())
        }
        TokenCommand::Init { data_dir } => {
            dyad_kit::tokens::init_service_token(data_dir)?;
            let (path, _) = crate::platform::local_token(data_dir)?;
            println!("{}", path.display());
            Ok(())
        }
        TokenCommand::List { data_dir } => {
            for e in dyad_kit::tokens::list(data_dir)? {
                println!(
                    "{}\t{}\t{}\t{}",
                    e.id,
                    e.role.as_str(),
                    e.label,
                    e.created_unix
                );
            }
            Ok(())
        }
        TokenCommand::Revoke { data_dir, id } => {
            if dyad_kit::tokens::revoke(data_dir, id)? {
                eprintln!("token {id} revoked");
                Ok(())
            } else {
                anyhow::bail!("no token with id {id:?} in {}", data_dir.display())
            }
        }
    }
}
