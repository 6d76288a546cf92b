//! The training loop: rollouts, PPO updates, metrics, checkpoints, resume, policy export.

use std::collections::BTreeMap;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use astrodog_ppo::Ppo;
use astrodog_sim::{Robot, JOINT_NAMES, NUM_JOINTS};
use serde::{Deserialize, Serialize};

use crate::config::{LoadedConfig, TrainConfig};
use crate::rollout::{collect, stream_seed};
use crate::TrainError;

/// Format tag of policy files (written and checked by astrodog-ppo).
pub use astrodog_ppo::POLICY_FORMAT;

/// How `train` was asked to run.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Training config file.
    pub config: PathBuf,
    /// Overrides the config's total steps.
    pub steps: Option<u64>,
    /// Output directory: checkpoint, metrics, policy, curve.
    pub out: PathBuf,
    /// Continue from the checkpoint in `out`.
    pub resume: bool,
    /// Without `resume`, when `out` already holds a run: move it aside to
    /// `OUT.old-N` (never deleted) instead of refusing.
    pub force: bool,
}

/// One update's record, as appended to `metrics.csv`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct UpdateRecord {
    /// Update index (1-based).
    pub update: u64,
    /// Environment steps so far.
    pub steps: u64,
    /// Training wall time so far, over every sitting (s).
    pub wall_s: f64,
    /// Environment steps per second of this update's rollout.
    pub rollout_steps_per_s: f64,
    /// Episodes finished in this update's rollout.
    pub episodes: usize,
    /// Their mean return.
    pub mean_return: f64,
    /// Their success rate (every axis within the tolerance at the end).
    pub success_rate: f64,
    /// Their mean final worst-axis error (deg).
    pub mean_final_error_deg: f64,
    /// Episodes cut short by a physics blow-up.
    pub blowups: usize,
    /// PPO: clipped surrogate loss.
    pub policy_loss: f64,
    /// PPO: value loss.
    pub value_loss: f64,
    /// PPO: policy entropy.
    pub entropy: f64,
    /// PPO: approximate KL divergence.
    pub approx_kl: f64,
    /// PPO: fraction of clipped ratios.
    pub clip_fraction: f64,
    /// PPO: learning rate.
    pub learning_rate: f64,
    /// PPO: gradient norm before clipping.
    pub grad_norm: f64,
    /// PPO: explained variance of the value function.
    pub explained_variance: f64,
    /// Rollout wall time (s).
    pub rollout_s: f64,
    /// Update wall time (s).
    pub update_s: f64,
    /// Share of this update's wall time the workers spent stepping physics.
    pub physics_share: f64,
}

/// What the checkpoint stores beside PPO's own state.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
struct Progress {
    config_text: String,
    update: u64,
    steps: u64,
    wall_s: f64,
}

/// The outcome of a sitting.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainSummary {
    /// Steps trained in total.
    pub steps: u64,
    /// Updates in total.
    pub updates: u64,
    /// Wall time over every sitting (s).
    pub wall_s: f64,
    /// The last update's record.
    pub last: Option<UpdateRecord>,
    /// Stopped by the stop flag before the target steps.
    pub interrupted: bool,
    /// Where the policy was written.
    pub policy: PathBuf,
}

/// Whether two training configs' texts say the same thing: equal as TOML tables, so a
/// comment or a layout change does not stop a resume but any changed value does, except
/// `run.checkpoint_every` and `run.snapshot_every`, which change what is written and
/// not what is learned.
fn same_settings(a: &str, b: &str) -> bool {
    fn learning(text: &str) -> Option<toml::Table> {
        let mut t = text.parse::<toml::Table>().ok()?;
        if let Some(toml::Value::Table(run)) = t.get_mut("run") {
            run.remove("checkpoint_every");
            run.remove("snapshot_every");
        }
        Some(t)
    }
    match (learning(a), learning(b)) {
        (Some(a), Some(b)) => a == b,
        _ => a == b,
    }
}

/// Paths inside a run directory.
pub fn checkpoint_path(out: &Path) -> PathBuf {
    out.join("checkpoint.safetensors")
}
/// The metrics file of a run directory.
pub fn metrics_path(out: &Path) -> PathBuf {
    out.join("metrics.csv")
}
/// The exported policy of a run directory.
pub fn policy_path(out: &Path) -> PathBuf {
    out.join("policy.safetensors")
}
/// The policy kept at `update` by `run.snapshot_every`.
pub fn snapshot_path(out: &Path, update: u64) -> PathBuf {
    out.join("snapshots")
        .join(format!("policy.{update:05}.safetensors"))
}

