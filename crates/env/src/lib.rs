//! astrodog-env: one runner drives every episode.
//!
//! Scenario -> [`Sim`] -> [`Controller`] -> PD targets -> `Sim::step` -> [`Frame`] ->
//! sinks. The sinks (trajectory file, evaluator, later Rerun, WebSocket and the
//! trainer) only consume frames; none re-simulates.

mod controller;
pub mod landing;
mod mdp;
mod reward;
mod runner;
mod stepper;
pub mod takeoff;
pub mod touchdown;
mod trajectory;

pub use controller::{Controller, ScriptController, ZeroPolicy};
pub use mdp::{
    action_to_targets, observe, uniform_rotation, AttitudeEncoding, AttitudeRange, MdpEnv,
    ObservationSpec, PerturbRanges, Range, StepOutcome, TaskConfig,
};
pub use reward::{
    attitude_error, RewardConfig, RewardInput, RewardState, RewardTerms, CLEARANCE_PAIRS,
    CLEARANCE_REAR_PAIRS,
};
pub use runner::{
    pair_frames, run_episode, run_stepper, Episode, EpisodeMeter, EpisodeSummary, FrameSink,
    PairFrames, StepRecord, LANDING_MAX_JOINT_SPEED_RMS, LANDING_WINDOW_S,
};
pub use stepper::{
    aim_at, decides_at, hold_start, steers_at, Aim, CommandFilter, Hold, HoldPose, Sensed, Stepper,
    FEET,
};
pub use takeoff::{HopMeter, HopSummary, Takeoff};
pub use touchdown::{CompliantLanding, TouchdownMeter, TouchdownSummary};
pub use trajectory::{TrajectoryFile, TrajectoryWriter};

pub use astrodog_sim::{Frame, Robot, Scenario, Sim};
