//! Rollouts on every core. With a random stream per environment (`[run] streams`, the
//! default) each environment of an update runs on its own, with its own seeded stream
//! and inference, and the threads take the environments from one queue, the costlier
//! first (an episode in the `accurate` fidelity steps its solver four times): the same
//! seed gives bit-identical rollouts on any number of threads, or of Ray actors. With a
//! stream per worker the environments are split into one fixed contiguous group per
//! worker, each stepped with batched inference (one forward pass per control step for
//! the group) and the worker's stream: the same seed and thread count give bit-identical
//! rollouts.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use astrodog_env::MdpEnv;
use astrodog_ppo::{Ppo, Rollout};
use astrodog_sim::{Robot, Scenario, NUM_JOINTS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::config::{Streams, TrainConfig};
use crate::TrainError;

/// What a rollout measured besides its transitions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RolloutStats {
    /// Episodes that ended (by time limit or blow-up) during the rollout.
    pub episodes: usize,
    /// Sum of their returns.
    pub return_sum: f64,
    /// How many of them ended within the success tolerance on every axis.
    pub successes: usize,
    /// Sum of their final worst-axis attitude errors (deg).
    pub final_error_sum: f64,
    /// Episodes cut short by a physics blow-up.
    pub blowups: usize,
    /// Seconds the workers spent stepping physics, summed over workers.
    pub physics_s: f64,
    /// Seconds the workers spent in inference, summed over workers.
    pub inference_s: f64,
    /// Wall seconds of the rollout.
    pub wall_s: f64,
}

impl RolloutStats {
    fn merge(&mut self, o: &RolloutStats) {
        self.episodes += o.episodes;
        self.return_sum += o.return_sum;
        self.successes += o.successes;
        self.final_error_sum += o.final_error_sum;
        self.blowups += o.blowups;
        self.physics_s += o.physics_s;
        self.inference_s += o.inference_s;
    }
}