const CSV_HEADER: &str = "update,steps,wall_s,rollout_steps_per_s,episodes,mean_return,success_rate,mean_final_error_deg,blowups,policy_loss,value_loss,entropy,approx_kl,clip_fraction,learning_rate,grad_norm,explained_variance,rollout_s,update_s,physics_share";

impl UpdateRecord {
    fn csv(&self) -> String {
        format!(
            "{},{},{:.3},{:.1},{},{:.4},{:.4},{:.3},{},{:.6},{:.6},{:.5},{:.6},{:.4},{:.3e},{:.4},{:.4},{:.3},{:.3},{:.3}",
            self.update,
            self.steps,
            self.wall_s,
            self.rollout_steps_per_s,
            self.episodes,
            self.mean_return,
            self.success_rate,
            self.mean_final_error_deg,
            self.blowups,
            self.policy_loss,
            self.value_loss,
            self.entropy,
            self.approx_kl,
            self.clip_fraction,
            self.learning_rate,
            self.grad_norm,
            self.explained_variance,
            self.rollout_s,
            self.update_s,
            self.physics_share
        )
    }

    /// Parses a `metrics.csv` row.
    pub fn from_csv(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 20 {
            return None;
        }
        let p = |i: usize| f[i].parse::<f64>().ok();
        Some(Self {
            update: f[0].parse().ok()?,
            steps: f[1].parse().ok()?,
            wall_s: p(2)?,
            rollout_steps_per_s: p(3)?,
            episodes: f[4].parse().ok()?,
            mean_return: p(5)?,
            success_rate: p(6)?,
            mean_final_error_deg: p(7)?,
            blowups: f[8].parse().ok()?,
            policy_loss: p(9)?,
            value_loss: p(10)?,
            entropy: p(11)?,
            approx_kl: p(12)?,
            clip_fraction: p(13)?,
            learning_rate: p(14)?,
            grad_norm: p(15)?,
            explained_variance: p(16)?,
            rollout_s: p(17)?,
            update_s: p(18)?,
            physics_share: p(19)?,
        })
    }
}

/// Reads a run's metrics.
pub fn read_metrics(out: &Path) -> Vec<UpdateRecord> {
    std::fs::read_to_string(metrics_path(out))
        .map(|t| {
            t.lines()
                .skip(1)
                .filter_map(UpdateRecord::from_csv)
                .collect()
        })
        .unwrap_or_default()
}

/// The metadata every policy file carries.
pub fn policy_metadata(
    robot: &Robot,
    loaded: &LoadedConfig,
    steps: u64,
    wall_s: f64,
) -> BTreeMap<String, String> {
    let cfg = &loaded.config;
    let obs = cfg.task.observation();
    let mut meta = BTreeMap::from([
        ("observation_dim".into(), obs.len().to_string()),
        ("observation_layout".into(), obs.layout()),
        ("attitude_encoding".into(), obs.attitude.name().into()),
        ("action_dim".into(), NUM_JOINTS.to_string()),
        ("action_layout".into(), "12 joint targets normalised to the URDF ranges: -1 lower, 0 middle, +1 upper; clipped to [-1, 1]".into()),
        ("joint_names".into(), JOINT_NAMES.join(",")),
        ("joint_ranges".into(), robot.limits.iter().map(|l| format!("{}:{}", l.lower, l.upper)).collect::<Vec<_>>().join(",")),
        ("control_hz".into(), loaded.scenario.control_hz.to_string()),
        ("decimation".into(), cfg.task.decimation.to_string()),
        ("planar".into(), loaded.scenario.planar.to_string()),
        ("training_config".into(), loaded.text.clone()),
        ("training_steps".into(), steps.to_string()),
        ("training_wall_s".into(), format!("{wall_s:.1}")),
    ]);
    // written only when set, so that the seed's policies keep their metadata
    for (key, on) in [
        ("observe_body_rate", obs.body_rate),
        ("observe_previous_action", obs.previous_action),
        ("observe_time_left", obs.time_left),
        ("observe_landing_attitude", obs.landing_attitude),
    ] {
        if on {
            meta.insert(key.into(), "true".into());
        }
    }
    if cfg.task.action_filter_s > 0.0 {
        meta.insert(
            "action_filter_s".into(),
            cfg.task.action_filter_s.to_string(),
        );
    }
    if cfg.task.hold_last_s > 0.0 {
        meta.insert("hold_last_s".into(), cfg.task.hold_last_s.to_string());
        meta.insert("hold_pose".into(), cfg.task.hold_pose.name().into());
        if cfg.task.hold_handover_deg > 0.0 {
            meta.insert(
                "hold_handover_deg".into(),
                cfg.task.hold_handover_deg.to_string(),
            );
        }
    }
    meta
}

