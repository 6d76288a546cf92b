//! The perturbations of a real takeoff, as data: what the controller senses wrongly
//! (noise, bias), how late its targets act (latency), how the drive and the body differ
//! from the nominal model. A scenario's `[perturb]` table holds one concrete draw; a
//! training task draws one per episode. The model errors are applied here, to the
//! robot's URDF before it is converted, so that the simulator, the momentum reference
//! and every command see the same perturbed body; the sensing errors and the latency
//! are applied by astrodog-env's stepper, where observations and targets pass.

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::robot::Robot;

/// One episode's perturbations. Every field is optional in TOML; the defaults are no
/// perturbation at all.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Perturbation {
    /// A controller's targets take effect this much later (s); a whole number of
    /// control steps.
    pub latency_s: f64,
    /// White noise (standard deviation per axis, deg) on the attitude the controller
    /// sees, drawn every control step.
    pub attitude_noise_deg: f64,
    /// A constant error (roll, pitch, yaw about the body axes, deg) on the attitude
    /// the controller sees.
    pub attitude_bias_deg: [f64; 3],
    /// White noise (standard deviation, rad) on each joint angle the controller sees.
    pub joint_noise_rad: f64,
    /// White noise (standard deviation, rad/s) on each joint speed the controller sees.
    pub joint_speed_noise_radps: f64,
    /// The simulated PD stiffness is the nominal times this.
    pub kp_scale: f64,
    /// The simulated PD damping is the nominal times this.
    pub kd_scale: f64,
    /// The simulated torque limit is the URDF's times this.
    pub torque_limit_scale: f64,
    /// Every link's mass is the URDF's times this.
    pub mass_scale: f64,
    /// Every link's inertia tensor is the URDF's times this.
    pub inertia_scale: f64,
    /// The trunk's centre of mass is moved by this (m, trunk frame).
    pub trunk_com_offset_m: [f64; 3],
    /// A point mass (kg) fixed at the trunk's origin.
    pub payload_kg: f64,
    /// Seed of the episode's noise stream.
    pub seed: u64,
    /// White noise (standard deviation per axis, deg/s) on the trunk's body rate that
    /// the controller sees (a gyro), for controllers that observe it.
    pub body_rate_noise_dps: f64,
}

impl Default for Perturbation {
    fn default() -> Self {
        Self {
            latency_s: 0.0,
            attitude_noise_deg: 0.0,
            attitude_bias_deg: [0.0; 3],
            joint_noise_rad: 0.0,
            joint_speed_noise_radps: 0.0,
            kp_scale: 1.0,
            kd_scale: 1.0,
            torque_limit_scale: 1.0,
            mass_scale: 1.0,
            inertia_scale: 1.0,
            trunk_com_offset_m: [0.0; 3],
            payload_kg: 0.0,
            seed: 0,
            body_rate_noise_dps: 0.0,
        }
    }
}

impl Perturbation {
    /// True when nothing is perturbed (the seed aside).
    pub fn is_nominal(&self) -> bool {
        Self {
            seed: self.seed,
            ..Self::default()
        } == *self
    }

    /// True when the robot's body differs from the URDF's.
    pub fn changes_model(&self) -> bool {
        self.mass_scale != 1.0
            || self.inertia_scale != 1.0
            || self.trunk_com_offset_m != [0.0; 3]
            || self.payload_kg != 0.0
    }

    /// The total mass (kg) of `robot` under these model errors: every link's mass
    /// scaled, the payload added (as [`Perturbation::apply_to`] builds it).
    pub fn simulated_mass(&self, robot: &Robot) -> f64 {
        robot.total_mass() * self.mass_scale + self.payload_kg
    }

