//! File formats, both safetensors with their settings in the header's metadata and a
//! checksum of every tensor's bytes, both written atomically (temporary file, then rename):
//! - the training checkpoint: everything [`Ppo`] needs to continue bit for bit, plus the
//!   caller's own state;
//! - the policy file: what acting needs (actor, log-std, observation normaliser) and the
//!   caller's description of the robot and the training run.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::mlp::MlpShape;
use crate::ppo::{
    gaussian_log_prob, normalize_rows, normalizer_f32, sample_gaussian, ActorCritic, Adam,
    ObsNormalizer, Ppo, PpoConfig, OBS_CLIP, OBS_EPSILON,
};
use crate::PpoError;

/// Format version of policy files, in their header's `format` key.
pub const POLICY_FORMAT: &str = "astrodog-policy/1";
/// Format version of training checkpoints, in their header's `format` key.
pub const CHECKPOINT_FORMAT: &str = "astrodog-ppo-checkpoint/1";

const KEY_FORMAT: &str = "format";
/// How errors name a checkpoint held in memory.
const IN_MEMORY: &str = "<checkpoint in memory>";
const KEY_CHECKSUM: &str = "checksum";
/// Keys of a policy file's metadata that this crate writes; callers may not use them.
const POLICY_PREFIX: &str = "policy.";

/// A tensor on its way to a file.
struct OutTensor {
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

fn f32_tensor(name: &str, shape: &[usize], data: &[f32]) -> OutTensor {
    OutTensor {
        name: name.to_string(),
        dtype: Dtype::F32,
        shape: shape.to_vec(),
        bytes: data.iter().flat_map(|x| x.to_le_bytes()).collect(),
    }
}

fn f64_tensor(name: &str, data: &[f64]) -> OutTensor {
    OutTensor {
        name: name.to_string(),
        dtype: Dtype::F64,
        shape: vec![data.len()],
        bytes: data.iter().flat_map(|x| x.to_le_bytes()).collect(),
    }
}

/// FNV-1a (64 bit) over every tensor's name, dtype, shape and bytes, in name order.
fn checksum<'a>(tensors: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>) -> String {
    let mut all: Vec<_> = tensors.collect();
    all.sort_by(|a, b| a.0.cmp(b.0));
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for (name, dtype, shape, bytes) in all {
        eat(name.as_bytes());
        eat(format!("/{dtype:?}/").as_bytes());
        for &d in shape {
            eat(&(d as u64).to_le_bytes());
        }
        eat(bytes);
    }
    format!("fnv1a64:{h:016x}")
}

fn encode(
    path: &Path,
    tensors: &[OutTensor],
    mut meta: HashMap<String, String>,
) -> Result<Vec<u8>, PpoError> {
    let bad = |e: safetensors::SafeTensorError| PpoError::BadFile {
        path: path.to_path_buf(),
        reason: format!("cannot encode: {e}"),
    };
    let sum = checksum(tensors.iter().map(|t| {
        (
            t.name.as_str(),
            t.dtype,
            t.shape.as_slice(),
            t.bytes.as_slice(),
        )
    }));
    meta.insert(KEY_CHECKSUM.into(), sum);
    let views = tensors
        .iter()
        .map(|t| {
            Ok((
                t.name.clone(),
                TensorView::new(t.dtype, t.shape.clone(), &t.bytes)?,
            ))
        })
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
        .map_err(bad)?;
    safetensors::serialize(views, Some(meta)).map_err(bad)
}

/// Writes `bytes` to a temporary file beside `path`, flushes it to disk and renames it over
/// `path`, so a reader sees the old file or the new one, never a part.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PpoError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| PpoError::Io { path: p, source }
    };
    let name = path
        .file_name()
        .ok_or_else(|| PpoError::InvalidInput(format!("{} is not a file path", path.display())))?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io(path))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// A safetensors file read whole and checked: parsed header, format version, checksum.
struct InFile {
    path: PathBuf,
    bytes: Vec<u8>,
    meta: HashMap<String, String>,
}