/// Trains, calling `on_update` after every update; stops cleanly (checkpoint saved)
/// when `stop` is raised. Rollouts run on this machine's cores ([`collect`]).
pub fn train(
    opts: &TrainOptions,
    robot: &Robot,
    stop: &AtomicBool,
    on_update: &mut dyn FnMut(&UpdateRecord, u64),
) -> Result<TrainSummary, TrainError> {
    let mut trainer = Trainer::open(opts, robot.clone())?;
    let cfg = trainer.config().clone();
    let threads = if cfg.run.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        cfg.run.threads
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| TrainError::Io(e.to_string()))?;
    let mut interrupted = false;
    while !trainer.done() {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let t0 = Instant::now();
        let (rollout, stats) = collect(
            trainer.learner(),
            trainer.robot(),
            trainer.scenario(),
            &cfg,
            trainer.update(),
            &pool,
        )?;
        let rec = trainer.apply(&rollout, &stats, t0, threads.min(cfg.run.envs))?;
        on_update(&rec, trainer.total_steps());
    }
    trainer.finish(interrupted)
}

/// A training run, one update at a time: opened afresh, warm-started or resumed from its
/// checkpoint, given each update's rollout, and finished with its policy written. [`train`]
/// drives it with rollouts collected here; a distributed driver (the Python package's Ray
/// trainer) with the [`collect_part`](crate::rollout::collect_part)s of remote workers,
/// each sent the acting learner as [`Trainer::learner_bytes`].
pub struct Trainer {
    robot: Robot,
    loaded: LoadedConfig,
    out: PathBuf,
    total: u64,
    ppo: Ppo,
    progress: Progress,
    metrics: std::fs::File,
    sitting: Instant,
    wall_before: f64,
    last: Option<UpdateRecord>,
}

impl Trainer {
    /// Opens the run `opts` asks for; nothing is written before the config, the output
    /// folder and (with `resume`) the checkpoint are found good.
    pub fn open(opts: &TrainOptions, robot: Robot) -> Result<Self, TrainError> {
        let loaded = TrainConfig::load(&opts.config)?;
        let cfg = &loaded.config;
        let total = opts.steps.unwrap_or(cfg.run.total_steps);
        if total == 0 {
            return Err(TrainError::Config("--steps must be positive".into()));
        }
        if !opts.resume {
            keep_previous_run(&opts.out, opts.force)?;
        }
        std::fs::create_dir_all(&opts.out)
            .map_err(|e| TrainError::Io(format!("cannot create {}: {e}", opts.out.display())))?;
        let ckpt = checkpoint_path(&opts.out);
        let obs_dim = cfg.task.observation().len();
        let (ppo, progress) = if opts.resume {
            if !ckpt.exists() {
                return Err(TrainError::Checkpoint(format!(
                    "--resume: no checkpoint at {}",
                    ckpt.display()
                )));
            }
            let (ppo, extra) = Ppo::load_checkpoint(&ckpt, &cfg.ppo)
                .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
            let mut progress: Progress = serde_json::from_value(extra)
                .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", ckpt.display())))?;
            if !same_settings(&progress.config_text, &loaded.text) {
                return Err(TrainError::Checkpoint(format!(
                    "{} was written by another training config; refusing to resume",
                    ckpt.display()
                )));
            }
            progress.config_text = loaded.text.clone();
            if ppo.obs_dim() != obs_dim {
                return Err(TrainError::Checkpoint(
                    "checkpoint observation size differs from the config's".into(),
                ));
            }
            truncate_metrics(&opts.out, progress.update)?;
            (ppo, progress)
        } else {
            let mut ppo = Ppo::new(
                obs_dim,
                NUM_JOINTS,
                cfg.ppo.clone(),
                stream_seed(cfg.run.seed, u64::MAX, 0),
            )
            .map_err(|e| TrainError::Ppo(e.to_string()))?;
            if let Some(init) = &cfg.run.init_policy {
                let path = loaded.path.parent().unwrap_or(Path::new(".")).join(init);
                let policy = astrodog_ppo::Policy::load(&path)
                    .map_err(|e| TrainError::Policy(format!("run.init_policy: {e}")))?;
                // as many observations as ten batches of decisions
                let count = 10.0 * (cfg.run.batch_steps / cfg.task.decimation) as f64;
                ppo.warm_start(&policy, count).map_err(|e| {
                    TrainError::Policy(format!("run.init_policy {}: {e}", path.display()))
                })?;
                if let Some(l) = cfg.run.init_log_std {
                    ppo.set_log_std(l)
                        .map_err(|e| TrainError::Ppo(e.to_string()))?;
                }
            }
            let _ = std::fs::remove_file(metrics_path(&opts.out));
            (
                ppo,
                Progress {
                    config_text: loaded.text.clone(),
                    update: 0,
                    steps: 0,
                    wall_s: 0.0,
                },
            )
        };
        let mut metrics = OpenOptions::new()
            .create(true)
            .append(true)
            .open(metrics_path(&opts.out))
            .map_err(|e| TrainError::Io(e.to_string()))?;
        if metrics.metadata().map(|m| m.len() == 0).unwrap_or(true) {
            writeln!(metrics, "{CSV_HEADER}").map_err(|e| TrainError::Io(e.to_string()))?;
        }
        let wall_before = progress.wall_s;
        Ok(Trainer {
            robot,
            loaded,
            out: opts.out.clone(),
            total,
            ppo,
            progress,
            metrics,
            sitting: Instant::now(),
            wall_before,
            last: None,
        })
    }

