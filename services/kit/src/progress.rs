//! A progress bar on stderr for long commands (`dyad demo`, training, planning), drawn only
//! when stderr is a terminal: redirected output and CI logs stay clean.

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// Width of the bar itself, in characters.
const WIDTH: usize = 30;

/// A progress bar over `total` steps. Drawn in place on a terminal, silent otherwise.
#[derive(Debug)]
pub struct Bar {
    total: u64,
    done: u64,
    label: String,
    started: Instant,
    draw: bool,
}

impl Bar {
    /// A bar over `total` steps, labelled `label` ("trials", "episodes"...).
    pub fn new(total: u64, label: &str) -> Self {
        Bar {
            total,
            done: 0,
            label: label.into(),
            started: Instant::now(),
            draw: std::io::stderr().is_terminal(),
        }
    }

    /// Whether the bar is drawn (stderr is a terminal). Commands print a line per step to
    /// stdout instead when it is not, for scripts that follow their progress.
    pub fn is_drawn(&self) -> bool {
        self.draw
    }

    /// Sets the number of finished steps and redraws with `note` after the count.
    pub fn set(&mut self, done: u64, note: &str) {
        self.done = done.min(self.total);
        if self.draw {
            let line = render(
                self.done,
                self.total,
                &self.label,
                self.started.elapsed().as_secs_f64(),
                note,
            );
            let mut err = std::io::stderr().lock();
            // A failed write to a terminal is not worth failing the command for.
            let _ = write!(err, "\r\x1b[2K{line}");
            let _ = err.flush();
        }
    }

    /// Clears the bar's line, leaving the terminal as it was.
    pub fn finish(&mut self) {
        if self.draw {
            let mut err = std::io::stderr().lock();
            let _ = write!(err, "\r\x1b[2K");
            let _ = err.flush();
            self.draw = false;
        }
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.finish();
    }
}

/// One line of the bar: `[#########-----------] 3/16 trials 12 s  note`.
pub fn render(done: u64, total: u64, label: &str, elapsed_s: f64, note: &str) -> String {
    let filled = if total == 0 {
        WIDTH
    } else {
        // `done <= total`, so the product fits and the quotient is at most WIDTH.
        (done.min(total) as u128 * WIDTH as u128 / total as u128) as usize
    };
    let bar: String = "#".repeat(filled) + &"-".repeat(WIDTH - filled);
    let mut line = format!("[{bar}] {done}/{total} {label} {elapsed_s:.0} s");
    if !note.is_empty() {
        line.push_str("  ");
        line.push_str(note);
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_fraction_count_and_note() {
        assert_eq!(
            render(0, 4, "trials", 0.2, ""),
            format!("[{}] 0/4 trials 0 s", "-".repeat(WIDTH))
        );
        let half = render(2, 4, "trials", 12.4, "left arm");
        assert!(
            half.starts_with(&format!("[{}{}]", "#".repeat(15), "-".repeat(15))),
            "{half}"
        );
        assert!(half.ends_with("2/4 trials 12 s  left arm"), "{half}");
        assert!(render(9, 4, "x", 0.0, "").starts_with(&format!("[{}]", "#".repeat(WIDTH))));
        assert!(render(0, 0, "x", 0.0, "").starts_with(&format!("[{}]", "#".repeat(WIDTH))));
    }

    #[test]
    fn a_bar_off_a_terminal_draws_nothing_and_counts() {
        let mut b = Bar::new(3, "steps");
        b.draw = false;
        b.set(5, "");
        assert_eq!(b.done, 3, "capped at the total");
        b.finish();
    }
}
