//! The asteroid's surface: a plane the robot's links collide with through rapier's
//! contact solver (`[ground]` in a scenario), strewn with rocks when it is rough (a
//! rapier heightfield over the plane). Without one the robot is in free flight.

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Half the side (m) of the square patch of rocks of a rough ground, centred under the
/// robot's start; beyond it the ground is the bare plane.
pub const ROCK_FIELD_HALF_M: f64 = 4.0;
/// The grid step (m) of the rocks' heightfield.
pub const ROCK_CELL_M: f64 = 0.02;
/// The share of the rock field's area the rocks' footprints add up to (overlapping
/// rocks cover somewhat less).
const ROCK_COVER: f64 = 0.3;
/// A rock's height as a fraction of `roughness_m`, drawn uniformly from this range.
const ROCK_HEIGHT: (f64, f64) = (0.3, 1.0);
/// A rock's footprint radius as a multiple of its height, drawn uniformly.
const ROCK_WIDTH: (f64, f64) = (1.5, 3.0);
/// The closing speed (m/s) below which an impact on the ground does not bounce (a
/// resting foot gains `g dt` per physics step: 0.2 mm/s in 0.05 m/s^2 at 240 Hz).
pub const RESTITUTION_MIN_SPEED_MPS: f64 = 2e-3;
/// Clearance (m) between a rock's footprint and a link that starts near the ground.
const ROCK_CLEARANCE_M: f64 = 0.06;

/// The ground: a plane, level or sloped, bare or strewn with rocks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ground {
    /// Height of the plane (m) where it passes above or below the world origin.
    #[serde(default)]
    pub height_m: f64,
    /// The plane's upward normal (world frame, any length); `[0, 0, 1]` (level) when
    /// neither this nor `slope_deg` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<[f64; 3]>,
    /// A slope instead of a normal: the plane rises along +x by this angle (deg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slope_deg: Option<f64>,
    /// Coulomb friction coefficient between a link and the ground.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Newton's coefficient of restitution of an impact on the ground, in [0, 1]: a
    /// link's point that meets the ground closing faster than
    /// [`RESTITUTION_MIN_SPEED_MPS`] leaves it at this fraction of its closing speed
    /// (along the normal, the robot's joints free during the impact). 0, the default:
    /// the ground stops it.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub restitution: f64,
    /// The tallest rock (m) of a rough ground; 0 (the default) is a bare plane. Rocks
    /// are half-ellipsoids standing on the plane ([`Rock`]), 0.3 to 1 of this tall and
    /// 1.5 to 3 times as wide as tall, covering 30 % of a square of 8 m around the start.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub roughness_m: f64,
    /// The rocks' stream: the same seed lays the same rocks.
    #[serde(default, skip_serializing_if = "is_zero_u64")]
    pub seed: u64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_zero_u64(v: &u64) -> bool {
    *v == 0
}

/// One rock of a rough ground: a half-ellipsoid standing on the plane, round in the
/// plane, its axis along the plane's normal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rock {
    /// The centre of its footprint (world frame, on the plane).
    pub centre: [f64; 3],
    /// Its footprint's radius (m).
    pub radius_m: f64,
    /// Its height above the plane (m).
    pub height_m: f64,
}

impl Rock {
    /// The rock's height (m) above the plane at the point of the plane at `offset`
    /// (in the plane) from its centre; 0 outside its footprint.
    pub fn height_at(&self, offset: f64) -> f64 {
        let x = offset / self.radius_m;
        if x >= 1.0 {
            0.0
        } else {
            self.height_m * (1.0 - x * x).sqrt()
        }
    }
}

fn default_friction() -> f64 {
    0.8
}

impl Default for Ground {
    fn default() -> Self {
        Self {
            height_m: 0.0,
            normal: None,
            slope_deg: None,
            friction: default_friction(),
            restitution: 0.0,
            roughness_m: 0.0,
            seed: 0,
        }
    }
}