    /// Checks every value; `control_hz` is the rate the latency must be a whole number
    /// of steps of. The error is one line naming the field.
    pub fn validate(&self, control_hz: f64) -> std::result::Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("perturb.{name} = {v} must be finite"))
            }
        };
        let non_negative = |name: &str, v: f64, max: f64| {
            finite(name, v)?;
            if (0.0..=max).contains(&v) {
                Ok(())
            } else {
                Err(format!("perturb.{name} = {v} must be in [0, {max}]"))
            }
        };
        let scale = |name: &str, v: f64| {
            finite(name, v)?;
            if v > 0.0 && v <= 10.0 {
                Ok(())
            } else {
                Err(format!("perturb.{name} = {v} must be in (0, 10]"))
            }
        };
        non_negative("latency_s", self.latency_s, 1.0)?;
        let steps = self.latency_s * control_hz;
        // within a hundredth of a step, so that a rounded decimal such as 0.0208 (five
        // steps at 240 Hz) is accepted
        if (steps - steps.round()).abs() > 0.01 {
            return Err(format!(
                "perturb.latency_s = {} is not a whole number of control steps at {control_hz} Hz (one step is {:.6} s)",
                self.latency_s,
                1.0 / control_hz
            ));
        }
        non_negative("attitude_noise_deg", self.attitude_noise_deg, 90.0)?;
        for (k, b) in self.attitude_bias_deg.iter().enumerate() {
            finite("attitude_bias_deg", *b)?;
            if b.abs() > 90.0 {
                return Err(format!(
                    "perturb.attitude_bias_deg[{k}] = {b} must be within [-90, 90]"
                ));
            }
        }
        non_negative("joint_noise_rad", self.joint_noise_rad, 1.0)?;
        non_negative(
            "joint_speed_noise_radps",
            self.joint_speed_noise_radps,
            50.0,
        )?;
        scale("kp_scale", self.kp_scale)?;
        scale("kd_scale", self.kd_scale)?;
        scale("torque_limit_scale", self.torque_limit_scale)?;
        scale("mass_scale", self.mass_scale)?;
        scale("inertia_scale", self.inertia_scale)?;
        for c in self.trunk_com_offset_m {
            finite("trunk_com_offset_m", c)?;
            if c.abs() > 0.2 {
                return Err(format!(
                    "perturb.trunk_com_offset_m = {:?} must be within 0.2 m on each axis",
                    self.trunk_com_offset_m
                ));
            }
        }
        non_negative("payload_kg", self.payload_kg, 20.0)?;
        non_negative("body_rate_noise_dps", self.body_rate_noise_dps, 1000.0)?;
        Ok(())
    }

    /// Control steps of latency at `control_hz`.
    pub fn latency_steps(&self, control_hz: f64) -> usize {
        (self.latency_s * control_hz).round().max(0.0) as usize
    }

    /// The robot with this perturbation's model errors: masses and inertias scaled, the
    /// trunk's centre of mass moved, the payload added to the trunk. The URDF inside it
    /// is changed and converted again, so rapier's body and astrodog's own numbers stay
    /// one source.
    pub fn apply_to(&self, robot: &Robot) -> Result<Robot> {
        if !self.changes_model() {
            return Ok(robot.clone());
        }
        let mut urdf = robot.urdf.clone();
        let root = robot.links[0].name.clone();
        for link in &mut urdf.links {
            let i = &mut link.inertial;
            i.mass.value *= self.mass_scale;
            let t = &mut i.inertia;
            for v in [
                &mut t.ixx, &mut t.ixy, &mut t.ixz, &mut t.iyy, &mut t.iyz, &mut t.izz,
            ] {
                *v *= self.inertia_scale;
            }
            if link.name != root {
                continue;
            }
            let offset = Vector3::from(self.trunk_com_offset_m);
            for k in 0..3 {
                i.origin.xyz.0[k] += offset[k];
            }
            if self.payload_kg > 0.0 {
                add_point_mass(i, self.payload_kg);
            }
        }
        Robot::from_urdf(urdf)
            .map_err(|e| SimError::Config(format!("the perturbed robot is not valid: {e}")))
    }
}

