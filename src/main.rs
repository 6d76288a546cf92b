//! The astrodog command line: run, bench, train, eval, export, serve, record.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

use astrodog_env::{run_episode, Controller, Episode, RewardConfig, TrajectoryWriter};
use astrodog_sim::{Fidelity, Robot, Scenario, Sim};
use astrodog_train::{build_controller, ControllerSpec};

mod bench;
mod eval;
mod learn;
mod record;
mod serve;

/// astrodog: a quadruped that rights itself in mid-air on an asteroid.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate one scenario and write its trajectory (JSON).
    Run {
        #[command(flatten)]
        episode: EpisodeArgs,
        /// Output trajectory file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Measure simulation speed and accuracy on one thread.
    Bench {
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Robot description.
        #[arg(long, default_value = "urdf/a1.urdf")]
        urdf: PathBuf,
        /// Simulated seconds per measurement.
        #[arg(long, default_value_t = 8.0)]
        seconds: f64,
        /// Instead: rollout throughput and PPO update time of this training config, on
        /// one thread and on every core.
        #[arg(long)]
        training: Option<PathBuf>,
        /// Updates per measurement with --training.
        #[arg(long, default_value_t = 3)]
        updates: usize,
        /// With --training: the rollouts' random streams instead of the config's
        /// (`environment`: one per environment, work stealing; `worker`: one per thread).
        #[arg(long, value_parser = parse_streams)]
        streams: Option<astrodog_train::Streams>,
    },
    /// Train a policy with PPO.
    Train(learn::TrainArgs),
    /// Write a policy as an ONNX model: the actor with its observation normaliser, the
    /// mean action out, the policy's header as metadata.
    Export {
        /// The policy file (safetensors).
        #[arg(long)]
        policy: PathBuf,
        /// The ONNX file to write.
        #[arg(long)]
        onnx: PathBuf,
    },
    /// Evaluate a policy on a scenario or an evaluation set.
    Eval(eval::EvalArgs),
    /// Serve the browser visualiser: watch and steer maneuvers live in a browser.
    Serve(serve::ServeArgs),
    /// Record one episode for the Rerun viewer: an .rrd file, or live to a viewer.
    Record(record::RecordArgs),
}

/// What `run` and `record` share: the episode and what drives it.
#[derive(clap::Args)]
struct EpisodeArgs {
    /// Scenario file (TOML).
    #[arg(long)]
    scenario: PathBuf,
    /// Policy file, `zero` for the built-in zero-action policy (the default), or
    /// `landing` for the built-in compliant landing law (for scenarios with a ground).
    #[arg(long, conflicts_with = "script")]
    policy: Option<String>,
    /// Scripted joint targets (TOML).
    #[arg(long)]
    script: Option<PathBuf>,
    /// Solver preset, overriding the scenario's: fast or accurate.
    #[arg(long)]
    fidelity: Option<String>,
    /// Robot description.
    #[arg(long, default_value = "urdf/a1.urdf")]
    urdf: PathBuf,
}

impl EpisodeArgs {
    /// The simulator at the scenario's start, the scenario and its controller.
    fn prepare(&self) -> Result<(Sim, Scenario, Box<dyn Controller + Send>)> {
        let robot = load_robot(&self.urdf)?;
        let sc = Scenario::from_file(&self.scenario)?;
        let fidelity = self.fidelity.as_deref().map(Fidelity::parse).transpose()?;
        let spec = ControllerSpec::from_args(self.script.as_deref(), self.policy.as_deref());
        let controller = build_controller(&spec, &robot, &sc)?;
        let sim = sc.build_sim(&robot, fidelity)?;
        Ok((sim, sc, controller))
    }
}

fn load_robot(path: &PathBuf) -> Result<Robot> {
    if path == &PathBuf::from("urdf/a1.urdf") && !path.exists() {
        // the default path outside the repository: the shipped robot
        return Ok(Robot::a1());
    }
    Ok(Robot::from_file(path)?)
}

fn run(args: EpisodeArgs, out: PathBuf) -> Result<()> {
    let (sim, sc, mut controller) = args.prepare()?;
    let mut writer = TrajectoryWriter::create(&out, &sim, &sc)?;
    let mut episode = Episode::new(sim, sc);
    let summary = run_episode(
        &mut episode,
        controller.as_mut(),
        RewardConfig::default(),
        &mut [&mut writer],
    )?;
    writer.finish(&summary)?;
    eprintln!(
        "{}: {} steps, final error roll {:.2} pitch {:.2} yaw {:.2} deg -> {}",
        summary.scenario,
        summary.steps,
        summary.final_error_deg[0],
        summary.final_error_deg[1],
        summary.final_error_deg[2],
        out.display()
    );
    Ok(())
}

fn export(policy: &std::path::Path, onnx: &std::path::Path) -> Result<()> {
    let p = astrodog_ppo::Policy::load(policy)?;
    let bytes = p.export_onnx(onnx)?;
    eprintln!(
        "{} -> {} ({bytes} bytes, ONNX opset {}, input obs [N, {}], output action [N, {}])",
        policy.display(),
        onnx.display(),
        astrodog_ppo::ONNX_OPSET,
        p.obs_dim(),
        p.act_dim()
    );
    Ok(())
}

/// The error and its causes on one line, each cause once: an error that already shows
/// its source (`cannot listen on ADDR: Address already in use`) is not followed by it again.
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string().replace(['\n', '\r'], " ");
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run { episode, out } => run(episode, out),
        Command::Bench {
            json,
            urdf,
            seconds,
            training,
            updates,
            streams,
        } => load_robot(&urdf).and_then(|r| match training {
            Some(cfg) => bench::training(r, &cfg, updates, streams, json),
            None => bench::run(r, json, seconds),
        }),
        Command::Serve(args) => serve::run(args),
        Command::Export { policy, onnx } => export(&policy, &onnx),
        Command::Record(args) => record::run(args),
        Command::Train(args) => {
            load_robot(&PathBuf::from("urdf/a1.urdf")).and_then(|r| learn::train_cmd(args, r))
        }
        Command::Eval(args) => {
            load_robot(&PathBuf::from("urdf/a1.urdf")).and_then(|r| eval::eval_cmd(args, r))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// `--streams`: `environment` or `worker`.
fn parse_streams(s: &str) -> std::result::Result<astrodog_train::Streams, String> {
    match s {
        "environment" => Ok(astrodog_train::Streams::Environment),
        "worker" => Ok(astrodog_train::Streams::Worker),
        other => Err(format!("{other:?}: expected environment or worker")),
    }
}
