//! What chooses the PD targets each control step.

use astrodog_sim::{Robot, Script, NUM_JOINTS};

use crate::stepper::{Hold, Sensed};

/// Chooses joint targets (rad) from what the sensors report. The stepper
/// ([`crate::Stepper`]) asks it every [`Controller::decimation`] control steps and
/// holds the targets in between.
pub trait Controller {
    /// Targets for the control step that starts at the sensed state.
    fn targets(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS];
    /// A short description for summaries and recordings.
    fn describe(&self) -> String;
    /// Control steps per decision (1: every step).
    fn decimation(&self) -> usize {
        1
    }
    /// The landing hold: in the episode's last seconds no new decision is asked for
    /// and the drive holds a pose (by default none).
    fn hold(&self) -> Hold {
        Hold::default()
    }
    /// Whether it drives the joints on the ground too. If not (the default: a flight
    /// policy), the stepper hands the joints to the compliant landing law
    /// ([`crate::CompliantLanding`]) at the first ground contact.
    fn drives_landing(&self) -> bool {
        false
    }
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
    fn targets(&mut self, _sensed: &Sensed) -> [f64; NUM_JOINTS] {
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
    fn targets(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS] {
        self.script.targets(sensed.t, &self.hold)
    }
    /// A script's targets hold for the whole episode, on the ground too.
    fn drives_landing(&self) -> bool {
        true
    }
    fn describe(&self) -> String {
        format!("script {}", self.name)
    }
}
