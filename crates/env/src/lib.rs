//! astrodog-env: one runner drives every episode.
//!
//! Scenario -> [`Sim`] -> [`Controller`] -> PD targets -> `Sim::step` -> [`Frame`] ->
//! sinks. The sinks (trajectory file, evaluator, later Rerun, WebSocket and the
//! trainer) only consume frames; none re-simulates.

mod controller;
mod mdp;
mod reward;
mod runner;
mod trajectory;

pub use controller::{Controller, ScriptController, ZeroPolicy};
pub use mdp::{
    action_to_targets, observation_layout, observation_len, observe, AttitudeEncoding,
    AttitudeRange, MdpEnv, Range, StepOutcome, TaskConfig,
};
pub use reward::{attitude_error, RewardConfig, RewardState, RewardTerms};
pub use runner::{run_episode, Episode, EpisodeSummary, FrameSink, StepRecord};
pub use trajectory::TrajectoryWriter;

pub use astrodog_sim::{Frame, Robot, Scenario, Sim};
