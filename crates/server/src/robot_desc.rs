//! The robot as the page draws it, taken from the URDF: links with their collision
//! and visual geometry, joints with their ranges.

use astrodog_sim::{Geometry, Pose, Robot, Shape, JOINT_NAMES, NUM_JOINTS};
use serde::Serialize;

/// A rigid transform as JSON: translation and `[w, x, y, z]` rotation.
#[derive(Clone, Debug, Serialize)]
pub struct PoseDesc {
    /// Translation (m).
    pub xyz: [f64; 3],
    /// Rotation quaternion `[w, x, y, z]`.
    pub quat_wxyz: [f64; 4],
}

impl From<&Pose> for PoseDesc {
    fn from(p: &Pose) -> Self {
        let q = p.rotation.quaternion();
        Self {
            xyz: p.translation.into(),
            quat_wxyz: [q.w, q.i, q.j, q.k],
        }
    }
}

/// A primitive placed in its link's frame.
#[derive(Clone, Debug, Serialize)]
pub struct GeometryDesc {
    /// Pose in the link frame.
    pub origin: PoseDesc,
    /// The primitive (cylinders along their local z axis, as in URDF).
    pub shape: Shape,
}

impl From<&Geometry> for GeometryDesc {
    fn from(g: &Geometry) -> Self {
        Self {
            origin: (&g.origin).into(),
            shape: g.shape.clone(),
        }
    }
}

/// The joint by which a link hangs from its parent.
#[derive(Clone, Debug, Serialize)]
pub struct JointDesc {
    /// URDF joint name.
    pub name: String,
    /// Joint frame in the parent link's frame.
    pub origin: PoseDesc,
    /// Rotation axis in the joint frame; absent for a fixed joint.
    pub axis: Option<[f64; 3]>,
    /// Index into `joint_names` for an actuated joint.
    pub actuated: Option<usize>,
}

/// One link.
#[derive(Clone, Debug, Serialize)]
pub struct LinkDesc {
    /// URDF name; `link_poses[i]` of a frame is the pose of link `i`.
    pub name: String,
    /// Index of the parent link, absent for the root.
    pub parent: Option<usize>,
    /// The joint from the parent.
    pub joint: Option<JointDesc>,
    /// Mass (kg).
    pub mass: f64,
    /// Collision primitives.
    pub collision: Vec<GeometryDesc>,
    /// Visual primitives.
    pub visual: Vec<GeometryDesc>,
}

/// Range and limits of one actuated joint.
#[derive(Clone, Debug, Serialize)]
pub struct JointRange {
    /// URDF joint name.
    pub name: &'static str,
    /// Lower position limit (rad).
    pub lower: f64,
    /// Upper position limit (rad).
    pub upper: f64,
    /// Maximum torque (N m).
    pub effort: f64,
    /// Maximum speed (rad/s).
    pub velocity: f64,
}

/// `/api/robot`: everything the page needs to build and label the robot.
#[derive(Clone, Debug, Serialize)]
pub struct RobotDescription {
    /// URDF robot name.
    pub name: String,
    /// Links in the order of a frame's `link_poses`.
    pub links: Vec<LinkDesc>,
    /// The 12 actuated joints in canonical order (the order of `q`, `qd`, `tau`).
    pub joint_names: [&'static str; NUM_JOINTS],
    /// Their ranges and limits, same order.
    pub joints: Vec<JointRange>,
    /// Total mass (kg).
    pub total_mass: f64,
}

impl RobotDescription {
    /// The description of a robot.
    pub fn new(robot: &Robot) -> Self {
        Self {
            name: robot.urdf.name.clone(),
            links: robot
                .links
                .iter()
                .map(|l| LinkDesc {
                    name: l.name.clone(),
                    parent: l.parent,
                    joint: l.parent_joint.as_ref().map(|j| JointDesc {
                        name: j.name.clone(),
                        origin: (&j.origin).into(),
                        axis: j.axis.map(Into::into),
                        actuated: j.actuated,
                    }),
                    mass: l.inertial.mass,
                    collision: l.collision.iter().map(Into::into).collect(),
                    visual: l.visual.iter().map(Into::into).collect(),
                })
                .collect(),
            joint_names: JOINT_NAMES,
            joints: JOINT_NAMES
                .iter()
                .zip(&robot.limits)
                .map(|(name, l)| JointRange {
                    name,
                    lower: l.lower,
                    upper: l.upper,
                    effort: l.effort,
                    velocity: l.velocity,
                })
                .collect(),
            total_mass: robot.total_mass(),
        }
    }
}
