//! A hop (`[hop]` in a scenario): the robot starts standing on the ground, pushes off
//! to a commanded flight, and lands. This module holds what the scenario asks for and
//! the takeoff's plan, computed from ballistics alone: the centre of mass's velocity at
//! liftoff that gives the commanded flight time (or apex) and distance on the ground's
//! plane, the crouch the robot starts in and the straight push of the trunk over its
//! planted feet that reaches that velocity.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::ground::Ground;
use crate::robot::{Robot, NUM_JOINTS};

/// The A1's standing pose for a landing: each foot straight under its hip, 0.2 m below
/// it (the thigh and the calf, both 0.2 m, and the hip-to-foot line make an equilateral
/// triangle), about the height of the flight's nominal pose, so standing up from a
/// landing in the nominal pose neither lifts nor lowers the trunk much.
pub const STANCE: [f64; 3] = [
    0.0,
    std::f64::consts::FRAC_PI_3,
    -2.0 * std::f64::consts::FRAC_PI_3,
];

/// [`STANCE`] for all four legs, in the canonical joint order.
pub fn stance_pose() -> [f64; NUM_JOINTS] {
    std::array::from_fn(|k| STANCE[k % 3])
}

/// How far the landing pose splays each leg out from under its hip (rad of the hip's
/// abduction, outwards): feet 6 cm further out to the side widen what the robot stands
/// on, so that a touchdown moving sideways does not tip it over its feet.
pub const LANDING_SPLAY_RAD: f64 = 0.3;

/// The pose the legs land in and come to rest in: [`STANCE`] with each hip splayed out
/// by [`LANDING_SPLAY_RAD`] (the left legs, FL and RL, to +y; the right ones to -y).
pub fn landing_pose() -> [f64; NUM_JOINTS] {
    let mut q = stance_pose();
    for leg in 0..4 {
        q[3 * leg] = if leg % 2 == 0 {
            LANDING_SPLAY_RAD
        } else {
            -LANDING_SPLAY_RAD
        };
    }
    q
}

/// The feet (the leaf links of the four legs, canonical leg order FL, FR, RL, RR).
pub const FEET: [&str; 4] = ["FL_foot", "FR_foot", "RL_foot", "RR_foot"];

/// How far the trunk travels over its planted feet while it pushes (m).
pub const PUSH_STROKE_M: f64 = 0.1;
/// The trunk's height over the feet (along its own z) half way through the push (m).
const PUSH_MID_HEIGHT_M: f64 = 0.22;
/// The commanded velocity is reached at this fraction of the stroke, leaving the rest
/// for the drive's lag.
const PUSH_REACH: f64 = 0.8;

/// A commanded hop and the errors of its push-off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hop {
    /// Time from liftoff to touchdown (s); give this or `apex_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flight_s: Option<f64>,
    /// The centre of mass's highest rise above its height at liftoff, along the
    /// ground's normal (m); give this or `flight_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub apex_m: Option<f64>,
    /// How far the centre of mass travels along the ground from the start to the
    /// touchdown (m).
    #[serde(default)]
    pub distance_m: f64,
    /// The direction of travel on the ground, from the robot's forward axis about the
    /// ground's normal (deg, positive to the left).
    #[serde(default)]
    pub heading_deg: f64,
    /// Takeoff error: each leg's push as a fraction of the commanded one (FL, FR, RL,
    /// RR; 1 = as commanded).
    #[serde(default = "ones")]
    pub leg_strength: [f64; 4],
    /// Takeoff error: how late each leg starts to push (s; FL, FR, RL, RR).
    #[serde(default)]
    pub push_delay_s: [f64; 4],
}

fn ones() -> [f64; 4] {
    [1.0; 4]
}

