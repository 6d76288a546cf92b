//! astrodog's own training (its PPO, configs, checkpoints and policy files) driven from
//! Python, with the rollouts collected wherever the caller runs them: the Ray trainer of
//! `astrodog.distributed` keeps a [`Trainer`] on the driver and one [`RolloutWorker`] in
//! each Ray actor.
//!
//! One update: the driver sends [`Trainer::learner`]'s bytes to the workers; worker `w`
//! collects the environments [`Trainer::plan`] gives it with the random stream of
//! (seed, update, `w`), exactly as thread `w` of `astrodog train` does; the driver joins
//! the parts in worker order and updates ([`Trainer::apply`]). So a run with N workers is
//! bit for bit `astrodog train` with `run.threads = N`, wherever the workers run.

use std::path::PathBuf;
use std::time::Instant;

use astrodog_ppo::{Ppo, Rollout};
use astrodog_sim::{Robot, Scenario, NUM_JOINTS};
use astrodog_train::rollout::{assemble, collect_part, worker_bounds, RolloutPart, RolloutStats};
use astrodog_train::{TrainConfig, TrainOptions, UpdateRecord};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use serde::{Deserialize, Serialize};

use crate::{err, load_robot};

/// What a rollout worker needs of a run, sent as TOML text (exact for every float):
/// the config and its scenario as the driver read them, so that workers on other
/// machines need no copy of the files.
#[derive(Serialize, Deserialize)]
struct TaskSpec {
    config: TrainConfig,
    scenario: Scenario,
}

/// The driver of a training run: the learner, the metrics, the checkpoints and the policy
/// file, as `astrodog train` writes them into `out`.
#[pyclass(module = "astrodog._astrodog")]
pub struct Trainer {
    inner: Option<astrodog_train::Trainer>,
    /// When the current update's collection began (the last `learner` call).
    started: Option<Instant>,
}

impl Trainer {
    fn inner(&self) -> PyResult<&astrodog_train::Trainer> {
        self.inner
            .as_ref()
            .ok_or_else(|| err("the training run is finished"))
    }
}

#[pymethods]
impl Trainer {
    /// Opens the run of the training config `config` in the folder `out`: afresh, or
    /// `resume`d from its checkpoint; `force` moves a previous run aside; `steps`
    /// overrides the config's total.
    #[new]
    #[pyo3(signature = (config, out, steps = None, resume = false, force = false, urdf = None))]
    fn new(
        config: PathBuf,
        out: PathBuf,
        steps: Option<u64>,
        resume: bool,
        force: bool,
        urdf: Option<PathBuf>,
    ) -> PyResult<Self> {
        let robot = load_robot(urdf.as_deref())?;
        let opts = TrainOptions {
            config,
            steps,
            out,
            resume,
            force,
        };
        let inner = astrodog_train::Trainer::open(&opts, robot).map_err(err)?;
        Ok(Self {
            inner: Some(inner),
            started: None,
        })
    }

    /// What a `RolloutWorker` is built from: the config and scenario as TOML text.
    fn task(&self) -> PyResult<String> {
        let t = self.inner()?;
        let spec = TaskSpec {
            config: t.config().clone(),
            scenario: t.scenario().clone(),
        };
        toml::to_string(&spec).map_err(err)
    }

