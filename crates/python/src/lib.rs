//! `astrodog._astrodog`: astrodog's MDP and runner for Python, through PyO3.
//!
//! - [`Env`]: one environment of a training config's task ([`MdpEnv`], the trainer's
//!   own), seeded like the trainer (`ChaCha8Rng::seed_from_u64`).
//! - [`VecEnv`]: N of them stepped in one call on every core with the GIL released,
//!   each with its own random stream, so a seeded run does not depend on the thread
//!   count; finished episodes reset in the same step (their last observation is
//!   returned beside the new one).
//! - [`run`]: one episode through the one runner ([`run_stepper`]), driven by a
//!   policy file, a script, the zero policy or a Python callable; optionally written as
//!   DESIGN.md's trajectory JSON.
//! - [`Policy`]: a policy file's mean action, and its ONNX export.
//! - [`Flight`]: a scenario and a policy for another simulator (the MuJoCo sim-to-sim
//!   script): the start, the observation built by astrodog's code, the joint targets.
//! - [`reference_rollout`]: the Rust env stepped in a Rust loop, the yardstick of the
//!   package's bit-for-bit test.
//! - [`training::Trainer`] and [`training::RolloutWorker`]: astrodog's own training with
//!   the rollouts collected elsewhere (the Ray trainer of `astrodog.distributed`).
//!
//! `python/astrodog/` wraps these in `gymnasium.Env` and `gymnasium.vector.VectorEnv`.
//! Errors are raised as `astrodog.AstrodogError` with the CLI's one-line message.

use std::path::{Path, PathBuf};
use std::sync::Arc;

mod training;

use astrodog_env::{
    run_stepper, Controller, EpisodeSummary, FrameSink, MdpEnv, RewardConfig, RewardTerms, Sensed,
    StepRecord, Stepper, TaskConfig, TrajectoryWriter,
};
use astrodog_sim::{Fidelity, Robot, Scenario, Sim, JOINT_NAMES, NUM_JOINTS};
use astrodog_train::{build_controller, ControllerSpec, TrainConfig};
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

create_exception!(
    _astrodog,
    AstrodogError,
    PyException,
    "What astrodog refused or could not do, in the CLI's one-line words."
);

fn err(e: impl std::fmt::Display) -> PyErr {
    AstrodogError::new_err(astrodog_sim::one_line(&e.to_string()))
}

/// The robot: a URDF file, or the shipped A1 (`urdf/a1.urdf`, built in).
fn load_robot(urdf: Option<&Path>) -> PyResult<Robot> {
    match urdf {
        Some(p) => Robot::from_file(p).map_err(err),
        None => Ok(Robot::a1()),
    }
}

/// A training config's task: what every environment of it shares.
struct Task {
    robot: Robot,
    scenario: Scenario,
    task: TaskConfig,
    reward: RewardConfig,
    obs_len: usize,
    max_steps: usize,
    text: String,
}

impl Task {
    fn load(config: &Path, urdf: Option<&Path>) -> PyResult<Arc<Self>> {
        let loaded = TrainConfig::load(config).map_err(err)?;
        let robot = load_robot(urdf)?;
        let task = loaded.config.task;
        Ok(Arc::new(Self {
            obs_len: task.observation().len(),
            max_steps: loaded.scenario.num_steps().min(task.max_steps),
            robot,
            scenario: loaded.scenario,
            reward: loaded.config.reward,
            task,
            text: loaded.text,
        }))
    }

    fn env(&self, rng: &mut ChaCha8Rng) -> PyResult<MdpEnv> {
        MdpEnv::new(&self.robot, &self.scenario, &self.task, &self.reward, rng).map_err(err)
    }

    /// Control steps per decision.
    fn decimation(&self) -> usize {
        self.task.decimation.max(1)
    }

    /// Decisions per second.
    fn decision_hz(&self) -> f64 {
        self.scenario.control_hz / self.decimation() as f64
    }

    /// The observation's bounds as NumPy arrays.
    fn bounds<'py>(&self, py: Python<'py>) -> Bounds<'py> {
        let (lo, hi) = self.task.observation().bounds(&self.robot);
        (PyArray1::from_vec(py, lo), PyArray1::from_vec(py, hi))
    }
}

/// `(low, high)` of every observation value.
type Bounds<'py> = (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>);

fn check_action(a: &[f32]) -> PyResult<()> {
    if a.len() != NUM_JOINTS {
        return Err(PyValueError::new_err(format!(
            "an action has {NUM_JOINTS} values (one per joint), got {}",
            a.len()
        )));
    }
    if let Some(k) = a.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "action value {k} ({}) is not finite",
            JOINT_NAMES[k]
        )));
    }
    Ok(())
}

/// The reward terms as a dict of floats (the names of a trajectory's `reward`).
fn terms_dict<'py>(py: Python<'py>, r: &RewardTerms) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in r.to_map() {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// One step's outcome of one environment, as `info` reports it.
#[derive(Clone, Copy, Default)]
struct Outcome {
    reward: RewardTerms,
    terminated: bool,
    truncated: bool,
    blew_up: bool,
    attitude_error_deg: [f64; 3],
    self_collision: bool,
    t: f64,
}

fn step_env(env: &mut MdpEnv, action: &[f32]) -> Outcome {
    let out = env.step(action);
    Outcome {
        reward: out.reward,
        // a physics blow-up ends the episode in a state no policy can act from; so does
        // the landing of a policy that observes the time left to it
        terminated: out.done && !out.truncated,
        truncated: out.truncated,
        blew_up: out.blew_up,
        attitude_error_deg: env.attitude_error_deg(),
        self_collision: !env.sim().self_contacts().is_empty(),
        t: env.sim().time(),
    }
}

fn info_dict<'py>(py: Python<'py>, o: &Outcome) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item(
        "attitude_error_deg",
        PyArray1::from_slice(py, &o.attitude_error_deg),
    )?;
    d.set_item("reward_terms", terms_dict(py, &o.reward)?)?;
    d.set_item("self_collision", o.self_collision)?;
    d.set_item("blew_up", o.blew_up)?;
    d.set_item("t", o.t)?;
    Ok(d)
}

