//! `astrodog train` and `astrodog eval`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use astrodog_env::{run_episode, Episode, EpisodeSummary, RewardConfig};
use astrodog_sim::{Fidelity, Robot, Scenario, Sim};
use astrodog_train::{plot, read_metrics, train, PolicyController, TrainConfig, TrainOptions};

/// `astrodog train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Training config (TOML).
    #[arg(long)]
    config: PathBuf,
    /// Environment steps to train for, overriding the config's `run.total_steps`.
    #[arg(long)]
    steps: Option<u64>,
    /// Output directory (default: runs/<config name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue exactly from the checkpoint in the output directory.
    #[arg(long)]
    resume: bool,
    /// When the output directory already holds a run, move it aside to DIR.old-N (it is
    /// never deleted) and start afresh.
    #[arg(long, conflicts_with = "resume")]
    force: bool,
}

/// `astrodog eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// Policy file (safetensors), or `zero`.
    #[arg(long)]
    policy: String,
    /// Scenario file, or a directory of scenario files (an evaluation set).
    #[arg(long)]
    scenario: PathBuf,
    /// Episodes per scenario (they differ only when --sample draws actions).
    #[arg(long, default_value_t = 1)]
    episodes: usize,
    /// Seed for sampled actions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Sample actions from the policy instead of acting with its mean.
    #[arg(long)]
    sample: bool,
    /// Solver preset, overriding the scenarios': fast or accurate.
    #[arg(long)]
    fidelity: Option<String>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Also draw attitude error against time (PNG) for up to 12 of the episodes,
    /// evenly spread over the set.
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// Collects one episode's per-axis attitude error against time for the plot.
struct ErrorTrace {
    target: nalgebra::UnitQuaternion<f64>,
    axes: [Vec<(f64, f64)>; 3],
}

impl astrodog_env::FrameSink for ErrorTrace {
    fn frame(&mut self, _: &Sim, rec: &astrodog_env::StepRecord<'_>) -> astrodog_sim::Result<()> {
        let e = astrodog_env::attitude_error(rec.frame, &self.target);
        for (k, a) in self.axes.iter_mut().enumerate() {
            a.push((rec.frame.t, e[k].to_degrees()));
        }
        Ok(())
    }
}

/// Runs `train`, with a progress bar, and saves a checkpoint on Ctrl-C or SIGTERM (what a
/// cluster scheduler sends); a second Ctrl-C exits at once.
pub fn train_cmd(args: TrainArgs, robot: Robot) -> Result<()> {
    // refuse a bad config before any work starts
    let loaded = TrainConfig::load(&args.config)?;
    let name = args
        .config
        .file_stem()
        .map_or("run".into(), |s| s.to_string_lossy().replace(".train", ""));
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("runs").join(&name));
    let total = args.steps.unwrap_or(loaded.config.run.total_steps);
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                eprintln!("\nstopped at once, without a checkpoint");
                std::process::exit(130);
            }
            eprintln!("\nstopping after this update; a checkpoint will be saved (Ctrl-C again to stop at once)");
        })
        .context("cannot install the Ctrl-C handler")?;
    }
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {msg}  ETA {eta}")
            .expect("valid template"),
    );
    let opts = TrainOptions {
        config: args.config.clone(),
        steps: Some(total),
        out: out.clone(),
        resume: args.resume,
        force: args.force,
    };
    let summary = train(&opts, &robot, &stop, &mut |rec, _| {
        bar.set_position(rec.steps.min(total));
        bar.set_message(format!(
            "{:.0} steps/s  return {:.1}  success {:.0}%  err {:.1} deg",
            rec.rollout_steps_per_s,
            rec.mean_return,
            rec.success_rate * 100.0,
            rec.mean_final_error_deg
        ));
    })?;
    bar.finish_and_clear();
    let records = read_metrics(&out);
    let curve = out.join("training_curve.png");
    plot::training_curve(&records, &name, &curve)?;
    eprintln!(
        "{} {} steps in {} updates, {:.0} s of training; policy {}, curve {}",
        if summary.interrupted {
            "stopped at"
        } else {
            "trained"
        },
        summary.steps,
        summary.updates,
        summary.wall_s,
        summary.policy.display(),
        curve.display()
    );
    Ok(())
}

/// One episode of an evaluation.
#[derive(Serialize)]
struct EvalEpisode {
    scenario: String,
    episode: usize,
    #[serde(flatten)]
    summary: EpisodeSummary,
}

#[derive(Serialize)]
struct EvalReport {
    policy: String,
    fidelity: Option<String>,
    episodes: Vec<EvalEpisode>,
    success_rate: f64,
    mean_final_error_deg: [f64; 3],
    /// The largest start-to-target angle among the successful episodes (deg).
    largest_corrected_deg: f64,
    /// Time from which the attitude stays within the tolerance, over the successful
    /// episodes: mean and worst (s).
    mean_time_to_tolerance_s: f64,
    worst_time_to_tolerance_s: f64,
    /// The largest error on an axis the maneuver does not turn, over the episodes that
    /// turn at all (deg).
    max_cross_axis_error_deg: f64,
}

fn scenario_files(path: &Path) -> Result<Vec<PathBuf>> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("cannot read {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        if files.is_empty() {
            bail!("no scenario files (*.toml) in {}", path.display());
        }
        Ok(files)
    } else {
        Ok(vec![path.to_path_buf()])
    }
}

