//! Proximal Policy Optimisation with a Gaussian actor-critic, top to bottom:
//!
//! 1. [`PpoConfig`]: every setting and every known PPO detail, each switchable;
//! 2. [`Rollout`]: the storage of `steps x envs` transitions a policy collected;
//! 3. [`ObsNormalizer`]: running mean and variance of the observations;
//! 4. [`gae`]: the generalised advantage estimate, with episode ends and time-limit bootstrap;
//! 5. [`ActorCritic`]: actor MLP -> action mean, a state-independent log-std, critic MLP;
//! 6. [`Ppo::act`]: batched sampling for all environments at once;
//! 7. [`Ppo::update`]: epochs of shuffled minibatches; per minibatch the clipped surrogate,
//!    the (optionally clipped) value loss and the entropy bonus, differentiated by candle;
//!    global-norm gradient clipping; [`Adam`]; the learning-rate schedule.
//!
//! Actions: the policy's raw Gaussian sample is what the rollout stores and what the loss is
//! evaluated on (its log-probability is exact); only the copy sent to the environment is
//! clipped to [-1, 1] ([`Ppo::env_actions`], switched by [`PpoConfig::clip_actions`]). The
//! environment's side does that clipping, so the policy never learns from a clipped action.

use std::borrow::Cow;
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::mlp::{MlpOp, MlpShape};
use crate::PpoError;

// ------------------------------------------------------------------------------------------
// 1. Config
// ------------------------------------------------------------------------------------------

/// The `[ppo]` section of a training config. Defaults are the seed's values (see DESIGN.md);
/// unknown fields are refused. Check a config with [`PpoConfig::validate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Adam's step size at the start of training.
    pub learning_rate: f64,
    /// How the step size changes over training.
    pub lr_schedule: LrSchedule,
    /// Discount per control step.
    pub gamma: f64,
    /// GAE's lambda: 0 is the one-step TD error, 1 the Monte-Carlo return.
    pub gae_lambda: f64,
    /// The surrogate's clip: the probability ratio is kept within 1 +- clip_range.
    pub clip_range: f64,
    /// Passes over each rollout.
    pub epochs: usize,
    /// Transitions per gradient step (the last minibatch of an epoch may be smaller).
    pub minibatch_size: usize,
    /// Global L2 norm the gradient is clipped to before each Adam step.
    pub max_grad_norm: f64,
    /// Weight of the entropy bonus.
    pub entropy_coef: f64,
    /// Weight of the value loss.
    pub value_coef: f64,
    /// Clip of the value prediction around the rollout's value, in value units; `false` in
    /// TOML (None) turns value clipping off.
    #[serde(with = "off_or_number")]
    pub value_clip: Option<f64>,
    /// Normalise observations by a running mean and variance (updated from each rollout,
    /// frozen during an update, saved with the policy).
    pub normalize_observations: bool,
    /// Normalise advantages to zero mean and unit variance within each minibatch.
    pub normalize_advantages: bool,
    /// Clip the action sent to the environment to [-1, 1] (the raw sample is stored).
    pub clip_actions: bool,
    /// Initial log standard deviation of every action dimension.
    pub log_std_init: f64,
    /// Widths of the actor's tanh hidden layers.
    pub actor_hidden: Vec<usize>,
    /// Widths of the critic's tanh hidden layers.
    pub critic_hidden: Vec<usize>,
}

/// Learning-rate schedule over training `progress` in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// `learning_rate` throughout.
    #[default]
    Constant,
    /// From `learning_rate` at progress 0 linearly down to 0 at progress 1.
    Linear,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            learning_rate: 3e-4,
            lr_schedule: LrSchedule::Constant,
            gamma: 0.999,
            gae_lambda: 0.95,
            clip_range: 0.2,
            epochs: 5,
            minibatch_size: 12_000,
            max_grad_norm: 1.0,
            entropy_coef: 0.02,
            value_coef: 0.5,
            value_clip: Some(0.2),
            normalize_observations: true,
            normalize_advantages: true,
            clip_actions: true,
            log_std_init: -0.5,
            actor_hidden: vec![128, 128, 128],
            critic_hidden: vec![128, 128],
        }
    }
}

impl PpoConfig {
    /// Refuses NaN, infinities and values outside each setting's meaningful range.
    pub fn validate(&self) -> Result<(), PpoError> {
        let bad = |name: &str, v: f64, want: &str| {
            Err(PpoError::InvalidConfig(format!(
                "{name} = {v}: must be {want}"
            )))
        };
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(name, v, "a finite number > 0")
            }
        };
        let non_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                bad(name, v, "a finite number >= 0")
            }
        };
        positive("learning_rate", self.learning_rate)?;
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad("gamma", self.gamma, "in (0, 1]");
        }
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad("gae_lambda", self.gae_lambda, "in [0, 1]");
        }
        if !(self.clip_range > 0.0 && self.clip_range < 1.0) {
            return bad("clip_range", self.clip_range, "in (0, 1)");
        }
        if self.epochs == 0 {
            return Err(PpoError::InvalidConfig("epochs = 0: must be >= 1".into()));
        }
        if self.minibatch_size == 0 {
            return Err(PpoError::InvalidConfig(
                "minibatch_size = 0: must be >= 1".into(),
            ));
        }
        positive("max_grad_norm", self.max_grad_norm)?;
        non_negative("entropy_coef", self.entropy_coef)?;
        non_negative("value_coef", self.value_coef)?;
        if let Some(c) = self.value_clip {
            positive("value_clip", c)?;
        }
        if !(self.log_std_init.is_finite() && (-10.0..=3.0).contains(&self.log_std_init)) {
            return bad("log_std_init", self.log_std_init, "in [-10, 3]");
        }
        for (name, layers) in [
            ("actor_hidden", &self.actor_hidden),
            ("critic_hidden", &self.critic_hidden),
        ] {
            if layers.is_empty() || layers.iter().any(|&w| w == 0 || w > 65_536) {
                return Err(PpoError::InvalidConfig(format!(
                    "{name} = {layers:?}: must be one or more widths in 1..=65536"
                )));
            }
        }
        Ok(())
    }

    /// The step size at training `progress` in [0, 1].
    pub fn learning_rate_at(&self, progress: f64) -> f64 {
        match self.lr_schedule {
            LrSchedule::Constant => self.learning_rate,
            LrSchedule::Linear => self.learning_rate * (1.0 - progress.clamp(0.0, 1.0)),
        }
    }
}

