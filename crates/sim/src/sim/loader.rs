//! The loader: a robot's URDF into one rapier multibody and its colliders, placed in its initial state.

use super::*;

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
}
