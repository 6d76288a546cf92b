//! The joints' limits: the speed limit and the position limits, enforced after rapier's step.

use super::*;

impl Sim {
    /// The URDF's joint speed limit, which rapier does not enforce.
    pub(super) fn clamp_joint_speeds(&mut self) {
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
    pub(super) fn enforce_joint_limits(&mut self) {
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
    pub(super) fn push_back_onto_limits(
        &mut self,
        q: &[f64; NUM_JOINTS],
        outside: &[(usize, f64)],
    ) {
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
}