    /// The acting learner as bytes, for the workers; marks the start of the update (its
    /// rollout's wall time in the metrics counts from here).
    fn learner<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let bytes = self.inner()?.learner_bytes().map_err(err)?;
        self.started = Some(Instant::now());
        Ok(PyBytes::new(py, &bytes))
    }

    /// The environments of each of `workers` workers, as `(first, end)` ranges in
    /// worker order: `astrodog train`'s split over as many threads.
    fn plan(&self, workers: usize) -> PyResult<Vec<(usize, usize)>> {
        let envs = self.inner()?.config().run.envs;
        if workers == 0 || workers > envs {
            return Err(PyValueError::new_err(format!(
                "workers must be in [1, {envs}] (the config's run.envs), got {workers}"
            )));
        }
        let b = worker_bounds(envs, workers);
        Ok(b.windows(2).map(|w| (w[0], w[1])).collect())
    }

    /// One PPO update from the workers' parts, in worker order (as `RolloutWorker.collect`
    /// returned them): appends the metrics row, checkpoints when due, returns the row.
    fn apply<'py>(
        &mut self,
        py: Python<'py>,
        parts: Vec<Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let started = self
            .started
            .take()
            .ok_or_else(|| err("apply: call learner() first, then collect with its bytes"))?;
        let inner = self
            .inner
            .as_mut()
            .ok_or_else(|| err("the training run is finished"))?;
        let parts: Vec<RolloutPart> = parts.iter().map(part_from_dict).collect::<PyResult<_>>()?;
        let (rollout, mut stats) = assemble(&parts, inner.config()).map_err(err)?;
        stats.wall_s = started.elapsed().as_secs_f64();
        let workers = parts.len();
        let rec = py
            .detach(|| inner.apply(&rollout, &stats, started, workers))
            .map_err(err)?;
        record_dict(py, &rec)
    }

    /// Saves the checkpoint and the policy file; returns `steps`, `updates`, `wall_s`,
    /// `interrupted` and `policy` (its path). The run is closed after.
    #[pyo3(signature = (interrupted = false))]
    fn finish<'py>(&mut self, py: Python<'py>, interrupted: bool) -> PyResult<Bound<'py, PyDict>> {
        let inner = self
            .inner
            .take()
            .ok_or_else(|| err("the training run is finished"))?;
        let s = inner.finish(interrupted).map_err(err)?;
        let d = PyDict::new(py);
        d.set_item("steps", s.steps)?;
        d.set_item("updates", s.updates)?;
        d.set_item("wall_s", s.wall_s)?;
        d.set_item("interrupted", s.interrupted)?;
        d.set_item("policy", s.policy)?;
        Ok(d)
    }

    /// Whether the run has trained its steps.
    #[getter]
    fn done(&self) -> PyResult<bool> {
        Ok(self.inner()?.done())
    }

    /// Updates done (the index of the next rollout's random streams).
    #[getter]
    fn update(&self) -> PyResult<u64> {
        Ok(self.inner()?.update())
    }

    /// Steps trained so far.
    #[getter]
    fn steps(&self) -> PyResult<u64> {
        Ok(self.inner()?.steps())
    }

    /// Steps the run trains for.
    #[getter]
    fn total_steps(&self) -> PyResult<u64> {
        Ok(self.inner()?.total_steps())
    }

    /// The config's `run.envs`.
    #[getter]
    fn num_envs(&self) -> PyResult<usize> {
        Ok(self.inner()?.config().run.envs)
    }
}

/// Collects rollout parts of a run for its driver: built from `Trainer.task()`.
#[pyclass(module = "astrodog._astrodog")]
pub struct RolloutWorker {
    robot: Robot,
    config: TrainConfig,
    scenario: Scenario,
}

#[pymethods]
impl RolloutWorker {
    /// A worker for the run `task` describes (the text of `Trainer.task()`).
    #[new]
    #[pyo3(signature = (task, urdf = None))]
    fn new(task: &str, urdf: Option<PathBuf>) -> PyResult<Self> {
        let spec: TaskSpec = toml::from_str(task)
            .map_err(|e| err(format!("not a task from Trainer.task(): {e}")))?;
        Ok(Self {
            robot: load_robot(urdf.as_deref())?,
            config: spec.config,
            scenario: spec.scenario,
        })
    }

    /// Worker `worker`'s part of update `update`'s rollout over the environments
    /// `[first, end)`, acted by the learner `learner` (bytes of `Trainer.learner()`), with
    /// the GIL released: arrays `obs` `[steps, envs, obs]`, `actions` `[steps, envs, 12]`,
    /// `log_probs`, `values`, `rewards`, `dones`, `bootstrap` `[steps, envs]`,
    /// `last_values` `[envs]`, and `stats` (episodes, returns, successes, timings).
    fn collect<'py>(
        &self,
        py: Python<'py>,
        learner: &[u8],
        update: u64,
        worker: u64,
        first: usize,
        end: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        if first >= end {
            return Err(PyValueError::new_err(format!(
                "empty environment range [{first}, {end})"
            )));
        }
        let bytes = learner.to_vec();
        let part = py
            .detach(|| {
                let (ppo, _) = Ppo::from_checkpoint_bytes(bytes, &self.config.ppo)
                    .map_err(|e| e.to_string())?;
                collect_part(
                    &ppo,
                    &self.robot,
                    &self.scenario,
                    &self.config,
                    update,
                    worker,
                    first..end,
                )
                .map_err(|e| e.to_string())
            })
            .map_err(err)?;
        part_dict(py, part)
    }
}

