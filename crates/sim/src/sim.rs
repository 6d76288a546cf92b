//! The simulator: the robot as one rapier multibody in free fall (or on the planar
//! air-bearing platform), driven by the seed's PD law.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3, Vector6};
use rapier3d::math::{Pose as RPose, Rotation as RRot, Vector as RVec};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};

use crate::attitude;
use crate::config::{SelfCollision, SimConfig};
use crate::error::{Result, SimError};
use crate::frame::{Frame, GroundContact, Phase, SelfContact, REST_SPEED_MPS};
use crate::ground::{rock_grid, Ground, Rock, ROCK_FIELD_HALF_M};
use crate::robot::{Inertial, Robot, NUM_JOINTS};

/// How close (m) a link's contact point must be to the ground to count as touching
/// it: a foot at rest under its robot's weight in weak gravity sits within a fraction
/// of a millimetre of the plane, its contact points at distances of either sign.
pub const GROUND_TOUCH_M: f64 = 1e-3;

/// Initial state of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct InitialState {
    /// Trunk attitude `[roll, pitch, yaw]` (rad), see [`crate::attitude`].
    pub attitude_rpy: [f64; 3],
    /// Trunk angular velocity in body axes (rad/s).
    pub body_rate: [f64; 3],
    /// Joint angles (rad), canonical order.
    pub joints: [f64; NUM_JOINTS],
    /// Position of the trunk's origin (m, world frame).
    pub base_pos: [f64; 3],
    /// Velocity of the centre of mass (m/s, world frame).
    pub base_velocity: [f64; 3],
    /// Whether the robot starts standing on the ground (a hop's stance): its phase is
    /// then [`Phase::Stance`] until no link touches the ground.
    pub standing: bool,
}

impl InitialState {
    /// At rest at the world origin: an attitude, body rates and joint angles.
    pub fn at_rest(attitude_rpy: [f64; 3], body_rate: [f64; 3], joints: [f64; NUM_JOINTS]) -> Self {
        Self {
            attitude_rpy,
            body_rate,
            joints,
            base_pos: [0.0; 3],
            base_velocity: [0.0; 3],
            standing: false,
        }
    }
}

/// Total momentum of the robot and its natural scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Momentum {
    /// Centre of mass (m), world frame.
    pub com: Vector3<f64>,
    /// Velocity of the centre of mass (m/s).
    pub com_velocity: Vector3<f64>,
    /// Linear momentum (kg m/s).
    pub linear: Vector3<f64>,
    /// Angular momentum about the centre of mass (kg m^2/s), world frame.
    pub angular: Vector3<f64>,
    /// Natural scale of the angular momentum: sum over links of |I w| + |r x m v|, with
    /// r and v relative to the centre of mass.
    pub angular_scale: f64,
    /// Natural scale of the linear momentum: sum over links of |m v| relative to the COM.
    pub linear_scale: f64,
}

/// A contact point between two links, carried to their current poses.
#[derive(Clone, Copy)]
struct ContactPoint {
    /// Robot link indices.
    a: usize,
    b: usize,
    /// Gap along the normal (m); negative is penetration.
    gap: f64,
    /// Midpoint of the two surface points.
    point: Vector3<f64>,
    /// Unit normal from link a toward link b.
    normal: Vector3<f64>,
}

/// The state at the start of a physics step that the root-pose correction needs.
/// Where the mass is and how momentum depends on the generalized velocities.
struct Kinematics {
    /// Centre of mass.
    com: Vector3<f64>,
    /// Centroidal momentum matrix: `(P, L) = a u`.
    a: nalgebra::DMatrix<f64>,
}

struct Snapshot {
    centroidal: nalgebra::DMatrix<f64>,
    q: [f64; NUM_JOINTS],
    rotation: UnitQuaternion<f64>,
    planar_angle: Option<f64>,
}

/// Per-link data the momentum computations need, in f64.
struct LinkState {
    mass: f64,
    com: Vector3<f64>,
    inertia: Matrix3<f64>,
    v: Vector3<f64>,
    w: Vector3<f64>,
}

/// Solver group of the links with the ground (they never solve with each other).
const LINK_SOLVER: Group = Group::GROUP_1;
/// Collision and solver group of the ground.
const GROUND: Group = Group::GROUP_32;

/// The robot in flight (or, with a ground, on it).
pub struct Sim {
    robot: Robot,
    /// The nominal robot controllers are told of, where it differs from the simulated
    /// one (a scenario's model errors); None: the same.
    model: Option<Robot>,
    cfg: SimConfig,
    gravity: RVec,
    params: IntegrationParameters,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    /// Any joint of the multibody, to reach it.
    mb_handle: MultibodyJointHandle,
    /// Multibody link id of each robot link's body (robot.links order).
    link_ids: Vec<usize>,
    /// The link whose body each link belongs to (itself unless merged: the feet).
    body_of: Vec<usize>,
    /// A merged link's pose in its body's frame.
    in_body: Vec<Option<(Vector3<f64>, UnitQuaternion<f64>)>>,
    /// Mass, centre of mass and inertia of each body in its frame (indexed by its link).
    body_inertial: Vec<Inertial>,
    /// The generalized velocities that can move each link: the root's and its leg's
    /// joints (every other column of its Jacobian is zero).
    chains: Vec<Vec<usize>>,
    /// Generalized-coordinate index of each actuated joint.
    joint_dof: [usize; NUM_JOINTS],
    /// Multibody link id of each actuated joint's child link.
    joint_link: [usize; NUM_JOINTS],
    /// Of each collider: the link it is reported as, and the link of its body.
    collider_link: HashMap<ColliderHandle, (usize, usize)>,
    /// The ground's collider, if there is a ground.
    ground_collider: Option<ColliderHandle>,
    /// The rocks' heightfield on a rough ground.
    rock_collider: Option<ColliderHandle>,
    /// The rocks of a rough ground (empty on a bare plane).
    rocks: Vec<Rock>,
    /// Links that touched the ground in this control step (ascending).
    ground_links: Vec<usize>,
    /// The robot's feet: its leaf links.
    feet: Vec<usize>,
    phase: Phase,
    /// Normal impulse of the ground on the robot in this control step (N s).
    ground_impulse: f64,
    /// Number of generalized velocities of the root (6 free, 3 planar).
    root_dofs: usize,
    total_mass: f64,
    /// Momentum the flight must keep: linear (changing only by M g dt) and angular.
    p_target: Vector3<f64>,
    l_target: Vector3<f64>,
    /// Where the centre of mass must be: it moves ballistically in free fall.
    c_target: Vector3<f64>,
    targets: [f64; NUM_JOINTS],
    /// The start-of-step state the root-pose correction needs, kept from the end of
    /// the previous physics step.
    start: Option<Snapshot>,
    t: f64,
    steps: u64,
    contacts: Vec<SelfContact>,
    speed_clamps: u64,
}

fn nvec(v: RVec) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn nquat(q: RRot) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q.w as f64, q.x as f64, q.y as f64, q.z as f64,
    ))
}

