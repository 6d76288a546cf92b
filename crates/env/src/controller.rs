//! What chooses the PD targets each control step.

use astrodog_sim::{Frame, Robot, Script, NUM_JOINTS};

/// Chooses joint targets (rad) from the latest frame.
pub trait Controller {
    /// Targets for the control step that starts at `frame`.
    fn targets(&mut self, frame: &Frame) -> [f64; NUM_JOINTS];
    /// A short description for summaries and recordings.
    fn describe(&self) -> String;
}

/// The built-in zero-action policy: the normalised action 0 on every joint, which the
/// action mapping sends to the middle of each joint's range.
pub struct ZeroPolicy {
    targets: [f64; NUM_JOINTS],
}

impl ZeroPolicy {
    /// The zero policy for a robot.
    pub fn new(robot: &Robot) -> Self {
        Self {
            targets: robot.nominal_pose(),
        }
    }
}

impl Controller for ZeroPolicy {
    fn targets(&mut self, _frame: &Frame) -> [f64; NUM_JOINTS] {
        self.targets
    }
    fn describe(&self) -> String {
        "zero policy".into()
    }
}

/// Scripted sinusoidal targets; joints the script does not name hold their initial angle.
pub struct ScriptController {
    script: Script,
    hold: [f64; NUM_JOINTS],
    name: String,
}

impl ScriptController {
    /// A script that starts from initial joint angles `hold`.
    pub fn new(script: Script, hold: [f64; NUM_JOINTS], name: impl Into<String>) -> Self {
        Self {
            script,
            hold,
            name: name.into(),
        }
    }
}

impl Controller for ScriptController {
    fn targets(&mut self, frame: &Frame) -> [f64; NUM_JOINTS] {
        self.script.targets(frame.t, &self.hold)
    }
    fn describe(&self) -> String {
        format!("script {}", self.name)
    }
}
