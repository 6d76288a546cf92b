//! The one loop that runs an episode and hands its frames to the sinks.

use std::collections::BTreeMap;

use astrodog_sim::{Frame, Result, Scenario, Sim, SimError, NUM_JOINTS};
use serde::Serialize;

use crate::controller::Controller;
use crate::reward::{attitude_error, RewardConfig};
use crate::stepper::{Stepper, FEET};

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
    /// Feet below the trunk's plane (trunk frame) at the end, of four.
    pub feet_under_trunk_end: usize,
    /// Ready to land: within the tolerance at the end, and over the last
    /// [`LANDING_WINDOW_S`] joint speed rms at most [`LANDING_MAX_JOINT_SPEED_RMS`], no
    /// self-collision, all four feet below the trunk's plane (None without a success
    /// criterion).
    pub landing_ready: Option<bool>,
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
/// sinks, and measures it.
pub fn run_stepper(
    stepper: &mut Stepper,
    controller: &mut dyn Controller,
    sinks: &mut [&mut dyn FrameSink],
) -> Result<EpisodeSummary> {
    let sc = stepper.scenario().clone();
    let goal = *stepper.goal();
    let steps = sc.num_steps();
    let dt = 1.0 / sc.control_hz;
    let tol = sc.success.as_ref().map(|s| s.tolerance_deg);
    let mut frame = stepper.sim().frame();
    let l0 = nalgebra::Vector3::from(frame.angular_momentum);
    let mut scale_max = frame.angular_momentum_scale;
    let mut drift_max: f64 = 0.0;
    let mut max_err = [0.0f64; 3];
    let mut within_since: Option<f64> = None;
    let mut cross_ok = true;
    let mut cross_max: f64 = 0.0;
    let turned: [bool; 3] = std::array::from_fn(|k| {
        (sc.initial.attitude_deg[k] - sc.target.attitude_deg[k]).abs() > 1e-9
    });
    let mut total_reward = 0.0;
    let mut collision_steps = 0;
    let mut last_err = [0.0; 3];
    let mut work = 0.0;
    let window_start = sc.duration_s - LANDING_WINDOW_S;
    let (mut window_n, mut speed_sq, mut torque_sq, mut window_collisions) = (0usize, 0.0, 0.0, 0);
    for i in 0..=steps {
        let terms = if i > 0 {
            let r = stepper.control_step(controller)?;
            frame = stepper.sim().frame();
            total_reward += r.total;
            work += frame
                .tau
                .iter()
                .zip(&frame.qd)
                .map(|(t, v)| (t * v).abs())
                .sum::<f64>()
                * dt;
            r.to_map()
        } else {
            stepper.initial_terms().to_map()
        };
        let colliding = !frame.self_collisions.is_empty();
        if colliding {
            collision_steps += 1;
        }
        if frame.t >= window_start - 1e-9 {
            window_n += 1;
            speed_sq += frame.qd.iter().map(|v| v * v).sum::<f64>() / NUM_JOINTS as f64;
            torque_sq += frame.tau.iter().map(|v| v * v).sum::<f64>() / NUM_JOINTS as f64;
            window_collisions += usize::from(colliding);
        }
        let e = attitude_error(&frame, &goal).map(f64::to_degrees);
        last_err = [e.x, e.y, e.z];
        for k in 0..3 {
            if !turned[k] {
                cross_max = cross_max.max(last_err[k].abs());
            }
            max_err[k] = max_err[k].max(last_err[k].abs());
        }
        if let Some(c) = sc.success.as_ref().and_then(|s| s.cross_axis_deg) {
            for k in 0..3 {
                if !turned[k] && last_err[k].abs() > c {
                    cross_ok = false;
                }
            }
        }
        match tol {
            Some(t) if last_err.iter().all(|x| x.abs() <= t) => {
                within_since.get_or_insert(frame.t);
            }
            _ => within_since = None,
        }
        scale_max = scale_max.max(frame.angular_momentum_scale);
        drift_max = drift_max.max((nalgebra::Vector3::from(frame.angular_momentum) - l0).norm());
        let rec = StepRecord {
            frame: &frame,
            reward: &terms,
        };
        for s in sinks.iter_mut() {
            s.frame(stepper.sim(), &rec)?;
        }
    }
    let success = sc.success.as_ref().map(|s| {
        let by = s.within_s.unwrap_or(sc.duration_s);
        within_since.is_some_and(|t| t <= by + 1e-9) && cross_ok
    });
    let n = window_n.max(1) as f64;
    let joint_speed_rms = (speed_sq / n).sqrt();
    let feet_under = stepper.feet_under();
    let landing_ready = tol.map(|t| {
        last_err.iter().all(|x| x.abs() <= t)
            && joint_speed_rms <= LANDING_MAX_JOINT_SPEED_RMS
            && window_collisions == 0
            && feet_under == FEET.len()
    });
    Ok(EpisodeSummary {
        scenario: sc.name.clone(),
        controller: controller.describe(),
        steps,
        final_error_deg: last_err,
        max_error_deg: max_err,
        time_to_tolerance_s: within_since,
        max_cross_axis_error_deg: cross_max,
        success,
        total_reward,
        self_collision_steps: collision_steps,
        angular_momentum_drift: if scale_max > 0.0 {
            drift_max / scale_max
        } else {
            0.0
        },
        work_j: work,
        joint_speed_rms_end: joint_speed_rms,
        torque_rms_end: (torque_sq / n).sqrt(),
        self_collision_steps_end: window_collisions,
        feet_under_trunk_end: feet_under,
        landing_ready,
    })
}
