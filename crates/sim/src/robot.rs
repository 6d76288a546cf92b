//! The robot as its URDF describes it: links, inertials, geometry, joints and limits.
//!
//! Parsed with urdf-rs, independently of rapier, so that the same numbers feed the
//! simulator, the independent momentum check and the visualisers.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::error::{Result, SimError};

/// The 12 actuated joints in canonical order: FL, FR, RL, RR legs; within a leg the
/// abduction hip, flexion hip, knee (the seed's q vector).
pub const JOINT_NAMES: [&str; 12] = [
    "FL_hip_joint",
    "FL_thigh_joint",
    "FL_calf_joint",
    "FR_hip_joint",
    "FR_thigh_joint",
    "FR_calf_joint",
    "RL_hip_joint",
    "RL_thigh_joint",
    "RL_calf_joint",
    "RR_hip_joint",
    "RR_thigh_joint",
    "RR_calf_joint",
];

/// Number of actuated joints.
pub const NUM_JOINTS: usize = 12;

/// A rigid transform in f64: translation and rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Translation (m).
    pub translation: Vector3<f64>,
    /// Rotation.
    pub rotation: UnitQuaternion<f64>,
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            translation: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
        }
    }

    /// From a URDF origin (xyz, fixed-axis roll-pitch-yaw).
    fn from_urdf(p: &urdf_rs::Pose) -> Self {
        Self {
            translation: Vector3::from(p.xyz.0),
            rotation: UnitQuaternion::from_euler_angles(p.rpy.0[0], p.rpy.0[1], p.rpy.0[2]),
        }
    }

    /// Composition `self * other`.
    fn to_urdf(self) -> urdf_rs::Pose {
        let (r, p, y) = self.rotation.euler_angles();
        urdf_rs::Pose {
            xyz: urdf_rs::Vec3(self.translation.into()),
            rpy: urdf_rs::Vec3([r, p, y]),
        }
    }

    pub fn mul(&self, other: &Pose) -> Pose {
        Pose {
            translation: self.translation + self.rotation * other.translation,
            rotation: self.rotation * other.rotation,
        }
    }

    /// Maps a point from this frame to the parent frame.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.translation + self.rotation * p
    }
}

/// A link's mass properties, in the link frame.
#[derive(Clone, Copy, Debug)]
pub struct Inertial {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the link frame (m).
    pub com: Vector3<f64>,
    /// Inertia tensor about the COM, in link-frame axes (kg m^2).
    pub inertia: Matrix3<f64>,
}

/// A collision or visual primitive.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Shape {
    /// Box with full side lengths (m).
    Box {
        /// Full extents along x, y, z.
        size: [f64; 3],
    },
    /// Cylinder along its local z axis.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Length (m).
        length: f64,
    },
    /// Sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
}

/// A shape placed in its link's frame.
#[derive(Clone, Debug)]
pub struct Geometry {
    /// Pose of the shape in the link frame.
    pub origin: Pose,
    /// The primitive.
    pub shape: Shape,
}

/// One link of the robot.
#[derive(Clone, Debug)]
pub struct Link {
    /// URDF name.
    pub name: String,
    /// Mass properties.
    pub inertial: Inertial,
    /// Collision primitives.
    pub collision: Vec<Geometry>,
    /// Visual primitives.
    pub visual: Vec<Geometry>,
    /// Index of the parent link, `None` for the root.
    pub parent: Option<usize>,
    /// The joint from the parent: pose in the parent frame, and for a revolute joint
    /// its axis and the index into [`JOINT_NAMES`].
    pub parent_joint: Option<LinkJoint>,
}

/// How a link hangs from its parent.
#[derive(Clone, Debug)]
pub struct LinkJoint {
    /// URDF joint name.
    pub name: String,
    /// Joint frame in the parent link's frame (the URDF origin).
    pub origin: Pose,
    /// Rotation axis in the joint frame; `None` for a fixed joint.
    pub axis: Option<Vector3<f64>>,
    /// Index into [`JOINT_NAMES`] for an actuated joint.
    pub actuated: Option<usize>,
}

/// Limits of one actuated joint, read from the URDF.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct JointLimits {
    /// Lower position limit (rad).
    pub lower: f64,
    /// Upper position limit (rad).
    pub upper: f64,
    /// Maximum torque (N m).
    pub effort: f64,
    /// Maximum speed (rad/s).
    pub velocity: f64,
}