impl Sim {
    /// Builds the simulator for a robot loaded from `urdf_path`.
    pub fn from_urdf_file(
        path: impl AsRef<Path>,
        cfg: SimConfig,
        init: &InitialState,
    ) -> Result<Self> {
        Self::new(Robot::from_file(path)?, cfg, init)
    }

    /// Builds the simulator: loads the robot into one multibody, places it in its
    /// initial state and records the momentum the flight must keep.
    pub fn new(robot: Robot, cfg: SimConfig, init: &InitialState) -> Result<Self> {
        cfg.validate()?;
        let finite = init
            .attitude_rpy
            .iter()
            .chain(&init.body_rate)
            .chain(&init.joints)
            .chain(&init.base_pos)
            .chain(&init.base_velocity)
            .all(|v| v.is_finite());
        if !finite {
            return Err(SimError::Config("initial state must be finite".into()));
        }
        for (k, q) in init.joints.iter().enumerate() {
            let l = robot.limits[k];
            if *q < l.lower || *q > l.upper {
                return Err(SimError::Config(format!(
                    "initial angle {q} of {} is outside [{}, {}]",
                    crate::JOINT_NAMES[k],
                    l.lower,
                    l.upper
                )));
            }
        }
        let att = attitude::from_euler(init.attitude_rpy);
        let q = att.quaternion();
        let ground = cfg.ground.clone();
        let mut options = UrdfLoaderOptions {
            // the links need their shapes for each other or for the ground
            create_colliders_from_collision_shapes: cfg.self_collision != SelfCollision::Off
                || ground.is_some(),
            enable_joint_collisions: false,
            shift: RPose::from_parts(
                RVec::new(
                    init.base_pos[0] as f32,
                    init.base_pos[1] as f32,
                    init.base_pos[2] as f32,
                ),
                RRot::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
            ),
            ..Default::default()
        };
        // Friction between two links acts at contact points that lie a penetration depth
        // apart, so equal and opposite friction forces form a couple that breaks
        // conservation of angular momentum: self-contacts are frictionless.
        options.collider_blueprint = options.collider_blueprint.friction(0.0);
        if matches!(
            cfg.self_collision,
            SelfCollision::Detect | SelfCollision::Resolve
        ) {
            // rapier detects; it applies no contact force between links (Resolve applies
            // its own), only between a link and the ground
            let solver = if ground.is_some() {
                InteractionGroups::new(LINK_SOLVER, GROUND, InteractionTestMode::And)
            } else {
                InteractionGroups::none()
            };
            options.collider_blueprint = options.collider_blueprint.solver_groups(solver);
        }
        // fixed links (the feet) merged into their bodies: one multibody link per moving body
        let merged = robot.bodies();
        let urdf_robot = UrdfRobot::from_robot(&merged.urdf, options, Path::new("."));
        // rapier's link order may differ from ours: map by URDF link index.
        let urdf_link_of: Vec<usize> = urdf_robot.links.iter().map(|l| l.urdf_link_index).collect();
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut multibody_joints = MultibodyJointSet::new();
        let handles = urdf_robot.insert_using_multibody_joints(
            &mut bodies,
            &mut colliders,
            &mut multibody_joints,
            UrdfMultibodyOptions::empty(),
        );
        let name_to_robot_link: HashMap<&str, usize> = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        let mut body_of_link = vec![RigidBodyHandle::invalid(); robot.links.len()];
        let mut collider_link = HashMap::new();
        for (k, lh) in handles.links.iter().enumerate() {
            let name = merged.urdf.links[urdf_link_of[k]].name.as_str();
            let li = *name_to_robot_link
                .get(name)
                .ok_or_else(|| SimError::UrdfShape(format!("link {name} was not loaded")))?;
            body_of_link[li] = lh.body;
            let owners = &merged.collision_owner[li];
            for (ci, c) in lh.colliders.iter().enumerate() {
                // one collider per collision shape, in order; a link is reported by name
                let owner = if lh.colliders.len() == owners.len() {
                    owners[ci]
                } else {
                    li
                };
                collider_link.insert(c.handle, (owner, li));
            }
        }
        for (li, b) in merged.body_of.iter().enumerate() {
            if *b != li {
                body_of_link[li] = body_of_link[*b];
            }
        }
        // Links of one leg cannot reach each other past the joint limits (and neighbours
        // are excluded anyway): leave those pairs out of collision detection.
        let branch: Vec<Option<usize>> = (0..robot.links.len())
            .map(|mut i| {
                while let Some(p) = robot.links[i].parent {
                    if p == 0 {
                        return Some(i);
                    }
                    i = p;
                }
                None
            })
            .collect();
        for (handle, (li, _)) in &collider_link {
            let groups = match branch[*li] {
                _ if cfg.self_collision == SelfCollision::Off => {
                    // shapes for the ground only
                    InteractionGroups::new(Group::GROUP_1, GROUND, InteractionTestMode::And)
                }
                None => InteractionGroups::all(),
                Some(b) => {
                    // bits 2..=31 for the legs; the ground's is the 32nd
                    let own = Group::from_bits_truncate(1 << (1 + b % 30));
                    InteractionGroups::new(own, Group::ALL ^ own, InteractionTestMode::And)
                }
            };
            if let Some(c) = colliders.get_mut(*handle) {
                c.set_collision_groups(groups);
            }
        }
        if body_of_link
            .iter()
            .any(|h| *h == RigidBodyHandle::invalid())
        {
            return Err(SimError::UrdfShape(
                "an empty link was dropped by the loader; give every link an inertial".into(),
            ));
        }
        let mb_handle = handles
            .joints
            .iter()
            .find_map(|j| j.joint)
            .ok_or_else(|| SimError::UrdfShape("the robot has no joints".into()))?;
        let ground_collider = ground.as_ref().map(|g| {
            let body = bodies.insert(RigidBodyBuilder::fixed());
            let n = g.unit_normal();
            let p = g.point();
            // the ground meets everything, for detection and for the solver
            let groups = InteractionGroups::new(GROUND, Group::ALL, InteractionTestMode::And);
            let collider = ColliderBuilder::new(SharedShape::halfspace(RVec::new(
                n.x as f32, n.y as f32, n.z as f32,
            )))
            .translation(RVec::new(p.x as f32, p.y as f32, p.z as f32))
            .friction(g.friction as f32)
            .friction_combine_rule(CoefficientCombineRule::Max)
            .collision_groups(groups)
            .solver_groups(groups)
            .build();
            colliders.insert_with_parent(collider, body, &mut bodies)
        });
        let root_body = body_of_link[0];
        let mut root_dofs = 6;
        if cfg.planar {
            // The air-bearing platform: a fixed anchor and a joint leaving the trunk free
            // to translate in x and z and to rotate about y.
            let anchor = bodies.insert(RigidBodyBuilder::fixed());
            let joint = GenericJointBuilder::new(
                JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z,
            )
            .local_frame1(RPose::IDENTITY)
            .local_frame2(RPose::IDENTITY)
            .contacts_enabled(false)
            .build();
            multibody_joints
                .insert(anchor, root_body, joint, true)
                .ok_or_else(|| {
                    SimError::Config("cannot mount the trunk on the planar platform".into())
                })?;
            root_dofs = 3;
        }
        // rapier computes mass properties (the URDF's, added to the bodies) only in its
        // first step; the Jacobians and the initial momentum need them now
        for (_, rb) in bodies.iter_mut() {
            rb.recompute_mass_properties_from_colliders(&colliders);
            // a robot at rest must not fall asleep: rapier would then ignore new motor
            // targets, and a still start that later moves would stay frozen
            *rb.activation_mut() = RigidBodyActivation::cannot_sleep();
        }
        let mut link_ids = Vec::with_capacity(robot.links.len());
        {
            let (mb, _) = multibody_joints
                .get_mut(mb_handle)
                .expect("handle just created");
            // settles the root type (free or mounted) and with it the dof layout
            mb.forward_kinematics(&bodies, true);
            for h in &body_of_link {
                let id = mb
                    .links()
                    .find(|l| l.rigid_body_handle() == *h)
                    .map(|l| l.link_id())
                    .ok_or_else(|| {
                        SimError::UrdfShape("a link is not part of the robot's multibody".into())
                    })?;
                link_ids.push(id);
            }
        }
        let mut joint_dof = [0usize; NUM_JOINTS];
        let mut joint_link = [0usize; NUM_JOINTS];
        {
            let (mb, _) = multibody_joints
                .get_mut(mb_handle)
                .expect("handle just created");
            for (li, link) in robot.links.iter().enumerate() {
                if let Some(k) = link.parent_joint.as_ref().and_then(|j| j.actuated) {
                    let ml = mb.link(link_ids[li]).expect("link id from this multibody");
                    if ml.joint().ndofs() != 1 {
                        return Err(SimError::UrdfShape(format!(
                            "joint {} is not a 1-dof joint",
                            crate::JOINT_NAMES[k]
                        )));
                    }
                    joint_link[k] = link_ids[li];
                    joint_dof[k] = ml.assembly_id();
                }
            }
            if cfg.planar {
                mb.set_self_contacts_enabled(cfg.self_collision != SelfCollision::Off);
            }
            // The multibody's default damping (0.1 on every angular dof, the free root's
            // included) is an external drag that breaks conservation of angular momentum.
            mb.damping_mut().fill(0.0);
            for (k, &jl) in joint_link.iter().enumerate() {
                let link = mb.link_mut(jl).expect("joint link");
                let data = &mut link.joint.data;
                data.set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
                data.set_motor_position(
                    JointAxis::AngX,
                    init.joints[k] as f32,
                    cfg.kp as f32,
                    cfg.kd as f32,
                );
                data.set_motor_max_force(
                    JointAxis::AngX,
                    (robot.limits[k].effort * cfg.torque_limit_scale) as f32,
                );
            }
            // Joint angles: displace from the URDF's zero pose.
            mb.forward_kinematics(&bodies, true);
            let mut disp = vec![0.0f32; mb.ndofs()];
            for k in 0..NUM_JOINTS {
                disp[joint_dof[k]] = init.joints[k] as f32;
            }
            if cfg.planar {
                // the pitch of the trunk is the planar joint's rotation coordinate
                disp[2] = init.attitude_rpy[1] as f32;
            }
            mb.apply_displacements(&disp);
            mb.forward_kinematics(&bodies, false);
            mb.update_rigid_bodies(&mut bodies, true);
        }
        // the generalized velocities that move each link: the root's and its leg's joints
        let mut chains: Vec<Vec<usize>> = Vec::with_capacity(robot.links.len());
        for link in &robot.links {
            let mut chain = match link.parent {
                Some(p) => chains[p].clone(),
                None => (0..root_dofs).collect(),
            };
            if let Some(k) = link.parent_joint.as_ref().and_then(|j| j.actuated) {
                chain.push(joint_dof[k]);
            }
            chains.push(chain);
        }
        let in_body = merged
            .in_body
            .iter()
            .zip(merged.body_of.iter().enumerate())
            .map(|(pose, (li, b))| (*b != li).then_some((pose.translation, pose.rotation)))
            .collect();
        let params = IntegrationParameters {
            dt: cfg.physics_dt() as f32,
            num_solver_iterations: cfg.solver_iterations,
            // Recycled (stale) self-contacts apply their equal and opposite forces along
            // different lines of action and break conservation of angular momentum.
            contact_recycling: false,
            // Feet reach several m/s: a wide speculative margin catches a contact before
            // it penetrates, instead of pushing a deep penetration out afterwards.
            normalized_prediction_distance: 0.05,
            ..Default::default()
        };
        let total_mass = robot.total_mass();
        let parents: Vec<Option<usize>> = robot.links.iter().map(|l| l.parent).collect();
        let robot_links = robot.links.len();
        let mut sim = Sim {
            gravity: RVec::new(
                cfg.gravity[0] as f32,
                cfg.gravity[1] as f32,
                cfg.gravity[2] as f32,
            ),
            robot,
            model: None,
            params,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::new(),
            narrow_phase: NarrowPhase::new(),
            bodies,
            colliders,
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints,
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            mb_handle,
            link_ids,
            body_of: merged.body_of,
            in_body,
            body_inertial: merged.inertial,
            chains,
            joint_dof,
            joint_link,
            collider_link,
            ground_collider,
            rock_collider: None,
            rocks: Vec::new(),
            ground_links: Vec::new(),
            feet: (0..robot_links)
                .filter(|&i| !parents.contains(&Some(i)))
                .collect(),
            phase: if init.standing {
                Phase::Stance
            } else {
                Phase::Flight
            },
            ground_impulse: 0.0,
            root_dofs,
            total_mass,
            p_target: Vector3::zeros(),
            l_target: Vector3::zeros(),
            c_target: Vector3::zeros(),
            targets: init.joints,
            start: None,
            t: 0.0,
            steps: 0,
            contacts: Vec::new(),
            speed_clamps: 0,
            cfg,
        };
        if let Some(g) = sim.cfg.ground.clone().filter(|g| g.roughness_m > 0.0) {
            sim.lay_rocks(&g, &Vector3::from(init.base_pos));
        }
        // Initial body rate: a rigid rotation of the whole robot about its centre of mass.
        let w_world = att * Vector3::from(init.body_rate);
        let states = sim.link_states();
        let (com, _) = Self::com_of(&states);
        let mut l0 = Vector3::zeros();
        for s in &states {
            let r = s.com - com;
            l0 += s.inertia * w_world + s.mass * r.cross(&w_world.cross(&r));
        }
        let kin = sim.kinematics();
        let p0 = Vector3::from(init.base_velocity) * sim.total_mass;
        sim.set_root_velocity_for(&kin, &p0, &l0);
        let m = sim.momentum();
        sim.p_target = m.linear;
        sim.l_target = m.angular;
        sim.c_target = m.com;
        Ok(sim)
    }

