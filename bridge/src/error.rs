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
    /// The ROS 2 side of `sheartwin run` failed.
    #[error("ROS 2: {0}")]
    Ros(String),
}

impl BridgeError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        BridgeError::Io {
            path: path.into(),
            source,
        }
    }

    /// Exit status: 2 for bad input (scene, arguments, files), 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            BridgeError::Twin(_) | BridgeError::Usage(_) | BridgeError::File { .. } => 2,
            BridgeError::Io { .. } => 2,
            BridgeError::Ros(_)
            | BridgeError::Msgs(_)
            | BridgeError::McapWrite { .. }
            | BridgeError::Verdict(_) => 1,
        }
    }
}
