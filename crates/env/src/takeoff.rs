//! A hop's push-off and how it is judged.
//!
//! [`Takeoff`] is the scripted push-off: from the crouch of the scenario's
//! [`TakeoffPlan`] the feet stay planted while the trunk is driven along a straight line
//! at constant acceleration (inverse kinematics of the four legs, the drive's damping
//! fed forward), until the centre of mass moves along the push as fast as the planned
//! liftoff velocity (a leg-odometry estimate, the simulator's here; stopping on the
//! speed off the ground instead was measured to land fewer of the public hops); then
//! the joints are held where they are and the trunk leaves its feet behind. The hop's takeoff errors act
//! here: each leg pushes `leg_strength` times as far and starts `push_delay_s` late, so
//! the trunk leaves the ground turning, as after an uneven real push-off. After the
//! liftoff the legs tuck into the flight's pose and stay there until no leg can reach
//! the ground any more; then the flight's controller takes over (the stepper decides
//! when).
//!
//! [`HopMeter`] measures the hop from the frames: liftoff time, velocity and tumble,
//! flight time, travel and apex, against what was commanded.

use astrodog_sim::hop::PUSH_STROKE_M;
use astrodog_sim::{Frame, Hop, Phase, Robot, Scenario, SimConfig, TakeoffPlan, NUM_JOINTS};
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use crate::controller::Controller;
use crate::stepper::Sensed;

/// How long the legs take to tuck into the flight's pose after the push (s); the
/// flight's controller takes over after it.
pub const TUCK_S: f64 = 0.3;

/// The scripted push-off of a hop.
pub struct Takeoff {
    robot: Robot,
    plan: TakeoffPlan,
    hop: Hop,
    /// Drive damping over stiffness (s): the lead that feeds the damping forward.
    lead_s: f64,
    /// When the liftoff velocity was reached and the joints where they were then.
    released: Option<(f64, [f64; NUM_JOINTS])>,
    /// The flight's starting pose, which the legs tuck into after the push.
    tucked: [f64; NUM_JOINTS],
    last: [f64; NUM_JOINTS],
}

impl Takeoff {
    /// The push-off of a scenario's hop by its plan (None without a `[hop]`); `robot`
    /// is the nominal model (the plan's and the legs' kinematics).
    pub fn for_scenario(scenario: &Scenario, plan: &TakeoffPlan, robot: &Robot) -> Option<Self> {
        let nominal = SimConfig::default();
        Some(Self {
            robot: robot.clone(),
            last: plan.start_pose,
            hop: scenario.hop.clone()?,
            lead_s: nominal.kd / nominal.kp,
            released: None,
            tucked: robot.nominal_pose(),
            plan: plan.clone(),
        })
    }

    /// Whether it still drives the joints at time `t` (s) whatever the height: until
    /// the tuck after the push is done.
    pub fn drives_at(&self, t: f64) -> bool {
        self.released.is_none_or(|(t0, _)| t < t0 + TUCK_S)
    }

    /// The plan it follows.
    pub fn plan(&self) -> &TakeoffPlan {
        &self.plan
    }

    /// How far each leg has pushed the trunk at time `t` of the push (m).
    fn pushed(&self, t: f64) -> [f64; 4] {
        let a = self.plan.accel_mps2;
        std::array::from_fn(|i| {
            let tau = (t - self.hop.push_delay_s[i]).max(0.0);
            (0.5 * a * tau * tau * self.hop.leg_strength[i]).min(PUSH_STROKE_M)
        })
    }

    /// Where each foot should be (trunk frame) at time `t` of the push.
    fn feet_at(&self, t: f64) -> [Vector3<f64>; 4] {
        let s = self.pushed(t);
        std::array::from_fn(|i| self.plan.feet_start[i] - self.plan.push_dir_body * s[i])
    }
}

impl Controller for Takeoff {
    fn targets(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS] {
        if let Some((t0, q0)) = self.released {
            // tuck: the legs swing smoothly into the flight's pose, clear of the ground
            let x = ((sensed.t - t0) / TUCK_S).clamp(0.0, 1.0);
            let w = x * x * (3.0 - 2.0 * x);
            return std::array::from_fn(|k| q0[k] + w * (self.tucked[k] - q0[k]));
        }
        let v = self.plan.velocity;
        let along = sensed.com_velocity.unwrap_or_default().dot(&v) / v.norm();
        let stroke_done = self.pushed(sensed.t).iter().all(|s| *s >= PUSH_STROKE_M);
        if along >= v.norm() || stroke_done {
            self.released = Some((sensed.t, sensed.q));
            return sensed.q;
        }
        let dt = 1e-3;
        let q = self
            .plan
            .pose_for(&self.robot, &self.feet_at(sensed.t), &self.last)
            .unwrap_or(self.last);
        let ahead = self
            .plan
            .pose_for(&self.robot, &self.feet_at(sensed.t + dt), &q)
            .unwrap_or(q);
        self.last = q;
        std::array::from_fn(|k| q[k] + self.lead_s * (ahead[k] - q[k]) / dt)
    }

