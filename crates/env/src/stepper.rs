//! The one stepping path: every control step of every command (training, `run`,
//! `eval`, `serve`, `record`, `bench`) passes here. It holds a decision for
//! `decimation` control steps, delays targets by the scenario's latency, builds what the
//! controller senses (with the scenario's noise and bias), steps the simulator and
//! computes the reward.

use std::collections::VecDeque;

use astrodog_sim::{
    attitude::Goal, Perturbation, Phase, Result, Robot, Scenario, Sim, TakeoffPlan, NUM_JOINTS,
};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::controller::Controller;
use crate::landing::Steering;
use crate::reward::{RewardConfig, RewardInput, RewardState, RewardTerms};
use crate::takeoff::Takeoff;
use crate::touchdown::{predicted_touchdown_s, CompliantLanding};

pub use astrodog_sim::hop::FEET;

/// The state as the controller's sensors report it at a decision.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensed {
    /// Time (s) since the episode's start.
    pub t: f64,
    /// Time (s) left to the scenario's end, the landing (never negative): a hop's
    /// flight time is known from its takeoff, so a controller may plan for it.
    pub time_left: f64,
    /// Joint angles (rad), canonical order.
    pub q: [f64; NUM_JOINTS],
    /// Joint speeds (rad/s).
    pub qd: [f64; NUM_JOINTS],
    /// Trunk attitude as measured.
    pub attitude: UnitQuaternion<f64>,
    /// Trunk angular velocity in its own frame (rad/s) as a gyro measures it.
    pub body_rate: Vector3<f64>,
    /// Whether any link touched the ground in the last control step (a contact sensor;
    /// always false in free flight).
    pub touching_ground: bool,
    /// The centre of mass's velocity (m/s, world) as leg odometry and the IMU estimate
    /// it, in a scenario with a ground (the simulator's own; None in free flight, where
    /// no controller needs it).
    pub com_velocity: Option<Vector3<f64>>,
    /// What the flight controller aims for before an aimed landing hold
    /// ([`HoldPose::Aim`], [`HoldPose::Drift`]); None: the scenario's goal.
    pub aim: Option<Aim>,
}

/// What a flight controller is shown before an aimed landing hold: the attitude it aims
/// for now, and the body rate (trunk axes) at which that aim turns under the trunk, so
/// that the controller sees its attitude and its rate relative to the aim.
#[derive(Clone, Debug, PartialEq)]
pub struct Aim {
    /// The attitude aimed for (and whether its heading is free).
    pub goal: Goal,
    /// The aim's own rate (rad/s, trunk axes): zero for a fixed aim; for a drifting aim
    /// the rate the trunk turns at with its legs still.
    pub rate: Vector3<f64>,
}

/// What the drive holds in the landing hold.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HoldPose {
    /// The last decision's targets.
    #[default]
    Last,
    /// The nominal pose (the middle of every joint's range: legs under the body).
    Nominal,
    /// The steered landing ([`Steering`]): the legs move into the landing pose (the
    /// splayed stance [`crate::touchdown::landing_pose`] on a ground, else the nominal
    /// pose) while
    /// they turn the trunk onto its landing attitude, then hold still for the last
    /// [`crate::landing::STILL_S`].
    Steer,
    /// The steered landing, aimed: as [`HoldPose::Steer`], and before the hold the
    /// flight controller aims not at the goal but at the attitude from which the hold's
    /// drift carries the trunk onto it ([`crate::landing::Steering::aim`]).
    Aim,
    /// The steered landing, aimed along the drift: as [`HoldPose::Steer`], and before
    /// the hold the flight controller is shown, as its aim, the attitude on the
    /// torque-free drift that ends on the goal at the landing
    /// ([`crate::landing::Steering::drift_aim`]), and its body rate less the drift's:
    /// a trunk riding the drift with still legs sees no error and no rate. The reward's
    /// attitude terms measure against the same drifting aim (of the true state) all
    /// flight long, ending on the goal at the landing, so that a policy trained with it
    /// is paid for riding the drift onto the goal, not for holding an attitude against
    /// the tumble.
    Drift,
}

impl HoldPose {
    /// The name files carry.
    pub fn name(&self) -> &'static str {
        match self {
            HoldPose::Last => "last",
            HoldPose::Nominal => "nominal",
            HoldPose::Steer => "steer",
            HoldPose::Aim => "aim",
            HoldPose::Drift => "drift",
        }
    }

    /// The pose of a name files carry (None for a name that is not one).
    pub fn from_name(name: &str) -> Option<Self> {
        [
            HoldPose::Last,
            HoldPose::Nominal,
            HoldPose::Steer,
            HoldPose::Aim,
            HoldPose::Drift,
        ]
        .into_iter()
        .find(|p| p.name() == name)
    }

    /// The targets the hold commands at its start for a robot (None: the last
    /// decision's stay in force, or the steering decides).
    pub fn targets(&self, robot: &Robot) -> Option<[f64; NUM_JOINTS]> {
        match self {
            HoldPose::Last | HoldPose::Steer | HoldPose::Aim | HoldPose::Drift => None,
            HoldPose::Nominal => Some(robot.nominal_pose()),
        }
    }

    /// Whether the steering law decides in the hold ([`HoldPose::Steer`],
    /// [`HoldPose::Aim`] and [`HoldPose::Drift`]).
    pub fn steers(&self) -> bool {
        matches!(self, HoldPose::Steer | HoldPose::Aim | HoldPose::Drift)
    }
}

/// The landing hold: in the episode's last `seconds` no new decision is made and the
/// drive holds `pose`. The default, 0 s, is no hold. It also carries the flight
/// controller's command filter (`filter_s`), which the policy file records beside it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Hold {
    /// How long before the scenario's end the hold starts (s).
    pub seconds: f64,
    /// What the drive holds.
    pub pose: HoldPose,
    /// An early handover (deg; 0: none): with a steered hold, the hold also starts at
    /// the first decision (after the first) from which the trunk would land within
    /// this angle of the goal were the legs to move into the landing pose now
    /// ([`Steering::hands_over`]), so that the steering law, not the policy, rides the
    /// rest of the flight.
    pub handover_deg: f64,
    /// The flight controller's command filter (s; 0: none): its targets reach the drive
    /// through a first-order low-pass filter of this time constant, updated every
    /// control step, as a smoothing stage in front of the motors. It acts on the
    /// flight controller's decisions alone (not on a hop's push-off, the landing law
    /// or the hold's targets; at the hold the drive takes the hold's targets at once).
    pub filter_s: f64,
}

