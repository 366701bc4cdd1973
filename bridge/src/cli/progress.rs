//! The one progress style of the long commands (`simulate`, `record`, `hil`, `study`,
//! `calibrate`): sim time done of all, real-time factor, elapsed and ETA, on stderr when it is
//! a terminal and nowhere else; and `run`'s one live status line. The library reports where it
//! stands ([`bridge::progress`]); only this draws.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use bridge::progress::SimProgress;

/// A command shows its bar once it has run this long: a quick one stays quiet.
pub const SHOW_AFTER: Duration = Duration::from_secs(1);

/// Sim time is counted in microseconds on the bar.
const UNITS_PER_S: f64 = 1e6;

/// A bar over sim time, drawn only on a terminal, and only once `show_after` of wall time has
/// passed (so a quick command stays quiet).
pub struct SimBar {
    bar: ProgressBar,
    started: Instant,
    show_after: Duration,
    terminal: bool,
}

impl SimBar {
    pub fn new(what: &str, show_after: Duration) -> SimBar {
        let bar = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::hidden());
        bar.set_style(
            ProgressStyle::with_template("{prefix} {bar:30} {msg}  [{elapsed_precise}, eta {eta}]")
                .expect("valid template"),
        );
        bar.set_prefix(what.to_string());
        SimBar {
            bar,
            started: Instant::now(),
            show_after,
            terminal: std::io::stderr().is_terminal(),
        }
    }

    /// Where the command stands.
    pub fn set(&self, p: SimProgress) {
        if self.terminal && self.bar.is_hidden() && self.started.elapsed() >= self.show_after {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
        }
        let wall_s = self.started.elapsed().as_secs_f64();
        self.bar.set_length((p.total_s * UNITS_PER_S) as u64);
        self.bar.set_position((p.done_s * UNITS_PER_S) as u64);
        let rtf = if wall_s > 0.0 { p.done_s / wall_s } else { 0.0 };
        let runs = match p.runs {
            Some((done, total)) => format!(", {done}/{total} runs"),
            None => String::new(),
        };
        self.bar.set_message(format!(
            "sim {:.4}/{:.4} s, {} x real time{runs}",
            p.done_s,
            p.total_s,
            rate(rtf)
        ));
    }

    /// Runs `f` (which prints) with the bar out of the way.
    pub fn suspend<R>(&self, f: impl FnOnce() -> R) -> R {
        self.bar.suspend(f)
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// `run`'s status line: sim time, real-time factor and tier, redrawn in place on a terminal.
pub struct StatusLine {
    bar: ProgressBar,
}

impl StatusLine {
    pub fn new() -> StatusLine {
        // Stdin too: `hil` starts its node with stdin closed and draws its own bar.
        let target = if std::io::stderr().is_terminal() && std::io::stdin().is_terminal() {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        };
        let bar = ProgressBar::with_draw_target(None, target);
        bar.set_style(ProgressStyle::with_template("{spinner} {msg}").expect("valid template"));
        bar.set_message("starting");
        StatusLine { bar }
    }

    pub fn set(&self, text: String) {
        self.bar.set_message(text);
        self.bar.tick();
    }

    /// Prints a line above the status line.
    pub fn line(&self, text: &str) {
        self.bar.suspend(|| eprintln!("{text}"));
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// A real-time factor, readable from 1e-5 to 1e4.
pub fn rate(rtf: f64) -> String {
    if (0.01..1000.0).contains(&rtf) {
        format!("{rtf:.3}")
    } else {
        format!("{rtf:.2e}")
    }
}
