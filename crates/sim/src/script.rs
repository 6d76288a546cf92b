//! Scripted joint motions: sinusoidal joint targets (TOML `[[joint]]` tables).

use std::path::Path;

use serde::Deserialize;

use crate::error::{one_line, Result, SimError};
use crate::robot::{JOINT_NAMES, NUM_JOINTS};

/// One sinusoid: `target = offset + amplitude * sin(2 pi freq_hz t + phase_rad)`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointWave {
    /// URDF joint name.
    pub name: String,
    /// Mean target (rad).
    pub offset: f64,
    /// Amplitude (rad).
    #[serde(default)]
    pub amplitude: f64,
    /// Frequency (Hz).
    #[serde(default)]
    pub freq_hz: f64,
    /// Phase (rad).
    #[serde(default)]
    pub phase_rad: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScriptFile {
    #[serde(default)]
    joint: Vec<JointWave>,
}

/// A script: per-joint sinusoids; joints not named hold their initial angle.
#[derive(Clone, Debug, PartialEq)]
pub struct Script {
    waves: [Option<JointWave>; NUM_JOINTS],
}

impl Script {
    /// Reads and validates a script file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates script TOML; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let err = |reason: String| SimError::Script {
            path: origin.to_string(),
            reason,
        };
        let f: ScriptFile = toml::from_str(text).map_err(|e| err(one_line(&e.to_string())))?;
        let mut waves: [Option<JointWave>; NUM_JOINTS] = Default::default();
        for w in f.joint {
            let k = JOINT_NAMES
                .iter()
                .position(|n| *n == w.name)
                .ok_or_else(|| {
                    err(format!(
                        "unknown joint {:?}; expected one of {}",
                        w.name,
                        JOINT_NAMES.join(", ")
                    ))
                })?;
            if ![w.offset, w.amplitude, w.freq_hz, w.phase_rad]
                .iter()
                .all(|v| v.is_finite())
                || w.freq_hz < 0.0
            {
                return Err(err(format!(
                    "joint {}: values must be finite and freq_hz >= 0",
                    w.name
                )));
            }
            if waves[k].is_some() {
                return Err(err(format!("joint {} is named twice", w.name)));
            }
            waves[k] = Some(w);
        }
        Ok(Self { waves })
    }

    /// Joint targets at time `t`; `hold` gives the angle of joints the script leaves alone.
    pub fn targets(&self, t: f64, hold: &[f64; NUM_JOINTS]) -> [f64; NUM_JOINTS] {
        let mut out = *hold;
        for (k, w) in self.waves.iter().enumerate() {
            if let Some(w) = w {
                out[k] = w.offset
                    + w.amplitude
                        * (2.0 * std::f64::consts::PI * w.freq_hz * t + w.phase_rad).sin();
            }
        }
        out
    }
}