    /// The run's config.
    pub fn config(&self) -> &TrainConfig {
        &self.loaded.config
    }

    /// The config as read, with its scenario.
    pub fn loaded(&self) -> &LoadedConfig {
        &self.loaded
    }

    /// The task's base scenario.
    pub fn scenario(&self) -> &astrodog_sim::Scenario {
        &self.loaded.scenario
    }

    /// The robot trained.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The learner whose policy collects the next rollout.
    pub fn learner(&self) -> &Ppo {
        &self.ppo
    }

    /// The learner as bytes (the checkpoint format, without the run's progress), for
    /// rollout workers elsewhere: `Ppo::from_checkpoint_bytes` on the other side.
    pub fn learner_bytes(&self) -> Result<Vec<u8>, TrainError> {
        self.ppo
            .checkpoint_bytes(&serde_json::Value::Null)
            .map_err(|e| TrainError::Ppo(e.to_string()))
    }

    /// Updates done so far (the index of the next rollout's random streams).
    pub fn update(&self) -> u64 {
        self.progress.update
    }

    /// Steps trained so far.
    pub fn steps(&self) -> u64 {
        self.progress.steps
    }

    /// Steps the run trains for.
    pub fn total_steps(&self) -> u64 {
        self.total
    }

    /// Whether the run has trained its steps.
    pub fn done(&self) -> bool {
        self.progress.steps >= self.total
    }

    /// One PPO update from the rollout the current learner collected, begun (its
    /// collection started) at `started` by `workers` workers: updates, appends the
    /// metrics row, checkpoints when due, and returns the row.
    pub fn apply(
        &mut self,
        rollout: &astrodog_ppo::Rollout,
        stats: &crate::rollout::RolloutStats,
        started: Instant,
        workers: usize,
    ) -> Result<UpdateRecord, TrainError> {
        let cfg = &self.loaded.config;
        self.ppo.set_actor_frozen(
            cfg.run.init_policy.is_some() && self.progress.update < cfg.run.critic_warmup_updates,
        );
        let frac = (self.progress.steps as f64 / self.total as f64).clamp(0.0, 1.0);
        let u = self
            .ppo
            .update(rollout, frac)
            .map_err(|e| TrainError::Ppo(e.to_string()))?;
        let cycle = started.elapsed().as_secs_f64();
        let progress = &mut self.progress;
        progress.update += 1;
        progress.steps += cfg.run.batch_steps as u64;
        progress.wall_s = self.wall_before + self.sitting.elapsed().as_secs_f64();
        let eps = stats.episodes.max(1) as f64;
        let rec = UpdateRecord {
            update: progress.update,
            steps: progress.steps,
            wall_s: progress.wall_s,
            rollout_steps_per_s: cfg.run.batch_steps as f64 / stats.wall_s,
            episodes: stats.episodes,
            mean_return: stats.return_sum / eps,
            success_rate: stats.successes as f64 / eps,
            mean_final_error_deg: stats.final_error_sum / eps,
            blowups: stats.blowups,
            policy_loss: u.policy_loss,
            value_loss: u.value_loss,
            entropy: u.entropy,
            approx_kl: u.approx_kl,
            clip_fraction: u.clip_fraction,
            learning_rate: u.learning_rate,
            grad_norm: u.grad_norm,
            explained_variance: u.explained_variance,
            rollout_s: stats.wall_s,
            update_s: u.seconds,
            physics_share: stats.physics_s / workers.max(1) as f64 / cycle,
        };
        writeln!(self.metrics, "{}", rec.csv()).map_err(|e| TrainError::Io(e.to_string()))?;
        self.metrics
            .flush()
            .map_err(|e| TrainError::Io(e.to_string()))?;
        // the snapshot before the checkpoint: a run stopped between the two redoes the
        // update on resume and writes the same snapshot again
        let every = cfg.run.snapshot_every as u64;
        if every > 0 && progress.update % every == 0 {
            let path = snapshot_path(&self.out, progress.update);
            std::fs::create_dir_all(path.parent().unwrap_or(&self.out))
                .map_err(|e| TrainError::Io(format!("{}: {e}", path.display())))?;
            export(&self.ppo, &path, progress, &self.robot, &self.loaded)?;
        }
        if progress.update % cfg.run.checkpoint_every as u64 == 0 {
            save(&self.ppo, progress, &self.out, &self.robot, &self.loaded)?;
        }
        self.last = Some(rec.clone());
        Ok(rec)
    }

