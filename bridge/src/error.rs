//! The one error type of the bridge crate.

use std::path::PathBuf;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum BridgeError {
    #[error(transparent)]
    Twin(#[from] twin::TwinError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Msgs(#[from] msgs::MsgsError),
    /// Writing an MCAP log failed (disk full, I/O error): the run stops, nothing is lost silently.
    #[error("{path}: writing the MCAP log failed: {reason}")]
    McapWrite { path: PathBuf, reason: String },
    /// `sheartwin hil`: the twin did not follow the trace within its tolerance.
    #[error("{0}")]
    Verdict(String),
    /// A ROS 2 (DDS) call failed: what was being done, and why.
    #[error("ROS 2: {what}: {reason}")]
    Ros { what: String, reason: String },
    /// The Foxglove WebSocket server (`--foxglove`) could not start or serve.
    #[error("Foxglove: {what}: {reason}")]
    Foxglove { what: String, reason: String },
    /// A ROS 2 peer (the twin node, a service) did not answer in time.
    #[error("ROS 2: {what}: no answer within {limit_s} s")]
    NoAnswer { what: String, limit_s: u64 },
    /// A ROS 2 service answered, refusing.
    #[error("ROS 2: {service} refused: {message}")]
    ServiceRefused { service: String, message: String },
    /// A thread, runtime or signal handler could not be set up.
    #[error("{what}: {source}")]
    Thread {
        what: &'static str,
        source: std::io::Error,
    },
    /// A thread of the node ended without handing back its result.
    #[error("the {0} thread did not finish its work")]
    ThreadEnded(&'static str),
    /// A lock whose holder died: what it guarded.
    #[error("the {0} lock was left poisoned by a failed thread")]
    LockPoisoned(&'static str),
    /// `sheartwin hil`: the twin node process could not start or did not end well.
    #[error("the twin node: {0}")]
    Node(String),

    /// A streamed run whose inputs are not all shown to have taken effect at their stamps.
    #[error("the twin node acknowledged {received} of {sent} setpoints in its last diagnostics, {late} of them after their stamps: not every input took effect when the trace says; no verdict")]
    SetpointsNotProven { sent: u64, received: u64, late: u64 },
    /// A signal stopped a command before its job was done; `what` says what it left.
    #[error("interrupted by {}: {what}", signal.name())]
    Interrupted {
        signal: crate::stop::Signal,
        what: String,
    },
}

impl BridgeError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        BridgeError::Io {
            path: path.into(),
            source,
        }
    }

    /// Exit status: 2 for bad input (scene, arguments, files), 128 + the signal's number for
    /// a command a signal cut short, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            BridgeError::Interrupted { signal, .. } => signal.exit_code(),
            BridgeError::Twin(_) | BridgeError::Usage(_) | BridgeError::File { .. } => 2,
            BridgeError::Io { .. } => 2,
            BridgeError::Msgs(_)
            | BridgeError::McapWrite { .. }
            | BridgeError::Verdict(_)
            | BridgeError::Ros { .. }
            | BridgeError::Foxglove { .. }
            | BridgeError::NoAnswer { .. }
            | BridgeError::ServiceRefused { .. }
            | BridgeError::Thread { .. }
            | BridgeError::ThreadEnded(_)
            | BridgeError::LockPoisoned(_)
            | BridgeError::Node(_)
            | BridgeError::SetpointsNotProven { .. } => 1,
        }
    }
}