/// `value_clip` in TOML: a number, or `false` for no clipping.
mod off_or_number {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum OffOr {
        Off(bool),
        Number(f64),
    }

    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(x) => OffOr::Number(*x),
            None => OffOr::Off(false),
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        match OffOr::deserialize(d) {
            Ok(OffOr::Number(x)) => Ok(Some(x)),
            Ok(OffOr::Off(false)) => Ok(None),
            _ => Err(serde::de::Error::custom(
                "expected a number or false (no value clipping)",
            )),
        }
    }
}

// ------------------------------------------------------------------------------------------
// 2. Rollout storage
// ------------------------------------------------------------------------------------------

/// `steps x envs` transitions, time-major: transition (t, e) is at index `t * envs + e`, and
/// per-transition vectors (obs, actions) hold `obs_dim` / `act_dim` values at that index.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// Number of parallel environments.
    pub envs: usize,
    /// Control steps per environment.
    pub steps: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Raw (unnormalised) observations, `steps * envs * obs_dim`.
    pub obs: Vec<f32>,
    /// Raw Gaussian samples, not clipped, `steps * envs * act_dim`.
    pub actions: Vec<f32>,
    /// Log-probability of each action under the policy that acted.
    pub log_probs: Vec<f32>,
    /// Critic's value at each observation.
    pub values: Vec<f32>,
    /// Reward of each transition.
    pub rewards: Vec<f32>,
    /// The episode ended after this transition (terminal or truncated).
    pub dones: Vec<bool>,
    /// Value of the next state where an episode was truncated (time limit); 0 elsewhere,
    /// and 0 at a true terminal state.
    pub bootstrap: Vec<f32>,
    /// Critic's value at the observation after the last step, per environment.
    pub last_values: Vec<f32>,
}

/// One control step of every environment, for [`Rollout::push_step`].
#[derive(Debug, Clone, Copy)]
pub struct StepRecord<'a> {
    /// Observations the policy acted on, `envs * obs_dim`.
    pub obs: &'a [f32],
    /// Raw sampled actions, `envs * act_dim`.
    pub actions: &'a [f32],
    /// Their log-probabilities, `envs`.
    pub log_probs: &'a [f32],
    /// Critic values at `obs`, `envs`.
    pub values: &'a [f32],
    /// Rewards received, `envs`.
    pub rewards: &'a [f32],
    /// Episode ended after this step, `envs`.
    pub dones: &'a [bool],
    /// Value of the next state where the episode was truncated, else 0; `envs`.
    pub bootstrap: &'a [f32],
}

impl Rollout {
    /// An empty rollout with room for `steps x envs` transitions: fill it in time-major
    /// order with [`Rollout::push_step`] (or by extending the vectors), then set
    /// `last_values`.
    pub fn new(envs: usize, steps: usize, obs_dim: usize, act_dim: usize) -> Self {
        let n = envs * steps;
        Rollout {
            envs,
            steps,
            obs_dim,
            act_dim,
            obs: Vec::with_capacity(n * obs_dim),
            actions: Vec::with_capacity(n * act_dim),
            log_probs: Vec::with_capacity(n),
            values: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            dones: Vec::with_capacity(n),
            bootstrap: Vec::with_capacity(n),
            last_values: Vec::with_capacity(envs),
        }
    }

    /// A full-size rollout of zeros, for writing transitions by index.
    pub fn zeroed(envs: usize, steps: usize, obs_dim: usize, act_dim: usize) -> Self {
        let n = envs * steps;
        Rollout {
            envs,
            steps,
            obs_dim,
            act_dim,
            obs: vec![0.0; n * obs_dim],
            actions: vec![0.0; n * act_dim],
            log_probs: vec![0.0; n],
            values: vec![0.0; n],
            rewards: vec![0.0; n],
            dones: vec![false; n],
            bootstrap: vec![0.0; n],
            last_values: vec![0.0; envs],
        }
    }

    /// Number of transitions, `steps * envs`.
    pub fn len(&self) -> usize {
        self.envs * self.steps
    }

    /// True when the rollout holds no transition.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends the next control step of every environment.
    pub fn push_step(&mut self, s: StepRecord<'_>) -> Result<(), PpoError> {
        let e = self.envs;
        if self.rewards.len() + e > self.len() {
            return Err(PpoError::InvalidInput(format!(
                "rollout already holds its {} steps",
                self.steps
            )));
        }
        check_len("step obs", s.obs.len(), e * self.obs_dim)?;
        check_len("step actions", s.actions.len(), e * self.act_dim)?;
        for (what, len) in [
            ("step log_probs", s.log_probs.len()),
            ("step values", s.values.len()),
            ("step rewards", s.rewards.len()),
            ("step dones", s.dones.len()),
            ("step bootstrap", s.bootstrap.len()),
        ] {
            check_len(what, len, e)?;
        }
        self.obs.extend_from_slice(s.obs);
        self.actions.extend_from_slice(s.actions);
        self.log_probs.extend_from_slice(s.log_probs);
        self.values.extend_from_slice(s.values);
        self.rewards.extend_from_slice(s.rewards);
        self.dones.extend_from_slice(s.dones);
        self.bootstrap.extend_from_slice(s.bootstrap);
        Ok(())
    }

    /// Checks every length against the dimensions and that every number is finite.
    pub fn validate(&self) -> Result<(), PpoError> {
        let n = self.len();
        if n == 0 {
            return Err(PpoError::InvalidInput("empty rollout".into()));
        }
        check_len("rollout obs", self.obs.len(), n * self.obs_dim)?;
        check_len("rollout actions", self.actions.len(), n * self.act_dim)?;
        check_len("rollout log_probs", self.log_probs.len(), n)?;
        check_len("rollout values", self.values.len(), n)?;
        check_len("rollout rewards", self.rewards.len(), n)?;
        check_len("rollout dones", self.dones.len(), n)?;
        check_len("rollout bootstrap", self.bootstrap.len(), n)?;
        check_len("rollout last_values", self.last_values.len(), self.envs)?;
        for (what, v) in [
            ("obs", &self.obs),
            ("actions", &self.actions),
            ("log_probs", &self.log_probs),
            ("values", &self.values),
            ("rewards", &self.rewards),
            ("bootstrap", &self.bootstrap),
            ("last_values", &self.last_values),
        ] {
            check_finite(&format!("rollout {what}"), v)?;
        }
        Ok(())
    }
}