/// The command filter of [`Hold::filter_s`]: a first-order low-pass filter between a
/// flight controller's targets and the drive, one update per control step. Every
/// stepping loop, astrodog's and another simulator's, filters by this.
#[derive(Clone, Debug)]
pub struct CommandFilter {
    /// The share of the gap to the command closed per control step (1: no filter).
    gain: f64,
    state: [f64; NUM_JOINTS],
}

impl CommandFilter {
    /// The longest time constant a training config or a policy file may give (s): a
    /// filter slower than this leaves the legs all but still for a whole maneuver.
    pub const MAX_S: f64 = 10.0;

    /// Whether `filter_s` is a time constant a config or a policy file may give:
    /// finite, in [0, [`Self::MAX_S`]].
    pub fn valid(filter_s: f64) -> bool {
        filter_s.is_finite() && (0.0..=Self::MAX_S).contains(&filter_s)
    }

    /// A filter of time constant `filter_s` (s; 0: none) at `control_hz`, starting
    /// from the targets `start`.
    pub fn new(filter_s: f64, control_hz: f64, start: [f64; NUM_JOINTS]) -> Self {
        let gain = if filter_s > 0.0 {
            1.0 - (-1.0 / (filter_s * control_hz)).exp()
        } else {
            1.0
        };
        Self { gain, state: start }
    }

    /// The targets the drive acts on this control step for the `commanded` ones:
    /// filtered when `on`, else the commanded targets themselves, from which the
    /// filter goes on.
    pub fn drive(&mut self, commanded: &[f64; NUM_JOINTS], on: bool) -> [f64; NUM_JOINTS] {
        if on && self.gain < 1.0 {
            for (f, c) in self.state.iter_mut().zip(commanded) {
                *f += self.gain * (c - *f);
            }
        } else {
            self.state = *commanded;
        }
        self.state
    }
}

impl Hold {
    /// Whether `deg` is an early handover angle ([`Hold::handover_deg`]) a training
    /// config or a policy file may give: finite, in [0, 180] deg.
    pub fn valid_handover_deg(deg: f64) -> bool {
        deg.is_finite() && (0.0..=180.0).contains(&deg)
    }

    /// The steering law of this hold, when it steers ([`HoldPose::steers`]) and starts
    /// at all (`hold_from`, the control step it starts at, is not `usize::MAX`): the
    /// nominal `robot`'s, for `scenario`. Every stepping loop, astrodog's and another
    /// simulator's, builds it by this.
    pub fn steering(
        &self,
        robot: &Robot,
        scenario: &Scenario,
        hold_from: usize,
    ) -> Option<Steering> {
        (self.pose.steers() && hold_from != usize::MAX)
            .then(|| Steering::for_scenario(robot, scenario))
    }
}

/// The control step from which a landing hold of `hold_s` seconds holds the targets in
/// an episode of `num_steps` steps at `control_hz` (`usize::MAX` without a hold).
pub fn hold_start(num_steps: usize, control_hz: f64, hold_s: f64) -> usize {
    let steps = (hold_s * control_hz).round();
    if steps >= 1.0 {
        num_steps.saturating_sub(steps as usize)
    } else {
        usize::MAX
    }
}

/// Whether control step `tick` starts with a new decision: every `decimation` steps,
/// none from `hold_from` on (the first step always decides). Every stepping loop,
/// astrodog's and another simulator's, decides by this.
pub fn decides_at(tick: usize, decimation: usize, hold_from: usize) -> bool {
    tick % decimation.max(1) == 0 && (tick == 0 || tick < hold_from)
}

/// Whether a steered landing hold ([`HoldPose::steers`]) decides at control step `tick`:
/// every `decimation` steps from `hold_from` on.
pub fn steers_at(tick: usize, decimation: usize, hold_from: usize) -> bool {
    tick >= hold_from && tick % decimation.max(1) == 0
}

/// What a flight controller deciding at control step `tick` aims for, before an aimed
/// hold ([`HoldPose::Aim`]: [`Steering::aim`]; [`HoldPose::Drift`]:
/// [`Steering::drift_aim`]) that starts at `hold_from` with `steering` as its law; None
/// (the goal) for any other hold, and from the hold's start on. Every stepping loop,
/// astrodog's and another simulator's, aims by this.
pub fn aim_at(
    hold: &Hold,
    steering: Option<&Steering>,
    s: &Sensed,
    tick: usize,
    hold_from: usize,
) -> Option<Aim> {
    match steering {
        Some(st) if tick < hold_from => match hold.pose {
            HoldPose::Aim => Some(Aim {
                goal: st.aim(s, hold.seconds),
                rate: Vector3::zeros(),
            }),
            HoldPose::Drift => Some(st.drift_aim(s)),
            _ => None,
        },
        _ => None,
    }
}

/// How many of the points (world frame) lie below the plane of the trunk at `trunk`
/// (position, attitude): below its origin along its own z axis.
pub(crate) fn below_trunk(
    (p0, r0): (Vector3<f64>, UnitQuaternion<f64>),
    points: impl Iterator<Item = Vector3<f64>>,
) -> usize {
    points.filter(|p| (r0.inverse() * (p - p0)).z < 0.0).count()
}

