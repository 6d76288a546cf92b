//! The one error type of the crate; every message is one line.

use std::path::PathBuf;

/// Everything that can go wrong in astrodog-ppo. Messages are one line and say what to fix.
#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    /// A `[ppo]` setting is out of range or not a number.
    #[error("invalid [ppo] config: {0}")]
    InvalidConfig(String),
    /// A slice handed to the crate has the wrong length for the stated dimensions.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// Which argument or field.
        what: String,
        /// The length the dimensions imply.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A rollout or observation holds NaN or infinity, or an argument is out of range.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A checkpoint or policy file is damaged or not of the expected kind.
    #[error("{}: {reason}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A checkpoint was written by a run with another `[ppo]` config.
    #[error("{}: checkpoint is from another [ppo] config ({diff})", path.display())]
    ConfigMismatch {
        /// The checkpoint.
        path: PathBuf,
        /// The settings that differ, `name: checkpoint -> expected`.
        diff: String,
    },
    /// An error inside candle (tensor shapes, dtypes); a bug if it ever shows.
    #[error("tensor error: {0}")]
    Candle(String),
}

impl From<candle_core::Error> for PpoError {
    fn from(e: candle_core::Error) -> Self {
        // candle's messages may carry a backtrace on later lines: keep the first.
        let text = e.to_string();
        PpoError::Candle(text.lines().next().unwrap_or("").to_string())
    }
}
