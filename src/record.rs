//! `astrodog record`: one episode as a Rerun recording (the recorder is astrodog-record).
//!
//! The episode is built exactly as `astrodog run` builds it and driven by the same
//! runner; the recorder is one more frame sink, so the recording is never a second
//! simulation.

use std::path::PathBuf;

use anyhow::Result;
use astrodog_env::{run_episode, Episode, RewardConfig};
use astrodog_record::{Output, Recorder, RecordingMeta};
use astrodog_sim::{Fidelity, Scenario, Sim};

/// Options of `astrodog record`.
#[derive(clap::Args)]
pub struct RecordArgs {
    /// Scenario file (TOML).
    #[arg(long)]
    scenario: PathBuf,
    /// Policy file, or `zero` for the built-in zero-action policy (the default).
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
    /// Output recording (.rrd); open it with `rerun FILE.rrd` (viewer 0.36.3).
    #[arg(long, required_unless_present_any = ["spawn", "connect"], conflicts_with_all = ["spawn", "connect"])]
    out: Option<PathBuf>,
    /// Stream live to a viewer spawned from the `rerun` executable on PATH.
    #[arg(long, conflicts_with = "connect")]
    spawn: bool,
    /// Stream live to a running viewer: HOST:PORT or rerun+http://HOST:PORT/proxy.
    #[arg(long, value_name = "ADDR")]
    connect: Option<String>,
}

/// Runs `astrodog record`.
pub fn run(args: RecordArgs) -> Result<()> {
    let robot = crate::load_robot(&args.urdf)?;
    let sc = Scenario::from_file(&args.scenario)?;
    let fidelity = args.fidelity.as_deref().map(Fidelity::parse).transpose()?;
    let init = sc.initial_state(&robot)?;
    let mut controller = crate::build_controller(
        args.script.as_ref(),
        args.policy.as_deref(),
        &robot,
        &sc,
        &init,
    )?;
    let sim = Sim::new(robot, sc.sim_config(fidelity), &init)?;
    let output = match (&args.out, &args.connect) {
        (Some(path), _) => Output::File(path.clone()),
        (None, Some(addr)) => Output::Connect(addr.clone()),
        (None, None) => Output::Spawn,
    };
    let meta = RecordingMeta {
        scenario_path: args.scenario.display().to_string(),
        controller: controller.describe(),
        controller_path: match (&args.script, &args.policy) {
            (Some(p), _) => Some(p.display().to_string()),
            (None, Some(p)) if p != "zero" => Some(p.clone()),
            _ => None,
        },
        urdf: args.urdf.display().to_string(),
    };
    let mut recorder = Recorder::create(&output, sim.robot(), &sc, &meta)?;
    let mut episode = Episode::new(sim, sc);
    let summary = run_episode(
        &mut episode,
        controller.as_mut(),
        RewardConfig::default(),
        &mut [&mut recorder],
    )?;
    let stats = recorder.finish(&summary)?;
    eprintln!(
        "{}: {} frames, final error roll {:.2} pitch {:.2} yaw {:.2} deg -> {} (rerun {})",
        summary.scenario,
        stats.frames,
        summary.final_error_deg[0],
        summary.final_error_deg[1],
        summary.final_error_deg[2],
        stats.destination,
        astrodog_record::rerun_version(),
    );
    Ok(())
}