    /// The robot this simulator simulates (with a scenario's model errors).
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The nominal robot: what a controller knows of the simulated one. It differs from
    /// [`Sim::robot`] only under a scenario's model errors (mass, inertia, centre of
    /// mass, payload), of which a controller is told nothing.
    pub fn model(&self) -> &Robot {
        self.model.as_ref().unwrap_or(&self.robot)
    }

    /// This simulator with `model` as the nominal robot a controller is told of
    /// ([`Sim::model`]).
    pub fn with_model(mut self, model: Robot) -> Self {
        self.model = Some(model);
        self
    }

    /// The settings in force.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Control steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// How many times a joint speed was clamped to its URDF limit so far.
    pub fn speed_clamps(&self) -> u64 {
        self.speed_clamps
    }

    fn mb(&self) -> &Multibody {
        self.multibody_joints
            .get(self.mb_handle)
            .expect("multibody exists")
            .0
    }

    fn mb_mut(&mut self) -> &mut Multibody {
        self.multibody_joints
            .get_mut(self.mb_handle)
            .expect("multibody exists")
            .0
    }

    /// Joint angles (rad), canonical order.
    pub fn joint_positions(&self) -> [f64; NUM_JOINTS] {
        let mb = self.mb();
        std::array::from_fn(|k| {
            mb.link(self.joint_link[k])
                .expect("joint link")
                .joint()
                .coords()[3] as f64
        })
    }