impl Hop {
    /// Checks every value: a one-line reason naming the field.
    pub fn validate(&self) -> Result<(), String> {
        match (self.flight_s, self.apex_m) {
            (Some(_), Some(_)) => return Err("hop: give flight_s or apex_m, not both".into()),
            (None, None) => return Err("hop: give flight_s or apex_m".into()),
            (Some(t), None) if !(t.is_finite() && t > 0.0 && t <= 600.0) => {
                return Err(format!("hop.flight_s = {t} must be in (0, 600]"));
            }
            (None, Some(a)) if !(a.is_finite() && a > 0.0 && a <= 100.0) => {
                return Err(format!("hop.apex_m = {a} must be in (0, 100]"));
            }
            _ => {}
        }
        if !(self.distance_m.is_finite() && (0.0..=100.0).contains(&self.distance_m)) {
            return Err(format!(
                "hop.distance_m = {} must be in [0, 100]",
                self.distance_m
            ));
        }
        if !(self.heading_deg.is_finite() && self.heading_deg.abs() <= 360.0) {
            return Err(format!(
                "hop.heading_deg = {} must be finite and within 360",
                self.heading_deg
            ));
        }
        if let Some(s) = self
            .leg_strength
            .iter()
            .find(|s| !(s.is_finite() && **s > 0.0 && **s <= 2.0))
        {
            return Err(format!("hop.leg_strength: {s} must be in (0, 2]"));
        }
        if let Some(d) = self
            .push_delay_s
            .iter()
            .find(|d| !(d.is_finite() && (0.0..=2.0).contains(*d)))
        {
            return Err(format!("hop.push_delay_s: {d} must be in [0, 2]"));
        }
        Ok(())
    }
}

/// The takeoff of a hop as planned: where the robot stands, how it pushes and the
/// velocity its centre of mass must leave with.
#[derive(Clone, Debug, PartialEq)]
pub struct TakeoffPlan {
    /// The trunk's attitude standing: its z axis along the ground's normal, its heading
    /// the scenario's initial yaw.
    pub attitude: UnitQuaternion<f64>,
    /// The trunk origin's position at the start (m, world).
    pub base_pos: Vector3<f64>,
    /// The crouch the push starts from.
    pub start_pose: [f64; NUM_JOINTS],
    /// Each foot's position at the start in the trunk frame (m), FL, FR, RL, RR.
    pub feet_start: [Vector3<f64>; 4],
    /// The direction of the push in the trunk frame (unit): the trunk moves this way
    /// over its planted feet.
    pub push_dir_body: Vector3<f64>,
    /// The centre of mass's velocity at liftoff (m/s, world).
    pub velocity: Vector3<f64>,
    /// The push's acceleration along its direction (m/s^2).
    pub accel_mps2: f64,
    /// The commanded flight time (s).
    pub flight_s: f64,
    /// The commanded rise of the centre of mass above its height at liftoff (m).
    pub apex_m: f64,
    /// The commanded travel along the ground, world (m): distance times direction.
    pub travel: Vector3<f64>,
}

/// The rotation that stands a trunk on a plane of upward normal `n` with heading `yaw`
/// (rad) about it: `tilt(z -> n) * Rz(yaw)`.
pub fn standing_attitude(n: &Vector3<f64>, yaw: f64) -> UnitQuaternion<f64> {
    let tilt = UnitQuaternion::rotation_between(&Vector3::z(), n).unwrap_or_default();
    tilt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
}