/// A deterministic seed for (run seed, update, stream).
pub fn stream_seed(seed: u64, update: u64, stream: u64) -> u64 {
    // splitmix64 of the three, so neighbouring updates and workers are unrelated
    let mut z = seed
        ^ update.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One worker's share of a rollout: its environments' transitions (a [`Rollout`] of
/// its own, time-major over those environments) and what it measured. [`collect`] runs
/// one per thread here; a distributed trainer runs them on other machines
/// ([`collect_part`]) and joins them with [`assemble`].
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutPart {
    /// The part's transitions.
    pub transitions: Rollout,
    /// What the part measured.
    pub stats: RolloutStats,
}

/// Where `workers` fixed contiguous groups of `n_envs` environments begin and end:
/// worker `w` owns `[bounds[w], bounds[w + 1])`.
pub fn worker_bounds(n_envs: usize, workers: usize) -> Vec<usize> {
    (0..=workers).map(|w| w * n_envs / workers).collect()
}

/// Collects one batch: every environment starts a fresh episode drawn for this
/// update and runs `steps_per_env` steps, resetting when an episode ends.
pub fn collect(
    ppo: &Ppo,
    robot: &Robot,
    scenario: &Scenario,
    cfg: &TrainConfig,
    update: u64,
    pool: &rayon::ThreadPool,
) -> Result<(Rollout, RolloutStats), TrainError> {
    let start = Instant::now();
    let cfg = &cfg.at_update(update);
    let parts: Vec<Result<RolloutPart, TrainError>> = match cfg.run.streams {
        Streams::Environment => run_envs_queued(ppo, robot, scenario, cfg, update, pool),
        Streams::Worker => {
            let workers = pool.current_num_threads().min(cfg.run.envs).max(1);
            let bounds = worker_bounds(cfg.run.envs, workers);
            pool.install(|| {
                (0..workers)
                    .into_par_iter()
                    .map(|w| {
                        collect_part(
                            ppo,
                            robot,
                            scenario,
                            cfg,
                            update,
                            w as u64,
                            bounds[w]..bounds[w + 1],
                        )
                    })
                    .collect()
            })
        }
    };
    let parts: Vec<RolloutPart> = parts.into_iter().collect::<Result<_, _>>()?;
    let (rollout, mut stats) = assemble(&parts, cfg)?;
    stats.wall_s = start.elapsed().as_secs_f64();
    Ok((rollout, stats))
}

/// Joins the parts of every worker, in worker order, into one time-major rollout and
/// sums their statistics (`wall_s` is left to the caller). Refuses parts that do not
/// add up to the config's batch.
pub fn assemble(
    parts: &[RolloutPart],
    cfg: &TrainConfig,
) -> Result<(Rollout, RolloutStats), TrainError> {
    let n_envs = cfg.run.envs;
    let steps = cfg.steps_per_env();
    let obs_dim = cfg.task.observation().len();
    let envs: usize = parts.iter().map(|p| p.transitions.envs).sum();
    if envs != n_envs {
        return Err(TrainError::Ppo(format!(
            "rollout parts hold {envs} environments, the config {n_envs}"
        )));
    }
    for (w, p) in parts.iter().enumerate() {
        let r = &p.transitions;
        if (r.steps, r.obs_dim, r.act_dim) != (steps, obs_dim, NUM_JOINTS) {
            return Err(TrainError::Ppo(format!(
                "rollout part {w} holds {} steps of {} observations and {} actions; this config's task {steps}, {obs_dim} and {NUM_JOINTS}",
                r.steps, r.obs_dim, r.act_dim
            )));
        }
        r.validate()
            .map_err(|e| TrainError::Ppo(format!("rollout part {w}: {e}")))?;
    }
    Ok(interleave(parts, steps, obs_dim))
}

/// The parts' time-major transitions as one time-major rollout (their environments in
/// part order) and their summed statistics (`wall_s` left at 0).
fn interleave(parts: &[RolloutPart], steps: usize, obs_dim: usize) -> (Rollout, RolloutStats) {
    let n_envs = parts.iter().map(|p| p.transitions.envs).sum();
    let mut rollout = Rollout::new(n_envs, steps, obs_dim, NUM_JOINTS);
    let mut stats = RolloutStats::default();
    for t in 0..steps {
        for p in parts.iter().map(|p| &p.transitions) {
            let (a, b) = (t * p.envs, (t + 1) * p.envs);
            rollout
                .obs
                .extend_from_slice(&p.obs[a * obs_dim..b * obs_dim]);
            rollout
                .actions
                .extend_from_slice(&p.actions[a * NUM_JOINTS..b * NUM_JOINTS]);
            rollout.log_probs.extend_from_slice(&p.log_probs[a..b]);
            rollout.values.extend_from_slice(&p.values[a..b]);
            rollout.rewards.extend_from_slice(&p.rewards[a..b]);
            rollout.dones.extend_from_slice(&p.dones[a..b]);
            rollout.bootstrap.extend_from_slice(&p.bootstrap[a..b]);
        }
    }
    for p in parts {
        rollout
            .last_values
            .extend_from_slice(&p.transitions.last_values);
        stats.merge(&p.stats);
    }
    (rollout, stats)
}

/// One worker's share of update `update`'s rollout: the environments `envs` (of the
/// config's `run.envs`) with `ppo` acting, each on its own stream (`streams =
/// "environment"`: `worker` plays no part) or together on worker `worker`'s, so that the
/// same (seed, update, worker, envs) give the same part on any machine.
pub fn collect_part(
    ppo: &Ppo,
    robot: &Robot,
    scenario: &Scenario,
    cfg: &TrainConfig,
    update: u64,
    worker: u64,
    envs: std::ops::Range<usize>,
) -> Result<RolloutPart, TrainError> {
    let start = Instant::now();
    // a no-op where `collect` has already applied it
    let cfg = &cfg.at_update(update);
    if envs.is_empty() || envs.end > cfg.run.envs {
        return Err(TrainError::Ppo(format!(
            "environments {}..{} are not a part of the config's {}",
            envs.start, envs.end, cfg.run.envs
        )));
    }
    if ppo.obs_dim() != cfg.task.observation().len() || ppo.act_dim() != NUM_JOINTS {
        return Err(TrainError::Ppo(
            "the learner's observation or action size differs from the config's".into(),
        ));
    }
    match cfg.run.streams {
        Streams::Worker => {
            let seed = stream_seed(cfg.run.seed, update, worker);
            let mut part = run_group(ppo, robot, scenario, cfg, seed, envs.len())?;
            part.stats.wall_s = start.elapsed().as_secs_f64();
            Ok(part)
        }
        Streams::Environment => {
            let parts = envs
                .map(|e| run_env(ppo, robot, scenario, cfg, update, e))
                .collect::<Result<Vec<_>, _>>()?;
            let (transitions, mut stats) =
                interleave(&parts, cfg.steps_per_env(), cfg.task.observation().len());
            stats.wall_s = start.elapsed().as_secs_f64();
            Ok(RolloutPart { transitions, stats })
        }
    }
}

/// Every environment of update `update` on its own stream (`streams = "environment"`),
/// in environment order. The environments are built and their first episodes drawn
/// first; then each thread of `pool` takes the next from one queue ordered by the
/// physics steps of those episodes, the costliest first, so that no thread is left
/// with an `accurate` episode at the end while the other waits. What each
/// environment does depends only on its stream, not on the order or the thread.
fn run_envs_queued(
    ppo: &Ppo,
    robot: &Robot,
    scenario: &Scenario,
    cfg: &TrainConfig,
    update: u64,
    pool: &rayon::ThreadPool,
) -> Vec<Result<RolloutPart, TrainError>> {
    let n = cfg.run.envs;
    let started: Vec<Result<Group, TrainError>> = pool.install(|| {
        (0..n)
            .into_par_iter()
            .map(|e| {
                Group::start(
                    robot,
                    scenario,
                    cfg,
                    stream_seed(cfg.run.seed, update, e as u64),
                    1,
                )
            })
            .collect()
    });
    let cost = |g: &Result<Group, TrainError>| g.as_ref().map_or(usize::MAX, Group::cost);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&e| std::cmp::Reverse(cost(&started[e])));
    let slots: Vec<Mutex<Option<Result<Group, TrainError>>>> =
        started.into_iter().map(|g| Mutex::new(Some(g))).collect();
    let done: Vec<Mutex<Option<Result<RolloutPart, TrainError>>>> =
        (0..n).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    pool.scope(|s| {
        for _ in 0..pool.current_num_threads().min(n) {
            s.spawn(|_| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(&e) = order.get(k) else { break };
                let part = take(&slots[e])
                    .expect("each environment is taken once")
                    .and_then(|g| g.play(ppo, cfg));
                *done[e].lock().unwrap_or_else(|p| p.into_inner()) = Some(part);
            });
        }
    });
    done.iter()
        .map(|m| take(m).expect("every environment ran"))
        .collect()
}

