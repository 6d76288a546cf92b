//! Scenario files: a maneuver's start, target, physics and success criterion (TOML).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{Fidelity, SimConfig};
use crate::error::{one_line, Result, SimError};
use crate::ground::Ground;
use crate::hop::Hop;
use crate::perturb::Perturbation;
use crate::robot::{Robot, JOINT_NAMES, NUM_JOINTS};

/// A scenario as written in `tests/scenarios/*.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// Episode length (s).
    pub duration_s: f64,
    /// Control rate (Hz).
    #[serde(default = "default_control_hz")]
    pub control_hz: f64,
    /// Gravity (m/s^2), world frame, z up.
    #[serde(default = "default_gravity")]
    pub gravity_mps2: [f64; 3],
    /// Air-bearing platform (sagittal plane only).
    #[serde(default)]
    pub planar: bool,
    /// Solver preset; `--fidelity` on the command line overrides it.
    #[serde(default)]
    pub fidelity: Option<Fidelity>,
    /// Initial state.
    #[serde(default)]
    pub initial: Initial,
    /// Target attitude.
    #[serde(default)]
    pub target: Target,
    /// Success criterion.
    #[serde(default)]
    pub success: Option<Success>,
    /// Perturbations of sensing, actuation and the model (none by default).
    #[serde(default, skip_serializing_if = "Perturbation::is_nominal")]
    pub perturb: Perturbation,
    /// The ground (none by default: free flight).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground: Option<Ground>,
    /// A hop: the robot starts standing on the ground and pushes off (none by default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hop: Option<Hop>,
}

fn default_control_hz() -> f64 {
    240.0
}

fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -0.05]
}

/// Initial state of a scenario.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    /// Trunk attitude `[roll, pitch, yaw]` (deg), see [`crate::attitude`].
    #[serde(default)]
    pub attitude_deg: [f64; 3],
    /// Trunk angular velocity about its body x, y, z axes (deg/s): the takeoff's tumble.
    #[serde(default)]
    pub body_rate_dps: [f64; 3],
    /// Position of the trunk's origin (m, world frame).
    #[serde(default)]
    pub base_pos_m: [f64; 3],
    /// Velocity of the centre of mass (m/s, world frame): the takeoff's linear velocity.
    #[serde(default)]
    pub base_velocity_mps: [f64; 3],
    /// Joint angles (rad) by URDF joint name; joints not named take the nominal pose,
    /// the middle of each joint's range ([`Robot::nominal_pose`]).
    #[serde(default)]
    pub joints: BTreeMap<String, f64>,
}

/// Target of a maneuver.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    /// Target attitude `[roll, pitch, yaw]` (deg).
    #[serde(default)]
    pub attitude_deg: [f64; 3],
    /// Any heading about the target's up axis will do: a landing site, whose slope
    /// matters and not the heading on it (errors are then tilts only).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub free_yaw: bool,
}