impl Ground {
    /// Checks every value: a one-line reason naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.height_m.is_finite() && self.height_m.abs() <= 1000.0) {
            return Err(format!(
                "ground.height_m = {} must be finite and within 1000",
                self.height_m
            ));
        }
        match (self.normal, self.slope_deg) {
            (Some(_), Some(_)) => {
                return Err("ground: give normal or slope_deg, not both".into());
            }
            (Some(n), None) => {
                let v = Vector3::from(n);
                if !(n.iter().all(|x| x.is_finite()) && v.norm() > 1e-9) {
                    return Err(format!("ground.normal = {n:?} must be finite and non-zero"));
                }
                if v.z <= 0.0 {
                    return Err(format!(
                        "ground.normal = {n:?} must point up (a positive z)"
                    ));
                }
            }
            (None, Some(s)) => {
                if !(s.is_finite() && s.abs() < 90.0) {
                    return Err(format!("ground.slope_deg = {s} must be within (-90, 90)"));
                }
            }
            (None, None) => {}
        }
        if !(self.friction.is_finite() && (0.0..=10.0).contains(&self.friction)) {
            return Err(format!(
                "ground.friction = {} must be in [0, 10]",
                self.friction
            ));
        }
        if !(self.restitution.is_finite() && (0.0..=1.0).contains(&self.restitution)) {
            return Err(format!(
                "ground.restitution = {} must be in [0, 1]",
                self.restitution
            ));
        }
        if !(self.roughness_m.is_finite() && (0.0..=0.3).contains(&self.roughness_m)) {
            return Err(format!(
                "ground.roughness_m = {} must be in [0, 0.3] (m, the tallest rock)",
                self.roughness_m
            ));
        }
        if self.roughness_m > 0.0 && self.roughness_m < 2.0 * ROCK_CELL_M / ROCK_WIDTH.0 {
            return Err(format!(
                "ground.roughness_m = {} is below what the rocks' {} m grid can show \
                 (0 for a bare plane, or at least {:.3})",
                self.roughness_m,
                ROCK_CELL_M,
                2.0 * ROCK_CELL_M / ROCK_WIDTH.0
            ));
        }
        Ok(())
    }

    /// The rotation that takes the world's y axis to the plane's normal: the frame of
    /// the rocks' heightfield (rapier's heightfields stand along their y axis), whose x
    /// and z axes lie in the plane.
    pub fn plane_frame(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::rotation_between(&Vector3::y(), &self.unit_normal())
            .unwrap_or_else(UnitQuaternion::identity)
    }

    /// The plane frame's two in-plane axes ([`Ground::plane_frame`]'s x and z): the
    /// rock field's grid columns run along the first, its rows along the second.
    pub fn plane_axes(&self) -> (Vector3<f64>, Vector3<f64>) {
        let frame = self.plane_frame();
        (frame * Vector3::x(), frame * Vector3::z())
    }

    /// The point of the plane under `p` (along the normal).
    pub fn foot_of(&self, p: &Vector3<f64>) -> Vector3<f64> {
        p - self.unit_normal() * self.height_of(p)
    }

    /// The rocks of a rough ground (none on a bare plane), drawn from `seed` over the
    /// square of side 2 [`ROCK_FIELD_HALF_M`] centred on the plane under `centre`, in
    /// the plane's frame ([`Ground::plane_frame`]); a rock whose footprint comes within
    /// 6 cm of a point in `clear` (the robot's links that start near the ground) is left
    /// out, so that nothing starts inside a rock.
    pub fn rocks(&self, centre: &Vector3<f64>, clear: &[Vector3<f64>]) -> Vec<Rock> {
        if self.roughness_m <= 0.0 {
            return Vec::new();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let ((eu, ew), c0) = (self.plane_axes(), self.foot_of(centre));
        let h = ROCK_FIELD_HALF_M;
        // the mean footprint area of a rock, for the count that covers ROCK_COVER
        let mean = |(a, b): (f64, f64), k: i32| {
            (b.powi(k + 1) - a.powi(k + 1)) / ((k + 1) as f64 * (b - a))
        };
        let mean_r2 = mean(ROCK_HEIGHT, 2) * mean(ROCK_WIDTH, 2) * self.roughness_m.powi(2);
        let count =
            (ROCK_COVER * (2.0 * h).powi(2) / (std::f64::consts::PI * mean_r2)).round() as usize;
        let clear: Vec<Vector3<f64>> = clear.iter().map(|p| self.foot_of(p)).collect();
        (0..count)
            .filter_map(|_| {
                let height = self.roughness_m * rng.random_range(ROCK_HEIGHT.0..ROCK_HEIGHT.1);
                let radius = height * rng.random_range(ROCK_WIDTH.0..ROCK_WIDTH.1);
                let (u, w) = (rng.random_range(-h..h), rng.random_range(-h..h));
                let at = c0 + eu * u + ew * w;
                clear
                    .iter()
                    .all(|p| (p - at).norm() > radius + ROCK_CLEARANCE_M)
                    .then_some(Rock {
                        centre: at.into(),
                        radius_m: radius,
                        height_m: height,
                    })
            })
            .collect()
    }
}

