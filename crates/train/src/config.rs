//! Training configs (TOML): the task, the reward, PPO's hyperparameters and the run.
//! The one source of a training run's settings.

use std::path::{Path, PathBuf};

use astrodog_env::{RewardConfig, TaskConfig};
use astrodog_ppo::PpoConfig;
use astrodog_sim::Scenario;
use serde::{Deserialize, Serialize};

use crate::TrainError;

/// The `[run]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Control steps (simulated time at the scenario's control rate) to train for.
    pub total_steps: u64,
    /// Control steps per PPO update (the seed's batch, 48,000); a PPO batch holds
    /// `batch_steps / task.decimation` transitions.
    #[serde(default = "default_batch")]
    pub batch_steps: usize,
    /// Parallel environments; each runs `batch_steps / envs` control steps per
    /// update, starting fresh episodes at every update.
    pub envs: usize,
    /// Worker threads for rollouts (0: every core).
    #[serde(default)]
    pub threads: usize,
    /// Seed of everything random.
    #[serde(default)]
    pub seed: u64,
    /// Updates between checkpoints.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: usize,
    /// Every this many updates the policy file is also kept as
    /// `DIR/snapshots/policy.UUUUU.safetensors` (`UUUUU` the update; 0, the default:
    /// none), so that a run's checkpoints can be measured with `eval` afterwards;
    /// `DIR/policy.safetensors` holds only the latest.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub snapshot_every: usize,
    /// An episode counts as a success when every axis ends within this (deg).
    #[serde(default = "default_tolerance")]
    pub success_tolerance_deg: f64,
    /// Rewards are multiplied by this before PPO sees them (a positive scale leaves the
    /// optimal policy unchanged); default `1 - gamma`, so that returns, and the value
    /// targets, are of the order of one step's reward instead of 1/(1 - gamma) times it.
    #[serde(default)]
    pub reward_scale: Option<f64>,
    /// Start from this trained policy (path relative to the config) instead of fresh
    /// weights: its actor, action noise and observation statistics, with a fresh critic
    /// (fine-tuning; the policy must have this config's network, and its observation
    /// must be this config's or a prefix of it: the added inputs start unweighted).
    #[serde(default)]
    pub init_policy: Option<PathBuf>,
    /// With `init_policy`: the first this many updates train the fresh critic alone, so
    /// that the warm-started actor is not moved by advantages of a critic that knows
    /// nothing yet (0, the default: none).
    #[serde(default)]
    pub critic_warmup_updates: u64,
    /// With `init_policy`: the action noise's log standard deviation (every action
    /// dimension) starts at this instead of the policy's own, so that a fine-tune can
    /// explore less than the run it starts from (None, the default: the policy's).
    #[serde(default)]
    pub init_log_std: Option<f64>,
    /// Where a rollout's random draws (episode starts, perturbations, action noise) come
    /// from ([`Streams`]): a stream per environment, the default, or per worker thread.
    #[serde(default, skip_serializing_if = "Streams::is_environment")]
    pub streams: Streams,
}

/// Where a rollout's random draws come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Streams {
    /// A stream per environment and update (the default): a run is the same on any
    /// number of threads or Ray actors, and the environments go to the cores by work
    /// stealing, one at a time, each with its own inference.
    #[default]
    Environment,
    /// A stream per worker over a fixed contiguous group of environments (`run.envs`
    /// split over the threads, inference batched over the group): a run depends on the
    /// thread count. The scheme the shipped policies were trained with; their configs
    /// name it, so that their commands reproduce them.
    Worker,
}

impl Streams {
    fn is_environment(&self) -> bool {
        *self == Streams::Environment
    }
}

fn default_batch() -> usize {
    48_000
}
fn is_zero(n: &usize) -> bool {
    *n == 0
}
fn default_checkpoint_every() -> usize {
    5
}
fn default_tolerance() -> f64 {
    10.0
}

