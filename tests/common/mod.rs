//! Helpers shared by the scenario tests: load the repository's files, run an episode,
//! collect its frames.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use astrodog_sim::{Frame, Robot, Scenario, Script, SelfCollision, Sim, SimConfig};

pub fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The files of a repository folder with an extension, sorted by name.
pub fn files(dir: &str, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(repo(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    v.sort();
    v
}

/// Runs the CLI from the repository's root with extra environment variables.
pub fn astrodog_env(args: &[&str], env: &[(&str, &str)]) -> std::process::Output {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_astrodog"));
    cmd.args(args).current_dir(repo(""));
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("binary runs")
}

/// Runs the CLI from the repository's root.
pub fn astrodog(args: &[&str]) -> std::process::Output {
    astrodog_env(args, &[])
}

/// Runs the CLI with `args` and `--out out` (a `run` that writes a trajectory file),
/// asserts it succeeded, and returns the file's JSON.
pub fn cli_trajectory(args: &[&str], out: &Path) -> serde_json::Value {
    let mut all = args.to_vec();
    all.extend(["--out", out.to_str().expect("a UTF-8 path")]);
    let run = astrodog(&all);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(out).expect("the trajectory file"))
        .expect("trajectory JSON")
}

/// A path in this test process's own temporary folder `astrodog-<what>-<pid>`.
pub fn tmp_in(what: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("astrodog-{what}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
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
