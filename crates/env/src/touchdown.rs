//! Touchdown on the ground: how a landing is judged (feet first, no rebound, nothing but
//! the legs' lower ends on the ground, at rest standing soon after) and a compliant
//! landing law that gets there.
//!
//! In 0.05 m/s^2 a landing that rebounds at 0.1 m/s leaves the ground again for 4 s, so
//! the legs must absorb the impact rather than spring back: the drive's PD law
//! `tau = kp (target - q) - kd qd` is made soft by commanding targets close to where the
//! joints are ([`CompliantLanding`]), which keeps the drive's full damping and only a
//! fraction of its stiffness.

use astrodog_sim::{attitude::Goal, Frame, Phase, Robot, Scenario, Sim, NUM_JOINTS};
use nalgebra::Vector3;
use serde::Serialize;

use crate::controller::Controller;
use crate::reward::attitude_error;
use crate::stepper::{Sensed, FEET};

pub use astrodog_sim::hop::{landing_pose, stance_pose, LANDING_SPLAY_RAD, STANCE};
pub use astrodog_sim::REST_SPEED_MPS;
/// Largest speed away from the ground after the first contact, as a fraction of the
/// speed towards it at the contact.
pub const MAX_REBOUND_FRACTION: f64 = 0.2;
/// Longest time (s) from the first contact to rest of a good landing.
pub const REST_WITHIN_S: f64 = 10.0;

/// How a landing went: measured from the frames of a scenario with a ground.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TouchdownSummary {
    /// Time of the first ground contact (s).
    pub contact_s: f64,
    /// The links that touched first.
    pub first_links: Vec<String>,
    /// Whether only feet touched first.
    pub feet_first: bool,
    /// The trunk's speed towards the ground just before the first contact (m/s).
    pub impact_speed_mps: f64,
    /// Per-axis attitude error against the target at the first contact (deg).
    pub error_at_contact_deg: [f64; 3],
    /// The trunk's fastest speed away from the ground after the first contact (m/s; 0
    /// if it never moved away).
    pub max_rebound_speed_mps: f64,
    /// Control steps after the first contact in which the trunk, a hip or a thigh
    /// touched the ground.
    pub body_contact_steps: usize,
    /// Control steps after the first contact with a self-collision.
    pub self_collision_steps: usize,
    /// Time from the first contact to rest (s): the trunk under [`REST_SPEED_MPS`] with
    /// all four feet on the ground, and so to the end. None if never at rest.
    pub rest_after_s: Option<f64>,
    /// The verdict: feet first, no rebound faster than [`MAX_REBOUND_FRACTION`] of the
    /// impact speed, no trunk, hip or thigh on the ground, no self-collision, at rest
    /// within [`REST_WITHIN_S`] of the first contact.
    pub landed: bool,
}

/// Measures a landing frame by frame (the frames of a scenario with a `[ground]`).
pub struct TouchdownMeter {
    normal: Vector3<f64>,
    goal: Goal,
    names: Vec<String>,
    feet: Vec<usize>,
    /// The links whose ground contact spoils a landing: trunk, hips, thighs.
    body: Vec<usize>,
    prev: Option<(f64, Vector3<f64>)>,
    /// The trunk's velocity along the normal in the last frame before contact.
    approach: f64,
    contact: Option<TouchdownSummary>,
    rest_since: Option<f64>,
}

impl TouchdownMeter {
    /// A meter for a scenario's landing (None without a ground).
    pub fn new(scenario: &Scenario, robot: &Robot) -> Option<Self> {
        let ground = scenario.ground.as_ref()?;
        let names: Vec<String> = robot.links.iter().map(|l| l.name.clone()).collect();
        let body = names
            .iter()
            .enumerate()
            .filter(|(_, n)| n == &"trunk" || n.ends_with("_hip") || n.ends_with("_thigh"))
            .map(|(i, _)| i)
            .collect();
        Some(Self {
            normal: ground.unit_normal(),
            goal: scenario.goal(),
            feet: FEET.iter().filter_map(|f| robot.link_index(f)).collect(),
            body,
            names,
            prev: None,
            approach: 0.0,
            contact: None,
            rest_since: None,
        })
    }

