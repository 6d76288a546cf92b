//! The one loop that runs an episode and hands its frames to the sinks.

use std::collections::BTreeMap;

use astrodog_sim::{attitude, Frame, Result, Scenario, Sim};
use nalgebra::UnitQuaternion;
use serde::Serialize;

use crate::controller::Controller;
use crate::reward::{attitude_error, RewardConfig, RewardState};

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
}

/// An episode under way.
pub struct Episode {
    /// The simulator.
    pub sim: Sim,
    scenario: Scenario,
    target: UnitQuaternion<f64>,
}

impl Episode {
    /// Starts a scenario's episode with a simulator built for it.
    pub fn new(sim: Sim, scenario: Scenario) -> Self {
        let target = attitude::from_euler(scenario.target.attitude_deg.map(f64::to_radians));
        Self {
            sim,
            scenario,
            target,
        }
    }
}

/// Runs the whole episode: every frame, the first at t = 0, goes to every sink.
pub fn run_episode(
    episode: &mut Episode,
    controller: &mut dyn Controller,
    reward: RewardConfig,
    sinks: &mut [&mut dyn FrameSink],
) -> Result<EpisodeSummary> {
    let sc = &episode.scenario;
    let steps = sc.num_steps();
    let tol = sc.success.as_ref().map(|s| s.tolerance_deg);
    let mut rs = RewardState::new(reward, episode.target);
    let mut frame = episode.sim.frame();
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
    for i in 0..=steps {
        if i > 0 {
            let targets = controller.targets(&frame);
            episode.sim.step(&targets)?;
            frame = episode.sim.frame();
        }
        let terms = rs.terms(&frame);
        if i > 0 {
            total_reward += terms["total"];
        }
        if !frame.self_collisions.is_empty() {
            collision_steps += 1;
        }
        let e = attitude_error(&frame, &episode.target).map(f64::to_degrees);
        last_err = [e.x, e.y, e.z];
        for k in 0..3 {
            if !turned[k] {
                cross_max = cross_max.max(last_err[k].abs());
            }
        }
        for k in 0..3 {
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
            s.frame(&episode.sim, &rec)?;
        }
    }
    let success = sc.success.as_ref().map(|s| {
        let by = s.within_s.unwrap_or(sc.duration_s);
        within_since.is_some_and(|t| t <= by + 1e-9) && cross_ok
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
    })
}
