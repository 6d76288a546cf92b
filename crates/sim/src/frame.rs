//! Frames (one per control step) and the trajectory file of DESIGN.md's contract.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::robot::{Robot, JOINT_NAMES, NUM_JOINTS};

/// A pair of links in real contact (negative distance), robot link indices, with the
/// deepest penetration between them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SelfContact {
    /// The two links, smaller index first.
    pub links: [usize; 2],
    /// Penetration depth (m), positive.
    pub depth_m: f64,
}

/// Where an episode with a ground stands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// A hop's push-off: standing on the ground from the start until no link touches it.
    Stance,
    /// In the air, before the first ground contact (after a hop's liftoff).
    #[default]
    Flight,
    /// From the first ground contact on, while not at rest.
    Landing,
    /// At rest standing: every foot (the robot's leaf links) on the ground and the
    /// trunk's origin slower than [`REST_SPEED_MPS`] over the control step.
    Rest,
}

/// Trunk speed (m/s) under which a robot on all its feet is at rest.
pub const REST_SPEED_MPS: f64 = 0.01;

impl Phase {
    /// The name files carry.
    pub fn name(&self) -> &'static str {
        match self {
            Phase::Stance => "stance",
            Phase::Flight => "flight",
            Phase::Landing => "landing",
            Phase::Rest => "rest",
        }
    }

    /// The phase of a name files carry (None for a name that is not one).
    pub fn from_name(name: &str) -> Option<Self> {
        [Phase::Stance, Phase::Flight, Phase::Landing, Phase::Rest]
            .into_iter()
            .find(|p| p.name() == name)
    }
}

/// The robot on the ground during one control step (scenarios with a `[ground]`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GroundContact {
    /// Links touching the ground (robot link indices, ascending).
    pub links: Vec<usize>,
    /// Total normal force of the ground on the robot (N), averaged over the step.
    pub force_n: f64,
    /// The episode's phase after this control step.
    pub phase: Phase,
}

/// The state after one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Simulated time (s).
    pub t: f64,
    /// Root link (trunk) origin, world frame (m).
    pub base_pos: [f64; 3],
    /// Root link attitude, `[w, x, y, z]`.
    pub quat_wxyz: [f64; 4],
    /// `[roll, pitch, yaw]` (deg), see [`crate::attitude`].
    pub euler_deg: [f64; 3],
    /// Root link angular velocity, world frame (rad/s).
    pub base_angvel: [f64; 3],
    /// Joint angles (rad), canonical order.
    pub q: [f64; NUM_JOINTS],
    /// Joint speeds (rad/s).
    pub qd: [f64; NUM_JOINTS],
    /// PD torques commanded at this state (N m), clamped to the URDF's effort limit.
    pub tau: [f64; NUM_JOINTS],
    /// PD targets in force (rad).
    pub targets: [f64; NUM_JOINTS],
    /// Link pairs in real contact.
    pub self_collisions: Vec<SelfContact>,
    /// World pose of every link, robot link order: `[x, y, z, qw, qx, qy, qz]`.
    pub link_poses: Vec<[f64; 7]>,
    /// Centre of mass (m).
    pub com: [f64; 3],
    /// Linear momentum (kg m/s).
    pub linear_momentum: [f64; 3],
    /// Angular momentum about the centre of mass, world frame (kg m^2/s).
    pub angular_momentum: [f64; 3],
    /// Natural scale of the angular momentum (see [`crate::Momentum`]).
    pub angular_momentum_scale: f64,
    /// Contact with the ground in this control step; `None` without a ground.
    pub ground: Option<GroundContact>,
}

/// A frame as the trajectory file writes it.
#[derive(Serialize)]
pub struct FrameRecord<'a> {
    t: f64,
    base_pos: [f64; 3],
    quat_wxyz: [f64; 4],
    euler_deg: [f64; 3],
    base_angvel: [f64; 3],
    q: [f64; NUM_JOINTS],
    qd: [f64; NUM_JOINTS],
    tau: [f64; NUM_JOINTS],
    targets: [f64; NUM_JOINTS],
    self_collisions: Vec<[&'a str; 2]>,
    self_collision_depth_m: Vec<f64>,
    reward: &'a BTreeMap<String, f64>,
    link_poses: &'a [[f64; 7]],
    com: [f64; 3],
    linear_momentum: [f64; 3],
    angular_momentum: [f64; 3],
    angular_momentum_scale: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    ground_contacts: Option<Vec<&'a str>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ground_force_n: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    phase: Option<&'static str>,
}

impl Frame {
    /// The record of this frame, link indices turned into the robot's link names.
    pub fn record<'a>(
        &'a self,
        robot: &'a Robot,
        reward: &'a BTreeMap<String, f64>,
    ) -> FrameRecord<'a> {
        FrameRecord {
            t: self.t,
            base_pos: self.base_pos,
            quat_wxyz: self.quat_wxyz,
            euler_deg: self.euler_deg,
            base_angvel: self.base_angvel,
            q: self.q,
            qd: self.qd,
            tau: self.tau,
            targets: self.targets,
            self_collisions: self
                .self_collisions
                .iter()
                .map(|c| {
                    [
                        robot.links[c.links[0]].name.as_str(),
                        robot.links[c.links[1]].name.as_str(),
                    ]
                })
                .collect(),
            self_collision_depth_m: self.self_collisions.iter().map(|c| c.depth_m).collect(),
            reward,
            link_poses: &self.link_poses,
            com: self.com,
            linear_momentum: self.linear_momentum,
            angular_momentum: self.angular_momentum,
            angular_momentum_scale: self.angular_momentum_scale,
            ground_contacts: self.ground.as_ref().map(|g| {
                g.links
                    .iter()
                    .map(|&l| robot.links[l].name.as_str())
                    .collect()
            }),
            ground_force_n: self.ground.as_ref().map(|g| g.force_n),
            phase: self.ground.as_ref().map(|g| g.phase.name()),
        }
    }
}

/// Header of the trajectory file.
#[derive(Serialize)]
pub struct TrajectoryHeader<'a> {
    /// `astrodog-trajectory/1`.
    pub format: &'static str,
    /// Scenario name.
    pub scenario: &'a str,
    /// Control rate (Hz).
    pub control_hz: f64,
    /// The 12 joint names, canonical order.
    pub joint_names: [&'static str; NUM_JOINTS],
    /// Link names in the order of `link_poses`.
    pub link_names: Vec<String>,
    /// The perturbation in force (the scenario's `[perturb]`, every field written).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub perturb: Option<&'a crate::Perturbation>,
}

/// Format tag of trajectory files.
pub const TRAJECTORY_FORMAT: &str = "astrodog-trajectory/1";

impl<'a> TrajectoryHeader<'a> {
    /// The header for a robot and scenario.
    pub fn new(robot: &Robot, scenario: &'a str, control_hz: f64) -> Self {
        Self {
            format: TRAJECTORY_FORMAT,
            scenario,
            control_hz,
            joint_names: JOINT_NAMES,
            link_names: robot.link_names(),
            perturb: None,
        }
    }
}