/// The robot, validated: a tree rooted at one link with the 12 actuated joints.
#[derive(Clone, Debug)]
pub struct Robot {
    /// The URDF as parsed, handed to rapier3d-urdf.
    pub urdf: urdf_rs::Robot,
    /// Links in topological order (every parent before its children; the root first).
    pub links: Vec<Link>,
    /// Limits of the actuated joints in [`JOINT_NAMES`] order.
    pub limits: [JointLimits; NUM_JOINTS],
}

/// The rigid bodies of a [`Robot`] ([`Robot::bodies`]).
#[derive(Clone, Debug)]
pub(crate) struct Bodies {
    /// The URDF handed to rapier: merged links removed, their inertials and collision
    /// shapes added to their bodies'.
    pub urdf: urdf_rs::Robot,
    /// For each link: the link whose body it belongs to (itself unless merged).
    pub body_of: Vec<usize>,
    /// For each link: its pose in its body's frame (the identity unless merged).
    pub in_body: Vec<Pose>,
    /// For each body (indexed by its link): the body's mass, centre of mass and inertia
    /// in its frame; for a merged link its own.
    pub inertial: Vec<Inertial>,
    /// For each body (indexed by its link): the link each of its collision shapes
    /// comes from, in the URDF's order, the merged links' last; empty for merged links.
    pub collision_owner: Vec<Vec<usize>>,
}

