//! Simulator settings: rates, gravity, solver effort and the physics switches.

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::ground::Ground;

/// Named solver presets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fidelity {
    /// For training: one physics step of one solver iteration per control step.
    #[default]
    Fast,
    /// For verifying: four solver substeps per control step (rapier's default), so the
    /// joint dynamics are integrated four times finer than in training.
    Accurate,
}

impl Fidelity {
    /// `(physics steps per control step, solver iterations per physics step)`.
    pub fn substeps(self) -> (usize, usize) {
        match self {
            Fidelity::Fast => (1, 1),
            Fidelity::Accurate => (1, 4),
        }
    }

    /// Parses `fast` or `accurate`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "fast" => Ok(Fidelity::Fast),
            "accurate" => Ok(Fidelity::Accurate),
            other => Err(SimError::Config(format!(
                "unknown fidelity {other:?}: expected \"fast\" or \"accurate\""
            ))),
        }
    }
}

/// How links of the robot that touch each other are treated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelfCollision {
    /// No collision shapes at all: legs pass through each other, nothing is reported.
    Off,
    /// Contacts are detected and reported but exert no force.
    Detect,
    /// Contacts are detected, reported and resolved by astrodog's own contact impulses:
    /// equal and opposite at one point, through the multibody's mass matrix, so they
    /// conserve momentum (the default).
    #[default]
    Resolve,
    /// Contacts resolved by rapier's own multibody self-contact solver; measured to
    /// break conservation of momentum (kept to show by how much).
    Rapier,
}

/// Everything the simulator needs besides the robot and the initial state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// Control rate (Hz): one [`crate::Frame`] per control step.
    pub control_hz: f64,
    /// Gravity (m/s^2), world frame, z up.
    pub gravity: [f64; 3],
    /// Air-bearing platform: trunk confined to the x-z plane, rotating about y only.
    pub planar: bool,
    /// Physics steps per control step.
    pub physics_steps: usize,
    /// rapier solver iterations (substeps) per physics step.
    pub solver_iterations: usize,
    /// Restore total momentum after each physics step while in flight.
    pub momentum_projection: bool,
    /// Self-collision treatment.
    pub self_collision: SelfCollision,
    /// PD stiffness (N m / rad), the seed's Kp.
    pub kp: f64,
    /// PD damping (N m s / rad), the seed's Kd.
    pub kd: f64,
    /// The drive's torque limit is the URDF's effort times this.
    pub torque_limit_scale: f64,
    /// The ground, if any (free flight without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground: Option<Ground>,
}

impl Default for SimConfig {
    fn default() -> Self {
        let (physics_steps, solver_iterations) = Fidelity::Fast.substeps();
        Self {
            control_hz: 240.0,
            gravity: [0.0, 0.0, -0.05],
            planar: false,
            physics_steps,
            solver_iterations,
            momentum_projection: true,
            self_collision: SelfCollision::Resolve,
            kp: 10.0,
            kd: 1.0,
            torque_limit_scale: 1.0,
            ground: None,
        }
    }
}

impl SimConfig {
    /// Applies a fidelity preset.
    pub fn with_fidelity(mut self, f: Fidelity) -> Self {
        (self.physics_steps, self.solver_iterations) = f.substeps();
        self
    }

    /// Checks every value; the simulator refuses a config that fails.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(SimError::Config(m.to_string()));
        if !(self.control_hz.is_finite() && self.control_hz > 0.0 && self.control_hz <= 10_000.0) {
            return bad("control_hz must be in (0, 10000]");
        }
        if !self
            .gravity
            .iter()
            .all(|g| g.is_finite() && g.abs() <= 100.0)
        {
            return bad("gravity components must be finite and at most 100 m/s^2");
        }
        if !(1..=64).contains(&self.physics_steps) || !(1..=64).contains(&self.solver_iterations) {
            return bad("physics_steps and solver_iterations must be in 1..=64");
        }
        if !(self.kp.is_finite() && self.kp >= 0.0 && self.kd.is_finite() && self.kd >= 0.0) {
            return bad("kp and kd must be finite and non-negative");
        }
        if !(self.torque_limit_scale.is_finite() && self.torque_limit_scale > 0.0) {
            return bad("torque_limit_scale must be finite and positive");
        }
        if let Some(g) = &self.ground {
            g.validate().map_err(SimError::Config)?;
            if self.planar {
                return bad("the planar platform has no ground");
            }
        }
        Ok(())
    }

    /// Duration of one physics step (s).
    pub fn physics_dt(&self) -> f64 {
        1.0 / (self.control_hz * self.physics_steps as f64)
    }
}
