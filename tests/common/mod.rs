//! Helpers shared by the scenario tests: load the repository's files, run an episode,
//! collect its frames.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use astrodog_sim::{Frame, Robot, Scenario, Script, SelfCollision, Sim, SimConfig};

pub fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

pub fn robot() -> Robot {
    Robot::from_file(repo("urdf/a1.urdf")).expect("shipped URDF loads")
}

pub fn scenario(name: &str) -> Scenario {
    Scenario::from_file(repo(&format!("tests/scenarios/{name}.toml"))).expect("scenario loads")
}

pub fn script(name: &str) -> Script {
    Script::from_file(repo(&format!("tests/scenarios/scripts/{name}.toml"))).expect("script loads")
}

/// Runs a scenario under a script with a given config; returns every frame (t = 0 first).
pub fn run(
    robot: &Robot,
    scenario: &Scenario,
    script: Option<&Script>,
    cfg: SimConfig,
) -> Vec<Frame> {
    let init = scenario.initial_state(robot).expect("initial state");
    let mut sim = Sim::new(robot.clone(), cfg, &init).expect("sim builds");
    let mut frames = vec![sim.frame()];
    for i in 0..scenario.num_steps() {
        let t = i as f64 / scenario.control_hz;
        let targets = match script {
            Some(s) => s.targets(t, &init.joints),
            None => init.joints,
        };
        sim.step(&targets).expect("step");
        frames.push(sim.frame());
    }
    frames
}

/// The scenario's own settings with overrides.
pub fn config(scenario: &Scenario, f: impl FnOnce(&mut SimConfig)) -> SimConfig {
    let mut cfg = scenario.sim_config(None);
    f(&mut cfg);
    cfg
}

pub fn resolve() -> SelfCollision {
    SelfCollision::Resolve
}