fn check_len(what: &str, got: usize, expected: usize) -> Result<(), PpoError> {
    if got == expected {
        Ok(())
    } else {
        Err(PpoError::Length {
            what: what.to_string(),
            expected,
            got,
        })
    }
}

fn check_finite(what: &str, v: &[f32]) -> Result<(), PpoError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PpoError::InvalidInput(format!(
            "{what}[{i}] = {} is not finite",
            v[i]
        ))),
    }
}

// ------------------------------------------------------------------------------------------
// 3. Observation normalisation
// ------------------------------------------------------------------------------------------

/// Observations are clipped to +-this many standard deviations after normalisation.
pub const OBS_CLIP: f32 = 10.0;
/// Added to the variance before its square root.
pub const OBS_EPSILON: f64 = 1e-8;

/// Running mean and variance of observations (Chan et al.'s parallel update, in f64).
/// `normalize` maps `x` to `clamp((x - mean) / sqrt(var + 1e-8), -10, 10)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsNormalizer {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
    // f32 forms used to normalise, derived from the f32-rounded mean and variance so that a
    // policy file (which stores those) normalises bit for bit as training did.
    shift: Vec<f32>,
    scale: Vec<f32>,
}

impl ObsNormalizer {
    /// Mean 0, variance 1, a tiny prior count (so the first batch sets the statistics).
    pub fn new(dim: usize) -> Self {
        Self::from_parts(vec![0.0; dim], vec![1.0; dim], 1e-4)
    }

    pub(crate) fn from_parts(mean: Vec<f64>, var: Vec<f64>, count: f64) -> Self {
        let mut n = ObsNormalizer {
            mean,
            var,
            count,
            shift: Vec::new(),
            scale: Vec::new(),
        };
        n.refresh();
        n
    }

    fn refresh(&mut self) {
        let (shift, scale) = normalizer_f32(
            &self.mean.iter().map(|&m| m as f32).collect::<Vec<_>>(),
            &self.var.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        );
        self.shift = shift;
        self.scale = scale;
    }

    /// Observation width.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Running mean per observation value.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Running (population) variance per observation value.
    pub fn var(&self) -> &[f64] {
        &self.var
    }

    /// Number of observations seen (plus the 1e-4 prior).
    pub fn count(&self) -> f64 {
        self.count
    }

    /// Merges the statistics of a batch of rows (`rows * dim` values) into the running ones.
    pub fn update(&mut self, obs: &[f32]) {
        let dim = self.dim();
        if dim == 0 || obs.len() < dim {
            return;
        }
        let rows = obs.len() / dim;
        let n = rows as f64;
        let mut b_mean = vec![0.0f64; dim];
        for row in obs.chunks_exact(dim) {
            b_mean
                .iter_mut()
                .zip(row)
                .for_each(|(m, &x)| *m += x as f64);
        }
        b_mean.iter_mut().for_each(|m| *m /= n);
        let mut b_var = vec![0.0f64; dim];
        for row in obs.chunks_exact(dim) {
            b_var
                .iter_mut()
                .zip(row.iter().zip(&b_mean))
                .for_each(|(v, (&x, m))| *v += (x as f64 - m).powi(2));
        }
        b_var.iter_mut().for_each(|v| *v /= n);
        let total = self.count + n;
        for j in 0..dim {
            let delta = b_mean[j] - self.mean[j];
            let m2 =
                self.var[j] * self.count + b_var[j] * n + delta * delta * self.count * n / total;
            self.mean[j] += delta * n / total;
            self.var[j] = m2 / total;
        }
        self.count = total;
        self.refresh();
    }

    /// Normalises rows of observations (`rows * dim` values).
    pub fn normalize(&self, obs: &[f32]) -> Vec<f32> {
        normalize_rows(obs, &self.shift, &self.scale)
    }
}

/// `(shift, scale)` that normalise as `(x - shift) * scale`, from f32 mean and variance.
pub(crate) fn normalizer_f32(mean: &[f32], var: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let scale = var
        .iter()
        .map(|&v| (1.0 / (v as f64 + OBS_EPSILON).sqrt()) as f32)
        .collect();
    (mean.to_vec(), scale)
}

pub(crate) fn normalize_rows(obs: &[f32], shift: &[f32], scale: &[f32]) -> Vec<f32> {
    let mut out = obs.to_vec();
    for row in out.chunks_exact_mut(shift.len().max(1)) {
        for ((x, m), s) in row.iter_mut().zip(shift).zip(scale) {
            *x = ((*x - m) * s).clamp(-OBS_CLIP, OBS_CLIP);
        }
    }
    out
}

// ------------------------------------------------------------------------------------------
// 4. Generalised advantage estimate
// ------------------------------------------------------------------------------------------

/// GAE(gamma, lambda) over a rollout; returns `(advantages, returns)` with
/// `returns = advantages + values` (the critic's regression targets).
///
/// Per environment, backwards in time:
/// `delta_t = r_t + gamma * V_next - V(s_t)`, `A_t = delta_t + gamma * lambda * A_{t+1}`,
/// where, if the episode ended after step t, `V_next = bootstrap_t` (the value of the state
/// the time limit cut off, 0 at a true terminal) and `A_{t+1}` is not carried over; otherwise
/// `V_next = V(s_{t+1})` (for the last step, `last_values`).
pub fn gae(rollout: &Rollout, gamma: f64, lambda: f64) -> (Vec<f32>, Vec<f32>) {
    let (envs, steps) = (rollout.envs, rollout.steps);
    let mut adv = vec![0.0f32; envs * steps];
    for e in 0..envs {
        let mut next_adv = 0.0f64;
        let mut next_value = rollout.last_values[e] as f64;
        for t in (0..steps).rev() {
            let i = t * envs + e;
            let (v_next, carry) = if rollout.dones[i] {
                (rollout.bootstrap[i] as f64, 0.0)
            } else {
                (next_value, next_adv)
            };
            let value = rollout.values[i] as f64;
            let delta = rollout.rewards[i] as f64 + gamma * v_next - value;
            next_adv = delta + gamma * lambda * carry;
            adv[i] = next_adv as f32;
            next_value = value;
        }
    }
    let returns = adv
        .iter()
        .zip(&rollout.values)
        .map(|(a, v)| a + v)
        .collect();
    (adv, returns)
}