/// A standard normal draw (Box-Muller), so that noise needs no further dependency.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A scenario's episode under way: the simulator and everything that stands between it
/// and a controller.
pub struct Stepper {
    sim: Sim,
    scenario: Scenario,
    goal: Goal,
    reward: RewardState,
    decimation: usize,
    /// The control step from which no new decision is made (the landing hold).
    hold_from: usize,
    /// The targets the hold commands at its start (None: the last decision's).
    hold_targets: Option<[f64; NUM_JOINTS]>,
    /// The steered landing's law, when the hold steers.
    steering: Option<Steering>,
    tick: usize,
    latency: usize,
    /// Decided targets not yet in effect, oldest first.
    in_flight: VecDeque<[f64; NUM_JOINTS]>,
    /// The targets the drive acts on now.
    applied: [f64; NUM_JOINTS],
    /// The flight controller's command filter ([`Hold::filter_s`]).
    filter: CommandFilter,
    /// The latest decision (held until the next).
    decided: [f64; NUM_JOINTS],
    /// Summed squared change of the latest decision against the one before (rad^2).
    action_change: f64,
    noise: ChaCha8Rng,
    /// The gyro's noise: a stream of its own, so that the other readings' noise does
    /// not depend on whether the gyro is noisy.
    gyro_noise: ChaCha8Rng,
    bias: UnitQuaternion<f64>,
    sensed: Option<(usize, Sensed)>,
    feet: Vec<usize>,
    /// The link pairs the reward's `clearance` term watches, each with the distance (m)
    /// from which it counts (none where the term is off).
    clearance_pairs: Vec<([usize; 2], f64)>,
    /// When the flight ends (s): the predicted touchdown on a scenario's ground, else
    /// the scenario's end.
    landing_s: f64,
    /// What drives the joints from the first ground contact on.
    landing: Option<CompliantLanding>,
    /// A hop's push-off: drives the joints while the robot stands (its stance).
    takeoff: Option<Takeoff>,
    /// The hop's plan (of the nominal robot), kept after the push-off hands over.
    plan: Option<TakeoffPlan>,
    /// The flight controller's landing hold.
    hold: Hold,
    /// Whether the last control step ended in the stance.
    standing: bool,
    /// How far a leg reaches (m; computed for a hop only).
    reach: f64,
    /// Whether the hold started early ([`Hold::handover_deg`]).
    early: bool,
}

impl Stepper {
    /// Starts a scenario's episode with a simulator built for it
    /// ([`Scenario::build_sim`]); the controller decides every `decimation` control
    /// steps.
    pub fn new(sim: Sim, scenario: Scenario, reward: RewardConfig, decimation: usize) -> Self {
        let goal = scenario.goal();
        let mut rs = RewardState::new(reward, goal)
            .judging_within(scenario.success.as_ref().map(|s| s.tolerance_deg));
        rs.start_from(&sim.attitude());
        let p = &scenario.perturb;
        let bias = UnitQuaternion::from_scaled_axis(Vector3::from(
            p.attitude_bias_deg.map(f64::to_radians),
        ));
        let q0 = sim.joint_positions();
        // the controllers know the nominal robot alone, not the scenario's model errors
        let model = sim.model();
        let feet = FEET.iter().filter_map(|n| model.link_index(n)).collect();
        let clearance_pairs = rs
            .config()
            .clearance_pairs()
            .into_iter()
            .filter_map(|[a, b]| {
                let links = [model.link_index(a)?, model.link_index(b)?];
                Some((links, rs.config().clearance_margin_m([a, b])))
            })
            .collect();
        let plan = scenario.takeoff_plan(model).ok().flatten();
        let takeoff = plan
            .as_ref()
            .and_then(|p| Takeoff::for_scenario(&scenario, p, model));
        // a hop lands a flight time after its push, which lasts about v / a
        let landing_s = match &plan {
            Some(p) => p.velocity.norm() / p.accel_mps2 + p.flight_s,
            None => predicted_touchdown_s(&sim, &scenario).unwrap_or(scenario.duration_s),
        };
        Self {
            standing: sim.phase() == Some(Phase::Stance),
            reach: if takeoff.is_some() {
                astrodog_sim::hop::leg_reach(model)
            } else {
                0.0
            },
            takeoff,
            plan,
            hold: Hold::default(),
            landing_s,
            landing: scenario.ground.is_some().then(CompliantLanding::default),
            latency: p.latency_steps(scenario.control_hz),
            noise: ChaCha8Rng::seed_from_u64(p.seed),
            gyro_noise: {
                let mut r = ChaCha8Rng::seed_from_u64(p.seed);
                r.set_stream(1);
                r
            },
            bias,
            sim,
            goal,
            reward: rs,
            decimation: decimation.max(1),
            hold_from: usize::MAX,
            hold_targets: None,
            steering: None,
            tick: 0,
            in_flight: VecDeque::new(),
            applied: q0,
            filter: CommandFilter::new(0.0, scenario.control_hz, q0),
            decided: q0,
            action_change: 0.0,
            sensed: None,
            feet,
            clearance_pairs,
            scenario,
            early: false,
        }
    }

    /// A stepper for a controller: its decimation and its landing hold.
    pub fn for_controller(
        sim: Sim,
        scenario: Scenario,
        reward: RewardConfig,
        controller: &dyn Controller,
    ) -> Self {
        let mut s =
            Self::new(sim, scenario, reward, controller.decimation()).holding(controller.hold());
        if controller.drives_landing() {
            s.landing = None;
            s.takeoff = None;
        }
        s
    }

    /// The landing hold: in the last `hold.seconds` of the scenario no new decision is
    /// made and the drive holds `hold.pose` (0 s: no hold).
    pub fn holding(mut self, hold: Hold) -> Self {
        self.hold = hold;
        self.filter = CommandFilter::new(hold.filter_s, self.scenario.control_hz, self.applied);
        self.plan_hold();
        self
    }

    /// Times the landing hold by the landing (`landing_s`).
    fn plan_hold(&mut self) {
        let hold = self.hold;
        self.hold_from = hold_start(
            (self.landing_s * self.scenario.control_hz).round() as usize,
            self.scenario.control_hz,
            hold.seconds,
        );
        self.hold_targets = hold.pose.targets(self.sim.model());
        self.early = false;
        self.steering = hold.steering(self.sim.model(), &self.scenario, self.hold_from);
        if hold.pose == HoldPose::Drift {
            // the progress term counts from the first drifting aim
            self.reward.aim(self.drifting_aim());
            self.reward.start_from(&self.sim.attitude());
        }
    }

