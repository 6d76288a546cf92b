//! Self-contacts: the links' contact points and astrodog's frictionless, momentum-conserving resolution of them.

use super::*;

impl Sim {
    /// Contact points between links as they stand now: every point of rapier's contact
    /// manifolds (found at the start of the physics step, up to the prediction distance
    /// apart) carried with its two links to their current poses.
    pub(super) fn contact_points(&self) -> Vec<ContactPoint> {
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
}