/// A whole training config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// What episodes start from.
    pub task: TaskConfig,
    /// Reward weights.
    #[serde(default)]
    pub reward: RewardConfig,
    /// PPO hyperparameters.
    #[serde(default)]
    pub ppo: PpoConfig,
    /// The run.
    pub run: RunConfig,
}

/// A config read from a file, checked, with its scenario loaded.
#[derive(Clone, Debug)]
pub struct LoadedConfig {
    /// The config.
    pub config: TrainConfig,
    /// Its text as written (stored in checkpoints and policies).
    pub text: String,
    /// The task's base scenario.
    pub scenario: Scenario,
    /// Where it was read from.
    pub path: PathBuf,
}

impl TrainConfig {
    /// Reads and validates a config; nothing else starts before this succeeds.
    pub fn load(path: &Path) -> Result<LoadedConfig, TrainError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| TrainError::Config(format!("cannot read {}: {e}", path.display())))?;
        let config: TrainConfig = toml::from_str(&text).map_err(|e| {
            TrainError::Config(format!(
                "{}: {}",
                path.display(),
                astrodog_sim::one_line(&e.to_string())
            ))
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        let scenario = config
            .validate(base)
            .map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))?;
        Ok(LoadedConfig {
            config,
            text,
            scenario,
            path: path.to_path_buf(),
        })
    }

    /// Checks every value.
    pub fn validate(&self, base: &Path) -> Result<Scenario, String> {
        let scenario = self.task.validate(base).map_err(|e| e.to_string())?;
        self.ppo.validate().map_err(|e| e.to_string())?;
        let r = &self.run;
        if !(1..=100_000).contains(&r.envs) {
            return Err(format!("run: envs = {} must be in [1, 100000]", r.envs));
        }
        let per_update = r.envs * self.task.decimation;
        if r.batch_steps == 0 || r.batch_steps % per_update != 0 {
            return Err(format!(
                "run: batch_steps ({}) must be a positive multiple of envs x task.decimation ({} x {})",
                r.batch_steps, r.envs, self.task.decimation
            ));
        }
        if r.total_steps == 0 || r.checkpoint_every == 0 {
            return Err("run: total_steps and checkpoint_every must be positive".into());
        }
        if !(r.success_tolerance_deg.is_finite() && r.success_tolerance_deg > 0.0) {
            return Err("run: success_tolerance_deg must be positive".into());
        }
        if let Some(x) = r.reward_scale {
            if !(x.is_finite() && x > 0.0) {
                return Err("run: reward_scale must be positive".into());
            }
        }
        if let Some(x) = r.init_log_std {
            if r.init_policy.is_none() {
                return Err("run: init_log_std needs init_policy".into());
            }
            if !(x.is_finite() && (-10.0..=3.0).contains(&x)) {
                return Err(format!("run: init_log_std = {x} must be in [-10, 3]"));
            }
        }
        if r.threads > 256 {
            return Err("run: threads must be at most 256".into());
        }
        self.reward.validate()?;
        Ok(scenario)
    }

    /// The scale applied to rewards for PPO.
    pub fn reward_scale(&self) -> f64 {
        self.run.reward_scale.unwrap_or(1.0 - self.ppo.gamma)
    }

    /// The config in force for update `update` (0 the first): the reward's weights
    /// [`at_training_step`](RewardConfig::at_training_step) the update's first control
    /// step, the rest as written. Every rollout of training goes through this.
    pub fn at_update(&self, update: u64) -> TrainConfig {
        TrainConfig {
            reward: self
                .reward
                .at_training_step(update.saturating_mul(self.run.batch_steps as u64)),
            ..self.clone()
        }
    }

    /// Policy decisions (PPO transitions) each environment makes per update:
    /// `batch_steps` counts control steps, `decimation` of them per decision.
    pub fn steps_per_env(&self) -> usize {
        self.run.batch_steps / (self.run.envs * self.task.decimation)
    }
}