/// One environment of a training config's task: reset draws an episode (start,
/// target, joints, tumble, perturbation) from the environment's random stream, step
/// applies one normalised action for one decision (`decimation` control steps).
#[pyclass(module = "astrodog._astrodog")]
pub struct Env {
    task: Arc<Task>,
    env: Option<MdpEnv>,
    rng: ChaCha8Rng,
}

#[pymethods]
impl Env {
    /// An environment of the training config `config` (`urdf`: another robot file).
    #[new]
    #[pyo3(signature = (config, urdf = None))]
    fn new(config: PathBuf, urdf: Option<PathBuf>) -> PyResult<Self> {
        Ok(Self {
            task: Task::load(&config, urdf.as_deref())?,
            env: None,
            rng: ChaCha8Rng::seed_from_u64(rand::random()),
        })
    }

    /// Starts an episode: with `seed`, a new random stream seeded as the trainer seeds
    /// its own; without, the next episode of the current stream. Returns the
    /// observation and an info dict.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        match self.env.as_mut() {
            Some(env) if seed.is_none() => env.reset(&mut self.rng).map_err(err)?,
            _ => self.env = Some(self.task.env(&mut self.rng)?),
        }
        let env = self.env.as_mut().expect("just set");
        let mut obs = vec![0.0f32; self.task.obs_len];
        env.observe(&mut obs);
        let info = PyDict::new(py);
        info.set_item("start_deg", PyArray1::from_slice(py, &env.start_deg))?;
        info.set_item("target_deg", PyArray1::from_slice(py, &env.target_deg))?;
        info.set_item(
            "attitude_error_deg",
            PyArray1::from_slice(py, &env.attitude_error_deg()),
        )?;
        Ok((PyArray1::from_vec(py, obs), info))
    }

    /// One decision: `(observation, reward, terminated, truncated, info)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f32>>,
        f64,
        bool,
        bool,
        Bound<'py, PyDict>,
    )> {
        let a = action
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        check_action(a)?;
        let env = self
            .env
            .as_mut()
            .ok_or_else(|| AstrodogError::new_err("step before reset: call reset() first"))?;
        let o = py.detach(|| step_env(env, a));
        let mut obs = vec![0.0f32; self.task.obs_len];
        env.observe(&mut obs);
        let info = info_dict(py, &o)?;
        Ok((
            PyArray1::from_vec(py, obs),
            o.reward.total,
            o.terminated,
            o.truncated,
            info,
        ))
    }

    /// Length of an observation.
    #[getter]
    fn observation_len(&self) -> usize {
        self.task.obs_len
    }

    /// What an observation holds, in order.
    #[getter]
    fn observation_layout(&self) -> String {
        self.task.task.observation().layout()
    }

    /// Bounds `(low, high)` of every observation value (for a `Box` space).
    #[getter]
    fn observation_bounds<'py>(&self, py: Python<'py>) -> Bounds<'py> {
        self.task.bounds(py)
    }

    /// The config's text as written.
    #[getter]
    fn config_text(&self) -> String {
        self.task.text.clone()
    }

    /// Decisions per second (the scenario's control rate over the decimation).
    #[getter]
    fn decision_hz(&self) -> f64 {
        self.task.decision_hz()
    }

    /// Control steps per decision.
    #[getter]
    fn decimation(&self) -> usize {
        self.task.decimation()
    }

    /// Control steps of an episode (it is truncated there, or, for a task that observes
    /// the time left, it ends there: the landing).
    #[getter]
    fn max_steps(&self) -> usize {
        self.task.max_steps
    }
}

/// N environments of one task stepped together in Rust, on every core.
#[pyclass(module = "astrodog._astrodog")]
pub struct VecEnv {
    task: Arc<Task>,
    members: Vec<Member>,
    /// Gymnasium's next-step autoreset (the call after an episode's end resets its
    /// environment instead of stepping it) instead of same-step.
    next_step: bool,
    /// Threads a call steps the environments on (the calling one and `threads - 1` more).
    threads: usize,
    /// `step` calls, and seconds in their parallel part and in the rest of them.
    calls: u64,
    parallel_s: f64,
    serial_s: f64,
}

/// One environment of a vector env: its MDP, its random stream, and (next-step
/// autoreset) whether its episode ended at the last call, so that this one resets it.
struct Member {
    env: MdpEnv,
    rng: ChaCha8Rng,
    pending_reset: bool,
}

/// What a vector step hands back per environment, before it becomes NumPy arrays.
struct Slot {
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    outcome: Outcome,
    reset_error: Option<String>,
}

#[pymethods]
impl VecEnv {
    /// `num_envs` environments of the training config `config`, stepped on `threads`
    /// threads (default: every core). Environment i is seeded `seed + i` at a seeded
    /// reset, so it plays the episodes `Env` plays after `reset(seed=seed + i)`.
    /// `autoreset`: `"same_step"` (an ended episode's environment starts the next in the
    /// same call) or `"next_step"` (in the next call, which ignores its action and
    /// returns the new episode's first observation with reward 0).
    #[new]
    #[pyo3(signature = (config, num_envs, threads = None, urdf = None, autoreset = "same_step"))]
    fn new(
        config: PathBuf,
        num_envs: usize,
        threads: Option<usize>,
        urdf: Option<PathBuf>,
        autoreset: &str,
    ) -> PyResult<Self> {
        let next_step = match autoreset {
            "same_step" => false,
            "next_step" => true,
            other => {
                return Err(PyValueError::new_err(format!(
                    "autoreset must be \"same_step\" or \"next_step\", got {other:?}"
                )))
            }
        };
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let task = Task::load(&config, urdf.as_deref())?;
        let threads = match threads {
            Some(0) => return Err(PyValueError::new_err("threads must be at least 1")),
            Some(t) => t,
            None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        };
        let members = (0..num_envs)
            .map(|_| {
                let mut rng = ChaCha8Rng::seed_from_u64(rand::random());
                Ok(Member {
                    env: task.env(&mut rng)?,
                    rng,
                    pending_reset: false,
                })
            })
            .collect::<PyResult<_>>()?;
        Ok(Self {
            task,
            members,
            next_step,
            threads,
            calls: 0,
            parallel_s: 0.0,
            serial_s: 0.0,
        })
    }