    /// The drifting aim of the true state ([`Steering::drift_aim`]'s attitude, without
    /// the sensors' noise and bias), that a [`HoldPose::Drift`] reward measures against; None
    /// without a steered hold, or once the flight is over.
    fn drifting_aim(&self) -> Option<Goal> {
        let st = self.steering.as_ref().filter(|_| self.flying())?;
        Some(st.drift_goal(&self.truth()))
    }

    /// The flight's state as exact sensors would report it (no noise, no bias, no aim),
    /// without the ground's readings ([`Stepper::sensed`] adds them): what the drifting
    /// aim of the reward reads at every control step.
    fn truth(&self) -> Sensed {
        Sensed {
            t: self.sim.time(),
            time_left: self.time_left(),
            q: self.sim.joint_positions(),
            qd: self.sim.joint_velocities(),
            attitude: self.sim.attitude(),
            body_rate: self.sim.body_rate(),
            touching_ground: false,
            com_velocity: None,
            aim: None,
        }
    }

    /// The simulator.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The scenario (with the perturbation in force).
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The hop's takeoff plan, of the nominal robot (None without a `[hop]`).
    pub fn takeoff_plan(&self) -> Option<&TakeoffPlan> {
        self.plan.as_ref()
    }

    /// The perturbation in force.
    pub fn perturbation(&self) -> &Perturbation {
        &self.scenario.perturb
    }

    /// The goal (target attitude, and whether its heading is free).
    pub fn goal(&self) -> &Goal {
        &self.goal
    }

    /// When the landing hold started (s from the episode's start; None before it
    /// starts, and without one).
    pub fn hold_start_s(&self) -> Option<f64> {
        (self.tick >= self.hold_from).then(|| self.hold_from as f64 / self.scenario.control_hz)
    }

    /// Whether the landing hold started early ([`Hold::handover_deg`]).
    pub fn handed_over_early(&self) -> bool {
        self.early
    }

    /// Control steps taken.
    pub fn steps(&self) -> usize {
        self.tick
    }

    /// Whether the next control step starts with a new decision.
    pub fn decision_due(&self) -> bool {
        decides_at(self.tick, self.decimation, self.hold_from)
    }

    /// The targets the drive acts on now (after the latency).
    pub fn applied_targets(&self) -> &[f64; NUM_JOINTS] {
        &self.applied
    }

    /// What the controller senses now: the true state with the scenario's noise and
    /// bias. Drawn once per control step (asking twice gives the same reading).
    pub fn sensed(&mut self) -> &Sensed {
        if self.sensed.as_ref().is_none_or(|(t, _)| *t != self.tick) {
            let mut s = Sensed {
                touching_ground: !self.sim.ground_links().is_empty(),
                com_velocity: self
                    .scenario
                    .ground
                    .is_some()
                    .then(|| self.sim.momentum().com_velocity),
                ..self.truth()
            };
            let p = &self.scenario.perturb;
            s.attitude *= self.bias;
            if p.attitude_noise_deg > 0.0 {
                let sd = p.attitude_noise_deg.to_radians();
                let n = Vector3::new(
                    normal(&mut self.noise),
                    normal(&mut self.noise),
                    normal(&mut self.noise),
                ) * sd;
                s.attitude *= UnitQuaternion::from_scaled_axis(n);
            }
            if p.joint_noise_rad > 0.0 {
                for v in &mut s.q {
                    *v += p.joint_noise_rad * normal(&mut self.noise);
                }
            }
            if p.joint_speed_noise_radps > 0.0 {
                for v in &mut s.qd {
                    *v += p.joint_speed_noise_radps * normal(&mut self.noise);
                }
            }
            if p.body_rate_noise_dps > 0.0 {
                let sd = p.body_rate_noise_dps.to_radians();
                for k in 0..3 {
                    s.body_rate[k] += sd * normal(&mut self.gyro_noise);
                }
            }
            s.aim = aim_at(
                &self.hold,
                self.steering.as_ref(),
                &s,
                self.tick,
                self.hold_from,
            );
            self.sensed = Some((self.tick, s));
        }
        &self.sensed.as_ref().expect("just set").1
    }

    /// Sets the decision that the next control steps hold.
    pub fn decide(&mut self, targets: [f64; NUM_JOINTS]) {
        self.action_change = targets
            .iter()
            .zip(&self.decided)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        self.decided = targets;
    }

    /// One control step with a controller: it decides when a decision is due, from
    /// what it senses.
    pub fn control_step(&mut self, controller: &mut dyn Controller) -> Result<RewardTerms> {
        let phase = self.sim.phase();
        let t = self.sim.time();
        let pushing = phase == Some(Phase::Stance)
            || (phase == Some(Phase::Flight)
                && self
                    .takeoff
                    .as_ref()
                    .is_some_and(|p| p.drives_at(t) || !self.clear_of_ground()));
        if !pushing && phase != Some(Phase::Stance) {
            // handed over for good: the push-off never drives again, low over the
            // ground before the landing least of all
            self.takeoff = None;
        }
        if phase != Some(Phase::Stance) && std::mem::take(&mut self.standing) {
            // liftoff: the flight now has a predicted end, which the hold is timed by
            self.landing_s = t + predicted_touchdown_s(&self.sim, &self.scenario)
                .unwrap_or(self.scenario.duration_s - t);
            self.plan_hold();
        }
        if pushing {
            // a hop's push-off decides every control step while the robot stands, and
            // tucks the legs in after the liftoff
            if let Some(mut push) = self.takeoff.take() {
                self.decide_by(&mut push);
                self.takeoff = Some(push);
                return self.advance();
            }
        }
        if !self.flying() {
            // on the ground the landing law decides, every control step
            if let Some(mut law) = self.landing.take() {
                self.decide_by(&mut law);
                self.landing = Some(law);
                return self.advance();
            }
        }
        if self.decision_due() {
            self.decide_by(controller);
        }
        self.advance()
    }

    /// A decision by a controller, from what it senses now.
    fn decide_by(&mut self, controller: &mut dyn Controller) {
        let s = self.sensed().clone();
        let t = controller.targets(&s);
        self.decide(t);
    }

