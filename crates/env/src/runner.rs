//! The one loop that runs an episode and hands its frames to the sinks.

use std::collections::BTreeMap;

use astrodog_sim::{Frame, Result, Scenario, Sim, SimError, TakeoffPlan, NUM_JOINTS};
use serde::Serialize;

use crate::controller::Controller;
use crate::reward::{attitude_error, RewardConfig};
use crate::stepper::{below_trunk, Stepper, FEET};
use crate::takeoff::{HopMeter, HopSummary};
use crate::touchdown::{TouchdownMeter, TouchdownSummary};

/// One control step as the sinks see it: the frame and its reward terms.
pub struct StepRecord<'a> {
    /// The state after the step (the first record is the initial state at t = 0).
    pub frame: &'a Frame,
    /// Reward terms of this frame.
    pub reward: &'a BTreeMap<String, f64>,
}

/// Anything that consumes frames: a file writer, a recorder, a socket, an evaluator.
pub trait FrameSink {
    /// Called once per frame, in order.
    fn frame(&mut self, sim: &Sim, rec: &StepRecord<'_>) -> Result<()>;
}

/// An episode's outcome.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EpisodeSummary {
    /// Scenario name.
    pub scenario: String,
    /// What drove the joints.
    pub controller: String,
    /// Control steps taken.
    pub steps: usize,
    /// Final per-axis attitude error against the target (deg), roll, pitch, yaw.
    pub final_error_deg: [f64; 3],
    /// Largest absolute per-axis error over the episode (deg).
    pub max_error_deg: [f64; 3],
    /// First time at which every axis is within the scenario's tolerance and stays
    /// so until the end (s), if any.
    pub time_to_tolerance_s: Option<f64>,
    /// Largest error on the axes the maneuver does not turn (start equals target there)
    /// over the whole episode (deg); 0 when every axis turns.
    pub max_cross_axis_error_deg: f64,
    /// Whether the scenario's success criterion holds (None without a criterion).
    pub success: Option<bool>,
    /// Sum of rewards.
    pub total_reward: f64,
    /// Steps with any self-collision.
    pub self_collision_steps: usize,
    /// Drift of angular momentum over the episode relative to its natural scale.
    pub angular_momentum_drift: f64,
    /// Mechanical work of the drive over the episode, `sum |tau qd| dt` (J).
    pub work_j: f64,
    /// Joint speed rms over the last [`LANDING_WINDOW_S`] (rad/s).
    pub joint_speed_rms_end: f64,
    /// Drive torque rms over the last [`LANDING_WINDOW_S`] (N m).
    pub torque_rms_end: f64,
    /// Control steps with a self-collision in the last [`LANDING_WINDOW_S`].
    pub self_collision_steps_end: usize,
    /// Which links struck: each pair in contact in any frame, with its frames, most
    /// frames first (a frame counts once for each pair in contact in it).
    pub self_collision_pairs: Vec<PairFrames>,
    /// Feet below the trunk's plane (trunk frame) at the end, of four.
    pub feet_under_trunk_end: usize,
    /// Ready to land: within the tolerance at the end, and over the last
    /// [`LANDING_WINDOW_S`] joint speed rms at most [`LANDING_MAX_JOINT_SPEED_RMS`], no
    /// self-collision, all four feet below the trunk's plane (None without a success
    /// criterion).
    pub landing_ready: Option<bool>,
    /// When the controller's landing hold started (s from the episode's start), for a
    /// run of astrodog's stepper with a hold: its seconds before the landing, or
    /// earlier where it handed over early ([`crate::Hold::handover_deg`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_start_s: Option<f64>,
    /// Whether that hold started early, handed over before its seconds before the
    /// landing.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub early_handover: bool,
    /// How the landing went, in a scenario with a ground whose robot touched it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub touchdown: Option<TouchdownSummary>,
    /// A hop's takeoff and flight against what was commanded (scenarios with a `[hop]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hop: Option<HopSummary>,
}

