//! The asteroid's surface: a plane the robot's links collide with through rapier's
//! contact solver (`[ground]` in a scenario). Without one the robot is in free flight.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A flat ground, level or sloped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ground {
    /// Height of the plane (m) where it passes above or below the world origin.
    #[serde(default)]
    pub height_m: f64,
    /// The plane's upward normal (world frame, any length); `[0, 0, 1]` (level) when
    /// neither this nor `slope_deg` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<[f64; 3]>,
    /// A slope instead of a normal: the plane rises along +x by this angle (deg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slope_deg: Option<f64>,
    /// Coulomb friction coefficient between a link and the ground.
    #[serde(default = "default_friction")]
    pub friction: f64,
}

fn default_friction() -> f64 {
    0.8
}

impl Default for Ground {
    fn default() -> Self {
        Self {
            height_m: 0.0,
            normal: None,
            slope_deg: None,
            friction: default_friction(),
        }
    }
}

impl Ground {
    /// Checks every value: a one-line reason naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.height_m.is_finite() && self.height_m.abs() <= 1000.0) {
            return Err(format!(
                "ground.height_m = {} must be finite and within 1000",
                self.height_m
            ));
        }
        match (self.normal, self.slope_deg) {
            (Some(_), Some(_)) => {
                return Err("ground: give normal or slope_deg, not both".into());
            }
            (Some(n), None) => {
                let v = Vector3::from(n);
                if !(n.iter().all(|x| x.is_finite()) && v.norm() > 1e-9) {
                    return Err(format!("ground.normal = {n:?} must be finite and non-zero"));
                }
                if v.z <= 0.0 {
                    return Err(format!(
                        "ground.normal = {n:?} must point up (a positive z)"
                    ));
                }
            }
            (None, Some(s)) => {
                if !(s.is_finite() && s.abs() < 90.0) {
                    return Err(format!("ground.slope_deg = {s} must be within (-90, 90)"));
                }
            }
            (None, None) => {}
        }
        if !(self.friction.is_finite() && (0.0..=10.0).contains(&self.friction)) {
            return Err(format!(
                "ground.friction = {} must be in [0, 10]",
                self.friction
            ));
        }
        Ok(())
    }

    /// The plane's unit upward normal.
    pub fn unit_normal(&self) -> Vector3<f64> {
        match (self.normal, self.slope_deg) {
            (Some(n), _) => Vector3::from(n).normalize(),
            (None, Some(s)) => {
                let s = s.to_radians();
                Vector3::new(-s.sin(), 0.0, s.cos())
            }
            (None, None) => Vector3::z(),
        }
    }

    /// A point of the plane: above (or below) the world origin by `height_m`.
    pub fn point(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, self.height_m)
    }

    /// Signed height of a point above the plane, along its normal (m).
    pub fn height_of(&self, p: &Vector3<f64>) -> f64 {
        (p - self.point()).dot(&self.unit_normal())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slope_tilts_the_normal_and_bad_values_are_refused_by_name() {
        let g = Ground {
            slope_deg: Some(30.0),
            ..Ground::default()
        };
        assert!(g.validate().is_ok());
        let n = g.unit_normal();
        assert!((n.z - 30f64.to_radians().cos()).abs() < 1e-12 && n.x < 0.0);
        // the plane rises along +x
        assert!(g.height_of(&Vector3::new(1.0, 0.0, 0.0)) < 0.0);
        for (bad, field) in [
            (
                Ground {
                    friction: -1.0,
                    ..Ground::default()
                },
                "friction",
            ),
            (
                Ground {
                    height_m: f64::NAN,
                    ..Ground::default()
                },
                "height_m",
            ),
            (
                Ground {
                    normal: Some([0.0, 0.0, -1.0]),
                    ..Ground::default()
                },
                "normal",
            ),
            (
                Ground {
                    normal: Some([0.0, 0.0, 1.0]),
                    slope_deg: Some(5.0),
                    ..Ground::default()
                },
                "not both",
            ),
            (
                Ground {
                    slope_deg: Some(90.0),
                    ..Ground::default()
                },
                "slope_deg",
            ),
        ] {
            let err = bad.validate().unwrap_err();
            assert!(err.contains(field) && !err.contains('\n'), "{err}");
        }
    }
}