/// The value in a slot, taken out (a slot whose holder panicked still gives its value).
fn take<T>(m: &Mutex<Option<T>>) -> Option<T> {
    m.lock().unwrap_or_else(|p| p.into_inner()).take()
}

/// Environment `e` of update `update` alone, on its own stream (`streams =
/// "environment"`).
fn run_env(
    ppo: &Ppo,
    robot: &Robot,
    scenario: &Scenario,
    cfg: &TrainConfig,
    update: u64,
    e: usize,
) -> Result<RolloutPart, TrainError> {
    let seed = stream_seed(cfg.run.seed, update, e as u64);
    run_group(ppo, robot, scenario, cfg, seed, 1)
}

/// `n` environments stepped together for one update's `steps_per_env` steps, drawing
/// their episodes and action noise from one stream seeded `seed`, with batched
/// inference.
fn run_group(
    ppo: &Ppo,
    robot: &Robot,
    scenario: &Scenario,
    cfg: &TrainConfig,
    seed: u64,
    n: usize,
) -> Result<RolloutPart, TrainError> {
    Group::start(robot, scenario, cfg, seed, n)?.play(ppo, cfg)
}

/// Environments built on one stream, their first episodes drawn, not yet stepped.
struct Group {
    rng: ChaCha8Rng,
    envs: Vec<MdpEnv>,
}