    /// Joint speeds (rad/s), canonical order.
    pub fn joint_velocities(&self) -> [f64; NUM_JOINTS] {
        let u = self.mb().generalized_velocity();
        std::array::from_fn(|k| u[self.joint_dof[k]] as f64)
    }

    /// World pose of robot link `i` (robot.links order): translation and rotation.
    pub fn link_pose(&self, i: usize) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let (o, r) = self.body_pose(i);
        match &self.in_body[i] {
            None => (o, r),
            Some((t, q)) => (o + r * t, r * q),
        }
    }

    /// The pose of link `i`'s body (its own unless it is merged).
    fn body_pose(&self, i: usize) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let p = self
            .mb()
            .link(self.link_ids[i])
            .expect("link")
            .local_to_world();
        (nvec(p.translation), nquat(p.rotation))
    }

    /// Trunk (URDF root link) attitude.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.link_pose(0).1
    }

    /// The trunk's angular velocity in its own frame (rad/s): what a gyro on the trunk
    /// reads.
    pub fn body_rate(&self) -> Vector3<f64> {
        let mb = self.mb();
        let id = self.link_ids[0];
        let vel = mb.body_jacobian(id) * mb.generalized_velocity();
        let w = Vector3::new(vel[3] as f64, vel[4] as f64, vel[5] as f64);
        self.attitude().inverse() * w
    }

    /// The PD torques the drive commands at the current state (N m), clamped.
    pub fn pd_torques(&self) -> [f64; NUM_JOINTS] {
        let q = self.joint_positions();
        let qd = self.joint_velocities();
        std::array::from_fn(|k| {
            let e = self.robot.limits[k].effort * self.cfg.torque_limit_scale;
            (self.cfg.kp * (self.targets[k] - q[k]) - self.cfg.kd * qd[k]).clamp(-e, e)
        })
    }

    /// Link pairs in real contact during the last control step (negative gap after any
    /// of its physics steps), with the deepest penetration.
    pub fn self_contacts(&self) -> &[SelfContact] {
        &self.contacts
    }

    /// Links touching the ground during the last control step (link indices,
    /// ascending; empty without a ground).
    pub fn ground_links(&self) -> &[usize] {
        &self.ground_links
    }

    /// The phase of an episode with a ground (None without one): a hop's stance until
    /// its liftoff (no link on the ground), flight until the first ground contact, then
    /// landing, at rest while every foot is on the ground and the trunk still.
    pub fn phase(&self) -> Option<Phase> {
        self.ground_collider.map(|_| self.phase)
    }

    /// Mass, centre of mass, inertia and velocity of every link (a merged link moves
    /// with its body: rapier's Jacobian gives the velocity of the body's centre of mass).
    fn link_states(&self) -> Vec<LinkState> {
        let mb = self.mb();
        let u = mb.generalized_velocity();
        (0..self.robot.links.len())
            .map(|i| {
                let (origin, rot) = self.link_pose(i);
                let r = rot.to_rotation_matrix();
                let inertial = &self.robot.links[i].inertial;
                let com = origin + rot * inertial.com;
                let vel = mb.body_jacobian(self.link_ids[i]) * u;
                let mut v = Vector3::new(vel[0] as f64, vel[1] as f64, vel[2] as f64);
                let w = Vector3::new(vel[3] as f64, vel[4] as f64, vel[5] as f64);
                let b = self.body_of[i];
                if b != i || self.body_inertial[b].com != inertial.com {
                    let (bo, br) = self.body_pose(i);
                    let body_com = bo + br * self.body_inertial[b].com;
                    v += w.cross(&(com - body_com));
                }
                LinkState {
                    mass: inertial.mass,
                    com,
                    inertia: r.matrix() * inertial.inertia * r.matrix().transpose(),
                    v,
                    w,
                }
            })
            .collect()
    }

    fn com_of(states: &[LinkState]) -> (Vector3<f64>, f64) {
        let m: f64 = states.iter().map(|s| s.mass).sum();
        (
            states.iter().map(|s| s.com * s.mass).sum::<Vector3<f64>>() / m,
            m,
        )
    }

    fn momentum_of(states: &[LinkState]) -> Momentum {
        let (com, m) = Self::com_of(states);
        let linear: Vector3<f64> = states.iter().map(|s| s.v * s.mass).sum();
        let vc = linear / m;
        let mut angular = Vector3::zeros();
        let mut angular_scale = 0.0;
        let mut linear_scale = 0.0;
        for s in states {
            let r = s.com - com;
            let iw = s.inertia * s.w;
            let rmv = r.cross(&(s.v * s.mass));
            angular += iw + rmv;
            angular_scale += iw.norm() + r.cross(&((s.v - vc) * s.mass)).norm();
            linear_scale += ((s.v - vc) * s.mass).norm();
        }
        Momentum {
            com,
            com_velocity: vc,
            linear,
            angular,
            angular_scale,
            linear_scale,
        }
    }

    /// Total momentum now.
    pub fn momentum(&self) -> Momentum {
        Self::momentum_of(&self.link_states())
    }

    /// The centroidal momentum matrix at the current configuration.
    fn kinematics(&self) -> Kinematics {
        let mb = self.mb();
        let n = mb.ndofs();
        let mut parts = Vec::with_capacity(self.link_ids.len());
        let mut com = Vector3::zeros();
        for b in (0..self.body_of.len()).filter(|&b| self.body_of[b] == b) {
            let (origin, rot) = self.body_pose(b);
            let r = rot.to_rotation_matrix();
            let i = &self.body_inertial[b];
            let c = origin + rot * i.com;
            com += c * i.mass;
            parts.push((
                b,
                i.mass,
                c,
                r.matrix() * i.inertia * r.matrix().transpose(),
            ));
        }
        com /= self.total_mass;
        let mut a = nalgebra::DMatrix::<f64>::zeros(6, n);
        for (b, m, c, inertia) in &parts {
            let j = mb.body_jacobian(self.link_ids[*b]);
            let r = c - com;
            for &d in &self.chains[*b] {
                let v = Vector3::new(j[(0, d)] as f64, j[(1, d)] as f64, j[(2, d)] as f64) * *m;
                let w = Vector3::new(j[(3, d)] as f64, j[(4, d)] as f64, j[(5, d)] as f64);
                let ang = inertia * w + r.cross(&v);
                for k in 0..3 {
                    a[(k, d)] += v[k];
                    a[(3 + k, d)] += ang[k];
                }
            }
        }
        Kinematics { com, a }
    }

    /// Total linear and angular momentum `A u`.
    fn momentum_with(&self, kin: &Kinematics) -> (Vector3<f64>, Vector3<f64>) {
        let u = self.mb().generalized_velocity();
        let mut h = Vector6::<f64>::zeros();
        for (d, x) in u.iter().enumerate() {
            for r in 0..6 {
                h[r] += kin.a[(r, d)] * *x as f64;
            }
        }
        (
            Vector3::new(h[0], h[1], h[2]),
            Vector3::new(h[3], h[4], h[5]),
        )
    }

    /// Solves the root block of `a` for a root velocity change that adds `err` to
    /// the momentum (in planar mode: its in-plane part, Px, Pz and Ly).
    fn solve_root(&self, a: &nalgebra::DMatrix<f64>, err: &Vector6<f64>) -> Option<Vec<f64>> {
        if self.root_dofs == 6 {
            let m = Matrix6::from_fn(|r, c| a[(r, c)]);
            m.lu().solve(err).map(|x| x.iter().copied().collect())
        } else {
            let rows = [0usize, 2, 4];
            let m = Matrix3::from_fn(|r, c| a[(rows[r], c)]);
            m.lu()
                .solve(&Vector3::new(err[0], err[2], err[4]))
                .map(|x| x.iter().copied().collect())
        }
    }

    /// Changes only the root's generalized velocities so that the total momentum
    /// becomes `(p, l)`. Every root change is a rigid motion of the whole robot, so
    /// joint motion is untouched.
    fn set_root_velocity_for(&mut self, kin: &Kinematics, p: &Vector3<f64>, l: &Vector3<f64>) {
        let (lin, ang) = self.momentum_with(kin);
        let err = Vector6::new(
            p.x - lin.x,
            p.y - lin.y,
            p.z - lin.z,
            l.x - ang.x,
            l.y - ang.y,
            l.z - ang.z,
        );
        if let Some(du) = self.solve_root(&kin.a, &err) {
            let mut u = self.mb_mut().generalized_velocity_mut();
            for (d, x) in du.iter().enumerate() {
                u[d] += *x as f32;
            }
        }
    }

    /// Sets the PD targets (rad), canonical order. A target beyond a joint's range
    /// drives the joint against its limit, which holds. A non-finite target is refused.
    pub fn set_targets(&mut self, targets: &[f64; NUM_JOINTS]) -> Result<()> {
        if let Some(k) = targets.iter().position(|t| !t.is_finite()) {
            return Err(SimError::Config(format!(
                "joint target for {} is {}",
                crate::JOINT_NAMES[k],
                targets[k]
            )));
        }
        self.targets = *targets;
        let (kp, kd) = (self.cfg.kp as f32, self.cfg.kd as f32);
        let targets = self.targets;
        let joint_link = self.joint_link;
        let mb = self.mb_mut();
        for (jl, target) in joint_link.iter().zip(targets) {
            mb.link_mut(*jl)
                .expect("joint link")
                .joint
                .data
                .set_motor_position(JointAxis::AngX, target as f32, kp, kd);
        }
        Ok(())
    }

    /// Advances one control step with PD targets `targets` and returns nothing; read
    /// the state with [`Sim::frame`]. Fails on a physics blow-up.
    pub fn step(&mut self, targets: &[f64; NUM_JOINTS]) -> Result<()> {
        self.set_targets(targets)?;
        // the phase on a ground needs the trunk's displacement over the control step
        let trunk_before = self.ground_collider.map(|_| self.link_pose(0).0);
        self.contacts.clear();
        self.ground_links.clear();
        self.ground_impulse = 0.0;
        let dt = self.cfg.physics_dt();
        let g = Vector3::from(self.cfg.gravity);
        for _ in 0..self.cfg.physics_steps {
            let start = if self.cfg.momentum_projection {
                // the end state of the previous step, or computed now for the first
                match self.start.take() {
                    Some(s) => Some(s),
                    None => Some(self.snapshot_with(self.kinematics().a)),
                }
            } else {
                None
            };
            self.pipeline.step(
                self.gravity,
                &self.params,
                &mut self.islands,
                &mut self.broad_phase,
                &mut self.narrow_phase,
                &mut self.bodies,
                &mut self.colliders,
                &mut self.impulse_joints,
                &mut self.multibody_joints,
                &mut self.soft_bodies,
                &mut self.ccd,
                &(),
                &(),
            );
            let p_before = self.p_target;
            self.p_target += g * (self.total_mass * dt);
            self.c_target += (p_before + self.p_target) * (0.5 * dt / self.total_mass);
            self.after_physics_step(start.as_ref(), &p_before);
        }
        self.t += 1.0 / self.cfg.control_hz;
        self.steps += 1;
        self.contacts.sort_by_key(|c| c.links);
        if let Some(p) = trunk_before {
            self.update_phase(p);
        }
        self.check_finite()
    }

    /// Joint limits, self-contact impulses, the speed limit, then the momentum the
    /// flight must keep.
    fn after_physics_step(&mut self, start: Option<&Snapshot>, p_start: &Vector3<f64>) {
        let points = if self.cfg.self_collision == SelfCollision::Off {
            Vec::new()
        } else {
            self.contact_points()
        };
        self.note_contacts(&points);
        // On the ground, external impulses change the momentum: no projection then
        let grounded = self.note_ground_contacts();
        let project = self.cfg.momentum_projection && !grounded;
        // Limits, contact impulses and the speed clamp are internal: whatever their
        // numerics, they must leave the total momentum as rapier's step left it.
        let before = (!project).then(|| self.momentum_with(&self.kinematics()));
        self.enforce_joint_limits();
        if self.cfg.self_collision == SelfCollision::Resolve && !points.is_empty() {
            self.resolve_contacts(&points);
        }
        self.clamp_joint_speeds();
        let kin = self.kinematics();
        match before {
            Some((p, l)) => {
                self.set_root_velocity_for(&kin, &p, &l);
                if grounded && self.cfg.momentum_projection {
                    // the flight after this contact keeps the momentum it leaves with
                    self.p_target = p;
                    self.l_target = l;
                    self.c_target = kin.com;
                    self.start = None;
                }
            }
            None => {
                let (p, l) = (self.p_target, self.l_target);
                // the root's velocity is solved once, where the root ends up
                let kin = match start {
                    Some(start) => {
                        self.correct_root_pose(&kin, start, p_start);
                        self.kinematics()
                    }
                    None => kin,
                };
                self.set_root_velocity_for(&kin, &p, &l);
                if start.is_some() {
                    self.start = Some(self.snapshot_with(kin.a));
                }
            }
        }
    }

    /// The planar platform's pitch coordinate (rad).
    fn planar_angle(&self) -> f64 {
        // the mounting joint's one free rotation is about y: coordinate 3 + 1
        self.mb()
            .link(self.link_ids[0])
            .expect("root")
            .joint()
            .coords()[4] as f64
    }

    /// What the root-pose correction needs from the start of a physics step, given
    /// the centroidal matrix there.
    fn snapshot_with(&self, centroidal: nalgebra::DMatrix<f64>) -> Snapshot {
        Snapshot {
            centroidal,
            q: self.joint_positions(),
            rotation: self.link_pose(0).1,
            planar_angle: (self.root_dofs == 3).then(|| self.planar_angle()),
        }
    }

    /// The root velocity (its generalized entries) that gives momentum `(p, l)` at the
    /// configuration of centroidal matrix `a` while the joints move at `qd`.
    fn root_velocity_at(
        &self,
        a: &nalgebra::DMatrix<f64>,
        qd: &[f64; NUM_JOINTS],
        p: &Vector3<f64>,
        l: &Vector3<f64>,
    ) -> Option<Vec<f64>> {
        let mut h = Vector6::new(p.x, p.y, p.z, l.x, l.y, l.z);
        for (k, v) in qd.iter().enumerate() {
            let d = self.joint_dof[k];
            for r in 0..6 {
                h[r] -= a[(r, d)] * v;
            }
        }
        self.solve_root(a, &h)
    }

    /// Second-order root pose. rapier turns the root with the velocity at the end of its
    /// step (first order, and leaking momentum); the joints moved along the chord from
    /// their start to their end angles at the mean speed `qd`. The root's rotation over
    /// the step is taken instead as `dt` times the mean of the zero-momentum root rates
    /// at the two ends of that chord (trapezoid rule), and the centre of mass is put
    /// where free fall has it. Joint angles are unchanged.
    fn correct_root_pose(&mut self, kin: &Kinematics, start: &Snapshot, p_start: &Vector3<f64>) {
        let dt = self.cfg.physics_dt();
        let q = self.joint_positions();
        let qd: [f64; NUM_JOINTS] = std::array::from_fn(|k| (q[k] - start.q[k]) / dt);
        let (Some(u0), Some(u1)) = (
            self.root_velocity_at(&start.centroidal, &qd, p_start, &self.l_target),
            self.root_velocity_at(&kin.a, &qd, &self.p_target, &self.l_target),
        ) else {
            return;
        };
        let (origin, rotation) = self.link_pose(0);
        let com = kin.com;
        let mut disp = vec![0.0f32; self.mb().ndofs()];
        let turn: UnitQuaternion<f64>;
        if self.root_dofs == 6 {
            let w = (Vector3::new(u0[3], u0[4], u0[5]) + Vector3::new(u1[3], u1[4], u1[5])) * 0.5;
            let target = UnitQuaternion::from_scaled_axis(w * dt) * start.rotation;
            turn = target * rotation.inverse();
            let delta = turn.scaled_axis();
            let com_turned = origin + turn * (com - origin);
            let shift = self.c_target - com_turned;
            for k in 0..3 {
                disp[k] = shift[k] as f32;
                disp[3 + k] = delta[k] as f32;
            }
        } else {
            let angle_now = self.planar_angle();
            let target = start.planar_angle.unwrap_or(angle_now) + 0.5 * (u0[2] + u1[2]) * dt;
            turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), target - angle_now);
            let com_turned = origin + turn * (com - origin);
            let shift = self.c_target - com_turned;
            disp[0] = shift.x as f32;
            disp[1] = shift.z as f32;
            disp[2] = (target - angle_now) as f32;
        }
        let mb = self
            .multibody_joints
            .get_mut(self.mb_handle)
            .expect("multibody")
            .0;
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&self.bodies, false);
        mb.update_rigid_bodies(&mut self.bodies, true);
    }

    /// The URDF's joint speed limit, which rapier does not enforce.
    fn clamp_joint_speeds(&mut self) {
        let limits: [f32; NUM_JOINTS] =
            std::array::from_fn(|k| self.robot.limits[k].velocity as f32);
        let dofs = self.joint_dof;
        let mut clamped = false;
        let mut u = self.mb_mut().generalized_velocity_mut();
        for (d, lim) in dofs.iter().zip(limits) {
            if u[*d].abs() > lim {
                u[*d] = u[*d].clamp(-lim, lim);
                clamped = true;
            }
        }
        if clamped {
            self.speed_clamps += 1;
        }
    }

    /// Hard joint position limits. rapier's limit constraints are soft and let a driven
    /// joint overshoot by a few milliradians; a joint found past a limit is moved back
    /// onto it and its outward speed removed, both along the multibody's inverse mass
    /// matrix times the joint's unit vector (an internal displacement and impulse).
    fn enforce_joint_limits(&mut self) {
        // f32 coordinates: a joint on its limit may read a few ulps past it
        const TOLERANCE: f64 = 1e-6;
        // corrections move the other joints too: a joint once put on its bound stays
        // in the set held there while a later pass adds the new violations
        let mut active: Vec<(usize, f64)> = Vec::new();
        for _ in 0..NUM_JOINTS {
            let q = self.joint_positions();
            let before = active.len();
            for (k, (qk, l)) in q.iter().zip(&self.robot.limits).enumerate() {
                let bound = if *qk < l.lower - TOLERANCE {
                    l.lower
                } else if *qk > l.upper + TOLERANCE {
                    l.upper
                } else {
                    continue;
                };
                if !active.iter().any(|(j, _)| *j == k) {
                    active.push((k, bound));
                }
            }
            if active.len() == before {
                return;
            }
            self.push_back_onto_limits(&q, &active);
        }
    }

    /// Moves the joints in `outside` exactly onto their bounds and removes their outward
    /// speed, solving for all of them at once.
    fn push_back_onto_limits(&mut self, q: &[f64; NUM_JOINTS], outside: &[(usize, f64)]) {
        let dofs = self.joint_dof;
        let mb = self
            .multibody_joints
            .get_mut(self.mb_handle)
            .expect("multibody")
            .0;
        let ndofs = mb.ndofs();
        let lu = mb.inv_augmented_mass();
        let cols: Vec<nalgebra::DVector<f64>> = outside
            .iter()
            .filter_map(|&(k, _)| {
                let mut e = nalgebra::DVector::<f32>::zeros(ndofs);
                e[dofs[k]] = 1.0;
                lu.solve(&e).map(|c| c.map(|x| x as f64))
            })
            .collect();
        if cols.len() != outside.len() {
            return;
        }
        let n = outside.len();
        // W[i][j]: how joint i moves per unit generalized impulse on joint j
        let w = nalgebra::DMatrix::from_fn(n, n, |i, j| cols[j][dofs[outside[i].0]]);
        let w_lu = w.clone().lu();
        let need = nalgebra::DVector::from_fn(n, |i, _| outside[i].1 - q[outside[i].0]);
        let Some(mu) = w_lu.solve(&need) else { return };
        let mut disp = nalgebra::DVector::<f64>::zeros(ndofs);
        for (c, m) in cols.iter().zip(mu.iter()) {
            disp.axpy(*m, c, 1.0);
        }
        // outward speeds (towards the violated side) are stopped
        let mut u: nalgebra::DVector<f64> =
            mb.generalized_velocity().map(|x| x as f64).into_owned();
        let moving_out: Vec<usize> = (0..n)
            .filter(|&i| {
                let (k, bound) = outside[i];
                (u[dofs[k]] > 0.0) == (bound > self.robot.limits[k].lower)
            })
            .collect();
        if !moving_out.is_empty() {
            let m = moving_out.len();
            let wo = nalgebra::DMatrix::from_fn(m, m, |i, j| w[(moving_out[i], moving_out[j])]);
            let rhs = nalgebra::DVector::from_fn(m, |i, _| -u[dofs[outside[moving_out[i]].0]]);
            if let Some(lambda) = wo.lu().solve(&rhs) {
                for (i, l) in moving_out.iter().zip(lambda.iter()) {
                    u.axpy(*l, &cols[*i], 1.0);
                }
            }
        }
        let mut out = mb.generalized_velocity_mut();
        for i in 0..ndofs {
            out[i] = u[i] as f32;
        }
        let disp: Vec<f32> = disp.iter().map(|x| *x as f32).collect();
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&self.bodies, false);
        mb.update_rigid_bodies(&mut self.bodies, true);
    }

    /// Contact points between links as they stand now: every point of rapier's contact
    /// manifolds (found at the start of the physics step, up to the prediction distance
    /// apart) carried with its two links to their current poses.
    fn contact_points(&self) -> Vec<ContactPoint> {
        let pose_of = |h: ColliderHandle, li: usize| -> (Vector3<f64>, UnitQuaternion<f64>) {
            let (o, r) = self.body_pose(li);
            match self.colliders.get(h).and_then(|c| c.position_wrt_parent()) {
                Some(rel) => (o + r * nvec(rel.translation), r * nquat(rel.rotation)),
                None => (o, r),
            }
        };
        let mut out = Vec::new();
        for pair in self.narrow_phase.contact_pairs() {
            let (Some(&(a, body_a)), Some(&(b, body_b))) = (
                self.collider_link.get(&pair.collider1),
                self.collider_link.get(&pair.collider2),
            ) else {
                continue;
            };
            let (o1, r1) = pose_of(pair.collider1, body_a);
            let (o2, r2) = pose_of(pair.collider2, body_b);
            for m in pair.manifolds() {
                let n = r1 * nvec(m.local_n1);
                for pt in &m.points {
                    let p1 = o1 + r1 * nvec(pt.local_p1);
                    let p2 = o2 + r2 * nvec(pt.local_p2);
                    out.push(ContactPoint {
                        a,
                        b,
                        gap: (p2 - p1).dot(&n),
                        point: (p1 + p2) * 0.5,
                        normal: n,
                    });
                }
            }
        }
        out
    }

    /// The phase after a control step that started with the trunk's origin at
    /// `trunk_before`.
    fn update_phase(&mut self, trunk_before: Vector3<f64>) {
        if self.phase == Phase::Stance {
            if self.ground_links.is_empty() {
                self.phase = Phase::Flight;
            }
            return;
        }
        if self.phase == Phase::Flight && self.ground_links.is_empty() {
            return;
        }
        let speed = (self.link_pose(0).0 - trunk_before).norm() * self.cfg.control_hz;
        let standing = self
            .feet
            .iter()
            .all(|f| self.ground_links.binary_search(f).is_ok());
        self.phase = if standing && speed < REST_SPEED_MPS {
            Phase::Rest
        } else {
            Phase::Landing
        };
    }

    /// Adds the links touching the ground (a contact point within [`GROUND_TOUCH_M`],
    /// or one that pushed) and the ground's normal impulse in this physics step to the
    /// control step's report; whether the ground acted on the robot.
    /// Lays a rough ground's rocks around the plane under `centre` (the start): a
    /// heightfield on the ground's body, in the ground's collision groups, clear of the
    /// links that start near the ground.
    fn lay_rocks(&mut self, g: &Ground, centre: &Vector3<f64>) {
        let Some(body) = self
            .ground_collider
            .and_then(|h| self.colliders.get(h))
            .and_then(|c| c.parent())
        else {
            return;
        };
        let near = g.roughness_m + 0.15;
        let clear: Vec<Vector3<f64>> = (0..self.robot.links.len())
            .map(|k| self.link_pose(k).0)
            .filter(|p| g.height_of(p) < near)
            .collect();
        self.rocks = g.rocks(centre, &clear);
        let (n, heights) = rock_grid(g, &self.rocks, centre);
        let side = (2.0 * ROCK_FIELD_HALF_M) as f32;
        let mut field = HeightField::new(
            rapier3d::parry::utils::Array2::new(n, n, heights.iter().map(|&h| h as f32).collect()),
            RVec::new(side, 1.0, side),
        );
        // off the rocks the plane alone meets the links: the cells there are removed, so
        // that a foot on the bare plane does not gather a manifold per triangle under it
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let bare = [(i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)]
                    .iter()
                    .all(|&(a, b)| heights[a + b * n] <= 0.0);
                if bare {
                    field.set_cell_status(i, j, HeightFieldCellStatus::CELL_REMOVED);
                }
            }
        }
        let shape = SharedShape::new(field);
        let (q, c0) = (g.plane_frame(), g.foot_of(centre));
        let groups = InteractionGroups::new(GROUND, Group::ALL, InteractionTestMode::And);
        let collider = ColliderBuilder::new(shape)
            .position(RPose::from_parts(
                RVec::new(c0.x as f32, c0.y as f32, c0.z as f32),
                RRot::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
            ))
            .friction(g.friction as f32)
            .friction_combine_rule(CoefficientCombineRule::Max)
            .collision_groups(groups)
            .solver_groups(groups)
            .build();
        self.rock_collider = Some(self.colliders.insert_with_parent(
            collider,
            body,
            &mut self.bodies,
        ));
    }

    /// The rocks of a rough ground (empty on a bare plane or without a ground).
    pub fn rocks(&self) -> &[Rock] {
        &self.rocks
    }

    fn note_ground_contacts(&mut self) -> bool {
        let mut acted = false;
        for gh in [self.ground_collider, self.rock_collider]
            .into_iter()
            .flatten()
        {
            acted |= self.note_contacts_with(gh);
        }
        acted
    }

    /// Adds the links touching one of the ground's colliders and its impulse; whether
    /// it pushed.
    fn note_contacts_with(&mut self, gh: ColliderHandle) -> bool {
        let mut acted = false;
        for pair in self.narrow_phase.contact_pairs_with(gh) {
            let other = if pair.collider1 == gh {
                pair.collider2
            } else {
                pair.collider1
            };
            let Some(&(link, _)) = self.collider_link.get(&other) else {
                continue;
            };
            let impulse = pair.total_impulse_magnitude() as f64;
            let touching = impulse > 0.0
                || pair
                    .manifolds()
                    .iter()
                    .any(|m| m.points.iter().any(|p| f64::from(p.dist) <= GROUND_TOUCH_M));
            self.ground_impulse += impulse;
            acted |= impulse > 0.0;
            if touching {
                if let Err(k) = self.ground_links.binary_search(&link) {
                    self.ground_links.insert(k, link);
                }
            }
        }
        acted
    }

    /// Adds the pairs in real contact (negative gap) to this control step's report.
    fn note_contacts(&mut self, points: &[ContactPoint]) {
        for &ContactPoint { a, b, gap, .. } in points {
            if gap < 0.0 {
                let (a, b) = if a <= b { (a, b) } else { (b, a) };
                match self.contacts.iter_mut().find(|c| c.links == [a, b]) {
                    Some(c) => c.depth_m = c.depth_m.max(-gap),
                    None => self.contacts.push(SelfContact {
                        links: [a, b],
                        depth_m: -gap,
                    }),
                }
            }
        }
    }

    /// astrodog's self-contact resolution, after rapier's step. Each contact point gives
    /// a generalized direction g (equal and opposite unit forces at one point, the
    /// midpoint of the two surface points, on the two links), so anything applied along
    /// the multibody's inverse mass matrix times g is internal. Projected Gauss-Seidel on
    /// non-negative impulses: no contact closes faster than its gap allows in the next
    /// step, and a penetration separates at a speed proportional to its depth. (A
    /// position-level push-out was tried and dropped: rapier's step then leaked far
    /// more momentum through its joint constraints.)
    fn resolve_contacts(&mut self, points: &[ContactPoint]) {
        const ITERATIONS: usize = 4;
        const PUSH_OUT: f64 = 0.2; // fraction of a penetration removed per physics step
        const MAX_PUSH_SPEED: f64 = 0.5; // m/s
        let dt = self.cfg.physics_dt();
        let mb = self.mb();
        let ndofs = mb.ndofs();
        let lu = mb.inv_augmented_mass();
        if lu.l().nrows() != ndofs {
            return;
        }
        struct Row {
            g: nalgebra::DVector<f64>,
            minv_g: nalgebra::DVector<f64>,
            k: f64,
            gap: f64,
            lambda: f64,
        }
        // G(link, p, n): the generalized direction whose dot with u is the speed of the
        // link's material point at p along n.
        let direction = |li: usize,
                         p: &Vector3<f64>,
                         n: &Vector3<f64>,
                         out: &mut nalgebra::DVector<f64>,
                         sign: f64| {
            let b = self.body_of[li];
            let (origin, rotation) = self.body_pose(b);
            let com = origin + rotation * self.body_inertial[b].com;
            let rn = (p - com).cross(n);
            let j = mb.body_jacobian(self.link_ids[b]);
            for &d in &self.chains[b] {
                let v = n.x * j[(0, d)] as f64 + n.y * j[(1, d)] as f64 + n.z * j[(2, d)] as f64;
                let w = rn.x * j[(3, d)] as f64 + rn.y * j[(4, d)] as f64 + rn.z * j[(5, d)] as f64;
                out[d] += sign * (v + w);
            }
        };
        let prediction = self.params.prediction_distance() as f64;
        let mut gs: Vec<(nalgebra::DVector<f64>, f64)> = Vec::new();
        for &ContactPoint {
            a,
            b,
            gap,
            point: p,
            normal: n,
        } in points
        {
            if gap > prediction {
                continue;
            }
            let mut g = nalgebra::DVector::<f64>::zeros(ndofs);
            direction(b, &p, &n, &mut g, 1.0);
            direction(a, &p, &n, &mut g, -1.0);
            gs.push((g, gap));
        }
        if gs.is_empty() {
            return;
        }
        // M^-1 G for every row in one solve
        let mut minv = nalgebra::DMatrix::<f32>::from_fn(ndofs, gs.len(), |r, c| gs[c].0[r] as f32);
        if !lu.solve_mut(&mut minv) {
            return;
        }
        let mut rows: Vec<Row> = Vec::with_capacity(gs.len());
        for (c, (g, gap)) in gs.into_iter().enumerate() {
            let minv_g = minv.column(c).map(|x| x as f64);
            let k = g.dot(&minv_g);
            if k > 1e-12 {
                rows.push(Row {
                    g,
                    minv_g,
                    k,
                    gap,
                    lambda: 0.0,
                });
            }
        }
        if rows.is_empty() {
            return;
        }
        let mut u: nalgebra::DVector<f64> =
            mb.generalized_velocity().map(|x| x as f64).into_owned();
        for _ in 0..ITERATIONS {
            for row in rows.iter_mut() {
                let target = if row.gap < 0.0 {
                    (PUSH_OUT * -row.gap / dt).min(MAX_PUSH_SPEED)
                } else {
                    -row.gap / dt
                };
                let new = (row.lambda + (target - row.g.dot(&u)) / row.k).max(0.0);
                u.axpy(new - row.lambda, &row.minv_g, 1.0);
                row.lambda = new;
            }
        }
        let mut out = self.mb_mut().generalized_velocity_mut();
        for d in 0..ndofs {
            out[d] = u[d] as f32;
        }
    }

    fn check_finite(&self) -> Result<()> {
        let u = self.mb().generalized_velocity();
        if let Some(i) = u.iter().position(|v| !v.is_finite()) {
            return Err(SimError::BlowUp {
                t: self.t,
                what: format!("generalized velocity {i} is {}", u[i]),
            });
        }
        let (p, q) = self.link_pose(0);
        if !(p.iter().all(|v| v.is_finite()) && q.coords.iter().all(|v| v.is_finite())) {
            return Err(SimError::BlowUp {
                t: self.t,
                what: "trunk pose".into(),
            });
        }
        Ok(())
    }

    /// The state now as a [`Frame`].
    pub fn frame(&self) -> Frame {
        let states = self.link_states();
        let m = Self::momentum_of(&states);
        let (base_pos, att) = self.link_pose(0);
        let q = att.quaternion();
        let rpy = attitude::to_euler(&att);
        let link_poses = (0..self.robot.links.len())
            .map(|i| {
                let (p, r) = self.link_pose(i);
                let c = r.quaternion();
                [p.x, p.y, p.z, c.w, c.i, c.j, c.k]
            })
            .collect();
        Frame {
            t: self.t,
            base_pos: base_pos.into(),
            quat_wxyz: [q.w, q.i, q.j, q.k],
            euler_deg: rpy.map(f64::to_degrees),
            base_angvel: states[0].w.into(),
            q: self.joint_positions(),
            qd: self.joint_velocities(),
            tau: self.pd_torques(),
            targets: self.targets,
            self_collisions: self.contacts.clone(),
            link_poses,
            com: m.com.into(),
            linear_momentum: m.linear.into(),
            angular_momentum: m.angular.into(),
            angular_momentum_scale: m.angular_scale,
            ground: self.ground_collider.map(|_| GroundContact {
                phase: self.phase,
                links: self.ground_links.clone(),
                force_n: self.ground_impulse * self.cfg.control_hz,
            }),
        }
    }
}