/// `1 - Var(returns - values) / Var(returns)`: 1 is a perfect critic, 0 no better than a
/// constant; 0 when the returns do not vary.
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let n = v.len().max(1) as f64;
        let m = v.iter().sum::<f64>() / n;
        v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / n
    };
    let var_y = var(&mut returns.iter().map(|&r| r as f64));
    if var_y <= 0.0 {
        return 0.0;
    }
    let var_err = var(&mut returns.iter().zip(values).map(|(&r, &v)| (r - v) as f64));
    1.0 - var_err / var_y
}

// ------------------------------------------------------------------------------------------
// 5. The actor-critic
// ------------------------------------------------------------------------------------------

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Gaussian policy and value function: `mean = actor(obs)`, `std = exp(log_std)` with
/// `log_std` a parameter independent of the state, `value = critic(obs)`; both MLPs have tanh
/// hidden layers and a linear output. `obs` here is the normalised observation.
#[derive(Debug)]
pub struct ActorCritic {
    actor: MlpShape,
    critic: MlpShape,
    /// All parameters, `[actor | critic | log_std]`: the optimiser's flat view, mirrored into
    /// the candle variables below after each step.
    params: Vec<f32>,
    actor_var: Var,
    critic_var: Var,
    log_std_var: Var,
}

impl ActorCritic {
    /// Orthogonal initialisation as in the usual PPO implementations: gain sqrt(2) on hidden
    /// layers, 0.01 on the actor's output (actions start near 0), 1 on the critic's output.
    fn new(
        obs_dim: usize,
        act_dim: usize,
        cfg: &PpoConfig,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, PpoError> {
        let actor = MlpShape::new(obs_dim, &cfg.actor_hidden, act_dim);
        let critic = MlpShape::new(obs_dim, &cfg.critic_hidden, 1);
        let mut params = actor.init(rng, 2f64.sqrt(), 0.01);
        params.extend(critic.init(rng, 2f64.sqrt(), 1.0));
        params.extend(std::iter::repeat_n(cfg.log_std_init as f32, act_dim));
        Self::from_params(actor, critic, params)
    }

    pub(crate) fn from_params(
        actor: MlpShape,
        critic: MlpShape,
        params: Vec<f32>,
    ) -> Result<Self, PpoError> {
        let (a, c) = (actor.n_params(), critic.n_params());
        check_len(
            "actor-critic parameters",
            params.len(),
            a + c + actor.output(),
        )?;
        let var =
            |r: std::ops::Range<usize>| Var::from_slice(&params[r.clone()], r.len(), &Device::Cpu);
        Ok(ActorCritic {
            actor_var: var(0..a)?,
            critic_var: var(a..a + c)?,
            log_std_var: var(a + c..params.len())?,
            actor,
            critic,
            params,
        })
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.actor.input()
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.actor.output()
    }

    /// The actor network's shape.
    pub fn actor_shape(&self) -> &MlpShape {
        &self.actor
    }

    /// The critic network's shape.
    pub fn critic_shape(&self) -> &MlpShape {
        &self.critic
    }

    /// All parameters, `[actor | critic | log_std]`.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The actor's flat parameters (see [`MlpShape`] for the layout).
    pub fn actor_params(&self) -> &[f32] {
        &self.params[..self.actor.n_params()]
    }

    /// The critic's flat parameters.
    pub fn critic_params(&self) -> &[f32] {
        let a = self.actor.n_params();
        &self.params[a..a + self.critic.n_params()]
    }

    /// The state-independent log standard deviation per action dimension.
    pub fn log_std(&self) -> &[f32] {
        &self.params[self.actor.n_params() + self.critic.n_params()..]
    }

    /// Gaussian mean for `n` normalised observations (one forward pass, this thread only).
    pub fn mean(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let mut out = Vec::new();
        self.actor
            .forward(self.actor_params(), obs, n, None, &mut out);
        out
    }

    /// Critic values for `n` normalised observations.
    pub fn value(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let mut out = Vec::new();
        self.critic
            .forward(self.critic_params(), obs, n, None, &mut out);
        out
    }

    fn set_params(&mut self, params: Vec<f32>) -> Result<(), PpoError> {
        let (a, c) = (self.actor.n_params(), self.critic.n_params());
        for (var, r) in [
            (&self.actor_var, 0..a),
            (&self.critic_var, a..a + c),
            (&self.log_std_var, a + c..params.len()),
        ] {
            var.set(&Tensor::from_slice(
                &params[r.clone()],
                r.len(),
                &Device::Cpu,
            )?)?;
        }
        self.params = params;
        Ok(())
    }
}

impl Clone for ActorCritic {
    /// A deep copy: fresh candle variables (a derived clone would share their storage).
    fn clone(&self) -> Self {
        Self::from_params(self.actor.clone(), self.critic.clone(), self.params.clone())
            .unwrap_or_else(|_| unreachable!("the parameters fit their own shapes"))
    }
}

/// Draws `a = mean + exp(log_std) * N(0, 1)` for `n` rows; returns the actions and their
/// log-probabilities, computed as the loss computes them.
pub(crate) fn sample_gaussian(
    mean: &[f32],
    log_std: &[f32],
    rng: &mut (impl Rng + ?Sized),
) -> (Vec<f32>, Vec<f32>) {
    let std: Vec<f32> = log_std.iter().map(|l| l.exp()).collect();
    let mut actions = Vec::with_capacity(mean.len());
    for row in mean.chunks_exact(log_std.len().max(1)) {
        for (m, s) in row.iter().zip(&std) {
            let eps: f32 = rng.sample(StandardNormal);
            actions.push(m + s * eps);
        }
    }
    let log_probs = gaussian_log_prob(&actions, mean, log_std);
    (actions, log_probs)
}

/// `log N(a; mean, exp(log_std))` summed over action dimensions, per row.
pub(crate) fn gaussian_log_prob(actions: &[f32], mean: &[f32], log_std: &[f32]) -> Vec<f32> {
    let inv_std: Vec<f32> = log_std.iter().map(|l| (-l).exp()).collect();
    let norm = log_std.iter().sum::<f32>() + (0.5 * LN_2PI * log_std.len() as f64) as f32;
    actions
        .chunks_exact(log_std.len().max(1))
        .zip(mean.chunks_exact(log_std.len().max(1)))
        .map(|(a, m)| {
            let sq: f32 = a
                .iter()
                .zip(m)
                .zip(&inv_std)
                .map(|((a, m), s)| ((a - m) * s).powi(2))
                .sum();
            sq * -0.5 - norm
        })
        .collect()
}

// ------------------------------------------------------------------------------------------
// 6-7. The learner: acting, the loss, the update
// ------------------------------------------------------------------------------------------

/// Rows per unit of gradient work. Minibatches are cut into chunks of this many rows whose
/// gradients are computed in parallel (on the current rayon pool) and summed in chunk order,
/// so results do not depend on the number of threads. Sized so that one chunk's activations
/// stay in a core's L2 cache.
const CHUNK_ROWS: usize = 1024;

/// The PPO learner: actor-critic, optimiser, observation normaliser, config and counters.
#[derive(Debug, Clone)]
pub struct Ppo {
    pub(crate) cfg: PpoConfig,
    pub(crate) model: ActorCritic,
    pub(crate) adam: Adam,
    pub(crate) normalizer: ObsNormalizer,
    /// Draws the minibatch shuffles.
    pub(crate) rng: ChaCha8Rng,
    pub(crate) updates: u64,
    /// While set, updates train the critic alone (the actor and its log-std are kept).
    pub(crate) actor_frozen: bool,
}

/// What one [`Ppo::update`] did; losses are means over its minibatches.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Clipped surrogate loss (negated objective).
    pub policy_loss: f64,
    /// Value loss: mean squared error to the GAE returns (the clipped one when clipping).
    pub value_loss: f64,
    /// Entropy of the Gaussian after the update (nats, summed over action dimensions).
    pub entropy: f64,
    /// Mean estimate of KL(old || new), `E[(r - 1) - ln r]`, over the minibatches.
    pub approx_kl: f64,
    /// Share of samples whose ratio was outside 1 +- clip_range.
    pub clip_fraction: f64,
    /// Step size used.
    pub learning_rate: f64,
    /// Mean global gradient norm before clipping.
    pub grad_norm: f64,
    /// Of the rollout's values against its returns (see [`explained_variance`]).
    pub explained_variance: f64,
    /// Wall-clock seconds of the update.
    pub seconds: f64,
}

