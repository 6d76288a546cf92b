//! `astrodog record`: one episode as a Rerun recording (the recorder is astrodog-record).
//!
//! The episode is built exactly as `astrodog run` builds it (`EpisodeArgs`) and driven
//! by the same runner; the recorder is one more frame sink, so the recording is never a
//! second simulation.

use std::path::PathBuf;

use anyhow::Result;
#[cfg(feature = "record")]
use astrodog_env::{
    run_episode, Episode, EpisodeMeter, EpisodeSummary, RewardConfig, StepRecord, TrajectoryFile,
};
#[cfg(feature = "record")]
use astrodog_record::{Output, Recorder, RecordingMeta};

/// Options of `astrodog record`.
#[derive(clap::Args)]
#[cfg_attr(not(feature = "record"), allow(dead_code))]
pub struct RecordArgs {
    #[command(flatten)]
    episode: crate::EpisodeArgs,
    /// Output recording (.rrd); open it with `rerun FILE.rrd` (viewer 0.36.3).
    #[arg(long, required_unless_present_any = ["spawn", "connect"], conflicts_with_all = ["spawn", "connect"])]
    out: Option<PathBuf>,
    /// Stream live to a viewer spawned from the `rerun` executable on PATH.
    #[arg(long, conflicts_with = "connect")]
    spawn: bool,
    /// Stream live to a running viewer: HOST:PORT or rerun+http://HOST:PORT/proxy.
    #[arg(long, value_name = "ADDR")]
    connect: Option<String>,
    /// Instead of simulating, record this trajectory file of the scenario: one that
    /// `astrodog run --out` wrote, or another simulator's in the same format (the MuJoCo
    /// sim-to-sim script's).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["policy", "script", "fidelity"])]
    trajectory: Option<PathBuf>,
}

/// Runs `astrodog record` (an error in a build without the `record` feature).
#[cfg(not(feature = "record"))]
pub fn run(_args: RecordArgs) -> Result<()> {
    anyhow::bail!(
        "this astrodog was built without the `record` feature (Rerun): build it with \
         `--features record`, e.g. `cargo run --release --features record -- record ...`"
    )
}

/// Runs `astrodog record`.
#[cfg(feature = "record")]
pub fn run(args: RecordArgs) -> Result<()> {
    let output = match (&args.out, &args.connect) {
        (Some(path), _) => Output::File(path.clone()),
        (None, Some(addr)) => Output::Connect(addr.clone()),
        (None, None) => Output::Spawn,
    };
    let (summary, stats) = match &args.trajectory {
        Some(file) => record_file(&args, file, &output)?,
        None => record_episode(&args, &output)?,
    };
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

/// Simulates the episode, the recorder one of the runner's sinks.
#[cfg(feature = "record")]
fn record_episode(
    args: &RecordArgs,
    output: &Output,
) -> Result<(EpisodeSummary, astrodog_record::RecordingStats)> {
    let (sim, sc, mut controller) = args.episode.prepare()?;
    let meta = RecordingMeta {
        scenario_path: args.episode.scenario.display().to_string(),
        controller: controller.describe(),
        controller_path: match (&args.episode.script, &args.episode.policy) {
            (Some(p), _) => Some(p.display().to_string()),
            (None, Some(p)) if p != "zero" => Some(p.clone()),
            _ => None,
        },
        urdf: args.episode.urdf.display().to_string(),
    };
    let mut recorder = Recorder::create(output, sim.robot(), &sc, &meta)?;
    let mut episode = Episode::new(sim, sc);
    let summary = run_episode(
        &mut episode,
        controller.as_mut(),
        RewardConfig::default(),
        &mut [&mut recorder],
    )?;
    let stats = recorder.finish(&summary)?;
    Ok((summary, stats))
}

/// Records a trajectory file's frames against the scenario, measured as `run` measures
/// an episode, on the scenario's ground (a rough one's rocks laid by a simulator built
/// from the scenario).
#[cfg(feature = "record")]
fn record_file(
    args: &RecordArgs,
    file: &std::path::Path,
    output: &Output,
) -> Result<(EpisodeSummary, astrodog_record::RecordingStats)> {
    let robot = crate::load_robot(&args.episode.urdf)?;
    let sc = astrodog_sim::Scenario::from_file(&args.episode.scenario)?;
    let traj = TrajectoryFile::read(file, &robot)?;
    if let Some(name) = traj.scenario.as_ref().filter(|n| **n != sc.name) {
        anyhow::bail!(
            "{} is a trajectory of scenario {name:?}, not of {:?} ({})",
            file.display(),
            sc.name,
            args.episode.scenario.display()
        );
    }
    if (traj.control_hz - sc.control_hz).abs() > 1e-9 {
        anyhow::bail!(
            "{} runs at {} Hz, its scenario at {} Hz",
            file.display(),
            traj.control_hz,
            sc.control_hz
        );
    }
    let controller = traj
        .controller
        .clone()
        .unwrap_or_else(|| "trajectory file".into());
    let meta = RecordingMeta {
        scenario_path: args.episode.scenario.display().to_string(),
        controller: controller.clone(),
        controller_path: Some(file.display().to_string()),
        urdf: args.episode.urdf.display().to_string(),
    };
    let mut recorder = Recorder::create(output, &robot, &sc, &meta)?;
    // a rough ground's rocks, as a simulator of the scenario lays them (they depend on
    // the robot's start, so they come from a built one)
    recorder.log_rocks(sc.build_sim(&robot, None)?.rocks())?;
    let mut meter = EpisodeMeter::for_frames(&sc, &robot);
    for (frame, reward) in traj.frames.iter().zip(&traj.rewards) {
        meter.add(frame, reward.get("total").copied().unwrap_or(0.0));
        recorder.log_frame(&robot, &StepRecord { frame, reward })?;
    }
    let summary = meter.summary(&controller);
    let stats = recorder.finish(&summary)?;
    Ok((summary, stats))
}