    /// Saves the checkpoint and the policy and says what the sitting did;
    /// `interrupted`: stopped before its steps.
    pub fn finish(mut self, interrupted: bool) -> Result<TrainSummary, TrainError> {
        self.progress.wall_s = self.wall_before + self.sitting.elapsed().as_secs_f64();
        save(
            &self.ppo,
            &self.progress,
            &self.out,
            &self.robot,
            &self.loaded,
        )?;
        Ok(TrainSummary {
            steps: self.progress.steps,
            updates: self.progress.update,
            wall_s: self.progress.wall_s,
            last: self.last,
            interrupted,
            policy: policy_path(&self.out),
        })
    }
}

fn save(
    ppo: &Ppo,
    progress: &Progress,
    out: &Path,
    robot: &Robot,
    loaded: &LoadedConfig,
) -> Result<(), TrainError> {
    let extra = serde_json::to_value(progress).map_err(|e| TrainError::Io(e.to_string()))?;
    ppo.save_checkpoint(&checkpoint_path(out), &extra)
        .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    export(ppo, &policy_path(out), progress, robot, loaded)
}

/// Writes the policy file at `path`, its metadata from the run so far.
fn export(
    ppo: &Ppo,
    path: &Path,
    progress: &Progress,
    robot: &Robot,
    loaded: &LoadedConfig,
) -> Result<(), TrainError> {
    let meta = policy_metadata(robot, loaded, progress.steps, progress.wall_s);
    ppo.export_policy(path, &meta)
        .map_err(|e| TrainError::Ppo(e.to_string()))
}

/// What of a run a folder holds: its metrics or a checkpoint.
fn holds_run(out: &Path) -> bool {
    metrics_path(out).exists() || checkpoint_path(out).exists()
}

/// Refuses to start afresh in a folder holding a run, or with `force` renames the folder
/// to the first free `OUT.old-N`, so no run is ever overwritten.
fn keep_previous_run(out: &Path, force: bool) -> Result<(), TrainError> {
    if !holds_run(out) {
        return Ok(());
    }
    if !force {
        return Err(TrainError::RunExists(format!(
            "{} already holds a run (metrics.csv or a checkpoint): pass --resume to continue it, or --force to move it aside and start afresh",
            out.display()
        )));
    }
    let name = out
        .file_name()
        .map_or("run".into(), |n| n.to_string_lossy().into_owned());
    let aside = (1..)
        .map(|n| out.with_file_name(format!("{name}.old-{n}")))
        .find(|p| !p.exists())
        .expect("some N is free");
    std::fs::rename(out, &aside).map_err(|e| {
        TrainError::Io(format!(
            "cannot move {} aside to {}: {e}",
            out.display(),
            aside.display()
        ))
    })?;
    eprintln!(
        "moved the previous run {} aside to {}",
        out.display(),
        aside.display()
    );
    Ok(())
}

/// Drops metrics rows past the checkpoint's update, so a resumed run appends exactly.
fn truncate_metrics(out: &Path, update: u64) -> Result<(), TrainError> {
    let path = metrics_path(out);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(());
    };
    let mut kept = String::from(CSV_HEADER);
    kept.push('\n');
    for line in text.lines().skip(1) {
        if UpdateRecord::from_csv(line).is_some_and(|r| r.update <= update) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    let tmp = path.with_extension("csv.partial");
    std::fs::write(&tmp, kept)
        .and_then(|_| std::fs::rename(&tmp, &path))
        .map_err(|e| TrainError::Io(e.to_string()))
}
