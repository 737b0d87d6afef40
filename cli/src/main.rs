//! The `dyad` command: see `dyad --help`.

use std::process::ExitCode;

fn main() -> ExitCode {
    match dyad_cli::cli::main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The chain of causes, one line, without a backtrace: these are users' errors
            // (a bad flag value, a missing file, a refused request), not crashes.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