impl InFile {
    fn read(path: &Path, format: &str, what: &str) -> Result<Self, PpoError> {
        let bytes = std::fs::read(path).map_err(|source| PpoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, bytes, format, what)
    }

    /// Checks `bytes` as `read` checks a file's; `path` names them in errors.
    fn parse(path: &Path, bytes: Vec<u8>, format: &str, what: &str) -> Result<Self, PpoError> {
        let bad = |reason: String| PpoError::BadFile {
            path: path.to_path_buf(),
            reason,
        };
        let (_, header) = SafeTensors::read_metadata(&bytes)
            .map_err(|e| bad(format!("not a readable {what} (damaged or truncated: {e})")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        match meta.get(KEY_FORMAT) {
            None => return Err(bad(format!("not an {what}: no format in its header"))),
            Some(f) if f != format => {
                return Err(bad(format!("format {f:?}, expected {format}")));
            }
            Some(_) => {}
        }
        let file = InFile {
            path: path.to_path_buf(),
            bytes,
            meta,
        };
        let st = file.tensors()?;
        let views = st.tensors();
        let sum = checksum(
            views
                .iter()
                .map(|(n, v)| (n.as_str(), v.dtype(), v.shape(), v.data())),
        );
        if file.meta.get(KEY_CHECKSUM) != Some(&sum) {
            return Err(bad(format!("damaged {what}: checksum mismatch")));
        }
        Ok(file)
    }

    fn bad(&self, reason: impl Into<String>) -> PpoError {
        PpoError::BadFile {
            path: self.path.clone(),
            reason: reason.into(),
        }
    }

    fn tensors(&self) -> Result<SafeTensors<'_>, PpoError> {
        SafeTensors::deserialize(&self.bytes).map_err(|e| self.bad(format!("damaged: {e}")))
    }

    fn meta(&self, key: &str) -> Result<&str, PpoError> {
        self.meta
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| self.bad(format!("no `{key}` in its header")))
    }

    fn meta_parse<T: std::str::FromStr>(&self, key: &str) -> Result<T, PpoError> {
        let v = self.meta(key)?;
        v.parse()
            .map_err(|_| self.bad(format!("header `{key}` = {v:?} is not valid")))
    }

