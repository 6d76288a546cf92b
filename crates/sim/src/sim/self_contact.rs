//! Self-contacts: the links' contact points and astrodog's frictionless, momentum-conserving resolution of them.

use super::*;

impl Sim {
    /// The world pose of a link's collider now, from its body's (of link `body`) pose:
    /// the colliders' own poses lag behind astrodog's corrections.
    pub(super) fn collider_pose(
        &self,
        h: ColliderHandle,
        body: usize,
    ) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let (o, r) = self.body_pose(body);
        match self.colliders.get(h).and_then(|c| c.position_wrt_parent()) {
            Some(rel) => (o + r * nvec(rel.translation), r * nquat(rel.rotation)),
            None => (o, r),
        }
    }

    /// Adds `sign` times the generalized direction of link `li`'s material point at `p`
    /// along `n` to `out`: its dot with the generalized velocities is that point's speed
    /// along `n`.
    pub(super) fn add_point_direction(
        &self,
        li: usize,
        p: &Vector3<f64>,
        n: &Vector3<f64>,
        out: &mut nalgebra::DVector<f64>,
        sign: f64,
    ) {
        let b = self.body_of[li];
        let (origin, rotation) = self.body_pose(b);
        let com = origin + rotation * self.body_inertial[b].com;
        let rn = (p - com).cross(n);
        let j = self.mb().body_jacobian(self.link_ids[b]);
        for &d in &self.chains[b] {
            let v = n.x * j[(0, d)] as f64 + n.y * j[(1, d)] as f64 + n.z * j[(2, d)] as f64;
            let w = rn.x * j[(3, d)] as f64 + rn.y * j[(4, d)] as f64 + rn.z * j[(5, d)] as f64;
            out[d] += sign * (v + w);
        }
    }

    /// Non-negative impulses along the multibody's inverse mass matrix times each row's
    /// generalized direction g, such that `g . u` reaches at least the row's target speed
    /// (projected Gauss-Seidel, `iterations` sweeps), applied to the generalized
    /// velocities. Returns each row's impulse (all 0 where the solve fails).
    pub(super) fn apply_impulses(
        &mut self,
        rows: Vec<(nalgebra::DVector<f64>, f64)>,
        iterations: usize,
    ) -> Vec<f64> {
        let mut lambda = vec![0.0; rows.len()];
        if rows.is_empty() {
            return lambda;
        }
        let mb = self.mb();
        let ndofs = mb.ndofs();
        let lu = mb.inv_augmented_mass();
        if lu.l().nrows() != ndofs {
            return lambda;
        }
        // M^-1 G for every row in one solve
        let mut minv =
            nalgebra::DMatrix::<f32>::from_fn(ndofs, rows.len(), |r, c| rows[c].0[r] as f32);
        if !lu.solve_mut(&mut minv) {
            return lambda;
        }
        let minv: Vec<nalgebra::DVector<f64>> = (0..rows.len())
            .map(|c| minv.column(c).map(|x| x as f64))
            .collect();
        let k: Vec<f64> = rows.iter().zip(&minv).map(|((g, _), m)| g.dot(m)).collect();
        let mut u: nalgebra::DVector<f64> =
            mb.generalized_velocity().map(|x| x as f64).into_owned();
        for _ in 0..iterations {
            for (i, (g, target)) in rows.iter().enumerate() {
                if k[i] <= 1e-12 {
                    continue;
                }
                let new = (lambda[i] + (target - g.dot(&u)) / k[i]).max(0.0);
                u.axpy(new - lambda[i], &minv[i], 1.0);
                lambda[i] = new;
            }
        }
        let mut out = self.mb_mut().generalized_velocity_mut();
        for d in 0..ndofs {
            out[d] = u[d] as f32;
        }
        lambda
    }

    /// Contact points between links as they stand now: every point of rapier's contact
    /// manifolds (found at the start of the physics step, up to the prediction distance
    /// apart) carried with its two links to their current poses.
    pub(super) fn contact_points(&self) -> Vec<ContactPoint> {
        let mut out = Vec::new();
        for pair in self.narrow_phase.contact_pairs() {
            let (Some(&(a, body_a)), Some(&(b, body_b))) = (
                self.collider_link.get(&pair.collider1),
                self.collider_link.get(&pair.collider2),
            ) else {
                continue;
            };
            let (o1, r1) = self.collider_pose(pair.collider1, body_a);
            let (o2, r2) = self.collider_pose(pair.collider2, body_b);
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

    /// Adds the pairs in real contact (negative gap) to this control step's report.
    pub(super) fn note_contacts(&mut self, points: &[ContactPoint]) {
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
    pub(super) fn resolve_contacts(&mut self, points: &[ContactPoint]) {
        const ITERATIONS: usize = 4;
        const PUSH_OUT: f64 = 0.2; // fraction of a penetration removed per physics step
        const MAX_PUSH_SPEED: f64 = 0.5; // m/s
        let dt = self.cfg.physics_dt();
        let ndofs = self.mb().ndofs();
        let prediction = self.params.prediction_distance() as f64;
        let mut rows = Vec::new();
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
            // equal and opposite unit forces at one point on the two links: internal
            let mut g = nalgebra::DVector::<f64>::zeros(ndofs);
            self.add_point_direction(b, &p, &n, &mut g, 1.0);
            self.add_point_direction(a, &p, &n, &mut g, -1.0);
            let target = if gap < 0.0 {
                (PUSH_OUT * -gap / dt).min(MAX_PUSH_SPEED)
            } else {
                -gap / dt
            };
            rows.push((g, target));
        }
        self.apply_impulses(rows, ITERATIONS);
    }
}