/// The PPO loss of a batch at the current parameters, and its gradient.
#[derive(Debug, Clone, PartialEq)]
pub struct LossEvaluation {
    /// `policy_loss + value_coef * value_loss - entropy_coef * entropy`.
    pub loss: f64,
    /// Clipped surrogate loss.
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Entropy of the Gaussian.
    pub entropy: f64,
    /// `E[(r - 1) - ln r]`.
    pub approx_kl: f64,
    /// Share of ratios outside 1 +- clip_range.
    pub clip_fraction: f64,
    /// d(loss)/d(params), laid out as [`ActorCritic::params`], before clipping.
    pub gradient: Vec<f32>,
}

/// A rollout prepared for the loss: normalised observations and the GAE targets.
struct Batch<'a> {
    rollout: &'a Rollout,
    obs: Cow<'a, [f32]>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

/// Sums over one chunk of a minibatch.
struct ChunkOut {
    gradient: Vec<f32>,
    policy_loss: f64,
    value_loss: f64,
    kl: f64,
    clipped: usize,
}

impl Ppo {
    /// A new learner for `obs_dim` observations and `act_dim` actions; `seed` fixes the
    /// initial weights and every minibatch shuffle.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        cfg: PpoConfig,
        seed: u64,
    ) -> Result<Self, PpoError> {
        cfg.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(PpoError::InvalidInput(format!(
                "obs_dim {obs_dim} and act_dim {act_dim} must be at least 1"
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let model = ActorCritic::new(obs_dim, act_dim, &cfg, &mut rng)?;
        Ok(Ppo {
            adam: Adam::new(model.params.len()),
            normalizer: ObsNormalizer::new(obs_dim),
            model,
            rng,
            updates: 0,
            actor_frozen: false,
            cfg,
        })
    }

    /// Starts from a trained policy (fine-tuning): its actor, log-std and observation
    /// statistics replace the fresh ones; the critic stays fresh. The statistics count
    /// as `obs_count` observations, so new data moves them gradually.
    ///
    /// The policy may observe fewer values than this learner when its observation is a
    /// prefix of this one's (the same network otherwise): the added inputs start with
    /// zero weights (the policy acts exactly as before) and unit statistics.
    pub fn warm_start(&mut self, policy: &crate::Policy, obs_count: f64) -> Result<(), PpoError> {
        let (actor, critic) = (&self.model.actor, &self.model.critic);
        let theirs = policy.actor_shape();
        let (n_in, n_new) = (theirs.input(), actor.input());
        let widened = MlpShape::new(n_new, &theirs.sizes()[1..theirs.layers()], theirs.output());
        if n_in > n_new || widened != *actor {
            return Err(PpoError::InvalidInput(format!(
                "the policy's actor is {:?}, this config's {:?}",
                theirs, actor
            )));
        }
        let mut params = self.model.params.clone();
        let a = actor.n_params();
        let c = critic.n_params();
        let src = policy.actor_params();
        // the first layer's weights (out x in, row-major) column by column, the rest as is
        let hidden = actor.sizes()[1];
        for o in 0..hidden {
            params[o * n_new..o * n_new + n_in].copy_from_slice(&src[o * n_in..(o + 1) * n_in]);
            params[o * n_new + n_in..(o + 1) * n_new].fill(0.0);
        }
        params[hidden * n_new..a].copy_from_slice(&src[hidden * n_in..]);
        params[a + c..].copy_from_slice(policy.log_std());
        self.model = ActorCritic::from_params(actor.clone(), critic.clone(), params)?;
        self.adam = Adam::new(self.model.params.len());
        let (mean, var) = policy.obs_stats();
        let widen = |v: &[f32], fill: f64| -> Vec<f64> {
            let mut out: Vec<f64> = v.iter().map(|&x| x as f64).collect();
            out.resize(n_new, fill);
            out
        };
        self.normalizer =
            ObsNormalizer::from_parts(widen(mean, 0.0), widen(var, 1.0), obs_count.max(1e-4));
        Ok(())
    }

    /// Sets every action dimension's log standard deviation (the action noise) to
    /// `log_std`; the optimiser's moments start afresh.
    pub fn set_log_std(&mut self, log_std: f64) -> Result<(), PpoError> {
        if !log_std.is_finite() {
            return Err(PpoError::InvalidInput(format!(
                "log_std {log_std} is not finite"
            )));
        }
        let (actor, critic) = (self.model.actor.clone(), self.model.critic.clone());
        let mut params = self.model.params.clone();
        params[actor.n_params() + critic.n_params()..].fill(log_std as f32);
        self.model = ActorCritic::from_params(actor, critic, params)?;
        self.adam = Adam::new(self.model.params.len());
        Ok(())
    }

    /// Freezes the actor (and its log-std and the observation statistics it acts on) or
    /// lets it learn again: while frozen, an update trains the critic alone, as a
    /// warm-started actor's fresh critic needs before its advantages mean anything.
    pub fn set_actor_frozen(&mut self, frozen: bool) {
        self.actor_frozen = frozen;
    }

    /// The config this learner was made with.
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// The networks and the log-std.
    pub fn model(&self) -> &ActorCritic {
        &self.model
    }

    /// The observation normaliser (identity statistics when normalisation is off).
    pub fn normalizer(&self) -> &ObsNormalizer {
        &self.normalizer
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.model.obs_dim()
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.model.act_dim()
    }

    fn check_obs(&self, obs: &[f32], n: usize) -> Result<(), PpoError> {
        check_len("observations", obs.len(), n * self.obs_dim())?;
        check_finite("observations", obs)
    }

    /// The observations the networks see: normalised if the config says so.
    fn normalized<'a>(&self, obs: &'a [f32]) -> Cow<'a, [f32]> {
        if self.cfg.normalize_observations {
            Cow::Owned(self.normalizer.normalize(obs))
        } else {
            Cow::Borrowed(obs)
        }
    }

    /// Acts for `n` environments at once (one forward pass each for actor and critic, on
    /// this thread): returns the raw sampled actions (`n * act_dim`, not clipped), their
    /// log-probabilities and the critic's values. Sampling draws from `rng` only, so a
    /// rollout worker with its own seeded RNG is reproducible.
    #[allow(clippy::type_complexity)] // (actions, log_probs, values), as the trainer destructures it
    pub fn act(
        &self,
        obs: &[f32],
        n: usize,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>), PpoError> {
        self.check_obs(obs, n)?;
        let x = self.normalized(obs);
        let mean = self.model.mean(&x, n);
        let (actions, log_probs) = sample_gaussian(&mean, self.model.log_std(), rng);
        Ok((actions, log_probs, self.model.value(&x, n)))
    }

    /// The deterministic action (the Gaussian's mean) for `n` observations.
    pub fn act_mean(&self, obs: &[f32], n: usize) -> Result<Vec<f32>, PpoError> {
        self.check_obs(obs, n)?;
        Ok(self.model.mean(&self.normalized(obs), n))
    }

    /// The critic's values for `n` observations (e.g. `last_values`, or `bootstrap` at a
    /// time limit).
    pub fn values(&self, obs: &[f32], n: usize) -> Result<Vec<f32>, PpoError> {
        self.check_obs(obs, n)?;
        Ok(self.model.value(&self.normalized(obs), n))
    }

    /// The action to send to the environment for a raw sample: clipped to [-1, 1] when
    /// `clip_actions` is on. Store the raw sample in the rollout, not this.
    pub fn env_actions(&self, raw: &[f32]) -> Vec<f32> {
        if self.cfg.clip_actions {
            raw.iter().map(|a| a.clamp(-1.0, 1.0)).collect()
        } else {
            raw.to_vec()
        }
    }

    /// One PPO update from a rollout the current policy collected. In order:
    /// 1. the observation normaliser takes in the rollout's observations and is then frozen
    ///    for the rest of the update (the stored log-probabilities stay those of the acting
    ///    policy, so the ratio accounts for the change of normalisation);
    /// 2. GAE advantages and returns from the stored values;
    /// 3. `epochs` passes over the rollout in shuffled minibatches, each one gradient step:
    ///    loss gradient, global-norm clipping, Adam at the scheduled learning rate.
    ///
    /// `progress` in [0, 1] (training steps done / total) drives the learning-rate schedule.
    /// Runs on the current rayon thread pool; the result does not depend on its size. On an
    /// error (bad rollout, a non-finite gradient) the learner is left as it was.
    pub fn update(&mut self, rollout: &Rollout, progress: f64) -> Result<UpdateStats, PpoError> {
        let start = Instant::now();
        self.check_rollout(rollout)?;
        if !(0.0..=1.0).contains(&progress) {
            return Err(PpoError::InvalidInput(format!(
                "progress {progress} outside [0, 1]"
            )));
        }
        let before = (
            self.model.params.clone(),
            self.adam.clone(),
            self.normalizer.clone(),
            self.rng.clone(),
        );
        let result = self.run_update(rollout, progress, start);
        if result.is_err() {
            let (params, adam, normalizer, rng) = before;
            self.model.set_params(params)?;
            (self.adam, self.normalizer, self.rng) = (adam, normalizer, rng);
        }
        result
    }

    fn run_update(
        &mut self,
        rollout: &Rollout,
        progress: f64,
        start: Instant,
    ) -> Result<UpdateStats, PpoError> {
        // a frozen actor keeps the statistics it acts on as well
        if self.cfg.normalize_observations && !self.actor_frozen {
            self.normalizer.update(&rollout.obs);
        }
        let batch = self.prepare(rollout);
        let explained_variance = explained_variance(&rollout.values, &batch.returns);
        let lr = self.cfg.learning_rate_at(progress);

        let n = rollout.len();
        let mut order: Vec<usize> = (0..n).collect();
        let (mut policy_loss, mut value_loss, mut kl, mut grad_norm) = (0.0, 0.0, 0.0, 0.0);
        let (mut clipped, mut seen, mut minibatches) = (0.0, 0usize, 0usize);
        for _epoch in 0..self.cfg.epochs {
            order.shuffle(&mut self.rng);
            for idx in order.chunks(self.cfg.minibatch_size) {
                let mut eval = self.evaluate_indices(&batch, idx)?;
                if self.actor_frozen {
                    let a = self.model.actor.n_params();
                    let c = self.model.critic.n_params();
                    eval.gradient[..a].fill(0.0);
                    eval.gradient[a + c..].fill(0.0);
                }
                let norm = clip_grad_norm(&mut eval.gradient, self.cfg.max_grad_norm);
                if !norm.is_finite() {
                    return Err(PpoError::InvalidInput(format!(
                        "non-finite gradient (norm {norm}) in update {}: not applied",
                        self.updates + 1
                    )));
                }
                let mut params = self.model.params.clone();
                self.adam.step(&mut params, &eval.gradient, lr);
                if self.actor_frozen {
                    // Adam's momentum would move them even without a gradient
                    let a = self.model.actor.n_params();
                    let c = self.model.critic.n_params();
                    params[..a].copy_from_slice(&self.model.params[..a]);
                    params[a + c..].copy_from_slice(&self.model.params[a + c..]);
                }
                self.model.set_params(params)?;
                policy_loss += eval.policy_loss;
                value_loss += eval.value_loss;
                kl += eval.approx_kl;
                grad_norm += norm;
                clipped += eval.clip_fraction * idx.len() as f64;
                seen += idx.len();
                minibatches += 1;
            }
        }
        self.updates += 1;
        let m = minibatches as f64;
        Ok(UpdateStats {
            policy_loss: policy_loss / m,
            value_loss: value_loss / m,
            entropy: self.entropy(),
            approx_kl: kl / m,
            clip_fraction: clipped / seen as f64,
            learning_rate: lr,
            grad_norm: grad_norm / m,
            explained_variance,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// The PPO loss of a whole rollout as one minibatch at the current parameters, and its
    /// gradient; changes nothing (the normaliser is used as it is).
    pub fn evaluate(&self, rollout: &Rollout) -> Result<LossEvaluation, PpoError> {
        self.check_rollout(rollout)?;
        let batch = self.prepare(rollout);
        let idx: Vec<usize> = (0..rollout.len()).collect();
        self.evaluate_indices(&batch, &idx)
    }

    /// Entropy of the Gaussian: `sum(log_std) + act_dim * (1 + ln 2 pi) / 2`.
    pub fn entropy(&self) -> f64 {
        let a = self.act_dim() as f64;
        self.model.log_std().iter().map(|&l| l as f64).sum::<f64>() + 0.5 * a * (1.0 + LN_2PI)
    }

    fn check_rollout(&self, r: &Rollout) -> Result<(), PpoError> {
        if r.obs_dim != self.obs_dim() || r.act_dim != self.act_dim() {
            return Err(PpoError::InvalidInput(format!(
                "rollout of obs_dim {} / act_dim {} for a policy of {} / {}",
                r.obs_dim,
                r.act_dim,
                self.obs_dim(),
                self.act_dim()
            )));
        }
        r.validate()
    }

    fn prepare<'a>(&self, rollout: &'a Rollout) -> Batch<'a> {
        let (advantages, returns) = gae(rollout, self.cfg.gamma, self.cfg.gae_lambda);
        Batch {
            rollout,
            obs: self.normalized(&rollout.obs),
            advantages,
            returns,
        }
    }

    /// Loss and gradient of one minibatch (rows `idx` of the batch).
    fn evaluate_indices(
        &self,
        batch: &Batch<'_>,
        idx: &[usize],
    ) -> Result<LossEvaluation, PpoError> {
        // Advantages of this minibatch, normalised within it if asked.
        let mut adv: Vec<f32> = idx.iter().map(|&i| batch.advantages[i]).collect();
        if self.cfg.normalize_advantages && adv.len() > 1 {
            let n = adv.len() as f64;
            let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / n;
            let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (n - 1.0);
            let inv = 1.0 / (var.sqrt() + 1e-8);
            adv.iter_mut()
                .for_each(|a| *a = ((*a as f64 - mean) * inv) as f32);
        }

        // Policy and value terms: data-parallel over fixed chunks, summed in chunk order.
        let chunks: Vec<(usize, usize)> = (0..idx.len())
            .step_by(CHUNK_ROWS)
            .map(|s| (s, (s + CHUNK_ROWS).min(idx.len())))
            .collect();
        let parts = chunks
            .par_iter()
            .map(|&(s, e)| self.chunk_loss(batch, &idx[s..e], &adv[s..e], idx.len()))
            .collect::<Result<Vec<_>, PpoError>>()?;
        let mut gradient = vec![0.0f32; self.model.params.len()];
        let (mut policy_loss, mut value_loss, mut kl, mut clipped) = (0.0, 0.0, 0.0, 0);
        for p in parts {
            gradient
                .iter_mut()
                .zip(&p.gradient)
                .for_each(|(g, d)| *g += d);
            policy_loss += p.policy_loss;
            value_loss += p.value_loss;
            kl += p.kl;
            clipped += p.clipped;
        }

        // Entropy bonus. The Gaussian's entropy does not depend on the state, only on
        // log_std, so it is one term per minibatch: loss -= entropy_coef * entropy.
        let log_std = self.model.log_std_var.as_tensor();
        let a = self.act_dim() as f64;
        let entropy = (log_std.sum_all()? + 0.5 * a * (1.0 + LN_2PI))?;
        let grads = (&entropy * -self.cfg.entropy_coef)?.backward()?;
        if let Some(g) = grads.get(log_std) {
            let off = self.model.actor.n_params() + self.model.critic.n_params();
            gradient[off..]
                .iter_mut()
                .zip(g.to_vec1::<f32>()?)
                .for_each(|(g, d)| *g += d);
        }
        let entropy = entropy.to_scalar::<f32>()? as f64;

        let n = idx.len() as f64;
        let (policy_loss, value_loss) = (policy_loss / n, value_loss / n);
        Ok(LossEvaluation {
            loss: policy_loss + self.cfg.value_coef * value_loss - self.cfg.entropy_coef * entropy,
            policy_loss,
            value_loss,
            entropy,
            approx_kl: kl / n,
            clip_fraction: clipped as f64 / n,
            gradient,
        })
    }

    /// Policy and value loss of one chunk, scaled as its share of the minibatch mean
    /// (`1 / minibatch_len`), and their gradient.
    fn chunk_loss(
        &self,
        batch: &Batch<'_>,
        idx: &[usize],
        adv: &[f32],
        minibatch_len: usize,
    ) -> Result<ChunkOut, PpoError> {
        let (r, c) = (batch.rollout, idx.len());
        let (od, ad) = (self.obs_dim(), self.act_dim());
        let dev = &Device::Cpu;
        let rows = |src: &[f32], w: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(c * w);
            idx.iter()
                .for_each(|&i| out.extend_from_slice(&src[i * w..(i + 1) * w]));
            out
        };
        let obs = Tensor::from_vec(rows(&batch.obs, od), (c, od), dev)?;
        let actions = Tensor::from_vec(rows(&r.actions, ad), (c, ad), dev)?;
        let old_log_prob = Tensor::from_vec(rows(&r.log_probs, 1), c, dev)?;
        let old_value = Tensor::from_vec(rows(&r.values, 1), c, dev)?;
        let returns = Tensor::from_vec(rows(&batch.returns, 1), c, dev)?;
        let adv = Tensor::from_slice(adv, c, dev)?;
        let scale = 1.0 / minibatch_len as f64;

        // The current policy's log-likelihood of the stored raw actions.
        let model = &self.model;
        let mean = obs.apply_op2(model.actor_var.as_tensor(), MlpOp::new(&model.actor))?;
        let log_std = model.log_std_var.as_tensor();
        let z = (&actions - &mean)?.broadcast_mul(&log_std.neg()?.exp()?)?;
        let norm = (log_std.sum_all()? + 0.5 * LN_2PI * ad as f64)?;
        let log_prob = (z.sqr()?.sum(1)? * -0.5)?.broadcast_sub(&norm)?;

        // Clipped surrogate: -min(r A, clip(r, 1 - eps, 1 + eps) A).
        let eps = self.cfg.clip_range;
        let log_ratio = (&log_prob - &old_log_prob)?;
        let ratio = log_ratio.exp()?;
        let surrogate = (&ratio * &adv)?.minimum(&(ratio.clamp(1.0 - eps, 1.0 + eps)? * &adv)?)?;
        let policy_loss = (surrogate.sum_all()? * -scale)?;

        // Value loss, optionally clipped around the acting critic's value:
        // max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2).
        let value = obs
            .apply_op2(model.critic_var.as_tensor(), MlpOp::new(&model.critic))?
            .squeeze(1)?;
        let mut sq_err = (&value - &returns)?.sqr()?;
        if let Some(clip) = self.cfg.value_clip {
            let clipped = (&old_value + (&value - &old_value)?.clamp(-clip, clip)?)?;
            sq_err = sq_err.maximum(&(clipped - &returns)?.sqr()?)?;
        }
        let value_loss = (sq_err.sum_all()? * scale)?;

        let loss = (&policy_loss + (&value_loss * self.cfg.value_coef)?)?;
        let grads = loss.backward()?;
        let mut gradient = Vec::with_capacity(model.params.len());
        for var in [&model.actor_var, &model.critic_var, &model.log_std_var] {
            match grads.get(var.as_tensor()) {
                Some(g) => gradient.extend(g.to_vec1::<f32>()?),
                None => gradient.extend(std::iter::repeat_n(0.0, var.elem_count())),
            }
        }

        // Diagnostics: sums over the chunk, so the minibatch means add up across chunks.
        let eps = eps as f32;
        let (mut kl, mut clipped) = (0.0f64, 0usize);
        for lr in log_ratio.to_vec1::<f32>()? {
            let ratio = lr.exp();
            kl += ((ratio - 1.0) - lr) as f64;
            clipped += usize::from((ratio - 1.0).abs() > eps);
        }
        Ok(ChunkOut {
            gradient,
            policy_loss: policy_loss.to_scalar::<f32>()? as f64 * minibatch_len as f64,
            value_loss: value_loss.to_scalar::<f32>()? as f64 * minibatch_len as f64,
            kl,
            clipped,
        })
    }
}