impl Robot {
    /// Reads and validates a URDF file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_str(&text)
    }

    /// The robot shipped in `urdf/a1.urdf`, compiled into the binary.
    pub fn a1() -> Self {
        // The shipped file is tested to load; failing here is a build defect, not input.
        Self::from_str(include_str!("../../../urdf/a1.urdf")).expect("shipped URDF is valid")
    }

    /// Parses and validates URDF text.
    #[allow(clippy::should_implement_trait)]
    pub fn from_str(text: &str) -> Result<Self> {
        let urdf = urdf_rs::read_from_string(text)
            .map_err(|e| SimError::UrdfParse(crate::error::one_line(&e.to_string())))?;
        // link and joint names are quoted as written: keep a name with a newline on one line
        Self::from_urdf(urdf).map_err(|e| match e {
            SimError::UrdfShape(m) => SimError::UrdfShape(crate::error::one_line(&m)),
            other => other,
        })
    }

    pub(crate) fn from_urdf(urdf: urdf_rs::Robot) -> Result<Self> {
        let shape_err = |m: String| SimError::UrdfShape(m);
        if urdf.links.is_empty() {
            return Err(shape_err("no links".into()));
        }
        let index: HashMap<&str, usize> = urdf
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        if index.len() != urdf.links.len() {
            return Err(shape_err("two links share a name".into()));
        }
        // parent joint of each URDF link
        let mut parent_of: Vec<Option<usize>> = vec![None; urdf.links.len()];
        for (ji, j) in urdf.joints.iter().enumerate() {
            let c = *index.get(j.child.link.as_str()).ok_or_else(|| {
                shape_err(format!(
                    "joint {} names unknown child link {}",
                    j.name, j.child.link
                ))
            })?;
            if !index.contains_key(j.parent.link.as_str()) {
                return Err(shape_err(format!(
                    "joint {} names unknown parent link {}",
                    j.name, j.parent.link
                )));
            }
            if parent_of[c].replace(ji).is_some() {
                return Err(shape_err(format!(
                    "link {} has two parent joints",
                    j.child.link
                )));
            }
        }
        let roots: Vec<usize> = (0..urdf.links.len())
            .filter(|&i| parent_of[i].is_none())
            .collect();
        if roots.len() != 1 {
            return Err(shape_err(format!(
                "expected one root link, found {}",
                roots.len()
            )));
        }
        let mut limits = [JointLimits {
            lower: 0.0,
            upper: 0.0,
            effort: 0.0,
            velocity: 0.0,
        }; NUM_JOINTS];
        let mut seen = [false; NUM_JOINTS];
        for j in &urdf.joints {
            let actuated = JOINT_NAMES.iter().position(|n| *n == j.name);
            match (&j.joint_type, actuated) {
                (urdf_rs::JointType::Revolute, Some(k)) => {
                    let l = &j.limit;
                    let ok = l.lower.is_finite()
                        && l.upper.is_finite()
                        && l.lower < l.upper
                        && l.effort.is_finite()
                        && l.effort > 0.0
                        && l.velocity.is_finite()
                        && l.velocity > 0.0;
                    if !ok {
                        return Err(shape_err(format!(
                            "joint {} needs lower < upper and positive effort and velocity limits",
                            j.name
                        )));
                    }
                    limits[k] = JointLimits {
                        lower: l.lower,
                        upper: l.upper,
                        effort: l.effort,
                        velocity: l.velocity,
                    };
                    seen[k] = true;
                }
                (urdf_rs::JointType::Fixed, None) => {}
                (t, _) => {
                    return Err(shape_err(format!(
                        "joint {} is {:?}: only the 12 revolute joints {} .. {} and fixed joints are supported",
                        j.name, t, JOINT_NAMES[0], JOINT_NAMES[11]
                    )))
                }
            }
        }
        if let Some(k) = seen.iter().position(|s| !s) {
            let n = seen.iter().filter(|s| **s).count();
            return Err(shape_err(format!(
                "expected the 12 revolute joints {} .. {}, found {n}; missing {}",
                JOINT_NAMES[0], JOINT_NAMES[11], JOINT_NAMES[k]
            )));
        }
        // topological order by breadth-first walk from the root
        let mut order = vec![roots[0]];
        let mut i = 0;
        while i < order.len() {
            let p = order[i];
            for (ji, j) in urdf.joints.iter().enumerate() {
                if j.parent.link == urdf.links[p].name {
                    let c = index[j.child.link.as_str()];
                    debug_assert_eq!(parent_of[c], Some(ji));
                    order.push(c);
                }
            }
            i += 1;
        }
        if order.len() != urdf.links.len() {
            return Err(shape_err("the links do not form one tree".into()));
        }
        let pos_in_order: HashMap<usize, usize> =
            order.iter().enumerate().map(|(k, &u)| (u, k)).collect();
        let mut links = Vec::with_capacity(order.len());
        for &u in &order {
            let l = &urdf.links[u];
            let inertial = convert_inertial(&l.inertial, &l.name)?;
            let (parent, parent_joint) = match parent_of[u] {
                None => (None, None),
                Some(ji) => {
                    let j = &urdf.joints[ji];
                    let actuated = JOINT_NAMES.iter().position(|n| *n == j.name);
                    let axis = if actuated.is_some() {
                        let a = Vector3::from(j.axis.xyz.0);
                        if a.norm() <= 1e-9 || !a.iter().all(|v| v.is_finite()) {
                            return Err(shape_err(format!("joint {} has a zero axis", j.name)));
                        }
                        Some(a.normalize())
                    } else {
                        None
                    };
                    (
                        Some(pos_in_order[&index[j.parent.link.as_str()]]),
                        Some(LinkJoint {
                            name: j.name.clone(),
                            origin: Pose::from_urdf(&j.origin),
                            axis,
                            actuated,
                        }),
                    )
                }
            };
            links.push(Link {
                name: l.name.clone(),
                inertial,
                collision: l
                    .collision
                    .iter()
                    .map(|c| convert_geometry(&c.origin, &c.geometry, &l.name))
                    .collect::<Result<_>>()?,
                visual: l
                    .visual
                    .iter()
                    .map(|c| convert_geometry(&c.origin, &c.geometry, &l.name))
                    .collect::<Result<_>>()?,
                parent,
                parent_joint,
            });
        }
        Ok(Self {
            urdf,
            links,
            limits,
        })
    }

    /// The nominal pose: the middle of every joint's range (rad), which is also where
    /// an all-zero normalised action drives the joints.
    pub fn nominal_pose(&self) -> [f64; NUM_JOINTS] {
        std::array::from_fn(|k| 0.5 * (self.limits[k].lower + self.limits[k].upper))
    }

    /// Standing level in pose `q`: how far above the ground the trunk's origin and the
    /// centre of mass are (m), the ground touching the lowest point of the robot's
    /// spheres (the feet).
    pub fn standing_heights(&self, q: &[f64; NUM_JOINTS]) -> (f64, f64) {
        let poses = self.forward_kinematics(q);
        let mut lowest = f64::INFINITY;
        for (link, pose) in self.links.iter().zip(&poses) {
            for g in &link.collision {
                if let Shape::Sphere { radius } = g.shape {
                    lowest = lowest.min(pose.mul(&g.origin).translation.z - radius);
                }
            }
        }
        (-lowest, self.com_of(&poses).z - lowest)
    }

    /// The centre of mass in the root (trunk) frame in pose `q` (m).
    pub fn centre_of_mass(&self, q: &[f64; NUM_JOINTS]) -> Vector3<f64> {
        self.com_of(&self.forward_kinematics(q))
    }

    /// The centre of mass of the links at `poses` (root frame).
    fn com_of(&self, poses: &[Pose]) -> Vector3<f64> {
        let sum: Vector3<f64> = self
            .links
            .iter()
            .zip(poses)
            .map(|(l, p)| p.transform_point(&l.inertial.com) * l.inertial.mass)
            .sum();
        sum / self.total_mass()
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.inertial.mass).sum()
    }

    /// Index (in [`Robot::links`]) of a link by name.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Link names in [`Robot::links`] order.
    pub fn link_names(&self) -> Vec<String> {
        self.links.iter().map(|l| l.name.clone()).collect()
    }

    /// The robot as the rigid bodies the simulator moves: a link joined to its parent by
    /// a fixed joint (the A1's feet) is merged into its parent's body, with its mass,
    /// inertia and collision shapes, so that rapier's multibody holds one link per moving
    /// body (13 for the A1, not 17). Every link keeps its name, pose and contacts.
    pub(crate) fn bodies(&self) -> Bodies {
        let n = self.links.len();
        let mut body_of: Vec<usize> = (0..n).collect();
        let mut in_body = vec![Pose::identity(); n];
        for (i, link) in self.links.iter().enumerate() {
            if let (Some(p), Some(j)) = (link.parent, &link.parent_joint) {
                if j.actuated.is_none() {
                    body_of[i] = body_of[p];
                    in_body[i] = in_body[p].mul(&j.origin);
                }
            }
        }
        let mut inertial: Vec<Inertial> = self.links.iter().map(|l| l.inertial).collect();
        let mut collision_owner: Vec<Vec<usize>> = self
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| vec![i; l.collision.len()])
            .collect();
        let mut urdf = self.urdf.clone();
        let urdf_index: HashMap<String, usize> = urdf
            .links
            .iter()
            .enumerate()
            .map(|(u, l)| (l.name.clone(), u))
            .collect();
        for b in (0..n).filter(|&b| body_of[b] == b) {
            let members: Vec<usize> = (0..n).filter(|&i| body_of[i] == b).collect();
            if members.len() == 1 {
                continue;
            }
            let mass: f64 = members.iter().map(|&i| self.links[i].inertial.mass).sum();
            let com = members
                .iter()
                .map(|&i| {
                    in_body[i].transform_point(&self.links[i].inertial.com)
                        * self.links[i].inertial.mass
                })
                .sum::<Vector3<f64>>()
                / mass;
            let mut inertia = Matrix3::zeros();
            for &i in &members {
                let l = &self.links[i].inertial;
                let r = in_body[i].rotation.to_rotation_matrix();
                let d = in_body[i].transform_point(&l.com) - com;
                inertia += r.matrix() * l.inertia * r.matrix().transpose()
                    + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * l.mass;
            }
            inertial[b] = Inertial { mass, com, inertia };
            let ub = urdf_index[&self.links[b].name];
            urdf.links[ub].inertial = urdf_rs::Inertial {
                origin: urdf_rs::Pose {
                    xyz: urdf_rs::Vec3(com.into()),
                    rpy: urdf_rs::Vec3([0.0; 3]),
                },
                mass: urdf_rs::Mass { value: mass },
                inertia: urdf_rs::Inertia {
                    ixx: inertia[(0, 0)],
                    ixy: inertia[(0, 1)],
                    ixz: inertia[(0, 2)],
                    iyy: inertia[(1, 1)],
                    iyz: inertia[(1, 2)],
                    izz: inertia[(2, 2)],
                },
            };
            for &i in members.iter().filter(|&&i| i != b) {
                let merged = urdf.links[urdf_index[&self.links[i].name]]
                    .collision
                    .clone();
                for mut c in merged {
                    c.origin = in_body[i].mul(&Pose::from_urdf(&c.origin)).to_urdf();
                    urdf.links[ub].collision.push(c);
                    collision_owner[b].push(i);
                }
                collision_owner[i].clear();
            }
        }
        // joints into merged links go; joints out of them start from their body
        let merged_name =
            |name: &str| -> Option<usize> { self.link_index(name).filter(|&i| body_of[i] != i) };
        urdf.joints.retain(|j| merged_name(&j.child.link).is_none());
        for j in &mut urdf.joints {
            if let Some(i) = merged_name(&j.parent.link) {
                j.origin = in_body[i].mul(&Pose::from_urdf(&j.origin)).to_urdf();
                j.parent.link = self.links[body_of[i]].name.clone();
            }
        }
        urdf.links.retain(|l| merged_name(&l.name).is_none());
        Bodies {
            urdf,
            body_of,
            in_body,
            inertial,
            collision_owner,
        }
    }

    /// Poses of every link in the root frame for joint angles `q` (forward kinematics,
    /// written independently of rapier).
    pub fn forward_kinematics(&self, q: &[f64; NUM_JOINTS]) -> Vec<Pose> {
        let mut out: Vec<Pose> = Vec::with_capacity(self.links.len());
        for link in &self.links {
            let pose = match (&link.parent, &link.parent_joint) {
                (Some(p), Some(j)) => {
                    let mut local = j.origin;
                    if let (Some(axis), Some(k)) = (j.axis, j.actuated) {
                        let r = UnitQuaternion::from_axis_angle(
                            &nalgebra::Unit::new_unchecked(axis),
                            q[k],
                        );
                        local.rotation *= r;
                    }
                    out[*p].mul(&local)
                }
                _ => Pose::identity(),
            };
            out.push(pose);
        }
        out
    }
}