impl TakeoffPlan {
    /// The plan for a hop from the ground, in `gravity` (m/s^2), the robot standing
    /// with heading `yaw` (rad) over the point of the plane under `xy` (m, world).
    pub fn new(
        robot: &Robot,
        hop: &Hop,
        ground: &Ground,
        gravity: [f64; 3],
        yaw: f64,
        xy: [f64; 2],
    ) -> Result<Self, String> {
        let n = ground.unit_normal();
        let g = Vector3::from(gravity);
        let g_n = -g.dot(&n);
        if g_n <= 1e-9 {
            return Err("hop: gravity must press the robot onto the ground".into());
        }
        let attitude = standing_attitude(&n, yaw);
        let head = attitude
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), hop.heading_deg.to_radians())
            * Vector3::x();
        let travel = head * hop.distance_m;
        let g_t = g + n * g_n;
        // the stance's feet, the middle of the push lower by the difference in height
        let stance = stance_pose();
        let feet = foot_indices(robot)?;
        let fk = robot.forward_kinematics(&stance);
        let under: [Vector3<f64>; 4] = std::array::from_fn(|i| {
            let p = fk[feet[i]].translation;
            let drop = PUSH_MID_HEIGHT_M - (-p.z);
            p - Vector3::z() * drop
        });
        let centroid = under.iter().sum::<Vector3<f64>>() / 4.0;
        let com = robot.centre_of_mass(&stance);
        // a push outside the friction cone cannot be made: refused before the legs are
        // asked to lean that far (equal heights at liftoff and touchdown here; the
        // plan below is checked again)
        let rough_t = hop
            .flight_s
            .or(hop.apex_m.map(|a| (8.0 * a / g_n).sqrt()))
            .unwrap_or(1.0);
        let rough_vt = (travel - g_t * (0.5 * rough_t * rough_t)) / rough_t;
        cone_check(hop, ground, rough_t, rough_vt.norm(), 0.5 * g_n * rough_t)?;
        let land_com = robot.standing_heights(&stance).1;
        let mut u = n;
        let mut plan = None;
        // the push's direction and the liftoff velocity depend on each other: a few
        // rounds of fixed-point iteration settle them
        for _ in 0..6 {
            let ub = attitude.inverse() * u;
            // the ground pushes along u through the feet: the feet's centroid sits on the
            // line through the centre of mass along u, so the push turns nothing
            let lambda = (com.z - centroid.z) / ub.z.max(0.1);
            let shift = com - centroid - ub * lambda;
            let shift = Vector3::new(shift.x, shift.y, 0.0);
            let mid: [Vector3<f64>; 4] = std::array::from_fn(|i| under[i] + shift);
            let feet_start: [Vector3<f64>; 4] =
                std::array::from_fn(|i| mid[i] + ub * (0.5 * PUSH_STROKE_M));
            let feet_end: [Vector3<f64>; 4] =
                std::array::from_fn(|i| mid[i] - ub * (0.5 * PUSH_STROKE_M));
            let start_pose = solve_feet(robot, &feet, &feet_start, &stance)?;
            let end_pose = solve_feet(robot, &feet, &feet_end, &start_pose)?;
            let (trunk0, _) = robot.standing_heights(&start_pose);
            let (trunk1, com1) = robot.standing_heights(&end_pose);
            // liftoff: the trunk has moved the stroke along u, the legs stretched
            let rise = u.dot(&n) * PUSH_STROKE_M;
            let lift_com = trunk0 + rise + (com1 - trunk1);
            let (flight_s, v_n) = match (hop.flight_s, hop.apex_m) {
                (Some(t), _) => (t, (land_com - lift_com + 0.5 * g_n * t * t) / t),
                (None, Some(a)) => {
                    let v_n = (2.0 * a * g_n).sqrt();
                    // lift + v t - g t^2 / 2 = land
                    let c = lift_com - land_com;
                    let t = (v_n + (v_n * v_n + 2.0 * g_n * c).max(0.0).sqrt()) / g_n;
                    (t, v_n)
                }
                (None, None) => return Err("hop: give flight_s or apex_m".into()),
            };
            let apex_m = v_n * v_n / (2.0 * g_n);
            // the push itself carries the centre of mass along the ground too
            let push_travel = (u - n * u.dot(&n)) * PUSH_STROKE_M;
            let v_t = (travel - push_travel - g_t * (0.5 * flight_s * flight_s)) / flight_s;
            let velocity = v_t + n * v_n;
            let speed = velocity.norm();
            let base_pos = ground.point() + ground_offset(ground, xy) + n * trunk0;
            plan = Some(TakeoffPlan {
                attitude,
                base_pos,
                start_pose,
                feet_start,
                push_dir_body: ub,
                velocity,
                accel_mps2: speed * speed / (2.0 * PUSH_REACH * PUSH_STROKE_M),
                flight_s,
                apex_m,
                travel,
            });
            u = velocity / speed;
        }
        let plan = plan.ok_or_else(|| "hop: no plan".to_string())?;
        // the feet push through friction: the liftoff velocity gained from standing must
        // lie within the ground's friction cone about its normal
        let v = plan.velocity;
        let vn = v.dot(&n);
        cone_check(hop, ground, plan.flight_s, (v - n * vn).norm(), vn)?;
        Ok(plan)
    }

    /// The joint angles that put the feet at `feet` (trunk frame), solved from `guess`.
    pub fn pose_for(
        &self,
        robot: &Robot,
        feet: &[Vector3<f64>; 4],
        guess: &[f64; NUM_JOINTS],
    ) -> Result<[f64; NUM_JOINTS], String> {
        solve_feet(robot, &foot_indices(robot)?, feet, guess)
    }
}

