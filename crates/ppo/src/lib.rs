//! astrodog-ppo: Proximal Policy Optimisation on candle for astrodog's controllers.
//!
//! - [`ppo`]: the algorithm, top to bottom in one module (config, rollout storage,
//!   observation normaliser, GAE, actor-critic, clipped surrogate, value loss, entropy bonus,
//!   update loop, gradient clipping, Adam, learning-rate schedule);
//! - [`mlp`]: the tanh MLP as a fused candle op with a fast tanh;
//! - checkpoints and policy files ([`Ppo::save_checkpoint`], [`Ppo::export_policy`],
//!   [`Policy`]), safetensors both; a policy as an ONNX model ([`Policy::to_onnx`]).
//!
//! Threads: [`Ppo::update`] spreads fixed chunks of each minibatch over the current rayon
//! pool and sums them in a fixed order, so its result is the same on any number of threads;
//! inference ([`Ppo::act`], [`Policy::act_mean`]) runs on the calling thread.

#![warn(missing_docs)]

mod error;
mod files;
pub mod mlp;
mod onnx;
pub mod ppo;

pub use error::PpoError;
pub use files::{Policy, CHECKPOINT_FORMAT, POLICY_FORMAT};
pub use mlp::{fast_tanh, MlpShape};
pub use onnx::{ONNX_IR_VERSION, ONNX_OPSET};
pub use ppo::{
    clip_grad_norm, explained_variance, gae, ActorCritic, Adam, LossEvaluation, LrSchedule,
    ObsNormalizer, Ppo, PpoConfig, Rollout, StepRecord, UpdateStats,
};