    fn describe(&self) -> String {
        "scripted push-off".into()
    }
}

/// How a hop went, measured from its frames.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct HopSummary {
    /// When the last link left the ground (s; None if the robot never took off).
    pub takeoff_s: Option<f64>,
    /// The centre of mass's velocity at liftoff (m/s, world).
    pub takeoff_velocity_mps: [f64; 3],
    /// The planned liftoff velocity (m/s, world).
    pub commanded_velocity_mps: [f64; 3],
    /// The trunk's rate about its own axes at liftoff (deg/s): the tumble the push-off
    /// left.
    pub tumble_dps: [f64; 3],
    /// Commanded time from liftoff to touchdown (s).
    pub commanded_flight_s: f64,
    /// Measured time from liftoff to the first contact after it (s).
    pub flight_s: Option<f64>,
    /// Commanded travel of the centre of mass along the ground (m).
    pub commanded_distance_m: f64,
    /// Measured travel of the centre of mass along the ground, start to touchdown (m).
    pub distance_m: Option<f64>,
    /// How far the touchdown is from the commanded one along the ground (m).
    pub distance_error_m: Option<f64>,
    /// Commanded rise of the centre of mass above its liftoff height (m).
    pub commanded_apex_m: f64,
    /// Measured highest rise of the centre of mass above its liftoff height (m).
    pub apex_m: Option<f64>,
}

/// The state at liftoff: time (s), centre of mass (m), its velocity (m/s) and the
/// trunk's body rates (deg/s).
type Liftoff = (f64, Vector3<f64>, Vector3<f64>, Vector3<f64>);

/// Measures a hop frame by frame.
pub struct HopMeter {
    normal: Vector3<f64>,
    mass: f64,
    plan: TakeoffPlan,
    start: Option<Vector3<f64>>,
    lift: Option<Liftoff>,
    apex: f64,
    touch: Option<(f64, Vector3<f64>)>,
    was_stance: bool,
}

impl HopMeter {
    /// A meter for a scenario's hop (None without a `[hop]`): `plan` the push-off's (of
    /// the nominal robot), `mass` the simulated robot's (it turns momentum into
    /// velocity).
    pub fn new(scenario: &Scenario, plan: Option<&TakeoffPlan>, mass: f64) -> Option<Self> {
        Some(Self {
            normal: scenario.ground.as_ref()?.unit_normal(),
            mass,
            plan: plan?.clone(),
            start: None,
            lift: None,
            apex: f64::NEG_INFINITY,
            touch: None,
            was_stance: true,
        })
    }

    /// Adds the next frame.
    pub fn add(&mut self, frame: &Frame) {
        let com = Vector3::from(frame.com);
        self.start.get_or_insert(com);
        let Some(phase) = frame.ground.as_ref().map(|g| g.phase) else {
            return;
        };
        let touching = frame.ground.as_ref().is_some_and(|g| !g.links.is_empty());
        if self.was_stance && phase == Phase::Flight && self.lift.is_none() {
            let q = frame.quat_wxyz;
            let att =
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
            let w = att.inverse() * Vector3::from(frame.base_angvel);
            self.lift = Some((
                frame.t,
                com,
                Vector3::from(frame.linear_momentum) / self.mass,
                w.map(f64::to_degrees),
            ));
        }
        self.was_stance = phase == Phase::Stance;
        if let Some((_, c0, _, _)) = self.lift {
            if self.touch.is_none() {
                self.apex = self.apex.max((com - c0).dot(&self.normal));
                if touching {
                    self.touch = Some((frame.t, com));
                }
            }
        }
    }

    /// The hop so far.
    pub fn summary(&self) -> HopSummary {
        let p = &self.plan;
        let n = self.normal;
        let along = |d: Vector3<f64>| d - n * d.dot(&n);
        let lift = self.lift;
        let travel = self.touch.zip(self.start).map(|((_, c), s)| along(c - s));
        HopSummary {
            takeoff_s: lift.map(|l| l.0),
            takeoff_velocity_mps: lift.map_or([0.0; 3], |l| l.2.into()),
            commanded_velocity_mps: p.velocity.into(),
            tumble_dps: lift.map_or([0.0; 3], |l| l.3.into()),
            commanded_flight_s: p.flight_s,
            flight_s: self.touch.zip(lift).map(|((t, _), l)| t - l.0),
            commanded_distance_m: p.travel.norm(),
            distance_m: travel.map(|d| d.norm()),
            distance_error_m: travel.map(|d| (d - p.travel).norm()),
            commanded_apex_m: p.apex_m,
            apex_m: lift.map(|_| self.apex),
        }
    }
}