    /// One control step with the decision held: the decided targets enter the latency
    /// line, the oldest in it drives the joints, the simulator steps, and the step's
    /// reward is returned.
    pub fn advance(&mut self) -> Result<RewardTerms> {
        let flying = self.flying();
        if self.tick == self.hold_from && flying {
            if let Some(t) = self.hold_targets {
                self.decide(t);
            }
        }
        if flying
            && self.steering.is_some()
            && steers_at(self.tick, self.decimation, self.hold_from)
        {
            let s = self.sensed().clone();
            let dt = self.decimation as f64 / self.scenario.control_hz;
            if let Some(st) = self.steering.as_mut() {
                let t = st.targets(&s, dt);
                self.decide(t);
            }
        }
        self.in_flight.push_back(self.decided);
        if self.in_flight.len() > self.latency {
            self.applied = self.in_flight.pop_front().expect("not empty");
        }
        let change = if self.decision_due() {
            std::mem::take(&mut self.action_change)
        } else {
            0.0
        };
        let drive = self.filter_command(flying);
        self.sim.step(&drive)?;
        self.tick += 1;
        self.hand_over_early();
        if self.hold.pose == HoldPose::Drift {
            let aim = self.drifting_aim();
            self.reward.aim(aim);
        }
        let to_end_s = self.scenario.duration_s - self.sim.time();
        let feet_under = if self.reward_needs_feet(to_end_s) {
            self.feet_under()
        } else {
            0
        };
        Ok(self.reward.compute(&RewardInput {
            attitude: &self.sim.attitude(),
            time_left: self.time_left(),
            to_end_s,
            any_contact: !self.sim.self_contacts().is_empty(),
            tau: &self.sim.pd_torques(),
            qd: &self.sim.joint_velocities(),
            feet_under,
            action_change: change,
            approach: self.approach(),
        }))
    }

    /// The watched link pairs' summed approach, `sum max(0, 1 - d / m)` with `m` each
    /// pair's margin ([`RewardConfig::clearance_margin_m`]; 0 where the reward's
    /// `clearance` term is off).
    fn approach(&self) -> f64 {
        self.clearance_pairs
            .iter()
            .map(|&([a, b], within)| 1.0 - self.sim.link_distance(a, b, within) / within)
            .sum()
    }

    /// The targets the drive acts on this control step: the applied targets through the
    /// command filter ([`Hold::filter_s`]) while the flight controller decides (in the
    /// flight, after a hop's push-off, before the hold), else the applied targets, which
    /// the filter then starts from.
    fn filter_command(&mut self, flying: bool) -> [f64; NUM_JOINTS] {
        let on = flying && self.takeoff.is_none() && self.tick < self.hold_from;
        self.filter.drive(&self.applied, on)
    }

    /// Starts the steered hold now, at a decision due before it, if the hold hands over
    /// early ([`Hold::handover_deg`]) and the steering law says the time has come
    /// ([`Steering::hands_over`]).
    fn hand_over_early(&mut self) {
        if self.hold.handover_deg <= 0.0 || !self.flying() || !self.decision_due() {
            return;
        }
        let s = self.sensed().clone();
        let deg = self.hold.handover_deg;
        if self
            .steering
            .as_mut()
            .is_some_and(|st| st.hands_over(&s, deg))
        {
            self.hold_from = self.tick;
            self.early = true;
        }
    }

    /// Time (s) left to the landing (never negative): to the predicted touchdown on a
    /// scenario's ground, else to the scenario's end.
    fn time_left(&self) -> f64 {
        (self.landing_s - self.sim.time()).max(0.0)
    }

    /// When the flight ends (s from the episode's start): the touchdown predicted at the
    /// start on a scenario's ground, else the scenario's end.
    pub fn landing_s(&self) -> f64 {
        self.landing_s
    }

    /// Whether no leg can reach the ground: every thigh joint further from it than a
    /// leg reaches ([`astrodog_sim::hop::leg_reach`]); true without a ground.
    fn clear_of_ground(&self) -> bool {
        let Some(g) = self.scenario.ground.as_ref() else {
            return true;
        };
        let robot = self.sim.model();
        (0..4).all(|i| {
            astrodog_sim::hop::thigh_index(robot, i)
                .is_none_or(|k| g.height_of(&self.sim.link_pose(k).0) > self.reach)
        })
    }

    /// Whether the robot has not touched the ground yet (always, without a ground).
    pub fn flying(&self) -> bool {
        self.sim.phase().is_none_or(|p| p == Phase::Flight)
    }

    /// Whether this step's reward counts the feet under the trunk: every step for the
    /// `stance` term, the scenario's last (`to_end_s` s to its end) for the landing
    /// verdict of `landing_bonus`.
    fn reward_needs_feet(&self, to_end_s: f64) -> bool {
        let c = self.reward.config();
        c.stance != 0.0 || (c.landing_bonus != 0.0 && crate::reward::at_scenario_end(to_end_s))
    }

    /// How many of the four feet are below the trunk's plane (in the trunk frame).
    pub fn feet_under(&self) -> usize {
        below_trunk(
            self.sim.link_pose(0),
            self.feet.iter().map(|&i| self.sim.link_pose(i).0),
        )
    }

