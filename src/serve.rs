//! `astrodog serve`: the browser visualiser (the server itself is astrodog-server).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Result;
use astrodog_env::Controller;
use astrodog_server::PolicyLoader;
use astrodog_sim::{InitialState, Robot, Scenario};

/// Trained policies (`policies/*.safetensors`) through astrodog-train.
struct TrainedPolicies {
    robot: Robot,
}

impl PolicyLoader for TrainedPolicies {
    fn check(&self, path: &Path) -> Result<(), String> {
        // whether the policy fits a scenario's rate and kind is checked, with its
        // reason, when an episode starts
        astrodog_train::PolicyController::check(path, &self.robot).map_err(|e| e.to_string())
    }

    fn load(
        &self,
        path: &Path,
        robot: &Robot,
        scenario: &Scenario,
        _init: &InitialState,
    ) -> Result<Box<dyn Controller>, String> {
        astrodog_train::PolicyController::load(path, robot, scenario)
            .map(|c| Box::new(c) as Box<dyn Controller>)
            .map_err(|e| e.to_string())
    }
}

/// Options of `astrodog serve`.
#[derive(clap::Args)]
pub struct ServeArgs {
    /// Address to listen on; loopback by default, port 0 picks a free port.
    #[arg(long, default_value = astrodog_server::DEFAULT_ADDR)]
    addr: SocketAddr,
    /// The page to serve (nothing outside this folder is served).
    #[arg(long, default_value = "web")]
    web: PathBuf,
    /// Scenario files offered to viewers.
    #[arg(long, default_value = "tests/scenarios")]
    scenarios: PathBuf,
    /// Script files offered as policies `script/NAME`.
    #[arg(long, default_value = "tests/scenarios/scripts")]
    scripts: PathBuf,
    /// Trained policies (`*.safetensors`) offered as `policy/NAME`.
    #[arg(long, default_value = "policies")]
    policies: PathBuf,
    /// Trajectory files (`*.json`, as `astrodog run --out` writes them) listed at
    /// `/api/trajectories` for the page to replay.
    #[arg(long, value_name = "DIR")]
    trajectories: Option<PathBuf>,
    /// Robot description.
    #[arg(long, default_value = "urdf/a1.urdf")]
    urdf: PathBuf,
    /// Viewers connected at once.
    #[arg(long, default_value_t = 64)]
    max_viewers: usize,
    /// Also answer requests whose Host is NAME (or NAME:PORT), e.g. this machine's name
    /// when binding another address than loopback; repeatable. Any other Host is refused.
    #[arg(long = "allow-host", value_name = "NAME")]
    allow_host: Vec<String>,
}

/// Serves until Ctrl-C.
pub fn run(args: ServeArgs) -> Result<()> {
    let mut cfg = astrodog_server::ServerConfig::in_repo(".", args.addr);
    cfg.web_dir = args.web;
    cfg.scenarios_dir = args.scenarios;
    cfg.scripts_dir = args.scripts;
    cfg.policies_dir = args.policies;
    cfg.trajectories_dir = args.trajectories;
    cfg.robot = super::load_robot(&args.urdf)?;
    cfg.policy_loader = Arc::new(TrainedPolicies {
        robot: cfg.robot.clone(),
    });
    cfg.allowed_hosts = args.allow_host;
    cfg.limits.max_viewers = args.max_viewers;
    astrodog_server::serve_blocking(cfg)?;
    Ok(())
}
