//! Stopping a long-running command by signal, one way for all of them (`run`, `record`,
//! `hil`, `replay`, `simulate`, `calibrate`): each calls [`install`] before any work; from
//! then on SIGINT, SIGTERM and SIGHUP only set a flag (signal-hook's async-signal-safe
//! handler), which the command checks between steps and while it waits, and it ends its
//! outputs cleanly within a fraction of a second. A signal that comes while a bed is packed
//! is kept and acted on as soon as the packing returns.
//!
//! What a stop means is the command's: `run` and `replay` run until stopped, so a signal is
//! their normal end (exit 0); the others were given a job that a stop leaves unfinished, so
//! after writing what they have they exit with 128 + the signal's number
//! ([`BridgeError::Interrupted`]: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP).
//!
//! A second signal is treated as the first: a supervisor that sends SIGTERM and then SIGHUP
//! (systemd's `SendSIGHUP`) must not cut the log it is waiting for; SIGKILL is the way to
//! end a command at once.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use signal_hook::consts::signal::{SIGHUP, SIGINT, SIGTERM};

use crate::BridgeError;

/// A signal that stops a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    Int,
    Term,
    Hup,
}

impl Signal {
    const ALL: [Signal; 3] = [Signal::Int, Signal::Term, Signal::Hup];

    pub fn number(self) -> i32 {
        match self {
            Signal::Int => SIGINT,
            Signal::Term => SIGTERM,
            Signal::Hup => SIGHUP,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Signal::Int => "SIGINT",
            Signal::Term => "SIGTERM",
            Signal::Hup => "SIGHUP",
        }
    }

    /// The shell's convention for a command ended by this signal.
    pub fn exit_code(self) -> i32 {
        128 + self.number()
    }

    fn of(number: usize) -> Option<Signal> {
        Signal::ALL
            .into_iter()
            .find(|s| s.number() as usize == number)
    }
}

/// The latest stopping signal's number, 0 while none came.
static RECEIVED: AtomicUsize = AtomicUsize::new(0);
static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();

/// How often waits look at the flag: well within the second a stop may take.
const POLL: Duration = Duration::from_millis(20);

/// Proof that the handlers are installed; asks whether a signal came.
#[derive(Debug, Clone, Copy)]
pub struct Stop(());

/// Installs the handlers (once per process; later calls return at once).
pub fn install() -> Result<Stop, BridgeError> {
    let installed = INSTALLED.get_or_init(|| {
        for s in Signal::ALL {
            signal_hook::flag::register_usize(s.number(), &RECEIVED, s.number() as usize)
                .map_err(|e| format!("{}: {e}", s.name()))?;
        }
        Ok(())
    });
    match installed {
        Ok(()) => Ok(Stop(())),
        Err(reason) => Err(BridgeError::Thread {
            what: "signal handler",
            source: std::io::Error::other(reason.clone()),
        }),
    }
}

impl Stop {
    /// The signal that asked the command to stop, if one came.
    pub fn signal(self) -> Option<Signal> {
        Signal::of(RECEIVED.load(Ordering::SeqCst))
    }

    /// Sleeps until `until`; returns early with the signal if one comes.
    pub fn sleep_until(self, until: Instant) -> Option<Signal> {
        loop {
            if let Some(s) = self.signal() {
                return Some(s);
            }
            let now = Instant::now();
            if now >= until {
                return None;
            }
            std::thread::sleep((until - now).min(POLL));
        }
    }

    /// Resolves when a signal comes.
    pub async fn wait(self) -> Signal {
        loop {
            if let Some(s) = self.signal() {
                return s;
            }
            tokio::time::sleep(POLL).await;
        }
    }
}
