//! astrodog-sim: the A1 quadruped from its URDF as one rapier multibody in weak-gravity
//! free fall, or on the planar air-bearing platform.
//!
//! - [`Robot`]: the URDF, parsed and validated (urdf-rs), the one source of the robot's
//!   numbers.
//! - [`Sim`]: rapier multibody, PD joint drive with the URDF's torque and speed limits,
//!   self-collision, and the momentum projection that keeps flight physical.
//! - [`Scenario`], [`Script`]: the TOML files that start and drive a maneuver.
//! - [`Frame`]: the state after each control step, as every sink consumes it.
//! - [`reference`]: the attitude that conservation of momentum implies for a recorded
//!   joint motion, computed without rapier, to check the simulator.

pub mod attitude;
mod config;
mod error;
mod frame;
mod ground;
pub mod hop;
mod perturb;
pub mod reference;
mod robot;
mod scenario;
mod script;
mod sim;

pub use config::{Fidelity, SelfCollision, SimConfig};
pub use error::{escape_control, one_line, Result, SimError};
pub use frame::{
    Frame, FrameRecord, GroundContact, Phase, SelfContact, TrajectoryHeader, REST_SPEED_MPS,
    TRAJECTORY_FORMAT,
};
pub use ground::{
    rock_height, Ground, Rock, RESTITUTION_MIN_SPEED_MPS, ROCK_CELL_M, ROCK_FIELD_HALF_M,
};
pub use hop::{Hop, TakeoffPlan};
pub use perturb::Perturbation;
pub use robot::{
    Geometry, Inertial, JointLimits, Link, LinkJoint, Pose, Robot, Shape, JOINT_NAMES, NUM_JOINTS,
};
pub use scenario::{Initial, Scenario, Success, Target};
pub use script::{JointWave, Script};
pub use sim::{InitialState, Momentum, Sim};

impl Scenario {
    /// The initial state of this scenario for a robot.
    pub fn initial_state(&self, robot: &Robot) -> Result<InitialState> {
        if let Some(plan) = self.takeoff_plan(robot)? {
            return Ok(InitialState {
                attitude_rpy: attitude::to_euler(&plan.attitude),
                body_rate: [0.0; 3],
                joints: plan.start_pose,
                base_pos: plan.base_pos.into(),
                base_velocity: [0.0; 3],
                standing: true,
            });
        }
        Ok(InitialState {
            attitude_rpy: self.initial.attitude_deg.map(f64::to_radians),
            body_rate: self.initial.body_rate_dps.map(f64::to_radians),
            joints: self.initial_joints(robot)?,
            base_pos: self.initial.base_pos_m,
            base_velocity: self.initial.base_velocity_mps,
            standing: false,
        })
    }

    /// The takeoff's plan of a hop (None without a `[hop]`).
    pub fn takeoff_plan(&self, robot: &Robot) -> Result<Option<TakeoffPlan>> {
        let (Some(hop), Some(ground)) = (&self.hop, &self.ground) else {
            return Ok(None);
        };
        let i = &self.initial;
        TakeoffPlan::new(
            robot,
            hop,
            ground,
            self.gravity_mps2,
            i.attitude_deg[2].to_radians(),
            [i.base_pos_m[0], i.base_pos_m[1]],
        )
        .map(Some)
        .map_err(|reason| SimError::Scenario {
            path: self.name.clone(),
            reason,
        })
    }

    /// The one way every command builds a scenario's simulator: the robot with the
    /// scenario's model errors, the drive with its gains, at its initial state; `robot`
    /// stays the nominal model controllers are told of ([`Sim::model`]). `fidelity`
    /// overrides the scenario's own.
    pub fn build_sim(&self, robot: &Robot, fidelity: Option<Fidelity>) -> Result<Sim> {
        let init = self.initial_state(robot)?;
        let sim = Sim::new(
            self.perturb.apply_to(robot)?,
            self.sim_config(fidelity),
            &init,
        )?;
        Ok(if self.perturb.changes_model() {
            sim.with_model(robot.clone())
        } else {
            sim
        })
    }
}
