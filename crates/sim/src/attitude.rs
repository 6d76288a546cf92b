//! Attitude conventions: Euler angles and the singularity-free attitude error.
//!
//! Euler angles are roll, pitch, yaw with `R = Rz(yaw) * Rx(roll) * Ry(pitch)` (z-x-y,
//! intrinsic): yaw is the heading about world z, roll the middle angle in [-90, 90] deg,
//! pitch in (-180, 180] deg. The seed's pitch maneuver (pitch to +-140 deg with roll =
//! yaw = 0) is then continuous, which the usual z-y-x order (pitch the middle angle,
//! folding at +-90 deg) is not; the singularity sits at roll = +-90 deg instead.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Rotation from Euler angles (rad): `[roll, pitch, yaw]`.
pub fn from_euler(rpy: [f64; 3]) -> UnitQuaternion<f64> {
    let [roll, pitch, yaw] = rpy;
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
}

/// Euler angles (rad) `[roll, pitch, yaw]` of a rotation, in this module's convention.
pub fn to_euler(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let r: Rotation3<f64> = q.to_rotation_matrix();
    let m: &Matrix3<f64> = r.matrix();
    let roll = m[(2, 1)].clamp(-1.0, 1.0).asin();
    let pitch = (-m[(2, 0)]).atan2(m[(2, 2)]);
    let yaw = (-m[(0, 1)]).atan2(m[(1, 1)]);
    [roll, pitch, yaw]
}

/// Attitude error (rad): the rotation vector of `target^-1 * q`, in the target's body
/// axes. For an error about one axis it equals the plain angle about that axis.
pub fn error(q: &UnitQuaternion<f64>, target: &UnitQuaternion<f64>) -> Vector3<f64> {
    (target.inverse() * q).scaled_axis()
}

/// A maneuver's goal: a target attitude, or with `free_yaw` any attitude that differs
/// from it by a turn about the target's own up axis (a landing site: its slope matters,
/// the heading on it does not).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Goal {
    /// The target attitude.
    pub target: UnitQuaternion<f64>,
    /// Any heading about the target's up axis will do.
    pub free_yaw: bool,
}

impl Goal {
    /// A goal from a target's `[roll, pitch, yaw]` (rad).
    pub fn from_euler(rpy: [f64; 3], free_yaw: bool) -> Self {
        Self {
            target: from_euler(rpy),
            free_yaw,
        }
    }

    /// The goal's attitude nearest to `q`: the target, and with a free yaw, the target
    /// turned about its up axis to `q`'s heading (the twist of the swing-twist
    /// decomposition of `target^-1 q`, so that what remains turns about a horizontal
    /// axis: a pure tilt).
    pub fn nearest(&self, q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
        if !self.free_yaw {
            return self.target;
        }
        let r = *(self.target.inverse() * q).quaternion();
        let k = (r.w * r.w + r.k * r.k).sqrt();
        if k < 1e-12 {
            // upside down by a half turn about a horizontal axis: every heading is as far
            return self.target;
        }
        self.target
            * UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w / k, 0.0, 0.0, r.k / k))
    }

    /// The attitude relative to the nearest attitude of the goal ([`Goal::nearest`]).
    pub fn relative(&self, q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
        self.nearest(q).inverse() * q
    }

    /// Per-axis error (rad): the rotation vector of [`Goal::relative`], in the
    /// target's body axes (with a free yaw, its z component is 0).
    pub fn error(&self, q: &UnitQuaternion<f64>) -> Vector3<f64> {
        self.relative(q).scaled_axis()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip_over_the_seed_maneuvers() {
        for pitch in (-179..=180).step_by(7) {
            for roll in [-80.0f64, -15.0, 0.0, 30.0, 85.0] {
                for yaw in [-170.0f64, -90.0, 0.0, 45.0, 90.0] {
                    let rpy = [
                        roll.to_radians(),
                        (pitch as f64).to_radians(),
                        yaw.to_radians(),
                    ];
                    let back = to_euler(&from_euler(rpy));
                    for k in 0..3 {
                        let d = (back[k] - rpy[k] + std::f64::consts::PI)
                            .rem_euclid(2.0 * std::f64::consts::PI)
                            - std::f64::consts::PI;
                        assert!(d.abs() < 1e-9, "{rpy:?} -> {back:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn pitch_sweep_through_140_degrees_is_continuous() {
        let mut last = to_euler(&from_euler([0.0, -140f64.to_radians(), 0.0]));
        for i in -1400..=1400 {
            let p = (i as f64 / 10.0).to_radians();
            let e = to_euler(&from_euler([0.0, p, 0.0]));
            assert!((e[1] - p).abs() < 1e-9 && e[0].abs() < 1e-9 && e[2].abs() < 1e-9);
            assert!((e[1] - last[1]).abs() < 0.01);
            last = e;
        }
    }

    #[test]
    fn single_axis_error_is_the_plain_angle() {
        let t = from_euler([0.0, 0.0, 0.0]);
        let e = error(&from_euler([0.0, 140f64.to_radians(), 0.0]), &t);
        assert!((e.y - 140f64.to_radians()).abs() < 1e-9 && e.x.abs() < 1e-12 && e.z.abs() < 1e-12);
        let e = error(&from_euler([-0.5, 0.0, 0.0]), &t);
        assert!((e.x + 0.5).abs() < 1e-12);
        let e = error(&from_euler([0.0, 0.0, 1.2]), &from_euler([0.0, 0.0, 0.2]));
        assert!((e.z - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_free_yaw_goal_ignores_the_heading_about_the_target_up_axis() {
        let slope = [10f64.to_radians(), -20f64.to_radians(), 0.0];
        let fixed = Goal::from_euler(slope, false);
        let free = Goal::from_euler(slope, true);
        for yaw in [-170.0f64, -60.0, 0.0, 35.0, 120.0] {
            // on the slope, at any heading about its normal: no error
            let on = fixed.target
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw.to_radians());
            assert!(free.error(&on).norm() < 1e-9, "yaw {yaw}");
            if yaw != 0.0 {
                assert!(fixed.error(&on).norm() > 0.5f64.to_radians());
            }
            // tilted off it by 30 deg about a horizontal axis: that tilt, whatever the heading
            let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians());
            let off = on * tilt;
            let e = free.error(&off);
            assert!((e.norm() - 30f64.to_radians()).abs() < 1e-9, "{e}");
            assert!(e.z.abs() < 1e-12);
            // the tilt is the angle between the body's up axis and the slope normal
            let up = off * Vector3::z();
            let n = fixed.target * Vector3::z();
            assert!((up.angle(&n) - e.norm()).abs() < 1e-9);
        }
    }
}
