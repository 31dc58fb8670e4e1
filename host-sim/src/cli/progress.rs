//! The progress line of the commands that fly many cases on several threads (`sweep`,
//! `campaign`): on a terminal one line updated in place, otherwise a line every 10 %; cases
//! finish out of order, so the last count shown is kept.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::Instant;

/// Prints `line(done, total, elapsed_s)` on stderr as cases finish (nothing when `quiet`).
pub struct Progress<F> {
    show: bool,
    tty: bool,
    started: Instant,
    shown: Mutex<usize>,
    line: F,
}

impl<F: Fn(usize, usize, f64) -> String + Sync> Progress<F> {
    /// Starts the clock.
    pub fn new(quiet: bool, line: F) -> Self {
        Self {
            show: !quiet,
            tty: std::io::stderr().is_terminal(),
            started: Instant::now(),
            shown: Mutex::new(0),
            line,
        }
    }

    /// `done` of `total` cases have finished.
    pub fn report(&self, done: usize, total: usize) {
        if !self.show {
            return;
        }
        let mut last = self
            .shown
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let due = if self.tty {
            done > *last
        } else {
            done * 10 / total.max(1) > *last * 10 / total.max(1)
        };
        if !due {
            return;
        }
        *last = done;
        let line = (self.line)(done, total, self.started.elapsed().as_secs_f64());
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r{line}    ");
        } else {
            let _ = writeln!(err, "{line}");
        }
    }

    /// Ends the updating line on a terminal.
    pub fn finish(&self) {
        if self.show && self.tty {
            eprintln!();
        }
    }

    /// Seconds since [`Progress::new`].
    pub fn elapsed_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}
