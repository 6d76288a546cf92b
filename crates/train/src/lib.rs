//! astrodog-train: the learning loop around astrodog-ppo.
//!
//! - [`TrainConfig`]: the TOML training config, refused whole if any value is bad.
//! - [`rollout`]: rollouts on every core, bit-identical for a seed and thread count.
//! - [`train`]: the loop with metrics, atomic checkpoints, exact resume and policy export,
//!   over a [`Trainer`] (one update at a time, for drivers whose rollouts run elsewhere).
//! - [`PolicyController`]: a policy file as a controller for the runner.

mod config;
pub mod plot;
mod policy;
pub mod rollout;
mod trainer;

pub use config::{LoadedConfig, RunConfig, Streams, TrainConfig};
pub use policy::{build_controller, ControllerSpec, PolicyController};
pub use trainer::{
    checkpoint_path, metrics_path, policy_metadata, policy_path, read_metrics, snapshot_path,
    train, TrainOptions, TrainSummary, Trainer, UpdateRecord, POLICY_FORMAT,
};

/// Everything that can go wrong in training or loading a policy; one line each.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The training config is unreadable or invalid.
    #[error("invalid training config: {0}")]
    Config(String),
    /// A checkpoint is missing, damaged or from another config.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The output folder holds a run and neither resuming nor replacing it was asked for.
    #[error("{0}")]
    RunExists(String),
    /// A policy file is missing, damaged or does not fit.
    #[error("{0}")]
    Policy(String),
    /// The simulator refused something.
    #[error("simulation: {0}")]
    Sim(String),
    /// PPO failed.
    #[error("ppo: {0}")]
    Ppo(String),
    /// A file could not be written.
    #[error("i/o: {0}")]
    Io(String),
}