/// The rocks' heightfield: heights (m above the plane; the bare plane 1 mm below it, so
/// that off the rocks the plane alone meets the links) on a square grid of
/// [`ROCK_CELL_M`] over the rock field centred under `centre`, in rapier's layout
/// (row i along the frame's z, column j along its x, the rows of each column
/// together). Returns the points per side and the heights.
pub(crate) fn rock_grid(
    ground: &Ground,
    rocks: &[Rock],
    centre: &Vector3<f64>,
) -> (usize, Vec<f64>) {
    let half = ROCK_FIELD_HALF_M;
    let n = (2.0 * half / ROCK_CELL_M).round() as usize + 1;
    let mut heights = vec![-1e-3_f64; n * n];
    let ((eu, ew), c0) = (ground.plane_axes(), ground.foot_of(centre));
    let index = |v: f64| ((v + half) / ROCK_CELL_M).clamp(0.0, (n - 1) as f64);
    for r in rocks {
        let d = Vector3::from(r.centre) - c0;
        let (u, w) = (d.dot(&eu), d.dot(&ew));
        let (j0, j1) = (
            index(u - r.radius_m).floor() as usize,
            index(u + r.radius_m).ceil() as usize,
        );
        let (i0, i1) = (
            index(w - r.radius_m).floor() as usize,
            index(w + r.radius_m).ceil() as usize,
        );
        for j in j0..=j1 {
            for i in i0..=i1 {
                let (gu, gw) = (
                    -half + j as f64 * ROCK_CELL_M,
                    -half + i as f64 * ROCK_CELL_M,
                );
                let h = r.height_at(((gu - u).powi(2) + (gw - w).powi(2)).sqrt());
                let cell = &mut heights[i + j * n];
                *cell = (*cell).max(h);
            }
        }
    }
    (n, heights)
}

/// The height (m) of a rough ground above its plane at the point of the plane under
/// `p`: the tallest of the rocks there (0 off every rock).
pub fn rock_height(ground: &Ground, rocks: &[Rock], p: &Vector3<f64>) -> f64 {
    let at = ground.foot_of(p);
    rocks
        .iter()
        .map(|r| r.height_at((at - Vector3::from(r.centre)).norm()))
        .fold(0.0, f64::max)
}

impl Ground {
    /// The plane's unit upward normal.
    pub fn unit_normal(&self) -> Vector3<f64> {
        match (self.normal, self.slope_deg) {
            (Some(n), _) => Vector3::from(n).normalize(),
            (None, Some(s)) => {
                let s = s.to_radians();
                Vector3::new(-s.sin(), 0.0, s.cos())
            }
            (None, None) => Vector3::z(),
        }
    }