/// Two links in contact and in how many frames ([`EpisodeSummary::self_collision_pairs`]).
#[derive(Clone, Debug, Serialize, PartialEq, Eq)]
pub struct PairFrames {
    /// The links' names, in the robot's link order.
    pub links: [String; 2],
    /// Frames in which they touch.
    pub frames: usize,
}

/// Pair counts as [`PairFrames`], most frames first (ties by name).
pub fn pair_frames(counts: &BTreeMap<[String; 2], usize>) -> Vec<PairFrames> {
    let mut out: Vec<PairFrames> = counts
        .iter()
        .map(|(links, &frames)| PairFrames {
            links: links.clone(),
            frames,
        })
        .collect();
    out.sort_by_key(|p| std::cmp::Reverse(p.frames));
    out
}

/// Over how long the end of an episode is judged for landing (s).
pub const LANDING_WINDOW_S: f64 = 1.0;

/// Largest joint speed rms (rad/s) over the landing window of a landing-ready end.
pub const LANDING_MAX_JOINT_SPEED_RMS: f64 = 0.5;

/// An episode ready to run: a scenario's simulator ([`Scenario::build_sim`]) and the
/// scenario.
pub struct Episode {
    sim: Option<Sim>,
    scenario: Scenario,
}

impl Episode {
    /// Starts a scenario's episode with a simulator built for it.
    pub fn new(sim: Sim, scenario: Scenario) -> Self {
        Self {
            sim: Some(sim),
            scenario,
        }
    }
}

/// Runs the whole episode through the one stepping path ([`Stepper`]): every frame,
/// the first at t = 0, goes to every sink. An episode runs once.
pub fn run_episode(
    episode: &mut Episode,
    controller: &mut dyn Controller,
    reward: RewardConfig,
    sinks: &mut [&mut dyn FrameSink],
) -> Result<EpisodeSummary> {
    let sim = episode
        .sim
        .take()
        .ok_or_else(|| SimError::Config("this episode has already run".into()))?;
    let mut stepper = Stepper::for_controller(sim, episode.scenario.clone(), reward, controller);
    run_stepper(&mut stepper, controller, sinks)
}

/// Runs a stepper's episode to its end with a controller, handing every frame to the
/// sinks, and measures it ([`EpisodeMeter`]).
pub fn run_stepper(
    stepper: &mut Stepper,
    controller: &mut dyn Controller,
    sinks: &mut [&mut dyn FrameSink],
) -> Result<EpisodeSummary> {
    let sc = stepper.scenario().clone();
    let sim = stepper.sim();
    let mut meter = EpisodeMeter::new(
        &sc,
        sim.model(),
        stepper.takeoff_plan(),
        sim.robot().total_mass(),
    );
    let mut frame = stepper.sim().frame();
    for i in 0..=sc.num_steps() {
        let terms = if i > 0 {
            let r = stepper.control_step(controller)?;
            frame = stepper.sim().frame();
            r.to_map()
        } else {
            stepper.initial_terms().to_map()
        };
        meter.add(&frame, terms.get("total").copied().unwrap_or(0.0));
        let rec = StepRecord {
            frame: &frame,
            reward: &terms,
        };
        for s in sinks.iter_mut() {
            s.frame(stepper.sim(), &rec)?;
        }
    }
    Ok(EpisodeSummary {
        hold_start_s: stepper.hold_start_s(),
        early_handover: stepper.handed_over_early(),
        ..meter.summary(&controller.describe())
    })
}