fn convert_inertial(i: &urdf_rs::Inertial, link: &str) -> Result<Inertial> {
    let t = &i.inertia;
    let m = i.mass.value;
    let local = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    let finite = m.is_finite() && local.iter().all(|v| v.is_finite());
    if !finite || m <= 0.0 {
        return Err(SimError::UrdfShape(format!(
            "link {link} needs a positive finite mass and a finite inertia"
        )));
    }
    let origin = Pose::from_urdf(&i.origin);
    let r: Rotation3<f64> = origin.rotation.to_rotation_matrix();
    let inertia = r.matrix() * local * r.matrix().transpose();
    let eig = inertia.symmetric_eigenvalues();
    if eig.iter().any(|e| *e <= 0.0) {
        return Err(SimError::UrdfShape(format!(
            "link {link} has an inertia tensor that is not positive definite"
        )));
    }
    Ok(Inertial {
        mass: m,
        com: origin.translation,
        inertia,
    })
}

fn convert_geometry(origin: &urdf_rs::Pose, g: &urdf_rs::Geometry, link: &str) -> Result<Geometry> {
    let shape = match g {
        urdf_rs::Geometry::Box { size } => Shape::Box { size: size.0 },
        urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
        _ => {
            return Err(SimError::UrdfShape(format!(
                "link {link}: only box, cylinder and sphere geometry is supported"
            )))
        }
    };
    Ok(Geometry {
        origin: Pose::from_urdf(origin),
        shape,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_feet_merge_into_their_calves_with_mass_inertia_and_shapes() {
        let robot = Robot::a1();
        let b = robot.bodies();
        assert_eq!(b.urdf.links.len(), 13);
        assert_eq!(b.urdf.joints.len(), 12);
        let total: f64 = (0..robot.links.len())
            .filter(|&i| b.body_of[i] == i)
            .map(|i| b.inertial[i].mass)
            .sum();
        assert!((total - robot.total_mass()).abs() < 1e-12);
        for leg in ["FL", "FR", "RL", "RR"] {
            let foot = robot.link_index(&format!("{leg}_foot")).unwrap();
            let calf = robot.link_index(&format!("{leg}_calf")).unwrap();
            assert_eq!(b.body_of[foot], calf);
            assert!(b.collision_owner[foot].is_empty());
            assert_eq!(
                b.collision_owner[calf]
                    .iter()
                    .filter(|&&o| o == foot)
                    .count(),
                robot.links[foot].collision.len()
            );
            // the foot's shapes sit where the foot is, in the calf's frame
            let j = robot.links[foot].parent_joint.as_ref().unwrap().origin;
            let merged = &b
                .urdf
                .links
                .iter()
                .find(|l| l.name == robot.links[calf].name)
                .unwrap();
            let last = merged.collision.last().unwrap();
            let expect = j.mul(&robot.links[foot].collision.last().unwrap().origin);
            assert!((Vector3::from(last.origin.xyz.0) - expect.translation).norm() < 1e-12);
            // the body's centre of mass lies between the calf's and the foot's
            let (mc, mf) = (
                robot.links[calf].inertial.mass,
                robot.links[foot].inertial.mass,
            );
            let com = (robot.links[calf].inertial.com * mc
                + j.transform_point(&robot.links[foot].inertial.com) * mf)
                / (mc + mf);
            assert!((b.inertial[calf].com - com).norm() < 1e-12);
            // parallel axes: the merged inertia exceeds the sum of the two about their own centres
            let sum = robot.links[calf].inertial.inertia + robot.links[foot].inertial.inertia;
            assert!((b.inertial[calf].inertia - sum)
                .symmetric_eigenvalues()
                .iter()
                .all(|e| *e > -1e-12));
        }
    }
}
