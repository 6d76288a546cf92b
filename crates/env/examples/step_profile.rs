//! The bench's motion (the vigorous script from a level start, `astrodog bench`) for N
//! control steps through the one stepper, for profilers: no timing of its own beyond one
//! line, so that `valgrind --tool=callgrind` counts the simulator's instructions.
//!
//! `cargo run --release -p astrodog-env --example step_profile -- [N] [fast|accurate]`
//! (N = 1920, 8 s at 240 Hz, by default); the URDF is `urdf/a1.urdf` or `$URDF`.
use std::error::Error;

use astrodog_env::{RewardConfig, ScriptController, Stepper};
use astrodog_sim::{Fidelity, Robot, Scenario, Script, Sim, SimConfig};

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().collect();
    let steps: usize = match args.get(1) {
        Some(s) => s.parse()?,
        None => 1920,
    };
    let fidelity = match args.get(2).map(String::as_str) {
        None | Some("fast") => Fidelity::Fast,
        Some("accurate") => Fidelity::Accurate,
        Some(other) => return Err(format!("fidelity {other:?}: fast or accurate").into()),
    };
    let robot = Robot::from_file(std::env::var("URDF").unwrap_or("urdf/a1.urdf".into()))?;
    let sc = Scenario::from_toml(
        include_str!("../../../tests/scenarios/cat_righting.toml"),
        "cat_righting",
    )?;
    let script = Script::from_toml(
        include_str!("../../../tests/scenarios/scripts/vigorous.toml"),
        "vigorous",
    )?;
    let init = sc.initial_state(&robot)?;
    let sim = Sim::new(robot, SimConfig::default().with_fidelity(fidelity), &init)?;
    let mut controller = ScriptController::new(script, init.joints, "vigorous");
    let mut stepper = Stepper::new(sim, sc, RewardConfig::default(), 1);
    let start = std::time::Instant::now();
    for _ in 0..steps {
        stepper.control_step(&mut controller)?;
    }
    let s = start.elapsed().as_secs_f64();
    let q = stepper.sim().frame().quat_wxyz;
    println!(
        "{steps} steps, {:.0} steps/s, final attitude (w, x, y, z) {q:?}",
        steps as f64 / s
    );
    Ok(())
}