    /// The reward terms of the initial state, which no step earned (the attitude terms
    /// alone; nothing is changed).
    pub fn initial_terms(&self) -> RewardTerms {
        self.reward.peek(&self.sim.attitude())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward::{CLEARANCE_PAIRS, CLEARANCE_REAR_PAIRS};
    use astrodog_sim::Robot;

    fn scenario(perturb: &str) -> Scenario {
        Scenario::from_toml(
            &format!(
                "name = \"s\"\nduration_s = 0.2\ncontrol_hz = 240.0\n\
                 [initial]\nattitude_deg = [0.0, 30.0, 0.0]\n[perturb]\n{perturb}\n"
            ),
            "test",
        )
        .unwrap()
    }

    fn stepper(perturb: &str, decimation: usize) -> Stepper {
        let sc = scenario(perturb);
        let sim = sc.build_sim(&Robot::a1(), None).unwrap();
        Stepper::new(sim, sc, RewardConfig::default(), decimation)
    }

    #[test]
    fn the_rear_pairs_are_clear_in_the_nominal_pose_and_priced_when_the_rear_legs_cross() {
        let approach = |joints: &str, rear: bool| {
            // no perturbation, the named joints' angles
            let sc = scenario(&format!("[initial.joints]\n{joints}"));
            let sim = sc.build_sim(&Robot::a1(), None).unwrap();
            let reward = RewardConfig {
                clearance: -1.0,
                clearance_foot_m: Some(0.05),
                clearance_rear_pairs: rear,
                ..RewardConfig::default()
            };
            let st = Stepper::new(sim, sc, reward, 1);
            (st.clearance_pairs.len(), st.approach())
        };
        let (n, a) = approach("", true);
        assert_eq!(n, CLEARANCE_PAIRS.len() + CLEARANCE_REAR_PAIRS.len());
        assert_eq!(a, 0.0, "the nominal pose is clear of every watched pair");
        // the rear legs swung in toward each other, to their hip limits
        let crossed = "RL_hip_joint = -0.8\nRR_hip_joint = 0.8";
        let (n, without) = approach(crossed, false);
        assert_eq!(n, CLEARANCE_PAIRS.len());
        let (_, with) = approach(crossed, true);
        assert!(
            with > without + 0.5,
            "the rear pairs price the crossing: {with} vs {without}"
        );
    }

    /// Counts its decisions; each decision's targets differ.
    struct Counter {
        base: [f64; NUM_JOINTS],
        calls: usize,
        times: Vec<f64>,
    }

    impl Controller for Counter {
        fn targets(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS] {
            self.calls += 1;
            self.times.push(sensed.t);
            self.base.map(|q| q + 0.01 * self.calls as f64)
        }
        fn describe(&self) -> String {
            "counter".into()
        }
    }

    fn counter() -> Counter {
        Counter {
            base: Robot::a1().nominal_pose(),
            calls: 0,
            times: vec![],
        }
    }

    #[test]
    fn latency_delays_every_decision_by_whole_control_steps() {
        let (mut plain, mut late) = (stepper("", 1), stepper("latency_s = 0.0125", 1));
        let q0 = *late.applied_targets();
        let (mut c1, mut c2) = (counter(), counter());
        let mut applied = (vec![], vec![]);
        for _ in 0..12 {
            plain.control_step(&mut c1).unwrap();
            late.control_step(&mut c2).unwrap();
            applied.0.push(*plain.applied_targets());
            applied.1.push(*late.applied_targets());
        }
        // three steps at 240 Hz: the initial joint angles hold until the first arrives
        for t in &applied.1[..3] {
            assert_eq!(*t, q0);
        }
        assert_eq!(&applied.1[3..], &applied.0[..9]);
    }

    #[test]
    fn the_command_filter_smooths_the_decisions_and_gives_way_to_the_hold() {
        // 0.2 s at 240 Hz: 48 steps; the hold (nominal pose) starts at step 24
        let hold = |filter_s| Hold {
            seconds: 0.1,
            pose: HoldPose::Nominal,
            handover_deg: 0.0,
            filter_s,
        };
        let (mut plain, mut smooth) = (
            stepper("", 1).holding(hold(0.0)),
            stepper("", 1).holding(hold(0.04)),
        );
        // the filter starts from the targets in force at the start
        let q0 = *smooth.applied_targets();
        let a = 1.0 - (-1.0_f64 / (0.04 * 240.0)).exp();
        let (mut c1, mut c2) = (counter(), counter());
        let mut filtered = q0;
        for step in 0..48 {
            plain.control_step(&mut c1).unwrap();
            smooth.control_step(&mut c2).unwrap();
            // the same decisions in force; the drive of the filtered one lags them
            assert_eq!(plain.applied_targets(), smooth.applied_targets());
            let drive = smooth.sim().frame().targets;
            if step < 24 {
                for (f, t) in filtered.iter_mut().zip(smooth.applied_targets()) {
                    *f += a * (t - *f);
                }
                for (d, f) in drive.iter().zip(&filtered) {
                    assert!((d - f).abs() < 1e-12, "step {step}: {d} against {f}");
                }
                assert_ne!(drive, plain.sim().frame().targets, "step {step}");
            } else {
                // the hold's targets act at once
                assert_eq!(drive, Robot::a1().nominal_pose(), "step {step}");
                assert_eq!(drive, plain.sim().frame().targets);
            }
        }
    }

    #[test]
    fn the_landing_hold_asks_for_no_decision_in_the_last_seconds() {
        // 0.2 s at 240 Hz: 48 steps; a hold of 0.1 s starts at step 24, so with
        // decisions every 5 steps the last is at step 20 and its targets hold to the end
        let mut s = stepper("", 5).holding(Hold {
            seconds: 0.1,
            pose: HoldPose::Last,
            handover_deg: 0.0,
            filter_s: 0.0,
        });
        let mut c = counter();
        let mut applied = vec![];
        for _ in 0..48 {
            s.control_step(&mut c).unwrap();
            applied.push(*s.applied_targets());
        }
        assert_eq!(c.calls, 5, "decisions at steps 0, 5, 10, 15, 20");
        assert!(applied[20..].iter().all(|t| *t == applied[20]));
        assert_ne!(applied[19], applied[20]);
        assert_eq!(
            (hold_start(48, 240.0, 0.1), hold_start(48, 240.0, 0.0)),
            (24, usize::MAX)
        );
        assert!(decides_at(0, 5, 0), "the first step always decides");
        assert!(!decides_at(25, 5, 24) && decides_at(20, 5, 24));
        // a controller asks for its hold
        struct Holding(Counter);
        impl Controller for Holding {
            fn targets(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS] {
                self.0.targets(sensed)
            }
            fn describe(&self) -> String {
                "holding".into()
            }
            fn hold(&self) -> Hold {
                Hold {
                    seconds: 0.1,
                    pose: HoldPose::Nominal,
                    handover_deg: 0.0,
                    filter_s: 0.0,
                }
            }
        }
        let sc = scenario("");
        let sim = sc.build_sim(&Robot::a1(), None).unwrap();
        let mut h = Holding(counter());
        let mut s = Stepper::for_controller(sim, sc, RewardConfig::default(), &h);
        for _ in 0..48 {
            s.control_step(&mut h).unwrap();
        }
        assert_eq!(h.0.calls, 24, "every step up to the hold");
        assert_eq!(
            *s.applied_targets(),
            Robot::a1().nominal_pose(),
            "then the nominal pose"
        );
    }

    #[test]
    fn an_aimed_hold_gives_the_flight_an_aim_until_the_hold_starts() {
        let sc = Scenario::from_toml(
            "name = \"s\"\nduration_s = 0.5\ncontrol_hz = 240.0\n\
             [initial]\nattitude_deg = [20.0, 0.0, 0.0]\nbody_rate_dps = [10.0, 0.0, 0.0]\n",
            "test",
        )
        .unwrap();
        let robot = Robot::a1();
        let hold = |pose| Hold {
            seconds: 0.25,
            pose,
            handover_deg: 0.0,
            filter_s: 0.0,
        };
        let mut aimed = Stepper::new(
            sc.build_sim(&robot, None).unwrap(),
            sc.clone(),
            RewardConfig::default(),
            4,
        )
        .holding(hold(HoldPose::Aim));
        let mut steered = Stepper::new(
            sc.build_sim(&robot, None).unwrap(),
            sc.clone(),
            RewardConfig::default(),
            4,
        )
        .holding(hold(HoldPose::Steer));
        let (mut before, mut after) = (0, 0);
        for k in 0..120 {
            assert_eq!(steered.sensed().aim, None, "a steered hold does not aim");
            let s = aimed.sensed().clone();
            if k < 60 {
                // rolling at +10 deg/s, the aim is behind the goal (level) in roll
                let aim = s.aim.expect("an aim before the hold").goal;
                let e = aim.target.inverse() * sc.goal().target;
                assert!(e.scaled_axis().x > 0.0, "{:?}", e.scaled_axis());
                before += 1;
            } else {
                assert_eq!(s.aim, None, "no aim in the hold");
                after += 1;
            }
            let q = s.q;
            aimed.decide(q);
            aimed.advance().unwrap();
            steered.decide(q);
            steered.advance().unwrap();
        }
        assert_eq!((before, after), (60, 60));
        assert!(HoldPose::Aim.steers() && HoldPose::from_name("aim") == Some(HoldPose::Aim));
    }

    #[test]
    fn a_drifting_hold_shows_the_flight_its_rate_less_the_drift_and_pays_for_riding_it() {
        // rolling at 10 deg/s with the legs held still, the drifting aim turns with the
        // trunk: the flight sees (almost) no rate, a still error to its aim, and the
        // reward's attitude terms stay where they began, while those toward the fixed
        // goal of a steered hold change as the trunk rolls past it
        let sc = Scenario::from_toml(
            "name = \"s\"\nduration_s = 2.0\ncontrol_hz = 240.0\n\
             [initial]\nattitude_deg = [-10.0, 0.0, 0.0]\nbody_rate_dps = [10.0, 0.0, 0.0]\n",
            "test",
        )
        .unwrap();
        let robot = Robot::a1();
        let stepper = |pose| {
            Stepper::new(
                sc.build_sim(&robot, None).unwrap(),
                sc.clone(),
                RewardConfig::default(),
                4,
            )
            .holding(Hold {
                seconds: 0.5,
                pose,
                handover_deg: 0.0,
                filter_s: 0.0,
            })
        };
        let (mut drifting, mut steered) = (stepper(HoldPose::Drift), stepper(HoldPose::Steer));
        let still = robot.nominal_pose();
        let (mut drift_terms, mut goal_terms) = (Vec::new(), Vec::new());
        for k in 0..360 {
            let s = drifting.sensed().clone();
            let aim = s.aim.clone().expect("an aim before the hold");
            let seen = (s.body_rate - aim.rate).norm().to_degrees();
            assert!(seen < 0.5, "step {k}: {seen:.3} deg/s relative to the aim");
            drifting.decide(still);
            steered.decide(still);
            drift_terms.push(drifting.advance().unwrap().attitude.iter().sum::<f64>());
            goal_terms.push(steered.advance().unwrap().attitude.iter().sum::<f64>());
        }
        let spread = |v: &[f64]| {
            v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
        };
        assert!(
            spread(&drift_terms) < 0.1 * spread(&goal_terms),
            "attitude terms vary by {:.4} riding the drift, {:.4} toward the goal",
            spread(&drift_terms),
            spread(&goal_terms)
        );
        assert_eq!(HoldPose::from_name("drift"), Some(HoldPose::Drift));
        assert!(HoldPose::Drift.steers());
    }

    #[test]
    fn the_controller_decides_every_decimation_steps_and_the_stepper_holds() {
        let mut s = stepper("", 4);
        let mut c = counter();
        let mut applied = vec![];
        for _ in 0..12 {
            s.control_step(&mut c).unwrap();
            applied.push(*s.applied_targets());
        }
        assert_eq!(c.calls, 3);
        let dt = 1.0 / 240.0;
        for (k, t) in c.times.iter().enumerate() {
            assert!(
                (t - 4.0 * k as f64 * dt).abs() < 1e-9,
                "decision {k} at {t}"
            );
        }
        assert!(applied[..4].iter().all(|a| *a == applied[0]));
        assert_ne!(applied[3], applied[4]);
    }

    #[test]
    fn nominal_sensing_is_the_truth_and_noise_has_its_size_and_seed() {
        let mut s = stepper("", 1);
        let truth = s.sim().attitude();
        assert_eq!(s.sensed().attitude, truth);
        let q = s.sensed().q;
        assert_eq!(q, s.sim().joint_positions());
        let noisy = "attitude_noise_deg = 2.0\njoint_noise_rad = 0.01\nseed = 7";
        let run = |p: &str| {
            let mut s = stepper(p, 1);
            let mut c = counter();
            let mut angles = vec![];
            let mut joint = vec![];
            for _ in 0..48 {
                let sensed = s.sensed().clone();
                angles.push(sensed.attitude.angle_to(&s.sim().attitude()).to_degrees());
                joint.push(sensed.q[0] - s.sim().joint_positions()[0]);
                // asking again in the same step reads the same
                assert_eq!(*s.sensed(), sensed);
                s.control_step(&mut c).unwrap();
            }
            (angles, joint)
        };
        let (a, j) = run(noisy);
        // the angle of a 3-D normal error of 2 deg per axis has rms 2 sqrt(3) deg
        let rms = (a.iter().map(|x| x * x).sum::<f64>() / a.len() as f64).sqrt();
        assert!((2.4..4.6).contains(&rms), "attitude noise rms {rms}");
        let jrms = (j.iter().map(|x| x * x).sum::<f64>() / j.len() as f64).sqrt();
        assert!((0.006..0.014).contains(&jrms), "joint noise rms {jrms}");
        assert_eq!(run(noisy), (a.clone(), j), "a seed repeats its noise");
        assert_ne!(run("attitude_noise_deg = 2.0\nseed = 8").0, a);
        // a bias alone is a constant rotation in body axes
        let mut b = stepper("attitude_bias_deg = [0.0, 2.0, 0.0]", 1);
        let seen = b.sensed().attitude;
        let err = b.sim().attitude().inverse() * seen;
        assert!((err.scaled_axis() - Vector3::new(0.0, 2f64.to_radians(), 0.0)).norm() < 1e-12);
    }

    #[test]
    fn the_gyro_reads_the_takeoff_tumble_in_body_axes_with_its_noise() {
        let sc = Scenario::from_toml(
            "name = \"s\"\nduration_s = 0.2\ncontrol_hz = 240.0\n\
             [initial]\nattitude_deg = [30.0, 50.0, -20.0]\nbody_rate_dps = [4.0, -6.0, 2.0]\n",
            "test",
        )
        .unwrap();
        let sim = sc.build_sim(&Robot::a1(), None).unwrap();
        let mut s = Stepper::new(sim, sc, RewardConfig::default(), 1);
        let want = Vector3::new(4.0f64, -6.0, 2.0).map(f64::to_radians);
        let got = s.sensed().body_rate;
        assert!((got - want).norm() < 1e-6, "{got} against {want}");
        // noise of its size, and the other readings' streams unchanged by it
        let run = |p: &str| {
            let mut s = stepper(p, 1);
            let mut c = counter();
            let mut err = vec![];
            let mut att = vec![];
            for _ in 0..96 {
                let sensed = s.sensed().clone();
                err.extend((sensed.body_rate - s.sim().body_rate()).iter().copied());
                att.push(sensed.attitude);
                s.control_step(&mut c).unwrap();
            }
            (err, att)
        };
        let (e, att) = run("attitude_noise_deg = 1.0\nbody_rate_noise_dps = 3.0\nseed = 4");
        let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64)
            .sqrt()
            .to_degrees();
        assert!((2.4..3.6).contains(&rms), "gyro noise rms {rms} deg/s");
        assert_eq!(run("attitude_noise_deg = 1.0\nseed = 4").1, att);
    }

