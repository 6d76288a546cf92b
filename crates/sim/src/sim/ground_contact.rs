//! The ground: its rocks, the links touching it, its impulse and the phase of a grounded episode.

use super::*;

impl Sim {
    /// The phase after a control step that started with the trunk's origin at
    /// `trunk_before`.
    pub(super) fn update_phase(&mut self, trunk_before: Vector3<f64>) {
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

    /// Lays a rough ground's rocks around the plane under `centre` (the start): a
    /// heightfield on the ground's body, in the ground's collision groups, clear of the
    /// links that start near the ground.
    pub(super) fn lay_rocks(&mut self, g: &Ground, centre: &Vector3<f64>) {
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
            .position(rpose(&c0, &q))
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

    /// Adds the links touching the ground (a contact point within [`GROUND_TOUCH_M`],
    /// or one that pushed) and the ground's normal impulse in this physics step to the
    /// control step's report; whether the ground acted on the robot.
    pub(super) fn note_ground_contacts(&mut self) -> bool {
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
    pub(super) fn note_contacts_with(&mut self, gh: ColliderHandle) -> bool {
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

    /// Newton's restitution at the ground's impacts, after rapier's step (which stops
    /// them: rapier's own restitution does not act at astrodog's speculative contacts).
    /// Every contact point the ground pushed in this physics step gives a row, the speed
    /// of the link's material point along the ground's normal: where it closed faster
    /// than [`RESTITUTION_MIN_SPEED_MPS`] before the step (generalized velocities
    /// `u_before`), it leaves at `restitution` times that speed; the other points do not
    /// close. Non-negative impulses through the multibody's inverse mass matrix (the
    /// joints free during the impact), solved together; they join the ground's impulse.
    pub(super) fn ground_restitution(&mut self, u_before: &nalgebra::DVector<f64>) {
        const ITERATIONS: usize = 50;
        let Some(e) = self
            .cfg
            .ground
            .as_ref()
            .map(|g| g.restitution)
            .filter(|e| *e > 0.0)
        else {
            return;
        };
        let ndofs = self.mb().ndofs();
        let mut rows = Vec::new();
        for gh in [self.ground_collider, self.rock_collider]
            .into_iter()
            .flatten()
        {
            for pair in self.narrow_phase.contact_pairs_with(gh) {
                let ground_first = pair.collider1 == gh;
                let other = if ground_first {
                    pair.collider2
                } else {
                    pair.collider1
                };
                let Some(&(link, body)) = self.collider_link.get(&other) else {
                    continue;
                };
                let (o, r) = self.collider_pose(other, body);
                for m in pair.manifolds() {
                    let n1 = nvec(m.data.normal);
                    // the normal out of the ground, into the link
                    let n = if ground_first { n1 } else { -n1 };
                    for pt in m.points.iter().filter(|pt| pt.data.impulse > 0.0) {
                        let local = if ground_first {
                            pt.local_p2
                        } else {
                            pt.local_p1
                        };
                        let p = o + r * nvec(local);
                        let mut g = nalgebra::DVector::<f64>::zeros(ndofs);
                        self.add_point_direction(link, &p, &n, &mut g, 1.0);
                        let closing = -g.dot(u_before);
                        let target = if closing > RESTITUTION_MIN_SPEED_MPS {
                            e * closing
                        } else {
                            0.0
                        };
                        rows.push((g, target));
                    }
                }
            }
        }
        if rows.iter().any(|(_, target)| *target > 0.0) {
            let impulses = self.apply_impulses(rows, ITERATIONS);
            self.ground_impulse += impulses.iter().sum::<f64>();
        }
    }
}
