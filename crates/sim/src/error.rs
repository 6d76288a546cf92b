//! The one error type of the simulation crate.

use std::path::PathBuf;

/// Everything that can go wrong when loading a robot, a scenario or a script, or when
/// stepping the simulation. Every variant reads as one line.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The URDF is not well-formed XML or not a URDF.
    #[error("malformed URDF: {0}")]
    UrdfParse(String),
    /// The URDF parses but does not describe the robot astrodog expects.
    #[error("unsupported URDF: {0}")]
    UrdfShape(String),
    /// A scenario file is malformed or holds invalid values.
    #[error("invalid scenario {path}: {reason}")]
    Scenario {
        /// The file (or `<string>`).
        path: String,
        /// What is wrong, in one line.
        reason: String,
    },
    /// A script file is malformed or holds invalid values.
    #[error("invalid script {path}: {reason}")]
    Script {
        /// The file (or `<string>`).
        path: String,
        /// What is wrong, in one line.
        reason: String,
    },
    /// A trajectory file is malformed or does not fit the robot.
    #[error("invalid trajectory {path}: {reason}")]
    Trajectory {
        /// The file.
        path: PathBuf,
        /// What is wrong, in one line.
        reason: String,
    },
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The simulation produced a non-finite state.
    #[error("physics blow-up at t = {t:.4} s: {what}")]
    BlowUp {
        /// Simulated time of the blow-up.
        t: f64,
        /// What became non-finite.
        what: String,
    },
}

/// Result alias of this crate.
pub type Result<T, E = SimError> = std::result::Result<T, E>;

/// Flattens a multi-line parser message (toml's carets and spans) into one line.
pub fn one_line(msg: &str) -> String {
    let joined = msg
        .split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.chars().all(|c| c == '|' || c == '^' || c == ' '))
        .collect::<Vec<_>>()
        .join(" ");
    // a quoted input can hold other control characters (a lone carriage return)
    escape_control(&joined)
}

/// Escapes every control character (`\n`, `\r`, ...) so that text quoted from an
/// input stays on one line.
pub fn escape_control(text: &str) -> String {
    text.chars()
        .flat_map(|c| {
            let escaped: Vec<char> = if c.is_control() {
                c.escape_default().collect()
            } else {
                vec![c]
            };
            escaped
        })
        .collect()
}
