//! The independent check: the trunk attitude that conservation of angular momentum
//! implies for a recorded joint motion, computed with this module's own forward
//! kinematics and the URDF's inertias, without rapier.
//!
//! In free fall the angular momentum about the centre of mass is constant, L0. With
//! the trunk frame held still, joint motion alone gives a momentum `h(q, qd)` about the
//! COM; a rigid rotation w of the whole robot adds `I_c(q) w`. So the trunk's body rate
//! is `w = I_c^-1 (R^T L0 - h)`, and `dR/dt = R [w]x` integrates to the attitude. Between
//! frames q(t) is the cubic Hermite interpolant of the recorded q and qd; the attitude
//! is integrated with classical Runge-Kutta.

use nalgebra::{Matrix3, SMatrix, UnitQuaternion, Vector3};

use crate::frame::Frame;
use crate::robot::{Robot, NUM_JOINTS};

/// Centroidal inertia and joint-motion momentum in the trunk frame.
fn centroidal(
    robot: &Robot,
    q: &[f64; NUM_JOINTS],
    qd: &[f64; NUM_JOINTS],
) -> (Matrix3<f64>, Vector3<f64>) {
    centroidal_at(robot, &robot.forward_kinematics(q), qd)
}

/// [`centroidal`] for the link poses of a configuration (its forward kinematics).
fn centroidal_at(
    robot: &Robot,
    poses: &[crate::robot::Pose],
    qd: &[f64; NUM_JOINTS],
) -> (Matrix3<f64>, Vector3<f64>) {
    let n = robot.links.len();
    let mut w = vec![Vector3::zeros(); n];
    let mut v_origin = vec![Vector3::zeros(); n];
    let mut com = vec![Vector3::zeros(); n];
    let mut mass_total = 0.0;
    let mut c = Vector3::zeros();
    for (i, link) in robot.links.iter().enumerate() {
        if let (Some(p), Some(j)) = (link.parent, &link.parent_joint) {
            let o = poses[i].translation;
            v_origin[i] = v_origin[p] + w[p].cross(&(o - poses[p].translation));
            w[i] = w[p];
            if let (Some(axis), Some(k)) = (j.axis, j.actuated) {
                w[i] += poses[i].rotation * axis * qd[k];
            }
        }
        com[i] = poses[i].transform_point(&link.inertial.com);
        mass_total += link.inertial.mass;
        c += com[i] * link.inertial.mass;
    }
    c /= mass_total;
    let mut ic = Matrix3::zeros();
    let mut h = Vector3::zeros();
    for (i, link) in robot.links.iter().enumerate() {
        let m = link.inertial.mass;
        let r = poses[i].rotation.to_rotation_matrix();
        let inertia = r.matrix() * link.inertial.inertia * r.matrix().transpose();
        let d = com[i] - c;
        ic += inertia + m * (Matrix3::identity() * d.norm_squared() - d * d.transpose());
        let v = v_origin[i] + w[i].cross(&(com[i] - poses[i].translation));
        h += inertia * w[i] + d.cross(&(v * m));
    }
    (ic, h)
}

/// The centroidal map of a configuration `q`, in the trunk frame: the whole robot's
/// inertia about its centre of mass, `I_c(q)`, and the 3x12 matrix `H(q)` whose product
/// with the joint speeds is their momentum about the COM with the trunk held still
/// (`h(q, qd) = H(q) qd`). The trunk's body rate for a momentum `L` (trunk frame) is
/// then `I_c^-1 (L - H qd)`: how joint motion turns the trunk, for a landing controller.
pub fn centroidal_map(
    robot: &Robot,
    q: &[f64; NUM_JOINTS],
) -> (Matrix3<f64>, SMatrix<f64, 3, NUM_JOINTS>) {
    // h is linear in qd: its columns are the unit joint speeds' momenta, all at the
    // same link poses
    let poses = robot.forward_kinematics(q);
    let mut h = SMatrix::<f64, 3, NUM_JOINTS>::zeros();
    let mut ic = Matrix3::zeros();
    for k in 0..NUM_JOINTS {
        let mut e = [0.0; NUM_JOINTS];
        e[k] = 1.0;
        let (i, col) = centroidal_at(robot, &poses, &e);
        ic = i;
        h.set_column(k, &col);
    }
    (ic, h)
}