/// What an episode's summary reports, measured frame by frame: the one measurement of
/// an episode, whether the frames come from astrodog's stepper or from a trajectory
/// file (another simulator's).
pub struct EpisodeMeter {
    scenario: Scenario,
    goal: astrodog_sim::attitude::Goal,
    /// The feet's link indices.
    feet: Vec<usize>,
    turned: [bool; 3],
    frames: usize,
    l0: nalgebra::Vector3<f64>,
    scale_max: f64,
    drift_max: f64,
    max_err: [f64; 3],
    last_err: [f64; 3],
    within_since: Option<f64>,
    cross_ok: bool,
    cross_max: f64,
    total_reward: f64,
    collision_steps: usize,
    /// Frames in contact per link pair (link indices, smaller first).
    pair_steps: BTreeMap<[usize; 2], usize>,
    /// The links' names (the nominal model's, which the simulated robot shares).
    link_names: Vec<String>,
    work: f64,
    window: (usize, f64, f64, usize),
    feet_under: usize,
    touchdown: Option<TouchdownMeter>,
    hop: Option<HopMeter>,
}

impl EpisodeMeter {
    /// A meter for a scenario's episode from frames alone (a trajectory file, another
    /// simulator's): `robot` is the nominal model; the hop's plan is computed from it
    /// and the simulated mass from the scenario's model errors.
    pub fn for_frames(scenario: &Scenario, robot: &astrodog_sim::Robot) -> Self {
        let plan = scenario.takeoff_plan(robot).ok().flatten();
        let mass = scenario.perturb.simulated_mass(robot);
        Self::new(scenario, robot, plan.as_ref(), mass)
    }

    /// A meter for a scenario's episode of a robot (`robot` the nominal model, the
    /// links' names): `plan` a hop's takeoff plan, `mass` the simulated robot's (kg).
    pub fn new(
        scenario: &Scenario,
        robot: &astrodog_sim::Robot,
        plan: Option<&TakeoffPlan>,
        mass: f64,
    ) -> Self {
        let sc = scenario;
        Self {
            goal: sc.goal(),
            feet: FEET.iter().filter_map(|f| robot.link_index(f)).collect(),
            turned: std::array::from_fn(|k| {
                (sc.initial.attitude_deg[k] - sc.target.attitude_deg[k]).abs() > 1e-9
            }),
            scenario: sc.clone(),
            frames: 0,
            l0: nalgebra::Vector3::zeros(),
            scale_max: 0.0,
            drift_max: 0.0,
            max_err: [0.0; 3],
            last_err: [0.0; 3],
            within_since: None,
            cross_ok: true,
            cross_max: 0.0,
            total_reward: 0.0,
            collision_steps: 0,
            pair_steps: BTreeMap::new(),
            link_names: robot.link_names(),
            work: 0.0,
            window: (0, 0.0, 0.0, 0),
            feet_under: 0,
            touchdown: TouchdownMeter::new(sc, robot),
            hop: HopMeter::new(sc, plan, mass),
        }
    }

    /// Adds the next frame (the first is the start, at t = 0) and its reward.
    pub fn add(&mut self, frame: &Frame, reward: f64) {
        let sc = &self.scenario;
        if self.frames == 0 {
            self.l0 = nalgebra::Vector3::from(frame.angular_momentum);
        } else {
            self.total_reward += reward;
            let dt = 1.0 / sc.control_hz;
            self.work += frame
                .tau
                .iter()
                .zip(&frame.qd)
                .map(|(t, v)| (t * v).abs())
                .sum::<f64>()
                * dt;
        }
        self.frames += 1;
        let colliding = !frame.self_collisions.is_empty();
        self.collision_steps += usize::from(colliding);
        for c in &frame.self_collisions {
            *self.pair_steps.entry(c.links).or_insert(0) += 1;
        }
        if frame.t >= sc.duration_s - LANDING_WINDOW_S - 1e-9 {
            let w = &mut self.window;
            w.0 += 1;
            w.1 += frame.qd.iter().map(|v| v * v).sum::<f64>() / NUM_JOINTS as f64;
            w.2 += frame.tau.iter().map(|v| v * v).sum::<f64>() / NUM_JOINTS as f64;
            w.3 += usize::from(colliding);
        }
        let e = attitude_error(frame, &self.goal).map(f64::to_degrees);
        self.last_err = [e.x, e.y, e.z];
        let cross_limit = sc.success.as_ref().and_then(|s| s.cross_axis_deg);
        for k in 0..3 {
            let err = self.last_err[k].abs();
            if !self.turned[k] {
                self.cross_max = self.cross_max.max(err);
                if cross_limit.is_some_and(|c| err > c) {
                    self.cross_ok = false;
                }
            }
            self.max_err[k] = self.max_err[k].max(err);
        }
        match sc.success.as_ref().map(|s| s.tolerance_deg) {
            Some(t) if self.last_err.iter().all(|x| x.abs() <= t) => {
                self.within_since.get_or_insert(frame.t);
            }
            _ => self.within_since = None,
        }
        self.scale_max = self.scale_max.max(frame.angular_momentum_scale);
        self.drift_max = self
            .drift_max
            .max((nalgebra::Vector3::from(frame.angular_momentum) - self.l0).norm());
        self.feet_under = feet_under(frame, &self.feet);
        if let Some(t) = self.touchdown.as_mut() {
            t.add(frame);
        }
        if let Some(h) = self.hop.as_mut() {
            h.add(frame);
        }
    }