    /// A point of the plane: above (or below) the world origin by `height_m`.
    pub fn point(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, self.height_m)
    }

    /// Signed height of a point above the plane, along its normal (m).
    pub fn height_of(&self, p: &Vector3<f64>) -> f64 {
        (p - self.point()).dot(&self.unit_normal())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slope_tilts_the_normal_and_bad_values_are_refused_by_name() {
        let g = Ground {
            slope_deg: Some(30.0),
            ..Ground::default()
        };
        assert!(g.validate().is_ok());
        let n = g.unit_normal();
        assert!((n.z - 30f64.to_radians().cos()).abs() < 1e-12 && n.x < 0.0);
        // the plane rises along +x
        assert!(g.height_of(&Vector3::new(1.0, 0.0, 0.0)) < 0.0);
        for (bad, field) in [
            (
                Ground {
                    friction: -1.0,
                    ..Ground::default()
                },
                "friction",
            ),
            (
                Ground {
                    height_m: f64::NAN,
                    ..Ground::default()
                },
                "height_m",
            ),
            (
                Ground {
                    normal: Some([0.0, 0.0, -1.0]),
                    ..Ground::default()
                },
                "normal",
            ),
            (
                Ground {
                    normal: Some([0.0, 0.0, 1.0]),
                    slope_deg: Some(5.0),
                    ..Ground::default()
                },
                "not both",
            ),
            (
                Ground {
                    slope_deg: Some(90.0),
                    ..Ground::default()
                },
                "slope_deg",
            ),
            (
                Ground {
                    restitution: 1.5,
                    ..Ground::default()
                },
                "restitution",
            ),
            (
                Ground {
                    restitution: f64::NAN,
                    ..Ground::default()
                },
                "restitution",
            ),
            (
                Ground {
                    roughness_m: -0.01,
                    ..Ground::default()
                },
                "roughness_m",
            ),
            (
                Ground {
                    roughness_m: 0.01,
                    ..Ground::default()
                },
                "roughness_m",
            ),
        ] {
            let err = bad.validate().unwrap_err();
            assert!(err.contains(field) && !err.contains('\n'), "{err}");
        }
    }

    #[test]
    fn a_seed_lays_its_rocks_on_the_plane_clear_of_the_start() {
        let g = Ground {
            slope_deg: Some(15.0),
            roughness_m: 0.05,
            seed: 4,
            ..Ground::default()
        };
        assert!(g.validate().is_ok());
        let centre = Vector3::new(0.3, -0.2, 0.25);
        let foot = g.foot_of(&Vector3::new(0.5, -0.1, 0.0));
        let rocks = g.rocks(&centre, &[foot]);
        assert_eq!(rocks, g.rocks(&centre, &[foot]));
        let other = Ground {
            seed: 5,
            ..g.clone()
        }
        .rocks(&centre, &[foot]);
        assert_ne!(rocks, other);
        assert!(Ground::default().rocks(&centre, &[]).is_empty());
        // about 30 % of the field covered: the count of that mean footprint
        let cover: f64 = rocks
            .iter()
            .map(|r| std::f64::consts::PI * r.radius_m.powi(2))
            .sum();
        let share = cover / (2.0 * ROCK_FIELD_HALF_M).powi(2);
        assert!((0.2..0.35).contains(&share), "{share}");
        let c0 = g.foot_of(&centre);
        for r in &rocks {
            let c = Vector3::from(r.centre);
            assert!(g.height_of(&c).abs() < 1e-9, "on the plane");
            let d = c - c0;
            let inside = |v: f64| v.abs() <= ROCK_FIELD_HALF_M + 1e-9;
            let (eu, ew) = g.plane_axes();
            assert!(inside(d.dot(&eu)) && inside(d.dot(&ew)));
            assert!((0.3 * 0.05 - 1e-12..=0.05).contains(&r.height_m));
            assert!(
                (c - foot).norm() > r.radius_m + ROCK_CLEARANCE_M,
                "clear of the start"
            );
            // the profile: the height at the centre, nothing at the rim
            assert!(
                (r.height_at(0.0) - r.height_m).abs() < 1e-12 && r.height_at(r.radius_m) == 0.0
            );
        }
        assert!(rock_height(&g, &rocks, &foot) == 0.0);
        // the heightfield holds the same rocks: at each rock's centre, its height (or a
        // taller neighbour's)
        let (n, heights) = rock_grid(&g, &rocks, &centre);
        let (eu, ew) = g.plane_axes();
        for r in rocks.iter().take(50) {
            let d = Vector3::from(r.centre) - c0;
            let j = ((d.dot(&eu) + ROCK_FIELD_HALF_M) / ROCK_CELL_M).round() as usize;
            let i = ((d.dot(&ew) + ROCK_FIELD_HALF_M) / ROCK_CELL_M).round() as usize;
            let p = c0
                + eu * (-ROCK_FIELD_HALF_M + j as f64 * ROCK_CELL_M)
                + ew * (-ROCK_FIELD_HALF_M + i as f64 * ROCK_CELL_M);
            assert!((heights[i + j * n] - rock_height(&g, &rocks, &p)).abs() < 1e-12);
        }
    }
}