    /// Starts an episode in every environment (seeded `seed + i`, or the next of each
    /// stream); returns observations `[N, obs]` and an info dict of arrays.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyDict>)> {
        let n = self.members.len();
        if let Some(s) = seed {
            for (i, m) in self.members.iter_mut().enumerate() {
                m.rng = ChaCha8Rng::seed_from_u64(s.wrapping_add(i as u64));
            }
        }
        let task = self.task.clone();
        let members = &mut self.members;
        let result: PyResult<()> = py.detach(|| {
            for_groups(self.threads, members, &[], |m, _| {
                m.pending_reset = false;
                if seed.is_some() {
                    m.env = task.env(&mut m.rng)?;
                    Ok(())
                } else {
                    m.env.reset(&mut m.rng).map_err(err)
                }
            })
            .into_iter()
            .collect()
        });
        result?;
        let obs_len = self.task.obs_len;
        let mut obs = vec![0.0f32; n * obs_len];
        let mut start = Vec::with_capacity(n * 3);
        let mut target = Vec::with_capacity(n * 3);
        for (i, m) in self.members.iter_mut().enumerate() {
            m.env.observe(&mut obs[i * obs_len..(i + 1) * obs_len]);
            start.extend_from_slice(&m.env.start_deg);
            target.extend_from_slice(&m.env.target_deg);
        }
        let info = PyDict::new(py);
        info.set_item("start_deg", rows(py, start, 3)?)?;
        info.set_item("target_deg", rows(py, target, 3)?)?;
        Ok((rows(py, obs, obs_len)?, info))
    }

    /// One decision in every environment, in parallel: `(obs, rewards, terminated,
    /// truncated, final_obs, info)`. Where an episode ended, its environment has
    /// already started the next: `obs` is the new episode's first observation and
    /// `final_obs` the ended one's last (elsewhere `final_obs` repeats `obs`).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyDict>,
    )> {
        let entered = std::time::Instant::now();
        let n = self.members.len();
        let shape = actions.shape();
        if shape != [n, NUM_JOINTS] {
            return Err(PyValueError::new_err(format!(
                "actions must have shape ({n}, {NUM_JOINTS}), got {shape:?}"
            )));
        }
        let a = actions
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        for row in a.chunks(NUM_JOINTS) {
            check_action(row)?;
        }
        let obs_len = self.task.obs_len;
        let (members, next_step) = (&mut self.members, self.next_step);
        let parallel = std::time::Instant::now();
        let slots: Vec<Slot> = py.detach(|| {
            for_groups(self.threads, members, a, |m, action| {
                step_slot(m, action, obs_len, next_step)
            })
        });
        let parallel_s = parallel.elapsed().as_secs_f64();
        if let Some(e) = slots.iter().find_map(|s| s.reset_error.clone()) {
            return Err(err(e));
        }
        let mut obs = Vec::with_capacity(n * obs_len);
        let mut final_obs = Vec::with_capacity(n * obs_len);
        let mut err_deg = Vec::with_capacity(n * 3);
        for s in &slots {
            obs.extend_from_slice(&s.obs);
            final_obs.extend_from_slice(&s.final_obs);
            err_deg.extend_from_slice(&s.outcome.attitude_error_deg);
        }
        let col = |f: &dyn Fn(&Outcome) -> f64| -> Vec<f64> {
            slots.iter().map(|s| f(&s.outcome)).collect()
        };
        let info = PyDict::new(py);
        info.set_item("attitude_error_deg", rows(py, err_deg, 3)?)?;
        let terms = PyDict::new(py);
        let maps: Vec<_> = slots.iter().map(|s| s.outcome.reward.to_map()).collect();
        for name in maps[0].keys() {
            let v: Vec<f64> = maps.iter().map(|m| m[name]).collect();
            terms.set_item(name, PyArray1::from_vec(py, v))?;
        }
        info.set_item("reward_terms", terms)?;
        info.set_item(
            "self_collision",
            PyArray1::from_vec(py, slots.iter().map(|s| s.outcome.self_collision).collect()),
        )?;
        info.set_item("t", PyArray1::from_vec(py, col(&|o| o.t)))?;
        let out = (
            rows(py, obs, obs_len)?,
            PyArray1::from_vec(py, col(&|o| o.reward.total)),
            PyArray1::from_vec(py, slots.iter().map(|s| s.outcome.terminated).collect()),
            PyArray1::from_vec(py, slots.iter().map(|s| s.outcome.truncated).collect()),
            rows(py, final_obs, obs_len)?,
            info,
        );
        self.calls += 1;
        self.parallel_s += parallel_s;
        self.serial_s += entered.elapsed().as_secs_f64() - parallel_s;
        Ok(out)
    }

    /// Where `step`'s time went since the environment was made: `calls`, `parallel_s`
    /// (the environments stepping on their threads) and `serial_s` (the rest of the calls:
    /// checking actions, gathering results, building the NumPy arrays and dicts).
    fn timings(&self) -> std::collections::BTreeMap<&'static str, f64> {
        std::collections::BTreeMap::from([
            ("calls", self.calls as f64),
            ("parallel_s", self.parallel_s),
            ("serial_s", self.serial_s),
        ])
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.members.len()
    }

    /// Threads a step call uses.
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    /// Control steps per decision.
    #[getter]
    fn decimation(&self) -> usize {
        self.task.decimation()
    }

    /// Length of an observation.
    #[getter]
    fn observation_len(&self) -> usize {
        self.task.obs_len
    }

    /// Bounds `(low, high)` of every observation value (for a `Box` space).
    #[getter]
    fn observation_bounds<'py>(&self, py: Python<'py>) -> Bounds<'py> {
        self.task.bounds(py)
    }

    /// Decisions per second.
    #[getter]
    fn decision_hz(&self) -> f64 {
        self.task.decision_hz()
    }
}