    fn raw(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<Vec<u8>, PpoError> {
        let st = self.tensors()?;
        let t = st
            .tensor(name)
            .map_err(|_| self.bad(format!("missing tensor `{name}`")))?;
        if t.dtype() != dtype {
            return Err(self.bad(format!(
                "tensor `{name}` is {:?}, expected {dtype:?}",
                t.dtype()
            )));
        }
        if t.shape() != shape {
            return Err(self.bad(format!(
                "tensor `{name}` has shape {:?}, expected {shape:?}",
                t.shape()
            )));
        }
        Ok(t.data().to_vec())
    }

    fn f32s(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, PpoError> {
        let raw = self.raw(name, Dtype::F32, shape)?;
        Ok(raw
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }

    fn f64s(&self, name: &str, len: usize) -> Result<Vec<f64>, PpoError> {
        let raw = self.raw(name, Dtype::F64, &[len])?;
        Ok(raw
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect())
    }
}

/// Differences between two configs as `name: checkpoint -> expected`.
fn config_diff(stored: &serde_json::Value, expected: &serde_json::Value) -> String {
    let empty = serde_json::Map::new();
    let s = stored.as_object().unwrap_or(&empty);
    let e = expected.as_object().unwrap_or(&empty);
    let mut keys: Vec<&String> = s.keys().chain(e.keys()).collect();
    keys.sort();
    keys.dedup();
    let show = |v: Option<&serde_json::Value>| v.map_or("(none)".to_string(), |v| v.to_string());
    keys.into_iter()
        .filter(|k| s.get(*k) != e.get(*k))
        .map(|k| format!("{k}: {} -> {}", show(s.get(k)), show(e.get(k))))
        .collect::<Vec<_>>()
        .join(", ")
}

fn json<T: serde::Serialize + ?Sized>(v: &T) -> Result<String, PpoError> {
    serde_json::to_string(v)
        .map_err(|e| PpoError::InvalidInput(format!("cannot serialise to JSON: {e}")))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex32(s: &str) -> Option<[u8; 32]> {
    if s.len() != 64 || !s.is_ascii() {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

impl Ppo {
    /// Writes a checkpoint atomically: weights and log-std, Adam's moments and step count,
    /// the observation normaliser, the shuffle RNG, the config, the update count, and
    /// `extra` (the caller's state, e.g. environment RNGs and step counts).
    pub fn save_checkpoint(&self, path: &Path, extra: &serde_json::Value) -> Result<(), PpoError> {
        write_atomic(path, &self.checkpoint_bytes_for(path, extra)?)
    }

    /// The bytes [`Ppo::save_checkpoint`] writes, in memory: how a distributed trainer
    /// ships the acting learner to its rollout workers ([`Ppo::from_checkpoint_bytes`]).
    pub fn checkpoint_bytes(&self, extra: &serde_json::Value) -> Result<Vec<u8>, PpoError> {
        self.checkpoint_bytes_for(Path::new(IN_MEMORY), extra)
    }

    fn checkpoint_bytes_for(
        &self,
        path: &Path,
        extra: &serde_json::Value,
    ) -> Result<Vec<u8>, PpoError> {
        let n = self.model.params().len();
        let tensors = vec![
            f32_tensor("params", &[n], self.model.params()),
            f32_tensor("adam.m", &[n], &self.adam.m),
            f32_tensor("adam.v", &[n], &self.adam.v),
            f64_tensor("obs.mean", self.normalizer.mean()),
            f64_tensor("obs.var", self.normalizer.var()),
            f64_tensor("obs.count", &[self.normalizer.count()]),
        ];
        let meta = HashMap::from([
            (KEY_FORMAT.to_string(), CHECKPOINT_FORMAT.to_string()),
            ("config".into(), json(&self.cfg)?),
            ("obs_dim".into(), self.obs_dim().to_string()),
            ("act_dim".into(), self.act_dim().to_string()),
            ("updates".into(), self.updates.to_string()),
            ("adam_steps".into(), self.adam.t.to_string()),
            ("rng_seed".into(), hex(&self.rng.get_seed())),
            ("rng_stream".into(), self.rng.get_stream().to_string()),
            ("rng_word_pos".into(), self.rng.get_word_pos().to_string()),
            ("extra".into(), json(extra)?),
        ]);
        encode(path, &tensors, meta)
    }

    /// Reads a checkpoint written by [`Ppo::save_checkpoint`] and returns the learner and the
    /// caller's `extra`. Refuses, before building anything, a file that is damaged, of
    /// another format, or from a run whose `[ppo]` config differs from `expect_cfg`.
    pub fn load_checkpoint(
        path: &Path,
        expect_cfg: &PpoConfig,
    ) -> Result<(Self, serde_json::Value), PpoError> {
        expect_cfg.validate()?;
        let f = InFile::read(path, CHECKPOINT_FORMAT, "astrodog PPO checkpoint")?;
        Self::from_checkpoint(f, expect_cfg)
    }

    /// [`Ppo::load_checkpoint`] from bytes [`Ppo::checkpoint_bytes`] made, with the same
    /// checks.
    pub fn from_checkpoint_bytes(
        bytes: Vec<u8>,
        expect_cfg: &PpoConfig,
    ) -> Result<(Self, serde_json::Value), PpoError> {
        expect_cfg.validate()?;
        let f = InFile::parse(
            Path::new(IN_MEMORY),
            bytes,
            CHECKPOINT_FORMAT,
            "astrodog PPO checkpoint",
        )?;
        Self::from_checkpoint(f, expect_cfg)
    }

    fn from_checkpoint(
        f: InFile,
        expect_cfg: &PpoConfig,
    ) -> Result<(Self, serde_json::Value), PpoError> {
        let path = f.path.clone();
        let path = path.as_path();
        let stored = f.meta("config")?;
        let expected = json(expect_cfg)?;
        if stored != expected {
            let stored: serde_json::Value = serde_json::from_str(stored)
                .map_err(|e| f.bad(format!("header `config` is not JSON: {e}")))?;
            let expected: serde_json::Value =
                serde_json::from_str(&expected).unwrap_or(serde_json::Value::Null);
            return Err(PpoError::ConfigMismatch {
                path: path.to_path_buf(),
                diff: config_diff(&stored, &expected),
            });
        }
        let obs_dim: usize = f.meta_parse("obs_dim")?;
        let act_dim: usize = f.meta_parse("act_dim")?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(f.bad("obs_dim and act_dim must be at least 1"));
        }
        let actor = MlpShape::new(obs_dim, &expect_cfg.actor_hidden, act_dim);
        let critic = MlpShape::new(obs_dim, &expect_cfg.critic_hidden, 1);
        let n = actor.n_params() + critic.n_params() + act_dim;
        let params = f.f32s("params", &[n])?;
        let m = f.f32s("adam.m", &[n])?;
        let v = f.f32s("adam.v", &[n])?;
        let mean = f.f64s("obs.mean", obs_dim)?;
        let var = f.f64s("obs.var", obs_dim)?;
        let count = f.f64s("obs.count", 1)?[0];
        let seed =
            unhex32(f.meta("rng_seed")?).ok_or_else(|| f.bad("header `rng_seed` is not valid"))?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(f.meta_parse("rng_stream")?);
        rng.set_word_pos(f.meta_parse("rng_word_pos")?);
        let extra: serde_json::Value = serde_json::from_str(f.meta("extra")?)
            .map_err(|e| f.bad(format!("header `extra` is not JSON: {e}")))?;
        let ppo = Ppo {
            cfg: expect_cfg.clone(),
            model: ActorCritic::from_params(actor, critic, params)?,
            adam: Adam {
                m,
                v,
                t: f.meta_parse("adam_steps")?,
            },
            normalizer: ObsNormalizer::from_parts(mean, var, count),
            rng,
            updates: f.meta_parse("updates")?,
            actor_frozen: false,
        };
        Ok((ppo, extra))
    }

    /// Writes the policy file atomically: the actor's layers (`actor.{l}.weight`, out x in,
    /// and `actor.{l}.bias`), `log_std`, and the normaliser's `obs_mean` and `obs_var`; the
    /// header holds `format` = [`POLICY_FORMAT`], the network's layout under `policy.*`, and
    /// every entry of `metadata` (observation and action layout, joint order, control rate,
    /// attitude encoding, training config, steps, wall time: whatever the caller records).
    pub fn export_policy(
        &self,
        path: &Path,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), PpoError> {
        let mut meta = HashMap::new();
        for (k, v) in metadata {
            if k == KEY_FORMAT || k == KEY_CHECKSUM || k.starts_with(POLICY_PREFIX) {
                return Err(PpoError::InvalidInput(format!(
                    "policy metadata key `{k}` is reserved"
                )));
            }
            meta.insert(k.clone(), v.clone());
        }
        let actor = self.model.actor_shape();
        let params = self.model.actor_params();
        let mut tensors = Vec::new();
        for l in 0..actor.layers() {
            let (i, o) = actor.layer_dims(l);
            tensors.push(f32_tensor(
                &format!("actor.{l}.weight"),
                &[o, i],
                &params[actor.weight_range(l)],
            ));
            tensors.push(f32_tensor(
                &format!("actor.{l}.bias"),
                &[o],
                &params[actor.bias_range(l)],
            ));
        }
        let a = self.act_dim();
        tensors.push(f32_tensor("log_std", &[a], self.model.log_std()));
        let to_f32 = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
        let od = self.obs_dim();
        tensors.push(f32_tensor(
            "obs_mean",
            &[od],
            &to_f32(self.normalizer.mean()),
        ));
        tensors.push(f32_tensor("obs_var", &[od], &to_f32(self.normalizer.var())));
        let layers = actor
            .sizes()
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(",");
        meta.extend([
            (KEY_FORMAT.to_string(), POLICY_FORMAT.to_string()),
            ("policy.actor_layers".into(), layers),
            ("policy.activation".into(), "tanh".into()),
            (
                "policy.obs_normalization".into(),
                self.cfg.normalize_observations.to_string(),
            ),
            ("policy.obs_clip".into(), OBS_CLIP.to_string()),
            ("policy.obs_epsilon".into(), OBS_EPSILON.to_string()),
        ]);
        write_atomic(path, &encode(path, &tensors, meta)?)
    }
}

/// A trained policy loaded from a policy file, for acting: the deterministic mean action by
/// default, a Gaussian sample on request. Inference runs on the calling thread.
#[derive(Debug, Clone)]
pub struct Policy {
    actor: MlpShape,
    params: Vec<f32>,
    log_std: Vec<f32>,
    /// `(shift, scale)` of the observation normaliser, when training normalised.
    normalizer: Option<(Vec<f32>, Vec<f32>)>,
    /// The normaliser's mean and variance as stored, for a warm start.
    obs_stats: (Vec<f32>, Vec<f32>),
    metadata: BTreeMap<String, String>,
}

impl Policy {
    /// Loads a policy file; refuses one that is missing, damaged or truncated, of another
    /// format version, or lacks a tensor or has one of the wrong shape.
    pub fn load(path: &Path) -> Result<Self, PpoError> {
        let f = InFile::read(path, POLICY_FORMAT, "astrodog policy file")?;
        let sizes: Vec<usize> = f
            .meta("policy.actor_layers")?
            .split(',')
            .map(|s| s.trim().parse::<usize>())
            .collect::<Result<_, _>>()
            .map_err(|_| f.bad("header `policy.actor_layers` is not a list of widths"))?;
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(f.bad("header `policy.actor_layers` needs at least two widths >= 1"));
        }
        let activation = f.meta("policy.activation")?;
        if activation != "tanh" {
            return Err(f.bad(format!("activation {activation:?} is not supported (tanh)")));
        }
        let normalize: bool = f.meta_parse("policy.obs_normalization")?;
        let clip: f32 = f.meta_parse("policy.obs_clip")?;
        let eps: f64 = f.meta_parse("policy.obs_epsilon")?;
        if clip != OBS_CLIP || eps != OBS_EPSILON {
            return Err(f.bad(format!(
                "observation clip {clip} / epsilon {eps} differ from this build's {OBS_CLIP} / {OBS_EPSILON}"
            )));
        }
        let (obs_dim, act_dim) = (sizes[0], sizes[sizes.len() - 1]);
        let actor = MlpShape::new(obs_dim, &sizes[1..sizes.len() - 1], act_dim);
        let mut params = vec![0.0f32; actor.n_params()];
        for l in 0..actor.layers() {
            let (i, o) = actor.layer_dims(l);
            params[actor.weight_range(l)]
                .copy_from_slice(&f.f32s(&format!("actor.{l}.weight"), &[o, i])?);
            params[actor.bias_range(l)].copy_from_slice(&f.f32s(&format!("actor.{l}.bias"), &[o])?);
        }
        let log_std = f.f32s("log_std", &[act_dim])?;
        let mean = f.f32s("obs_mean", &[obs_dim])?;
        let var = f.f32s("obs_var", &[obs_dim])?;
        if [&params, &log_std, &mean, &var]
            .iter()
            .any(|v| v.iter().any(|x| !x.is_finite()))
            || var.iter().any(|&v| v < 0.0)
        {
            return Err(f.bad("holds non-finite numbers or a negative variance"));
        }
        let metadata = f.meta.clone().into_iter().collect();
        Ok(Policy {
            actor,
            params,
            log_std,
            normalizer: normalize.then(|| normalizer_f32(&mean, &var)),
            obs_stats: (mean, var),
            metadata,
        })
    }

    /// The actor's flat parameters.
    pub(crate) fn actor_params(&self) -> &[f32] {
        &self.params
    }

    /// The actor's shape.
    pub(crate) fn actor_shape(&self) -> &MlpShape {
        &self.actor
    }

    /// The observation normaliser's mean and variance.
    pub(crate) fn obs_stats(&self) -> (&[f32], &[f32]) {
        (&self.obs_stats.0, &self.obs_stats.1)
    }

    /// `(shift, scale)` of the observation normaliser, when training normalised.
    pub(crate) fn normalizer(&self) -> Option<(&[f32], &[f32])> {
        self.normalizer
            .as_ref()
            .map(|(shift, scale)| (shift.as_slice(), scale.as_slice()))
    }

    /// A policy with arbitrary but fixed weights and statistics, for tests.
    #[cfg(test)]
    pub(crate) fn random_for_tests(
        obs: usize,
        hidden: &[usize],
        act: usize,
        normalize: bool,
    ) -> Self {
        let actor = MlpShape::new(obs, hidden, act);
        let params = (0..actor.n_params())
            .map(|k| ((k * 37 % 101) as f32 - 50.0) / 100.0)
            .collect();
        let mean: Vec<f32> = (0..obs).map(|k| k as f32 * 0.1).collect();
        let var: Vec<f32> = (0..obs).map(|k| 0.5 + k as f32).collect();
        Policy {
            actor,
            params,
            log_std: vec![-0.5; act],
            normalizer: normalize.then(|| normalizer_f32(&mean, &var)),
            obs_stats: (mean, var),
            metadata: BTreeMap::new(),
        }
    }

    /// Every entry of the file's header: the caller's metadata, `format` and `policy.*`.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.actor.input()
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.actor.output()
    }

    /// The state-independent log standard deviation.
    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }

    fn mean(&self, obs: &[f32], n: usize) -> Result<Vec<f32>, PpoError> {
        if obs.len() != n * self.obs_dim() {
            return Err(PpoError::Length {
                what: "observations".into(),
                expected: n * self.obs_dim(),
                got: obs.len(),
            });
        }
        if let Some(i) = obs.iter().position(|x| !x.is_finite()) {
            return Err(PpoError::InvalidInput(format!(
                "observations[{i}] = {} is not finite",
                obs[i]
            )));
        }
        let x = match &self.normalizer {
            Some((shift, scale)) => normalize_rows(obs, shift, scale),
            None => obs.to_vec(),
        };
        let mut out = Vec::new();
        self.actor.forward(&self.params, &x, n, None, &mut out);
        Ok(out)
    }

    /// The deterministic action (the Gaussian's mean) for `n` observations, batched. Raw:
    /// clip to [-1, 1] before sending it to the environment, as training did.
    pub fn act_mean(&self, obs: &[f32], n: usize) -> Result<Vec<f32>, PpoError> {
        self.mean(obs, n)
    }

    /// A sampled action for `n` observations, drawing from `rng`; equal to what
    /// [`Ppo::act`] draws from the same RNG state. Raw, like [`Policy::act_mean`].
    pub fn act_sample(
        &self,
        obs: &[f32],
        n: usize,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<Vec<f32>, PpoError> {
        let mean = self.mean(obs, n)?;
        Ok(sample_gaussian(&mean, &self.log_std, rng).0)
    }

    /// Log-probability of raw `actions` (`n * act_dim`) at `obs` under this policy.
    pub fn log_prob(&self, obs: &[f32], actions: &[f32], n: usize) -> Result<Vec<f32>, PpoError> {
        let mean = self.mean(obs, n)?;
        if actions.len() != mean.len() {
            return Err(PpoError::Length {
                what: "actions".into(),
                expected: mean.len(),
                got: actions.len(),
            });
        }
        Ok(gaussian_log_prob(actions, &mean, &self.log_std))
    }
}
