//! Errors: what stops the server from starting, and what a viewer is told when a
//! message cannot be acted on.

use std::path::PathBuf;

use serde::Serialize;

/// Why the server could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The static files folder is missing or holds no `index.html`.
    #[error("web folder {path} has no index.html (run from the repository root or pass --web)")]
    WebDir {
        /// The folder.
        path: PathBuf,
    },
    /// A catalog folder (scenarios, scripts, policies) could not be listed.
    #[error("cannot list {path}: {source}")]
    ListDir {
        /// The folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// No scenario could be loaded, so there is nothing to show.
    #[error("no scenario could be loaded from {path}")]
    NoScenarios {
        /// The folder.
        path: PathBuf,
    },
    /// The folder given with `--trajectories` cannot be listed.
    #[error("trajectories folder {path}: {reason}")]
    TrajectoriesDir {
        /// The folder.
        path: PathBuf,
        /// Why (no such folder, not a folder, not readable).
        reason: String,
    },
    /// The address could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: std::net::SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Serving failed.
    #[error("server failed: {0}")]
    Io(#[from] std::io::Error),
}

/// What went wrong with a viewer's message, as the `code` of an `error` message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Not JSON at all.
    BadJson,
    /// JSON, but not a message this server knows (unknown type, missing or extra field).
    BadMessage,
    /// No scenario with that id.
    UnknownScenario,
    /// No policy with that id.
    UnknownPolicy,
    /// The policy exists but cannot drive an episode in this build.
    PolicyUnavailable,
    /// An angle, speed or step count outside what the scenario or the server allows.
    OutOfRange,
    /// A message above the size limit.
    TooLarge,
    /// More messages than the rate limit; the excess is ignored.
    RateLimited,
    /// The server has no room for another viewer.
    Busy,
    /// A playback command while no episode has been started.
    NoEpisode,
    /// The simulation failed (a physics blow-up, or a policy that failed to load).
    SimFailed,
}

/// An error for a viewer: a code to act on and a sentence to show.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClientError {
    /// Machine-readable kind.
    pub code: ErrorCode,
    /// One line for a person.
    pub message: String,
}

impl ClientError {
    /// An error with a code and a message.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}
