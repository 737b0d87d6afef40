//! Structured logging, filtered by `DYAD_LOG` or `RUST_LOG` (e.g. `info`,
//! `dyad_records=debug`; `DYAD_LOG` wins when both are set).
//!
//! Servers (`dyad serve`, `dyad up`) log to stderr. Commands a person reads (`dyad demo`,
//! `simulate`, `score`, `stats`) keep the terminal for their results: the demo logs to a file
//! in its data directory, the others log nothing, unless `--verbose` or one of the variables
//! asks for the logs on stderr.

use std::path::Path;

/// Where log lines go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sink<'a> {
    /// Standard error, at `info` unless a variable says otherwise.
    Stderr,
    /// Appended to this file, at `info` unless a variable says otherwise.
    File(&'a Path),
    /// Nowhere.
    Off,
}

/// The filter a person asked for through `DYAD_LOG` or `RUST_LOG`, if any.
pub fn requested_filter() -> Option<String> {
    ["DYAD_LOG", "RUST_LOG"]
        .into_iter()
        .find_map(|k| std::env::var(k).ok().filter(|v| !v.trim().is_empty()))
}

/// Installs the global subscriber on stderr once; later calls are no-ops (tests start many
/// servers).
pub fn init() {
    // Stderr never fails to open.
    let _ = init_to(Sink::Stderr);
}

/// Installs the global subscriber for `sink` once; later calls are no-ops. Fails only when the
/// log file cannot be opened.
pub fn init_to(sink: Sink<'_>) -> std::io::Result<()> {
    let filter = |default: &str| {
        requested_filter()
            .and_then(|f| tracing_subscriber::EnvFilter::try_new(f).ok())
            .unwrap_or_else(|| tracing_subscriber::EnvFilter::new(default))
    };
    match sink {
        Sink::Stderr => {
            let _ = tracing_subscriber::fmt()
                .with_env_filter(filter("info"))
                .with_writer(std::io::stderr)
                // Colour only for a person at a terminal; log files and CI get plain text.
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
                .with_target(true)
                .try_init();
        }
        Sink::File(path) => {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)?;
            let _ = tracing_subscriber::fmt()
                .with_env_filter(filter("info"))
                .with_writer(std::sync::Mutex::new(file))
                .with_ansi(false)
                .with_target(true)
                .try_init();
        }
        Sink::Off => {}
    }
    Ok(())
}