/// `x` with two decimals, never `-0.00`: a value that rounds to zero prints as zero.
fn fixed2(x: f64) -> String {
    let s = format!("{x:.2}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// Runs `eval`: every scenario, every episode, through the one runner.
pub fn eval_cmd(args: EvalArgs, robot: Robot) -> Result<()> {
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let fidelity = args.fidelity.as_deref().map(Fidelity::parse).transpose()?;
    let files = scenario_files(&args.scenario)?;
    let scenarios: Vec<Scenario> = files
        .iter()
        .map(Scenario::from_file)
        .collect::<Result<_, _>>()?;
    let mut episodes = Vec::new();
    let mut angles = Vec::new();
    let total = scenarios.len() * args.episodes;
    let plotted = total.min(12);
    // episode indices drawn in the plot, evenly spread over the set
    let in_plot = |i: usize| {
        args.plot.is_some() && (0..plotted).any(|k| k * (total - 1) / (plotted - 1).max(1) == i)
    };
    let mut curves: Vec<plot::Curve> = Vec::new();
    let mut tolerance: f64 = 0.0;
    for sc in &scenarios {
        if sc.success.is_none() {
            bail!(
                "scenario {} has no [success] criterion to evaluate against",
                sc.name
            );
        }
        for ep in 0..args.episodes {
            let mut controller: Box<dyn astrodog_env::Controller> = if args.policy == "zero" {
                Box::new(astrodog_env::ZeroPolicy::new(&robot))
            } else {
                let c = PolicyController::load(Path::new(&args.policy), &robot, sc)?;
                Box::new(if args.sample {
                    c.sampling(args.seed.wrapping_add(ep as u64))
                } else {
                    c
                })
            };
            let init = sc.initial_state(&robot)?;
            let sim = Sim::new(robot.clone(), sc.sim_config(fidelity), &init)?;
            let mut episode = Episode::new(sim, sc.clone());
            let mut trace = ErrorTrace {
                target: astrodog_sim::attitude::from_euler(
                    sc.target.attitude_deg.map(f64::to_radians),
                ),
                axes: Default::default(),
            };
            let traced = in_plot(episodes.len());
            let mut sinks: Vec<&mut dyn astrodog_env::FrameSink> = Vec::new();
            if traced {
                sinks.push(&mut trace);
            }
            let summary = run_episode(
                &mut episode,
                controller.as_mut(),
                RewardConfig::default(),
                &mut sinks,
            )?;
            if traced {
                let [r, p, y] = sc.initial.attitude_deg;
                let [tr, tp, ty] = sc.target.attitude_deg;
                curves.push((
                    format!("{r:.0}/{p:.0}/{y:.0} -> {tr:.0}/{tp:.0}/{ty:.0}"),
                    trace.axes,
                ));
                tolerance = tolerance.max(sc.success.as_ref().map_or(0.0, |s| s.tolerance_deg));
            }
            let q = |d: [f64; 3]| astrodog_sim::attitude::from_euler(d.map(f64::to_radians));
            angles.push(
                q(sc.initial.attitude_deg)
                    .angle_to(&q(sc.target.attitude_deg))
                    .to_degrees(),
            );
            episodes.push(EvalEpisode {
                scenario: sc.name.clone(),
                episode: ep,
                summary,
            });
        }
    }
    let n = episodes.len() as f64;
    let successes = episodes
        .iter()
        .filter(|e| e.summary.success == Some(true))
        .count() as f64;
    let mut mean_err = [0.0; 3];
    for e in &episodes {
        for (m, x) in mean_err.iter_mut().zip(e.summary.final_error_deg) {
            *m += x.abs() / n;
        }
    }
    if let Some(path) = &args.plot {
        let title = format!(
            "{}: {} of {} episodes{}",
            args.policy,
            curves.len(),
            total,
            args.fidelity
                .as_ref()
                .map_or(String::new(), |f| format!(", {f} fidelity"))
        );
        plot::attitude_plot(&curves, &title, tolerance, path)?;
    }
    let won: Vec<(f64, f64)> = episodes
        .iter()
        .zip(&angles)
        .filter(|(e, _)| e.summary.success == Some(true))
        .map(|(e, a)| (*a, e.summary.time_to_tolerance_s.unwrap_or(f64::NAN)))
        .collect();
    let report = EvalReport {
        policy: args.policy.clone(),
        fidelity: args.fidelity.clone(),
        success_rate: successes / n,
        mean_final_error_deg: mean_err,
        largest_corrected_deg: won.iter().map(|w| w.0).fold(0.0, f64::max),
        // a float sum starts at -0.0: fold from +0.0 so no success reads "-0.00 s"
        mean_time_to_tolerance_s: won.iter().map(|w| w.1).fold(0.0, |a, b| a + b)
            / won.len().max(1) as f64,
        worst_time_to_tolerance_s: won.iter().map(|w| w.1).fold(0.0, f64::max),
        // an episode whose start is its target turns no axis: nothing is cross-axis there
        max_cross_axis_error_deg: episodes
            .iter()
            .zip(&angles)
            .filter(|(_, a)| **a > 1e-9)
            .map(|(e, _)| e.summary.max_cross_axis_error_deg)
            .fold(0.0, f64::max),
        episodes,
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        for e in &report.episodes {
            let s = &e.summary;
            let [r, p, y] = s.final_error_deg.map(fixed2);
            println!(
                "{:<28} final roll {r:>7} pitch {p:>7} yaw {y:>7} deg  {}",
                e.scenario,
                if s.success == Some(true) {
                    "success"
                } else {
                    "fail"
                }
            );
        }
        println!(
            "success rate {:.1}% over {} episodes; largest angle corrected {:.0} deg; within tolerance after {} s on average, {} s at worst; largest cross-axis error {:.1} deg",
            report.success_rate * 100.0,
            report.episodes.len(),
            report.largest_corrected_deg,
            fixed2(report.mean_time_to_tolerance_s),
            fixed2(report.worst_time_to_tolerance_s),
            report.max_cross_axis_error_deg
        );
    }
    Ok(())
}