/// One environment's decision, and its reset where the episode ended (same-step), or
/// (next-step) its reset alone where the episode ended at the last call.
fn step_slot(m: &mut Member, action: &[f32], obs_len: usize, next_step: bool) -> Slot {
    let (env, rng) = (&mut m.env, &mut m.rng);
    if m.pending_reset {
        m.pending_reset = false;
        let reset_error = env.reset(rng).err().map(|e| e.to_string());
        let mut obs = vec![0.0f32; obs_len];
        env.observe(&mut obs);
        let outcome = Outcome {
            attitude_error_deg: env.attitude_error_deg(),
            self_collision: !env.sim().self_contacts().is_empty(),
            t: env.sim().time(),
            ..Outcome::default()
        };
        return Slot {
            final_obs: obs.clone(),
            obs,
            outcome,
            reset_error,
        };
    }
    let outcome = step_env(env, action);
    let mut final_obs = vec![0.0f32; obs_len];
    env.observe(&mut final_obs);
    let mut reset_error = None;
    let done = outcome.terminated || outcome.truncated;
    let obs = if done && !next_step {
        reset_error = env.reset(rng).err().map(|e| e.to_string());
        let mut o = vec![0.0f32; obs_len];
        env.observe(&mut o);
        o
    } else {
        m.pending_reset = done;
        final_obs.clone()
    };
    Slot {
        obs,
        final_obs,
        outcome,
        reset_error,
    }
}

/// `f` on every environment with its random stream and its action row (`actions` may
/// be empty), in fixed contiguous groups: group 0 on the calling thread, each other on
/// a thread of its own for this call. Results in environment order.
///
/// Measured on this 2-core machine (release build, `python/examples/throughput.py`):
/// through a rayon pool, whose idle workers spin between calls and while the other
/// finishes, one thread made 7,300 to 8,300 control steps/s and two 11,500 to 12,100;
/// on the calling thread 9,900 to 10,100, and fixed groups on threads of their own
/// 10,700 to 13,900; environments taken one by one from a shared counter (moving between
/// threads) 10,700 to 11,800.
fn for_groups<R: Send>(
    threads: usize,
    members: &mut [Member],
    actions: &[f32],
    f: impl Fn(&mut Member, &[f32]) -> R + Sync,
) -> Vec<R> {
    let n = members.len();
    let w = threads.min(n).max(1);
    let row = |i: usize| {
        if actions.is_empty() {
            &actions[..0]
        } else {
            &actions[i * NUM_JOINTS..(i + 1) * NUM_JOINTS]
        }
    };
    let run = |first: usize, part: &mut [Member]| -> Vec<R> {
        part.iter_mut()
            .enumerate()
            .map(|(i, m)| f(m, row(first + i)))
            .collect()
    };
    std::thread::scope(|s| {
        let mut rest = members;
        let mut groups = Vec::with_capacity(w);
        for k in 0..w {
            let len = (k + 1) * n / w - k * n / w;
            let (part, tail) = rest.split_at_mut(len);
            groups.push((k * n / w, part));
            rest = tail;
        }
        let mut groups = groups.into_iter();
        let (first, part0) = groups.next().expect("at least one group");
        let run = &run;
        let handles: Vec<_> = groups
            .map(|(start, part)| s.spawn(move || run(start, part)))
            .collect();
        let mut out = run(first, part0);
        for h in handles {
            match h.join() {
                Ok(part) => out.extend(part),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        out
    })
}

/// A row-major `[len / cols, cols]` array.
fn rows<T: numpy::Element>(
    py: Python<'_>,
    v: Vec<T>,
    cols: usize,
) -> PyResult<Bound<'_, PyArray2<T>>> {
    let n = v.len() / cols.max(1);
    PyArray1::from_vec(py, v)
        .reshape([n, cols])
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The Rust env stepped in a Rust loop: `MdpEnv::new` on a `ChaCha8Rng` seeded `seed`
/// (as `Env.reset(seed=seed)`), then each row of `actions`, stopping where the episode
/// ends. Returns observations `[steps + 1, obs]`, rewards, terminated and truncated.
#[pyfunction]
#[allow(clippy::type_complexity)]
#[pyo3(signature = (config, seed, actions, urdf = None))]
fn reference_rollout<'py>(
    py: Python<'py>,
    config: PathBuf,
    seed: u64,
    actions: PyReadonlyArray2<'py, f32>,
    urdf: Option<PathBuf>,
) -> PyResult<(
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
)> {
    let task = Task::load(&config, urdf.as_deref())?;
    if actions.shape()[1] != NUM_JOINTS {
        return Err(PyValueError::new_err(format!(
            "actions must have {NUM_JOINTS} columns"
        )));
    }
    let a = actions
        .as_slice()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut env = task.env(&mut rng)?;
    let n = task.obs_len;
    let mut obs = vec![0.0f32; n];
    env.observe(&mut obs);
    let (mut rewards, mut terminated, mut truncated) = (Vec::new(), Vec::new(), Vec::new());
    for row in a.chunks(NUM_JOINTS) {
        let out = env.step(row);
        let k = obs.len();
        obs.resize(k + n, 0.0);
        env.observe(&mut obs[k..]);
        rewards.push(out.reward.total);
        terminated.push(out.done && !out.truncated);
        truncated.push(out.truncated);
        if out.done {
            break;
        }
    }
    Ok((
        rows(py, obs, n)?,
        PyArray1::from_vec(py, rewards),
        PyArray1::from_vec(py, terminated),
        PyArray1::from_vec(py, truncated),
    ))
}

/// A Python callable as a controller: `f(sensed: dict) -> targets` (12 joint angles,
/// rad). The first error it raises is kept and raised by [`run`]; the targets then hold.
struct PyController {
    f: Py<PyAny>,
    hold: [f64; NUM_JOINTS],
    decimation: usize,
    error: Option<PyErr>,
}

impl PyController {
    fn call(&mut self, s: &Sensed) -> PyResult<[f64; NUM_JOINTS]> {
        Python::attach(|py| {
            let d = PyDict::new(py);
            d.set_item("t", s.t)?;
            d.set_item("q", PyArray1::from_slice(py, &s.q))?;
            d.set_item("qd", PyArray1::from_slice(py, &s.qd))?;
            let q = s.attitude.quaternion();
            d.set_item("quat_wxyz", PyArray1::from_slice(py, &[q.w, q.i, q.j, q.k]))?;
            d.set_item(
                "body_rate",
                PyArray1::from_slice(py, s.body_rate.as_slice()),
            )?;
            let out = self.f.call1(py, (d,))?;
            let v: Vec<f64> = out.extract(py)?;
            let t: [f64; NUM_JOINTS] = v.try_into().map_err(|v: Vec<f64>| {
                PyValueError::new_err(format!(
                    "a controller returns {NUM_JOINTS} joint targets, this one returned {}",
                    v.len()
                ))
            })?;
            Ok(t)
        })
    }
}

impl Controller for PyController {
    fn targets(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS] {
        if self.error.is_none() {
            match self.call(sensed) {
                Ok(t) => self.hold = t,
                Err(e) => self.error = Some(e),
            }
        }
        self.hold
    }

    fn describe(&self) -> String {
        "python controller".into()
    }

    fn decimation(&self) -> usize {
        self.decimation
    }
}

/// Every frame's main fields, gathered for NumPy.
#[derive(Default)]
struct Frames {
    t: Vec<f64>,
    quat_wxyz: Vec<f64>,
    euler_deg: Vec<f64>,
    base_pos: Vec<f64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
    targets: Vec<f64>,
    reward: Vec<f64>,
    self_collision: Vec<bool>,
}

impl FrameSink for Frames {
    fn frame(&mut self, _sim: &Sim, rec: &StepRecord<'_>) -> astrodog_sim::Result<()> {
        let f = rec.frame;
        self.t.push(f.t);
        self.quat_wxyz.extend_from_slice(&f.quat_wxyz);
        self.euler_deg.extend_from_slice(&f.euler_deg);
        self.base_pos.extend_from_slice(&f.base_pos);
        self.q.extend_from_slice(&f.q);
        self.qd.extend_from_slice(&f.qd);
        self.tau.extend_from_slice(&f.tau);
        self.targets.extend_from_slice(&f.targets);
        self.reward
            .push(rec.reward.get("total").copied().unwrap_or(0.0));
        self.self_collision.push(!f.self_collisions.is_empty());
        Ok(())
    }
}

fn summary_dict<'py>(py: Python<'py>, s: &EpisodeSummary) -> PyResult<Bound<'py, PyAny>> {
    // through JSON, so the keys and values are exactly the trajectory file's summary
    let text = serde_json::to_string(s).map_err(err)?;
    py.import("json")?.call_method1("loads", (text,))
}

