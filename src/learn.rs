//! `astrodog train`.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use astrodog_sim::Robot;
use astrodog_train::{plot, read_metrics, train, TrainConfig, TrainOptions};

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