fn part_dict(py: Python<'_>, p: RolloutPart) -> PyResult<Bound<'_, PyDict>> {
    let r = p.transitions;
    let (steps, n) = (r.steps, r.envs);
    let d = PyDict::new(py);
    d.set_item("envs", n)?;
    d.set_item(
        "obs",
        PyArray1::from_vec(py, r.obs).reshape([steps, n, r.obs_dim])?,
    )?;
    d.set_item(
        "actions",
        PyArray1::from_vec(py, r.actions).reshape([steps, n, r.act_dim])?,
    )?;
    for (key, v) in [
        ("log_probs", r.log_probs),
        ("values", r.values),
        ("rewards", r.rewards),
        ("bootstrap", r.bootstrap),
    ] {
        d.set_item(key, PyArray1::from_vec(py, v).reshape([steps, n])?)?;
    }
    d.set_item(
        "dones",
        PyArray1::from_vec(py, r.dones).reshape([steps, n])?,
    )?;
    d.set_item("last_values", PyArray1::from_vec(py, r.last_values))?;
    let s = &p.stats;
    let stats = PyDict::new(py);
    stats.set_item("episodes", s.episodes)?;
    stats.set_item("return_sum", s.return_sum)?;
    stats.set_item("successes", s.successes)?;
    stats.set_item("final_error_sum", s.final_error_sum)?;
    stats.set_item("blowups", s.blowups)?;
    stats.set_item("physics_s", s.physics_s)?;
    stats.set_item("inference_s", s.inference_s)?;
    stats.set_item("wall_s", s.wall_s)?;
    d.set_item("stats", stats)?;
    Ok(d)
}

fn array<T: numpy::Element + Copy>(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<T>> {
    let item = d
        .get_item(key)?
        .ok_or_else(|| PyValueError::new_err(format!("rollout part without `{key}`")))?;
    let a: PyReadonlyArrayDyn<'_, T> = item.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "rollout part: `{key}` is not an array of the dtype collect() gives"
        ))
    })?;
    Ok(a.as_array().iter().copied().collect())
}

fn part_from_dict(d: &Bound<'_, PyDict>) -> PyResult<RolloutPart> {
    let get = |key: &str| {
        d.get_item(key)?
            .ok_or_else(|| PyValueError::new_err(format!("rollout part without `{key}`")))
    };
    let stats = get("stats")?;
    let stats = stats.cast::<PyDict>()?;
    let stat = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        stats
            .get_item(key)?
            .ok_or_else(|| PyValueError::new_err(format!("rollout part stats without `{key}`")))
    };
    let envs: usize = get("envs")?.extract()?;
    let (obs, rewards) = (array::<f32>(d, "obs")?, array::<f32>(d, "rewards")?);
    let steps = rewards.len() / envs.max(1);
    let obs_dim = obs.len() / (steps * envs).max(1);
    Ok(RolloutPart {
        transitions: Rollout {
            envs,
            steps,
            obs_dim,
            act_dim: NUM_JOINTS,
            obs,
            actions: array(d, "actions")?,
            log_probs: array(d, "log_probs")?,
            values: array(d, "values")?,
            rewards,
            dones: array(d, "dones")?,
            bootstrap: array(d, "bootstrap")?,
            last_values: array(d, "last_values")?,
        },
        stats: RolloutStats {
            episodes: stat("episodes")?.extract()?,
            return_sum: stat("return_sum")?.extract()?,
            successes: stat("successes")?.extract()?,
            final_error_sum: stat("final_error_sum")?.extract()?,
            blowups: stat("blowups")?.extract()?,
            physics_s: stat("physics_s")?.extract()?,
            inference_s: stat("inference_s")?.extract()?,
            wall_s: stat("wall_s")?.extract()?,
        },
    })
}

/// A metrics row as a dict, keyed like `metrics.csv`'s columns.
fn record_dict<'py>(py: Python<'py>, r: &UpdateRecord) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let value = serde_json::to_value(r).map_err(err)?;
    if let serde_json::Value::Object(m) = value {
        for (k, v) in m {
            match v {
                serde_json::Value::Number(x) if x.is_u64() => d.set_item(k, x.as_u64())?,
                serde_json::Value::Number(x) => d.set_item(k, x.as_f64())?,
                // serde_json writes a non-finite float (an undefined explained variance) as null
                serde_json::Value::Null => d.set_item(k, f64::NAN)?,
                other => d.set_item(k, other.to_string())?,
            }
        }
    }
    Ok(d)
}