/// What drives an episode of [`run`]: a controller the CLI can build, or a callable.
enum Driver {
    Built(Box<dyn Controller + Send>),
    Python(PyController),
}

impl Driver {
    fn controller(&mut self) -> &mut (dyn Controller + Send) {
        match self {
            Driver::Built(c) => c.as_mut(),
            Driver::Python(c) => c,
        }
    }
}

/// One episode of a scenario through the one runner: driven by `policy` (a policy
/// file, or "zero"), `script` (a script file) or `controller` (a Python callable
/// `f(sensed) -> 12 targets`, asked every `decimation` control steps), in `fidelity`
/// ("fast" or "accurate", default the scenario's). With `out`, the trajectory JSON of
/// DESIGN.md is written there (as `astrodog run --out`). Returns `(summary, frames)`:
/// the summary dict and a dict of NumPy arrays, one row per frame.
#[pyfunction]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
#[pyo3(signature = (scenario, policy = None, script = None, controller = None, decimation = 1, fidelity = None, out = None, urdf = None))]
fn run<'py>(
    py: Python<'py>,
    scenario: PathBuf,
    policy: Option<String>,
    script: Option<PathBuf>,
    controller: Option<Py<PyAny>>,
    decimation: usize,
    fidelity: Option<String>,
    out: Option<PathBuf>,
    urdf: Option<PathBuf>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let robot = load_robot(urdf.as_deref())?;
    let sc = Scenario::from_file(&scenario).map_err(err)?;
    let fidelity = fidelity
        .as_deref()
        .map(Fidelity::parse)
        .transpose()
        .map_err(err)?;
    let given = [policy.is_some(), script.is_some(), controller.is_some()];
    if given.iter().filter(|&&g| g).count() > 1 {
        return Err(PyValueError::new_err(
            "give at most one of policy, script and controller",
        ));
    }
    let mut driver = match controller {
        Some(f) => {
            if decimation == 0 {
                return Err(PyValueError::new_err("decimation must be at least 1"));
            }
            Driver::Python(PyController {
                f,
                hold: sc.initial_joints(&robot).map_err(err)?,
                decimation,
                error: None,
            })
        }
        None => {
            let spec = ControllerSpec::from_args(script.as_deref(), policy.as_deref());
            Driver::Built(build_controller(&spec, &robot, &sc).map_err(err)?)
        }
    };
    let sim = sc.build_sim(&robot, fidelity).map_err(err)?;
    let mut writer = match &out {
        Some(p) => Some(TrajectoryWriter::create(p, &sim, &sc).map_err(err)?),
        None => None,
    };
    let mut frames = Frames::default();
    let mut stepper =
        Stepper::for_controller(sim, sc, RewardConfig::default(), driver.controller());
    // the GIL is released while the runner steps; a Python controller takes it back
    let summary = py.detach(|| {
        let mut sinks: Vec<&mut dyn FrameSink> = vec![&mut frames];
        if let Some(w) = writer.as_mut() {
            sinks.push(w);
        }
        run_stepper(&mut stepper, driver.controller(), &mut sinks)
    });
    if let Driver::Python(PyController { error: Some(e), .. }) = &mut driver {
        return Err(e.clone_ref(py));
    }
    let summary = summary.map_err(err)?;
    if let Some(w) = writer {
        w.finish(&summary).map_err(err)?;
    }
    let arrays = PyDict::new(py);
    let n = frames.t.len();
    arrays.set_item("t", PyArray1::from_vec(py, frames.t))?;
    for (name, v, cols) in [
        ("quat_wxyz", frames.quat_wxyz, 4),
        ("euler_deg", frames.euler_deg, 3),
        ("base_pos", frames.base_pos, 3),
        ("q", frames.q, NUM_JOINTS),
        ("qd", frames.qd, NUM_JOINTS),
        ("tau", frames.tau, NUM_JOINTS),
        ("targets", frames.targets, NUM_JOINTS),
    ] {
        debug_assert_eq!(v.len(), n * cols);
        arrays.set_item(name, rows(py, v, cols)?)?;
    }
    arrays.set_item("reward", PyArray1::from_vec(py, frames.reward))?;
    arrays.set_item(
        "self_collision",
        PyArray1::from_vec(py, frames.self_collision),
    )?;
    Ok((summary_dict(py, &summary)?, arrays))
}

