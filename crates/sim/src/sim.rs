//! The simulator: the robot as one rapier multibody in free fall (or on the planar
//! air-bearing platform, or on a ground), driven by the seed's PD law.
//!
//! A control step ([`Sim::step`]) runs rapier's step `physics_steps` times, each
//! followed by astrodog's corrections in one place (`after_physics_step`): the ground's
//! restitution ([`ground_contact`]), the joints' limits ([`limits`]), the self-contacts
//! ([`self_contact`]), the speed limit, then the momentum free flight must keep
//! ([`momentum`]: the projection of the root's velocity and the second-order root pose),
//! except while the ground ([`ground_contact`]) pushes.
//! [`loader`] turns the robot into the multibody and its colliders.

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
use crate::ground::{rock_grid, Ground, Rock, RESTITUTION_MIN_SPEED_MPS, ROCK_FIELD_HALF_M};
use crate::robot::{Inertial, Robot, NUM_JOINTS};

mod ground_contact;
mod limits;
mod loader;
mod momentum;
mod self_contact;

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

/// rapier's pose of a position and rotation held in nalgebra's f64 (the inverse of
/// [`nvec`] and [`nquat`]).
fn rpose(o: &Vector3<f64>, r: &UnitQuaternion<f64>) -> RPose {
    RPose::from_parts(
        RVec::new(o.x as f32, o.y as f32, o.z as f32),
        RRot::from_xyzw(r.i as f32, r.j as f32, r.k as f32, r.w as f32),
    )
}

impl Sim {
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

    /// The least distance (m) between links `a` and `b` (link indices; every collision
    /// shape of each, at the links' poses now), at most `within_m`: `within_m` where
    /// they are farther apart (or a link has no shape), 0 where they touch or overlap.
    /// Whether the pair may collide at all is not asked: any two links can be measured.
    pub fn link_distance(&self, a: usize, b: usize, within_m: f64) -> f64 {
        let shapes = |link: usize| {
            self.collider_link
                .iter()
                .filter(move |(_, &(owner, _))| owner == link)
                .filter_map(|(&h, &(_, body))| {
                    let (o, r) = self.collider_pose(h, body);
                    self.colliders.get(h).map(|c| (rpose(&o, &r), c.shape()))
                })
        };
        // b's shapes and poses once, not once for every shape of a
        let of_b: Vec<_> = shapes(b).collect();
        let mut least = within_m;
        for (pa, sa) in shapes(a) {
            let box_a = sa.compute_local_aabb();
            for &(pb, sb) in &of_b {
                // in a's frame, the gap between the two boxes bounds the distance from
                // below: the exact query only for shapes that may be nearer than `least`
                let rel = pa.inv_mul(&pb);
                let box_b = sb.compute_aabb(&rel);
                let gap = (box_a.mins - box_b.maxs)
                    .max(box_b.mins - box_a.maxs)
                    .max_element();
                if gap as f64 >= least {
                    continue;
                }
                // shapes without a distance query (none of a URDF's) count as far
                if let Ok(d) = rapier3d::parry::query::distance(&RPose::IDENTITY, sa, &rel, sb) {
                    least = least.min((d.distance as f64).max(0.0));
                }
            }
        }
        least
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
            // the velocities an impact on the ground bounces from
            let u_before = self.bounces().then(|| {
                self.mb()
                    .generalized_velocity()
                    .map(|x| x as f64)
                    .into_owned()
            });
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
            self.after_physics_step(start.as_ref(), &p_before, u_before.as_ref());
        }
        self.t += 1.0 / self.cfg.control_hz;
        self.steps += 1;
        self.contacts.sort_by_key(|c| c.links);
        if let Some(p) = trunk_before {
            self.update_phase(p);
        }
        self.check_finite()
    }

    /// Whether the ground is bouncy (a restitution above 0).
    fn bounces(&self) -> bool {
        self.cfg
            .ground
            .as_ref()
            .is_some_and(|g| g.restitution > 0.0)
    }

    /// The ground's restitution, joint limits, self-contact impulses, the speed limit,
    /// then the momentum the flight must keep.
    fn after_physics_step(
        &mut self,
        start: Option<&Snapshot>,
        p_start: &Vector3<f64>,
        u_before: Option<&nalgebra::DVector<f64>>,
    ) {
        let points = if self.cfg.self_collision == SelfCollision::Off {
            Vec::new()
        } else {
            self.contact_points()
        };
        self.note_contacts(&points);
        // On the ground, external impulses change the momentum: no projection then
        let grounded = self.note_ground_contacts();
        if let (true, Some(u)) = (grounded, u_before) {
            self.ground_restitution(u);
        }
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