    /// Adds the next frame.
    pub fn add(&mut self, frame: &Frame) {
        if frame
            .ground
            .as_ref()
            .is_some_and(|g| g.phase == Phase::Stance)
        {
            // a hop's push-off: the landing is the contact after its flight
            self.prev = None;
            return;
        }
        let p = Vector3::from(frame.base_pos);
        let v = match self.prev {
            Some((t0, p0)) if frame.t > t0 => (p - p0) / (frame.t - t0),
            _ => Vector3::zeros(),
        };
        self.prev = Some((frame.t, p));
        let vn = v.dot(&self.normal);
        let links: &[usize] = frame.ground.as_ref().map_or(&[], |g| &g.links);
        match self.contact.as_mut() {
            None if links.is_empty() => self.approach = vn,
            None => {
                let e = attitude_error(frame, &self.goal).map(f64::to_degrees);
                self.contact = Some(TouchdownSummary {
                    contact_s: frame.t,
                    first_links: links.iter().map(|&i| self.names[i].clone()).collect(),
                    feet_first: links.iter().all(|i| self.feet.contains(i)),
                    impact_speed_mps: (-self.approach).max(0.0),
                    error_at_contact_deg: [e.x, e.y, e.z],
                    max_rebound_speed_mps: 0.0,
                    body_contact_steps: 0,
                    self_collision_steps: 0,
                    rest_after_s: None,
                    landed: false,
                });
            }
            Some(c) => {
                c.max_rebound_speed_mps = c.max_rebound_speed_mps.max(vn);
            }
        }
        let Some(c) = self.contact.as_mut() else {
            return;
        };
        c.body_contact_steps += usize::from(links.iter().any(|i| self.body.contains(i)));
        c.self_collision_steps += usize::from(!frame.self_collisions.is_empty());
        // at rest as the simulator's phase says (all feet down, trunk still)
        if frame
            .ground
            .as_ref()
            .is_some_and(|g| g.phase == Phase::Rest)
        {
            self.rest_since.get_or_insert(frame.t);
        } else {
            self.rest_since = None;
        }
    }

    /// The landing so far (None before the first contact).
    pub fn summary(&self) -> Option<TouchdownSummary> {
        let mut c = self.contact.clone()?;
        c.rest_after_s = self.rest_since.map(|t| t - c.contact_s);
        c.landed = c.feet_first
            && c.max_rebound_speed_mps <= MAX_REBOUND_FRACTION * c.impact_speed_mps
            && c.body_contact_steps == 0
            && c.self_collision_steps == 0
            && c.rest_after_s.is_some_and(|t| t <= REST_WITHIN_S);
        Some(c)
    }
}

/// When the robot in `sim`, flying free in the scenario's gravity from its state now,
/// touches down on the scenario's ground (s from now): the ballistic time at which its
/// centre of mass comes down to the height it has standing in the landing pose. Zero
/// if it is that low already; None without a ground or if it never comes down.
pub fn predicted_touchdown_s(sim: &Sim, scenario: &Scenario) -> Option<f64> {
    let ground = scenario.ground.as_ref()?;
    let n = ground.unit_normal();
    let m = sim.momentum();
    let (_, standing) = sim.robot().standing_heights(&landing_pose());
    // h(t) = h0 + v t + g t^2 / 2 along the normal
    let c = n.dot(&(m.com - ground.point())) - standing;
    let b = n.dot(&m.com_velocity);
    let a = 0.5 * n.dot(&Vector3::from(scenario.gravity_mps2));
    if c <= 0.0 {
        return Some(0.0);
    }
    if a.abs() < 1e-15 {
        return (b < 0.0).then(|| -c / b);
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let r = disc.sqrt();
    [(-b - r) / (2.0 * a), (-b + r) / (2.0 * a)]
        .into_iter()
        .filter(|t| *t > 0.0)
        .reduce(f64::min)
}

/// The compliant landing law: until the ground is felt it holds the pose it started
/// with; from the first contact on it commands `q + stiffness (stance - q)`, so that the
/// drive acts as a spring of `stiffness` times its own towards the stance pose with its
/// full damping: the legs absorb the impact instead of springing back, and then stand
/// the trunk over its feet.
pub struct CompliantLanding {
    stance: [f64; NUM_JOINTS],
    stiffness: f64,
    held: Option<[f64; NUM_JOINTS]>,
    touched: bool,
}

/// The landing law's default stiffness, a fraction of the drive's.
pub const LANDING_STIFFNESS: f64 = 0.05;

impl CompliantLanding {
    /// The law with a stiffness (fraction of the drive's, in (0, 1]).
    pub fn new(stiffness: f64) -> Self {
        Self {
            stance: landing_pose(),
            stiffness,
            held: None,
            touched: false,
        }
    }
}

impl Default for CompliantLanding {
    fn default() -> Self {
        Self::new(LANDING_STIFFNESS)
    }
}

impl Controller for CompliantLanding {
    fn targets(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS] {
        self.touched |= sensed.touching_ground;
        if !self.touched {
            return *self.held.get_or_insert(sensed.q);
        }
        std::array::from_fn(|k| sensed.q[k] + self.stiffness * (self.stance[k] - sensed.q[k]))
    }

    fn describe(&self) -> String {
        format!("compliant landing (stiffness {})", self.stiffness)
    }
    fn drives_landing(&self) -> bool {
        true
    }
}