/// A trained policy file, for acting from Python with astrodog's own inference.
#[pyclass(module = "astrodog._astrodog")]
pub struct Policy {
    policy: astrodog_ppo::Policy,
}

#[pymethods]
impl Policy {
    /// Loads and checks a policy file (safetensors).
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        Ok(Self {
            policy: astrodog_ppo::Policy::load(&path).map_err(err)?,
        })
    }

    /// The mean actions `[N, 12]` for observations `[N, obs_dim]`, raw (clip them to
    /// [-1, 1] before use, as every astrodog command does).
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let n = obs.shape()[0];
        let x = obs
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let a = self.policy.act_mean(x, n).map_err(err)?;
        rows(py, a, self.policy.act_dim())
    }

    /// Writes the policy as an ONNX model (as `astrodog export --onnx`); returns its size.
    fn export_onnx(&self, path: PathBuf) -> PyResult<usize> {
        self.policy.export_onnx(&path).map_err(err)
    }

    /// Observation width.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.policy.obs_dim()
    }

    /// Action width.
    #[getter]
    fn act_dim(&self) -> usize {
        self.policy.act_dim()
    }

    /// The file's header (decimation, control rate, layouts, joint names, config...).
    #[getter]
    fn metadata(&self) -> std::collections::BTreeMap<String, String> {
        self.policy.metadata().clone()
    }
}

/// A scenario and a policy checked to fit it, as another simulator needs them to fly
/// the policy (the MuJoCo sim-to-sim script): the start, the target, the policy's
/// observation built by astrodog's own code from a state given in numbers, and the
/// action's joint targets. Physics stays with the caller.
#[pyclass(module = "astrodog._astrodog")]
pub struct Flight {
    robot: Robot,
    scenario: Scenario,
    goal: astrodog_sim::attitude::Goal,
    spec: astrodog_env::ObservationSpec,
    decimation: usize,
    /// The control step of the landing hold's start (`usize::MAX`: none).
    hold_from: usize,
    /// What the hold commands at its start (None: the last targets held).
    hold_targets: Option<[f64; NUM_JOINTS]>,
    /// The steered landing's law, for a policy whose hold steers.
    steering: Option<astrodog_env::landing::Steering>,
    /// The policy's landing hold.
    hold: astrodog_env::Hold,
    /// The policy's command filter (`action_filter_s` in its file).
    filter: astrodog_env::CommandFilter,
}

fn quat(q: &[f64]) -> PyResult<nalgebra::UnitQuaternion<f64>> {
    match q {
        [w, x, y, z] if q.iter().all(|v| v.is_finite()) => Ok(
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(*w, *x, *y, *z)),
        ),
        _ => Err(PyValueError::new_err(
            "a quaternion is 4 finite numbers, w x y z",
        )),
    }
}

fn joints(v: &[f64], what: &str) -> PyResult<[f64; NUM_JOINTS]> {
    v.try_into().map_err(|_| {
        PyValueError::new_err(format!("{what} has {NUM_JOINTS} values, got {}", v.len()))
    })
}

/// What a controller senses of a state another simulator gives in numbers, at time `t`
/// of a scenario's episode.
fn sensed_of(
    sc: &Scenario,
    t: f64,
    q: &[f64],
    qd: &[f64],
    quat_wxyz: &[f64],
    body_rate: &[f64],
) -> PyResult<Sensed> {
    let rate: [f64; 3] = body_rate
        .try_into()
        .map_err(|_| PyValueError::new_err("body_rate has 3 values"))?;
    Ok(Sensed {
        t,
        time_left: (sc.duration_s - t).max(0.0),
        q: joints(q, "q")?,
        qd: joints(qd, "qd")?,
        attitude: quat(quat_wxyz)?,
        body_rate: rate.into(),
        // the flight has no ground
        touching_ground: false,
        com_velocity: None,
        aim: None,
    })
}