/// Scales `grad` so that its global L2 norm is at most `max_norm` (as PyTorch's
/// `clip_grad_norm_`: factor `max_norm / (norm + 1e-6)` when the norm exceeds it, here less
/// 2.4e-7 relative so that rounding to f32 never leaves the norm above); returns the norm
/// before clipping.
pub fn clip_grad_norm(grad: &mut [f32], max_norm: f64) -> f64 {
    let norm = grad.iter().map(|&g| (g as f64).powi(2)).sum::<f64>().sqrt();
    if norm > max_norm {
        // Rounding k and each product to f32 changes the norm by at most ~1.2e-7 relative.
        let k = (max_norm / (norm + 1e-6) * (1.0 - 2.4e-7)) as f32;
        grad.iter_mut().for_each(|g| *g *= k);
    }
    norm
}

// ------------------------------------------------------------------------------------------
// Adam
// ------------------------------------------------------------------------------------------

/// Adam on a flat parameter vector: candle-nn's `AdamW` with `weight_decay = 0` and its
/// defaults (beta1 0.9, beta2 0.999, eps 1e-8), computed in the same f32 operations (tested
/// bit for bit against it); written out because candle's `AdamW` keeps its moments private
/// and a checkpoint must hold them.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// First moment.
    pub(crate) m: Vec<f32>,
    /// Second moment.
    pub(crate) v: Vec<f32>,
    /// Steps taken.
    pub(crate) t: u64,
}

