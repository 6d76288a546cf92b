//! Momentum and the root: the links' states, the momentum of the whole robot, and the corrections that keep free flight's momentum (the projection of the root's velocity, the second-order root pose).

use super::*;

impl Sim {
    /// Mass, centre of mass, inertia and velocity of every link (a merged link moves
    /// with its body: rapier's Jacobian gives the velocity of the body's centre of mass).
    pub(super) fn link_states(&self) -> Vec<LinkState> {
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

    pub(super) fn com_of(states: &[LinkState]) -> (Vector3<f64>, f64) {
        let m: f64 = states.iter().map(|s| s.mass).sum();
        (
            states.iter().map(|s| s.com * s.mass).sum::<Vector3<f64>>() / m,
            m,
        )
    }

    pub(super) fn momentum_of(states: &[LinkState]) -> Momentum {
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
    pub(super) fn kinematics(&self) -> Kinematics {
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
    pub(super) fn momentum_with(&self, kin: &Kinematics) -> (Vector3<f64>, Vector3<f64>) {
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
    pub(super) fn solve_root(
        &self,
        a: &nalgebra::DMatrix<f64>,
        err: &Vector6<f64>,
    ) -> Option<Vec<f64>> {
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
    pub(super) fn set_root_velocity_for(
        &mut self,
        kin: &Kinematics,
        p: &Vector3<f64>,
        l: &Vector3<f64>,
    ) {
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

    /// The planar platform's pitch coordinate (rad).
    pub(super) fn planar_angle(&self) -> f64 {
        // the mounting joint's one free rotation is about y: coordinate 3 + 1
        self.mb()
            .link(self.link_ids[0])
            .expect("root")
            .joint()
            .coords()[4] as f64
    }

    /// What the root-pose correction needs from the start of a physics step, given
    /// the centroidal matrix there.
    pub(super) fn snapshot_with(&self, centroidal: nalgebra::DMatrix<f64>) -> Snapshot {
        Snapshot {
            centroidal,
            q: self.joint_positions(),
            rotation: self.link_pose(0).1,
            planar_angle: (self.root_dofs == 3).then(|| self.planar_angle()),
        }
    }

    /// The root velocity (its generalized entries) that gives momentum `(p, l)` at the
    /// configuration of centroidal matrix `a` while the joints move at `qd`.
    pub(super) fn root_velocity_at(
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
    pub(super) fn correct_root_pose(
        &mut self,
        kin: &Kinematics,
        start: &Snapshot,
        p_start: &Vector3<f64>,
    ) {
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
}
