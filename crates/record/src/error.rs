//! The one error type of the recording crate.

use std::path::PathBuf;

/// What can go wrong when recording a maneuver or reading a recording back. Every
/// variant reads as one line.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The output file (or its temporary sibling) could not be created.
    #[error("cannot write recording {path}: {source}")]
    Create {
        /// The requested output file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The output path names something that cannot hold a recording.
    #[error("cannot write recording {path}: {reason}")]
    BadOutput {
        /// The requested output file.
        path: PathBuf,
        /// Why not, in one line.
        reason: String,
    },
    /// No viewer could be spawned (for example, no `rerun` executable on PATH).
    #[error("cannot spawn a Rerun viewer: {0}")]
    Spawn(String),
    /// The address given for a live viewer is not one.
    #[error("invalid viewer address {addr}: {reason}")]
    BadAddress {
        /// The address as given.
        addr: String,
        /// Why it is not an address, in one line.
        reason: String,
    },
    /// The viewer (spawned or connected) did not take the recording.
    #[error("viewer at {addr} did not take the recording: {reason}")]
    Viewer {
        /// Where the viewer was expected.
        addr: String,
        /// What happened, in one line.
        reason: String,
    },
    /// The SDK refused to log something (a defect rather than bad input).
    #[error("cannot log {what} to the recording: {reason}")]
    Log {
        /// The entity or item that was being logged.
        what: String,
        /// The SDK's message, in one line.
        reason: String,
    },
    /// The recording could not be finished and moved into place.
    #[error("cannot finish recording {path}: {reason}")]
    Finish {
        /// The requested output file.
        path: PathBuf,
        /// What went wrong, in one line.
        reason: String,
    },
    /// A recording file could not be read back.
    #[error("cannot read recording {path}: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong, in one line.
        reason: String,
    },
}

/// Result alias of this crate.
pub type Result<T, E = RecordError> = std::result::Result<T, E>;

/// Flattens a multi-line message into one line.
pub(crate) fn one_line(msg: impl std::fmt::Display) -> String {
    msg.to_string()
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}