/// When a maneuver counts as a success.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Success {
    /// Largest per-axis attitude error at the end (deg).
    pub tolerance_deg: f64,
    /// Largest error allowed throughout on the axes the maneuver does not turn (deg).
    #[serde(default)]
    pub cross_axis_deg: Option<f64>,
    /// Time by which the tolerance must be reached (s); the duration when absent.
    #[serde(default)]
    pub within_s: Option<f64>,
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates scenario TOML; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let s: Scenario = toml::from_str(text).map_err(|e| SimError::Scenario {
            path: origin.to_string(),
            reason: one_line(&e.to_string()),
        })?;
        s.validate().map_err(|reason| SimError::Scenario {
            path: origin.to_string(),
            reason,
        })?;
        Ok(s)
    }

    fn validate(&self) -> std::result::Result<(), String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 3600.0) {
            return Err(format!(
                "duration_s = {} must be in (0, 3600]",
                self.duration_s
            ));
        }
        if !(self.control_hz.is_finite() && self.control_hz > 0.0 && self.control_hz <= 10_000.0) {
            return Err(format!(
                "control_hz = {} must be in (0, 10000]",
                self.control_hz
            ));
        }
        if !finite(&self.gravity_mps2) || self.gravity_mps2.iter().any(|g| g.abs() > 100.0) {
            return Err("gravity_mps2 must be finite, each component at most 100".into());
        }
        for (what, a) in [
            ("initial.attitude_deg", &self.initial.attitude_deg),
            ("target.attitude_deg", &self.target.attitude_deg),
        ] {
            if !finite(a) || a.iter().any(|x| x.abs() > 180.0) {
                return Err(format!(
                    "{what} = {a:?} must be finite and within [-180, 180]"
                ));
            }
            if a[0].abs() > 90.0 {
                return Err(format!(
                    "{what}: roll {} must be within [-90, 90] (the middle Euler angle)",
                    a[0]
                ));
            }
        }
        let r = &self.initial.body_rate_dps;
        if !finite(r) || r.iter().any(|x| x.abs() > 3600.0) {
            return Err(format!(
                "initial.body_rate_dps = {r:?} must be finite and within 3600 deg/s"
            ));
        }
        for (what, v, max) in [
            ("initial.base_pos_m", &self.initial.base_pos_m, 1000.0),
            (
                "initial.base_velocity_mps",
                &self.initial.base_velocity_mps,
                100.0,
            ),
        ] {
            if !finite(v) || v.iter().any(|x| x.abs() > max) {
                return Err(format!("{what} = {v:?} must be finite and within {max}"));
            }
        }
        self.perturb.validate(self.control_hz)?;
        if let Some(g) = &self.ground {
            g.validate()?;
            if self.planar {
                return Err("a planar scenario has no ground".into());
            }
        }
        if let Some(h) = &self.hop {
            h.validate()?;
            if self.ground.is_none() {
                return Err("a [hop] starts from the ground: add a [ground]".into());
            }
            let i = &self.initial;
            if i.attitude_deg[0] != 0.0
                || i.attitude_deg[1] != 0.0
                || i.base_pos_m[2] != 0.0
                || i.body_rate_dps != [0.0; 3]
                || i.base_velocity_mps != [0.0; 3]
                || !i.joints.is_empty()
            {
                return Err(
                    "with a [hop] the robot starts standing in its crouch on the ground: [initial] may give only the yaw of attitude_deg and the x and y of base_pos_m"
                        .into(),
                );
            }
        }
        if self.planar {
            let a = &self.initial.attitude_deg;
            let t = &self.target.attitude_deg;
            if a[0] != 0.0
                || a[2] != 0.0
                || t[0] != 0.0
                || t[2] != 0.0
                || r[0] != 0.0
                || r[2] != 0.0
                || self.initial.base_pos_m[1] != 0.0
                || self.initial.base_velocity_mps[1] != 0.0
            {
                return Err(
                    "a planar scenario turns about pitch only and moves in x and z: roll, yaw, their rates and the y of base_pos_m and base_velocity_mps must be 0"
                        .into(),
                );
            }
        }
        for (name, v) in &self.initial.joints {
            if !JOINT_NAMES.contains(&name.as_str()) {
                return Err(format!("initial.joints names unknown joint {name:?}"));
            }
            if !v.is_finite() {
                return Err(format!("initial.joints.{name} must be finite"));
            }
        }
        if let Some(s) = &self.success {
            let pos = |x: f64| x.is_finite() && x > 0.0;
            if !pos(s.tolerance_deg)
                || !s.cross_axis_deg.is_none_or(pos)
                || !s.within_s.is_none_or(|w| pos(w) && w <= self.duration_s)
            {
                return Err("success: tolerance_deg and cross_axis_deg must be positive, within_s in (0, duration_s]".into());
            }
        }
        Ok(())
    }

    /// Simulator settings of this scenario; `fidelity` overrides the scenario's own.
    /// The drive's gains and torque limit are the nominal ones times the perturbation's
    /// scales.
    pub fn sim_config(&self, fidelity: Option<Fidelity>) -> SimConfig {
        let nominal = SimConfig::default();
        SimConfig {
            control_hz: self.control_hz,
            gravity: self.gravity_mps2,
            planar: self.planar,
            kp: nominal.kp * self.perturb.kp_scale,
            kd: nominal.kd * self.perturb.kd_scale,
            torque_limit_scale: self.perturb.torque_limit_scale,
            ground: self.ground.clone(),
            ..nominal
        }
        .with_fidelity(fidelity.or(self.fidelity).unwrap_or_default())
    }

    /// Initial joint angles in canonical order, checked against the robot's ranges.
    pub fn initial_joints(&self, robot: &Robot) -> Result<[f64; NUM_JOINTS]> {
        let mut q = [0.0; NUM_JOINTS];
        for (k, name) in JOINT_NAMES.iter().enumerate() {
            q[k] = match self.initial.joints.get(*name) {
                Some(v) => *v,
                None => robot.nominal_pose()[k],
            };
            let l = &robot.limits[k];
            if q[k] < l.lower || q[k] > l.upper {
                return Err(SimError::Scenario {
                    path: self.name.clone(),
                    reason: format!(
                        "initial angle of {name} = {} rad is outside its range [{}, {}]",
                        q[k], l.lower, l.upper
                    ),
                });
            }
        }
        Ok(q)
    }

    /// The goal of the maneuver: the one place the target attitude is made.
    pub fn goal(&self) -> crate::attitude::Goal {
        crate::attitude::Goal::from_euler(
            self.target.attitude_deg.map(f64::to_radians),
            self.target.free_yaw,
        )
    }

    /// Number of control steps in an episode.
    pub fn num_steps(&self) -> usize {
        (self.duration_s * self.control_hz).round() as usize
    }
}