/// What a controller senses at control step `step` of a state given as optional
/// arguments (joint angles, joint speeds, attitude w x y z, body rate), which a landing
/// hold that `needs` them requires: an error naming them when one is missing.
fn sensed_at(
    sc: &Scenario,
    step: usize,
    state: [Option<Vec<f64>>; 4],
    needs: &str,
) -> PyResult<Sensed> {
    let [Some(q), Some(qd), Some(quat_wxyz), Some(body_rate)] = state else {
        return Err(PyValueError::new_err(format!(
            "this policy's landing hold {needs} needs q, qd, quat_wxyz and body_rate"
        )));
    };
    let t = step as f64 / sc.control_hz;
    sensed_of(sc, t, &q, &qd, &quat_wxyz, &body_rate)
}

#[pymethods]
impl Flight {
    /// The scenario file and the policy file (checked to fit, as `astrodog run` checks).
    #[new]
    #[pyo3(signature = (scenario, policy, urdf = None))]
    fn new(scenario: PathBuf, policy: PathBuf, urdf: Option<PathBuf>) -> PyResult<Self> {
        let robot = load_robot(urdf.as_deref())?;
        let sc = Scenario::from_file(&scenario).map_err(err)?;
        let c = astrodog_train::PolicyController::load(&policy, &robot, &sc).map_err(err)?;
        let hold_from = astrodog_env::hold_start(sc.num_steps(), sc.control_hz, c.hold().seconds);
        let filter = astrodog_env::CommandFilter::new(
            c.hold().filter_s,
            sc.control_hz,
            sc.initial_joints(&robot).map_err(err)?,
        );
        Ok(Self {
            filter,
            goal: sc.goal(),
            spec: c.observation_spec(),
            decimation: c.decimation(),
            hold_from,
            hold_targets: c.hold().pose.targets(&robot),
            steering: c.hold().steering(&robot, &sc, hold_from),
            hold: c.hold(),
            robot,
            scenario: sc,
        })
    }

