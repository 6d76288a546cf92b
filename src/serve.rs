//! `astrodog serve`: the browser visualiser (the server itself is astrodog-server).

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Result;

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
    /// Trained policies offered as `policy/NAME`.
    #[arg(long, default_value = "policies")]
    policies: PathBuf,
    /// Robot description.
    #[arg(long, default_value = "urdf/a1.urdf")]
    urdf: PathBuf,
    /// Viewers connected at once.
    #[arg(long, default_value_t = 64)]
    max_viewers: usize,
}

/// Serves until Ctrl-C.
pub fn run(args: ServeArgs) -> Result<()> {
    let mut cfg = astrodog_server::ServerConfig::in_repo(".", args.addr);
    cfg.web_dir = args.web;
    cfg.scenarios_dir = args.scenarios;
    cfg.scripts_dir = args.scripts;
    cfg.policies_dir = args.policies;
    cfg.robot = super::load_robot(&args.urdf)?;
    cfg.limits.max_viewers = args.max_viewers;
    astrodog_server::serve_blocking(cfg)?;
    Ok(())
}