/// Hermite interpolation of joint angles and speeds between two frames, `s` in [0, 1].
fn hermite(a: &Frame, b: &Frame, s: f64) -> ([f64; NUM_JOINTS], [f64; NUM_JOINTS]) {
    let h = b.t - a.t;
    let (s2, s3) = (s * s, s * s * s);
    let (h00, h10, h01, h11) = (
        2.0 * s3 - 3.0 * s2 + 1.0,
        s3 - 2.0 * s2 + s,
        -2.0 * s3 + 3.0 * s2,
        s3 - s2,
    );
    let (d00, d10, d01, d11) = (
        6.0 * s2 - 6.0 * s,
        3.0 * s2 - 4.0 * s + 1.0,
        -6.0 * s2 + 6.0 * s,
        3.0 * s2 - 2.0 * s,
    );
    let q = std::array::from_fn(|k| {
        h00 * a.q[k] + h10 * h * a.qd[k] + h01 * b.q[k] + h11 * h * b.qd[k]
    });
    let qd = std::array::from_fn(|k| {
        (d00 * a.q[k] + d10 * h * a.qd[k] + d01 * b.q[k] + d11 * h * b.qd[k]) / h
    });
    (q, qd)
}

fn quat(f: &Frame) -> UnitQuaternion<f64> {
    let [w, x, y, z] = f.quat_wxyz;
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
}

/// The reference attitude at every frame, and the angle (deg) between it and each
/// frame's simulated attitude. Starts from the first frame's attitude and body rate.
/// `substeps` Runge-Kutta steps are taken per frame interval.
pub fn attitude_errors(
    robot: &Robot,
    frames: &[Frame],
    substeps: usize,
) -> (Vec<UnitQuaternion<f64>>, Vec<f64>) {
    let Some(first) = frames.first() else {
        return (vec![], vec![]);
    };
    let mut r = quat(first);
    let (ic0, h0) = centroidal(robot, &first.q, &first.qd);
    let w0_body = r.inverse() * Vector3::from(first.base_angvel);
    let l0 = r * (ic0 * w0_body + h0);
    let rate =
        |r: &UnitQuaternion<f64>, q: &[f64; NUM_JOINTS], qd: &[f64; NUM_JOINTS]| -> Vector3<f64> {
            let (ic, h) = centroidal(robot, q, qd);
            ic.lu()
                .solve(&(r.inverse() * l0 - h))
                .unwrap_or_else(Vector3::zeros)
        };
    // dq/dt = q * (0, w/2) for a body rate w
    let deriv = |r: &nalgebra::Quaternion<f64>, w: &Vector3<f64>| {
        r * nalgebra::Quaternion::from_parts(0.0, *w * 0.5)
    };
    let mut refs = vec![r];
    let mut errs = vec![quat(first).angle_to(&r).to_degrees()];
    let n = substeps.max(1);
    for pair in frames.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let h = (b.t - a.t) / n as f64;
        for s in 0..n {
            let s0 = s as f64 / n as f64;
            let sm = (s as f64 + 0.5) / n as f64;
            let s1 = (s as f64 + 1.0) / n as f64;
            let (q0, qd0) = hermite(a, b, s0);
            let (qm, qdm) = hermite(a, b, sm);
            let (q1, qd1) = hermite(a, b, s1);
            let x = *r.quaternion();
            let unit = |x: nalgebra::Quaternion<f64>| UnitQuaternion::from_quaternion(x);
            let k1 = deriv(&x, &rate(&r, &q0, &qd0));
            let x2 = x + k1 * (h / 2.0);
            let k2 = deriv(&x2, &rate(&unit(x2), &qm, &qdm));
            let x3 = x + k2 * (h / 2.0);
            let k3 = deriv(&x3, &rate(&unit(x3), &qm, &qdm));
            let x4 = x + k3 * h;
            let k4 = deriv(&x4, &rate(&unit(x4), &q1, &qd1));
            r = unit(x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0));
        }
        refs.push(r);
        errs.push(quat(b).angle_to(&r).to_degrees());
    }
    (refs, errs)
}