impl Group {
    /// `n` environments drawing their episodes and action noise from one stream
    /// seeded `seed`.
    fn start(
        robot: &Robot,
        scenario: &Scenario,
        cfg: &TrainConfig,
        seed: u64,
        n: usize,
    ) -> Result<Group, TrainError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let envs = (0..n)
            .map(|_| MdpEnv::new(robot, scenario, &cfg.task, &cfg.reward, &mut rng))
            .collect::<Result<_, _>>()
            .map_err(|e| TrainError::Sim(e.to_string()))?;
        Ok(Group { rng, envs })
    }

    /// Solver iterations per control step of the first episodes, summed: what a
    /// control step of the group costs, near enough to order groups by.
    fn cost(&self) -> usize {
        self.envs
            .iter()
            .map(|e| {
                let c = e.sim().config();
                c.physics_steps * c.solver_iterations
            })
            .sum()
    }

    /// Steps the group for one update's `steps_per_env` steps with batched inference
    /// (the part's `wall_s` is the stepping alone, not the wait in a queue).
    fn play(self, ppo: &Ppo, cfg: &TrainConfig) -> Result<RolloutPart, TrainError> {
        let start = Instant::now();
        let Group { mut rng, mut envs } = self;
        let n = envs.len();
        let steps = cfg.steps_per_env();
        let obs_dim = cfg.task.observation().len();
        let mut part = RolloutPart {
            transitions: Rollout::new(n, steps, obs_dim, NUM_JOINTS),
            stats: RolloutStats::default(),
        };
        let mut returns = vec![0.0f64; n];
        let scale = cfg.reward_scale() as f32;
        let mut obs = vec![0.0f32; n * obs_dim];
        let mut next_obs = vec![0.0f32; obs_dim];
        for _ in 0..steps {
            for (i, env) in envs.iter_mut().enumerate() {
                env.observe(&mut obs[i * obs_dim..(i + 1) * obs_dim]);
            }
            let t0 = Instant::now();
            let (actions, log_probs, values) = ppo
                .act(&obs, n, &mut rng)
                .map_err(|e| TrainError::Ppo(e.to_string()))?;
            part.stats.inference_s += t0.elapsed().as_secs_f64();
            part.transitions.obs.extend_from_slice(&obs);
            part.transitions.actions.extend_from_slice(&actions);
            part.transitions.log_probs.extend_from_slice(&log_probs);
            part.transitions.values.extend_from_slice(&values);
            for (i, env) in envs.iter_mut().enumerate() {
                let t1 = Instant::now();
                let out = env.step(&actions[i * NUM_JOINTS..(i + 1) * NUM_JOINTS]);
                part.stats.physics_s += t1.elapsed().as_secs_f64();
                returns[i] += out.reward.total;
                part.transitions
                    .rewards
                    .push(out.reward.total as f32 * scale);
                part.transitions.dones.push(out.done);
                let mut boot = 0.0;
                if out.done {
                    if out.truncated {
                        env.observe(&mut next_obs);
                        boot = ppo
                            .values(&next_obs, 1)
                            .map_err(|e| TrainError::Ppo(e.to_string()))?[0];
                    }
                    let err = env.attitude_error_deg();
                    let worst = err.iter().map(|x| x.abs()).fold(0.0, f64::max);
                    let s = &mut part.stats;
                    s.episodes += 1;
                    s.return_sum += returns[i];
                    s.final_error_sum += worst;
                    s.successes +=
                        usize::from(!out.blew_up && worst <= cfg.run.success_tolerance_deg);
                    s.blowups += usize::from(out.blew_up);
                    returns[i] = 0.0;
                    let t2 = Instant::now();
                    env.reset(&mut rng)
                        .map_err(|e| TrainError::Sim(e.to_string()))?;
                    part.stats.physics_s += t2.elapsed().as_secs_f64();
                }
                part.transitions.bootstrap.push(boot);
            }
        }
        for (i, env) in envs.iter_mut().enumerate() {
            env.observe(&mut obs[i * obs_dim..(i + 1) * obs_dim]);
        }
        part.transitions.last_values = ppo
            .values(&obs, n)
            .map_err(|e| TrainError::Ppo(e.to_string()))?;
        part.stats.wall_s = start.elapsed().as_secs_f64();
        Ok(part)
    }
}