    /// A link's name (its index where a frame names a link the robot lacks).
    fn link_name(&self, link: usize) -> String {
        self.link_names
            .get(link)
            .cloned()
            .unwrap_or_else(|| format!("link {link}"))
    }

    /// The summary of the frames added, for the controller described.
    pub fn summary(&self, controller: &str) -> EpisodeSummary {
        let sc = &self.scenario;
        let tol = sc.success.as_ref().map(|s| s.tolerance_deg);
        let success = sc.success.as_ref().map(|s| {
            let by = s.within_s.unwrap_or(sc.duration_s);
            self.within_since.is_some_and(|t| t <= by + 1e-9) && self.cross_ok
        });
        let (window_n, speed_sq, torque_sq, window_collisions) = self.window;
        let n = window_n.max(1) as f64;
        let joint_speed_rms = (speed_sq / n).sqrt();
        let landing_ready = tol.map(|t| {
            self.last_err.iter().all(|x| x.abs() <= t)
                && joint_speed_rms <= LANDING_MAX_JOINT_SPEED_RMS
                && window_collisions == 0
                && self.feet_under == FEET.len()
        });
        EpisodeSummary {
            scenario: sc.name.clone(),
            controller: controller.to_string(),
            steps: self.frames.saturating_sub(1),
            final_error_deg: self.last_err,
            max_error_deg: self.max_err,
            time_to_tolerance_s: self.within_since,
            max_cross_axis_error_deg: self.cross_max,
            success,
            total_reward: self.total_reward,
            self_collision_steps: self.collision_steps,
            angular_momentum_drift: if self.scale_max > 0.0 {
                self.drift_max / self.scale_max
            } else {
                0.0
            },
            work_j: self.work,
            joint_speed_rms_end: joint_speed_rms,
            torque_rms_end: (torque_sq / n).sqrt(),
            self_collision_steps_end: window_collisions,
            self_collision_pairs: pair_frames(
                &self
                    .pair_steps
                    .iter()
                    .map(|(&[a, b], &n)| ([self.link_name(a), self.link_name(b)], n))
                    .collect(),
            ),
            feet_under_trunk_end: self.feet_under,
            landing_ready,
            hold_start_s: None,
            early_handover: false,
            touchdown: self.touchdown.as_ref().and_then(TouchdownMeter::summary),
            hop: self.hop.as_ref().map(HopMeter::summary),
        }
    }
}

/// How many of the feet (link indices) lie below the trunk's plane (trunk frame) in a
/// frame's link poses.
fn feet_under(frame: &Frame, feet: &[usize]) -> usize {
    let pose = |p: &[f64; 7]| {
        (
            nalgebra::Vector3::new(p[0], p[1], p[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                p[3], p[4], p[5], p[6],
            )),
        )
    };
    let Some(trunk) = frame.link_poses.first() else {
        return 0;
    };
    below_trunk(
        pose(trunk),
        feet.iter()
            .filter_map(|&i| frame.link_poses.get(i))
            .map(|p| pose(p).0),
    )
}