impl Adam {
    /// First moment's decay.
    pub const BETA1: f64 = 0.9;
    /// Second moment's decay.
    pub const BETA2: f64 = 0.999;
    /// Added to the root of the second moment.
    pub const EPS: f64 = 1e-8;

    /// Zero moments for `n` parameters.
    pub fn new(n: usize) -> Self {
        Adam {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// One step of size `lr` along `grad` (same length as `params`).
    pub fn step(&mut self, params: &mut [f32], grad: &[f32], lr: f64) {
        self.t += 1;
        let (b1, b2) = (Self::BETA1, Self::BETA2);
        let t = self.t.min(i32::MAX as u64) as i32;
        let scale_m = (1.0 / (1.0 - b1.powi(t))) as f32;
        let scale_v = (1.0 / (1.0 - b2.powi(t))) as f32;
        let (b1f, b2f) = (b1 as f32, b2 as f32);
        let (c1, c2) = ((1.0 - b1) as f32, (1.0 - b2) as f32);
        let (eps, lr) = (Self::EPS as f32, lr as f32);
        for (((p, g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = *m * b1f + *g * c1;
            *v = *v * b2f + (*g * *g) * c2;
            let m_hat = *m * scale_m;
            let v_hat = *v * scale_v;
            *p -= m_hat / (v_hat.sqrt() + eps) * lr;
        }
    }
}