    #[test]
    fn a_drive_perturbation_changes_the_motion_and_the_torque_clamp() {
        let run = |p: &str| {
            let mut s = stepper(p, 1);
            let mut c = counter();
            let mut tau_max: f64 = 0.0;
            for _ in 0..24 {
                s.control_step(&mut c).unwrap();
                tau_max = s
                    .sim()
                    .pd_torques()
                    .iter()
                    .fold(tau_max, |m, t| m.max(t.abs()));
            }
            (s.sim().joint_positions(), tau_max, s.sim().config().kp)
        };
        let (q, _, kp) = run("");
        let (q_soft, _, kp_soft) = run("kp_scale = 0.8\nkd_scale = 1.2");
        assert!((kp_soft - 0.8 * kp).abs() < 1e-12);
        assert_ne!(q, q_soft);
        let (_, tau, _) = run("torque_limit_scale = 0.01");
        let limit = 0.01 * Robot::a1().limits[0].effort;
        assert!(tau <= limit + 1e-9, "{tau} beyond the scaled limit {limit}");
    }

    #[test]
    fn an_early_handover_starts_the_steered_hold_where_the_trunk_would_land_on_the_goal() {
        // 1 s at 240 Hz, decisions every 8 steps, a drifting hold of the last 0.5 s that
        // hands over within 5 deg: from the goal itself, still, the legs in the pose,
        // the first decision after the start hands over; from 30 deg off, none does
        let run = |attitude: &str| {
            let sc = Scenario::from_toml(
                &format!(
                    "name = \"s\"\nduration_s = 1.0\ncontrol_hz = 240.0\n\
                     [initial]\nattitude_deg = {attitude}\n"
                ),
                "test",
            )
            .unwrap();
            let sim = sc.build_sim(&Robot::a1(), None).unwrap();
            let mut s = Stepper::new(sim, sc, RewardConfig::default(), 8).holding(Hold {
                seconds: 0.5,
                pose: HoldPose::Drift,
                handover_deg: 5.0,
                filter_s: 0.0,
            });
            let mut c = counter();
            c.base = Robot::a1().nominal_pose().map(|q| q - 0.01);
            for _ in 0..240 {
                s.control_step(&mut c).unwrap();
            }
            (c.times, s.handed_over_early(), s.hold_start_s())
        };
        let (times, early, from) = run("[0.0, 0.0, 0.0]");
        assert_eq!(times, vec![0.0], "handed over at step 8");
        assert!(early && (from.unwrap() - 8.0 / 240.0).abs() < 1e-12);
        let (times, early, from) = run("[0.0, 30.0, 0.0]");
        assert_eq!(
            times.len(),
            15,
            "decisions at steps 0, 8, .., 112: the hold from 120"
        );
        assert!(!early && (from.unwrap() - 0.5).abs() < 1e-12);
    }
}
