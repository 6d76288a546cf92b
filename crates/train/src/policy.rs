//! Trained policies as controllers for the runner: loaded from their safetensors file,
//! checked against the robot and the observation layout, acting on each frame.

use std::path::Path;

use astrodog_env::{action_to_targets, observation_len, observe, AttitudeEncoding, Controller};
use astrodog_ppo::Policy;
use astrodog_sim::{attitude, Frame, Robot, Scenario, JOINT_NAMES, NUM_JOINTS};
use nalgebra::UnitQuaternion;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::TrainError;

/// A policy driving the robot toward a scenario's target.
pub struct PolicyController {
    policy: Policy,
    robot: Robot,
    target: UnitQuaternion<f64>,
    encoding: AttitudeEncoding,
    name: String,
    sample: Option<ChaCha8Rng>,
    obs: Vec<f32>,
    /// Control steps per decision, and the targets held between decisions.
    decimation: usize,
    held: Option<[f64; NUM_JOINTS]>,
    tick: usize,
}

impl PolicyController {
    /// Loads a policy file and checks it fits the robot and the scenario.
    pub fn load(path: &Path, robot: &Robot, scenario: &Scenario) -> Result<Self, TrainError> {
        let shown = path.display().to_string();
        std::fs::metadata(path)
            .map_err(|e| TrainError::Policy(format!("cannot read policy {shown}: {e}")))?;
        let policy = Policy::load(path)
            .map_err(|e| TrainError::Policy(format!("corrupt policy {shown}: {e}")))?;
        let meta = policy.metadata();
        let get = |k: &str| {
            meta.get(k).cloned().ok_or_else(|| {
                TrainError::Policy(format!(
                    "policy {shown}: metadata lacks {k:?}; not an astrodog policy"
                ))
            })
        };
        if get("joint_names")? != JOINT_NAMES.join(",") {
            return Err(TrainError::Policy(format!(
                "policy {shown}: trained for other joints than this robot's {}",
                JOINT_NAMES.join(",")
            )));
        }
        let ranges = robot
            .limits
            .iter()
            .map(|l| format!("{}:{}", l.lower, l.upper))
            .collect::<Vec<_>>()
            .join(",");
        if get("joint_ranges")? != ranges {
            return Err(TrainError::Policy(format!(
                "policy {shown}: trained with other joint ranges than this robot's URDF"
            )));
        }
        let encoding = match get("attitude_encoding")?.as_str() {
            "euler" => AttitudeEncoding::Euler,
            "rotation_6d" => AttitudeEncoding::Rotation6d,
            other => {
                return Err(TrainError::Policy(format!(
                    "policy {shown}: unknown attitude encoding {other:?}"
                )))
            }
        };
        if policy.obs_dim() != observation_len(encoding) || policy.act_dim() != NUM_JOINTS {
            return Err(TrainError::Policy(format!(
                "policy {shown}: network takes {} observations and gives {} actions; the layout needs {} and {NUM_JOINTS}",
                policy.obs_dim(),
                policy.act_dim(),
                observation_len(encoding)
            )));
        }
        let hz: f64 = get("control_hz")?
            .parse()
            .map_err(|_| TrainError::Policy(format!("policy {shown}: bad control_hz")))?;
        if (hz - scenario.control_hz).abs() > 1e-9 {
            return Err(TrainError::Policy(format!(
                "policy {shown}: trained at {hz} Hz, the scenario runs at {} Hz",
                scenario.control_hz
            )));
        }
        // policies written before decimation existed act at every control step
        let decimation = match meta.get("decimation") {
            None => 1,
            Some(d) => d.parse::<usize>().ok().filter(|d| *d >= 1).ok_or_else(|| {
                TrainError::Policy(format!("policy {shown}: bad decimation {d:?}"))
            })?,
        };
        Ok(Self {
            policy,
            decimation,
            held: None,
            tick: 0,
            robot: robot.clone(),
            target: attitude::from_euler(scenario.target.attitude_deg.map(f64::to_radians)),
            encoding,
            name: shown,
            sample: None,
            obs: vec![0.0; observation_len(encoding)],
        })
    }

    /// Samples actions (seeded) instead of acting with the mean.
    pub fn sampling(mut self, seed: u64) -> Self {
        self.sample = Some(ChaCha8Rng::seed_from_u64(seed));
        self
    }

    /// The policy file's metadata.
    pub fn metadata(&self) -> &std::collections::BTreeMap<String, String> {
        self.policy.metadata()
    }
}

impl Controller for PolicyController {
    fn targets(&mut self, frame: &Frame) -> [f64; NUM_JOINTS] {
        // a new episode restarts at t = 0: decide afresh there
        if frame.t == 0.0 {
            self.tick = 0;
        }
        let tick = self.tick;
        self.tick += 1;
        if let Some(held) = self.held.filter(|_| tick % self.decimation != 0) {
            return held;
        }
        let t = self.decide(frame);
        self.held = Some(t);
        t
    }

    fn describe(&self) -> String {
        format!("policy {}", self.name)
    }
}

impl PolicyController {
    /// The policy's targets for one frame's state.
    fn decide(&mut self, frame: &Frame) -> [f64; NUM_JOINTS] {
        let [w, x, y, z] = frame.quat_wxyz;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        observe(
            &frame.q,
            &frame.qd,
            &q,
            &self.target,
            self.encoding,
            &mut self.obs,
        );
        let action = match &mut self.sample {
            Some(rng) => self.policy.act_sample(&self.obs, 1, rng),
            None => self.policy.act_mean(&self.obs, 1),
        };
        match action {
            Ok(a) => action_to_targets(&self.robot, &a),
            // a loaded, checked network does not fail on a finite observation; hold still if it does
            Err(_) => self.robot.nominal_pose(),
        }
    }
}