/// How far a leg reaches from its thigh joint (m): to the bottom of its foot with the
/// knee as straight as its range allows, the longest of the four legs. A trunk whose
/// thigh joints are all further than this from the ground cannot touch it with a leg.
pub fn leg_reach(robot: &Robot) -> f64 {
    let mut q = [0.0; NUM_JOINTS];
    for (k, l) in robot.limits.iter().enumerate() {
        // the knee (every third joint) at the end of its range nearest to straight
        q[k] = if k % 3 == 2 {
            if l.upper.abs() < l.lower.abs() {
                l.upper
            } else {
                l.lower
            }
        } else {
            0.0_f64.clamp(l.lower, l.upper)
        };
    }
    let fk = robot.forward_kinematics(&q);
    let mut reach: f64 = 0.0;
    for (i, f) in FEET.iter().enumerate() {
        let (Some(foot), Some(thigh)) = (robot.link_index(f), thigh_index(robot, i)) else {
            continue;
        };
        let radius = robot.links[foot]
            .collision
            .iter()
            .filter_map(|g| match g.shape {
                crate::robot::Shape::Sphere { radius } => Some(radius),
                _ => None,
            })
            .fold(0.0, f64::max);
        reach = reach.max((fk[foot].translation - fk[thigh].translation).norm() + radius);
    }
    reach
}

/// The thigh link of leg `i` (FL, FR, RL, RR).
pub fn thigh_index(robot: &Robot, i: usize) -> Option<usize> {
    robot.link_index(&format!("{}_thigh", &FEET[i][..2]))
}

/// The feet push through friction: the liftoff velocity gained from standing, `v_t`
/// along the ground and `v_n` off it, must lie within the ground's friction cone.
fn cone_check(hop: &Hop, ground: &Ground, flight_s: f64, v_t: f64, v_n: f64) -> Result<(), String> {
    if v_t <= ground.friction * v_n {
        return Ok(());
    }
    Err(format!(
        "hop: {} m in {:.2} s needs a push {:.1} deg from the ground's normal, outside the friction cone ({:.1} deg at friction {}): a longer flight or a shorter hop",
        hop.distance_m,
        flight_s,
        v_t.atan2(v_n).to_degrees(),
        ground.friction.atan().to_degrees(),
        ground.friction
    ))
}

/// The point of the plane under `xy` relative to [`Ground::point`], along the plane.
fn ground_offset(ground: &Ground, xy: [f64; 2]) -> Vector3<f64> {
    let n = ground.unit_normal();
    // the plane through point() with normal n: z = -(n.x x + n.y y) / n.z
    Vector3::new(xy[0], xy[1], -(n.x * xy[0] + n.y * xy[1]) / n.z)
}

fn foot_indices(robot: &Robot) -> Result<[usize; 4], String> {
    let mut out = [0; 4];
    for (i, f) in FEET.iter().enumerate() {
        out[i] = robot
            .link_index(f)
            .ok_or_else(|| format!("hop: the robot has no link {f}"))?;
    }
    Ok(out)
}

/// Inverse kinematics of the four legs: joint angles that put each foot's origin at
/// `targets` (trunk frame), by Newton's method on the robot's own forward kinematics
/// (a numerical Jacobian), leg by leg from `guess`, within the joints' ranges.
fn solve_feet(
    robot: &Robot,
    feet: &[usize; 4],
    targets: &[Vector3<f64>; 4],
    guess: &[f64; NUM_JOINTS],
) -> Result<[f64; NUM_JOINTS], String> {
    let mut q = *guess;
    let foot = |q: &[f64; NUM_JOINTS], i: usize| robot.forward_kinematics(q)[feet[i]].translation;
    for (i, target) in targets.iter().enumerate() {
        let mut err = f64::INFINITY;
        for _ in 0..30 {
            let p = foot(&q, i);
            let e = target - p;
            err = e.norm();
            if err < 1e-9 {
                break;
            }
            let mut jac = nalgebra::Matrix3::zeros();
            for c in 0..3 {
                let mut qh = q;
                qh[3 * i + c] += 1e-6;
                jac.set_column(c, &((foot(&qh, i) - p) / 1e-6));
            }
            let dq = jac
                .try_inverse()
                .ok_or_else(|| format!("hop: leg {} is stretched straight", FEET[i]))?
                * e;
            for c in 0..3 {
                let k = 3 * i + c;
                let l = &robot.limits[k];
                q[k] = (q[k] + dq[c].clamp(-0.3, 0.3)).clamp(l.lower, l.upper);
            }
        }
        if err > 1e-6 {
            return Err(format!(
                "hop: {} cannot reach {:.3?} (m, trunk frame) within its joints' ranges",
                FEET[i],
                target.as_slice()
            ));
        }
    }
    Ok(q)
}