    /// The start and the rest of the scenario: `control_hz`, `duration_s`, `steps`,
    /// `gravity_mps2`, `planar`, `initial_quat_wxyz` (trunk in the world, z up),
    /// `initial_body_rate_radps` (trunk frame), `initial_joints` (rad, every joint),
    /// `target_deg`, `tolerance_deg` (None without a criterion), `perturbed` (whether the
    /// scenario has a `[perturb]` table, which another simulator would have to model), the
    /// drive (`kp`, `kd`, `effort_nm`) and the URDF's limits (`joint_lower`, `joint_upper`,
    /// `speed_limit_radps`).
    #[getter]
    fn scenario<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let sc = &self.scenario;
        let d = PyDict::new(py);
        d.set_item("name", &sc.name)?;
        d.set_item("control_hz", sc.control_hz)?;
        d.set_item("duration_s", sc.duration_s)?;
        d.set_item("steps", sc.num_steps())?;
        d.set_item("gravity_mps2", sc.gravity_mps2.to_vec())?;
        d.set_item("planar", sc.planar)?;
        let q = astrodog_sim::attitude::from_euler(sc.initial.attitude_deg.map(f64::to_radians));
        d.set_item("initial_quat_wxyz", vec![q.w, q.i, q.j, q.k])?;
        d.set_item(
            "initial_body_rate_radps",
            sc.initial.body_rate_dps.map(f64::to_radians).to_vec(),
        )?;
        d.set_item(
            "initial_joints",
            sc.initial_joints(&self.robot).map_err(err)?.to_vec(),
        )?;
        d.set_item("target_deg", sc.target.attitude_deg.to_vec())?;
        d.set_item(
            "tolerance_deg",
            sc.success.as_ref().map(|s| s.tolerance_deg),
        )?;
        d.set_item(
            "perturbed",
            sc.perturb != astrodog_sim::Perturbation::default(),
        )?;
        // the drive: the seed's PD law, tau = kp (target - q) - kd qd, clamped to the effort
        let cfg = sc.sim_config(None);
        d.set_item("kp", cfg.kp)?;
        d.set_item("kd", cfg.kd)?;
        let limits = &self.robot.limits;
        d.set_item(
            "effort_nm",
            limits
                .iter()
                .map(|l| l.effort * cfg.torque_limit_scale)
                .collect::<Vec<_>>(),
        )?;
        d.set_item(
            "speed_limit_radps",
            limits.iter().map(|l| l.velocity).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "joint_lower",
            limits.iter().map(|l| l.lower).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "joint_upper",
            limits.iter().map(|l| l.upper).collect::<Vec<_>>(),
        )?;
        Ok(d)
    }

    /// Control steps per decision of the policy.
    #[getter]
    fn decimation(&self) -> usize {
        self.decimation
    }

    /// Whether the policy decides at control step `step` (every `decimation` steps, and
    /// none in its landing hold, as astrodog's own stepper decides). A policy whose hold
    /// hands over early (`hold_handover_deg` in its file) needs the state there (joint
    /// angles and speeds, the trunk's attitude w x y z and body rate, as
    /// [`Flight::observe`] takes them): at a decision the hold may start instead
    /// ([`astrodog_env::landing::Steering::hands_over`]), and then this step's targets
    /// are [`Flight::hold_targets`]'.
    #[pyo3(signature = (step, q = None, qd = None, quat_wxyz = None, body_rate = None))]
    fn decides(
        &mut self,
        step: usize,
        q: Option<Vec<f64>>,
        qd: Option<Vec<f64>>,
        quat_wxyz: Option<Vec<f64>>,
        body_rate: Option<Vec<f64>>,
    ) -> PyResult<bool> {
        let due = astrodog_env::decides_at(step, self.decimation, self.hold_from);
        let deg = self.hold.handover_deg;
        let Some(steering) = self
            .steering
            .as_mut()
            .filter(|_| due && step > 0 && deg > 0.0)
        else {
            return Ok(due);
        };
        let sensed = sensed_at(
            &self.scenario,
            step,
            [q, qd, quat_wxyz, body_rate],
            "hands over early: decides",
        )?;
        if steering.hands_over(&sensed, deg) {
            self.hold_from = step;
            return Ok(false);
        }
        Ok(true)
    }

    /// The joint targets (rad) the landing hold commands at control step `step`, else
    /// None (keep the targets in force): the nominal pose at the hold's start for a
    /// policy that holds it; for a steered hold, every `decimation` steps from its start,
    /// the steering law's targets for the state given (joint angles and speeds, the
    /// trunk's attitude w x y z and body rate, as [`Flight::observe`] takes them).
    #[pyo3(signature = (step, q = None, qd = None, quat_wxyz = None, body_rate = None))]
    fn hold_targets(
        &mut self,
        step: usize,
        q: Option<Vec<f64>>,
        qd: Option<Vec<f64>>,
        quat_wxyz: Option<Vec<f64>>,
        body_rate: Option<Vec<f64>>,
    ) -> PyResult<Option<Vec<f64>>> {
        let Some(steering) = self.steering.as_mut() else {
            return Ok(self
                .hold_targets
                .filter(|_| step == self.hold_from)
                .map(|t| t.to_vec()));
        };
        if !astrodog_env::steers_at(step, self.decimation, self.hold_from) {
            return Ok(None);
        }
        let sensed = sensed_at(
            &self.scenario,
            step,
            [q, qd, quat_wxyz, body_rate],
            "steers: hold_targets",
        )?;
        let dt = self.decimation as f64 / self.scenario.control_hz;
        Ok(Some(steering.targets(&sensed, dt).to_vec()))
    }

    /// The policy's observation of a state: joint angles and speeds, the trunk's
    /// attitude (w x y z, world frame), its body rate (trunk frame, rad/s), the
    /// previous normalised action and the time `t` (s) since the episode's start (the
    /// time left to the scenario's end is observed by policies that ask for it).
    #[pyo3(signature = (q, qd, quat_wxyz, body_rate, previous_action, t = 0.0))]
    #[allow(clippy::too_many_arguments)]
    fn observe<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        qd: Vec<f64>,
        quat_wxyz: Vec<f64>,
        body_rate: Vec<f64>,
        previous_action: Vec<f32>,
        t: f64,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        if !t.is_finite() {
            return Err(PyValueError::new_err("t must be finite"));
        }
        let mut sensed = sensed_of(&self.scenario, t, &q, &qd, &quat_wxyz, &body_rate)?;
        if previous_action.len() != NUM_JOINTS {
            return Err(PyValueError::new_err("previous_action has 12 values"));
        }
        let tick = (t * self.scenario.control_hz).round() as usize;
        sensed.aim = astrodog_env::aim_at(
            &self.hold,
            self.steering.as_ref(),
            &sensed,
            tick,
            self.hold_from,
        );
        let mut out = vec![0.0f32; self.spec.len()];
        self.spec
            .write(&sensed, &self.goal, &previous_action, &mut out);
        Ok(PyArray1::from_vec(py, out))
    }

    /// The joint targets (rad) the drive acts on at control step `step`, for the
    /// targets in force (`commanded`: the last decision's, or the hold's): through the
    /// policy's command filter (`action_filter_s` in its file, a first-order low-pass
    /// filter updated every control step) before the landing hold, the commanded ones
    /// from the hold on and for a policy without a filter, as astrodog's own stepper
    /// drives them. Call it once per control step, in order, from step 0.
    fn drive(&mut self, step: usize, commanded: Vec<f64>) -> PyResult<Vec<f64>> {
        let c = joints(&commanded, "commanded")?;
        if !c.iter().all(|v| v.is_finite()) {
            return Err(PyValueError::new_err("commanded targets must be finite"));
        }
        Ok(self.filter.drive(&c, step < self.hold_from).to_vec())
    }

    /// The policy's command filter's time constant (s; 0: none), `action_filter_s` in
    /// its file.
    #[getter]
    fn action_filter_s(&self) -> f64 {
        self.hold.filter_s
    }

    /// Joint targets (rad) of a normalised action (clipped to [-1, 1]).
    fn targets(&self, action: Vec<f32>) -> PyResult<Vec<f64>> {
        check_action(&action)?;
        Ok(astrodog_env::action_to_targets(&self.robot, &action).to_vec())
    }

    /// Roll, pitch, yaw (deg) of an attitude, in astrodog's convention.
    fn euler_deg(&self, quat_wxyz: Vec<f64>) -> PyResult<Vec<f64>> {
        Ok(astrodog_sim::attitude::to_euler(&quat(&quat_wxyz)?)
            .map(f64::to_degrees)
            .to_vec())
    }

    /// Per-axis error (deg) of an attitude against the scenario's target, as `eval`
    /// measures it.
    fn error_deg(&self, quat_wxyz: Vec<f64>) -> PyResult<Vec<f64>> {
        let e = self.goal.error(&quat(&quat_wxyz)?);
        Ok(vec![e.x.to_degrees(), e.y.to_degrees(), e.z.to_degrees()])
    }
}

/// The joint names in the order of every joint array (URDF names).
#[pyfunction]
fn joint_names() -> Vec<&'static str> {
    JOINT_NAMES.to_vec()
}

/// The repository the package was built from (its policies, configs and scenarios).
#[pyfunction]
fn source_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The extension module.
#[pymodule]
fn _astrodog(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VecEnv>()?;
    m.add_class::<Policy>()?;
    m.add_class::<Flight>()?;
    m.add_class::<training::Trainer>()?;
    m.add_class::<training::RolloutWorker>()?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(reference_rollout, m)?)?;
    m.add_function(wrap_pyfunction!(joint_names, m)?)?;
    m.add_function(wrap_pyfunction!(source_root, m)?)?;
    m.add("AstrodogError", m.py().get_type::<AstrodogError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