/// Adds a point mass at the link origin to a URDF inertial: the mass, the centre of
/// mass moved toward the origin, the inertia about the new centre (parallel axes).
fn add_point_mass(i: &mut urdf_rs::Inertial, m_point: f64) {
    let m = i.mass.value;
    let c = Vector3::from(i.origin.xyz.0);
    let rpy = i.origin.rpy.0;
    // the tensor is written in the inertial frame, rotated by rpy from the link frame
    let r = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]);
    let t = &i.inertia;
    let local = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    let in_link = r.matrix() * local * r.matrix().transpose();
    let total = m + m_point;
    let c_new = c * (m / total);
    let shift = |mass: f64, d: Vector3<f64>| {
        (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * mass
    };
    let in_link = in_link + shift(m, c - c_new) + shift(m_point, -c_new);
    let back = r.matrix().transpose() * in_link * r.matrix();
    i.mass.value = total;
    i.origin.xyz.0 = [c_new.x, c_new.y, c_new.z];
    let t = &mut i.inertia;
    (t.ixx, t.ixy, t.ixz) = (back[(0, 0)], back[(0, 1)], back[(0, 2)]);
    (t.iyy, t.iyz, t.izz) = (back[(1, 1)], back[(1, 2)], back[(2, 2)]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_nominal_and_leaves_the_robot_alone() {
        let p = Perturbation::default();
        assert!(p.is_nominal() && !p.changes_model());
        assert!(p.validate(240.0).is_ok());
        let robot = Robot::a1();
        assert_eq!(p.apply_to(&robot).unwrap().total_mass(), robot.total_mass());
    }

    #[test]
    fn model_errors_scale_masses_and_add_the_payload_at_the_trunk_origin() {
        let robot = Robot::a1();
        let p = Perturbation {
            mass_scale: 1.2,
            inertia_scale: 0.8,
            payload_kg: 1.0,
            trunk_com_offset_m: [0.01, 0.0, -0.02],
            ..Default::default()
        };
        let r = p.apply_to(&robot).unwrap();
        assert!((r.total_mass() - (1.2 * robot.total_mass() + 1.0)).abs() < 1e-9);
        assert!((p.simulated_mass(&robot) - r.total_mass()).abs() < 1e-9);
        let (t0, t1) = (&robot.links[0].inertial, &r.links[0].inertial);
        // first moment about the trunk origin: the scaled trunk at its moved COM, and
        // the payload contributing nothing
        let moment = (t0.com + Vector3::new(0.01, 0.0, -0.02)) * (1.2 * t0.mass);
        assert!((t1.com * t1.mass - moment).norm() < 1e-9);
        // the tensor about the origin is the scaled tensor plus both parallel-axis terms
        let about_origin = |i: &crate::Inertial| {
            i.inertia
                + (Matrix3::identity() * i.com.norm_squared() - i.com * i.com.transpose()) * i.mass
        };
        let c_moved = t0.com + Vector3::new(0.01, 0.0, -0.02);
        let expected = t0.inertia * 0.8
            + (Matrix3::identity() * c_moved.norm_squared() - c_moved * c_moved.transpose())
                * (1.2 * t0.mass);
        assert!((about_origin(t1) - expected).norm() < 1e-9);
        for (a, b) in robot.links.iter().zip(&r.links).skip(1) {
            assert!((b.inertial.mass - 1.2 * a.inertial.mass).abs() < 1e-12);
            assert!((b.inertial.inertia - a.inertial.inertia * 0.8).norm() < 1e-12);
            assert_eq!(a.inertial.com, b.inertial.com);
        }
    }

    #[test]
    fn bad_values_are_refused_in_one_line_naming_the_field() {
        let cases: Vec<(Perturbation, &str)> = vec![
            (
                Perturbation {
                    body_rate_noise_dps: -1.0,
                    ..Default::default()
                },
                "body_rate_noise_dps",
            ),
            (
                Perturbation {
                    latency_s: -0.01,
                    ..Default::default()
                },
                "latency_s",
            ),
            (
                Perturbation {
                    latency_s: 0.005,
                    ..Default::default()
                },
                "whole number",
            ),
            (
                Perturbation {
                    attitude_noise_deg: f64::NAN,
                    ..Default::default()
                },
                "attitude_noise_deg",
            ),
            (
                Perturbation {
                    kp_scale: 0.0,
                    ..Default::default()
                },
                "kp_scale",
            ),
            (
                Perturbation {
                    mass_scale: -1.0,
                    ..Default::default()
                },
                "mass_scale",
            ),
            (
                Perturbation {
                    inertia_scale: f64::INFINITY,
                    ..Default::default()
                },
                "inertia_scale",
            ),
            (
                Perturbation {
                    payload_kg: -0.5,
                    ..Default::default()
                },
                "payload_kg",
            ),
            (
                Perturbation {
                    attitude_bias_deg: [0.0, 120.0, 0.0],
                    ..Default::default()
                },
                "attitude_bias_deg",
            ),
            (
                Perturbation {
                    trunk_com_offset_m: [0.5, 0.0, 0.0],
                    ..Default::default()
                },
                "trunk_com_offset_m",
            ),
        ];
        for (p, field) in cases {
            let e = p.validate(240.0).unwrap_err();
            assert!(e.contains(field) && !e.contains('\n'), "{e}");
        }
        let ok = Perturbation {
            latency_s: 0.0125,
            ..Default::default()
        };
        assert!(ok.validate(240.0).is_ok(), "3 steps at 240 Hz");
        assert_eq!(ok.latency_steps(240.0), 3);
    }
}
