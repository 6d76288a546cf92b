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
    /// Whether `path` is a policy file that fits `robot` (its joints, their ranges and the
    /// observation layout), whatever the scenario; the listing of `astrodog serve` asks
    /// this, and [`PolicyController::load`] checks the scenario as well.
    pub fn check(path: &Path, robot: &Robot) -> Result<(), TrainError> {
        Checked::read(path, robot).map(|_| ())
    }

    /// Loads a policy file and checks it fits the robot and the scenario.
    pub fn load(path: &Path, robot: &Robot, scenario: &Scenario) -> Result<Self, TrainError> {
        let c = Checked::read(path, robot)?;
        let shown = c.shown;
        if (c.control_hz - scenario.control_hz).abs() > 1e-9 {
            return Err(TrainError::Policy(format!(
                "policy {shown}: trained at {} Hz, the scenario runs at {} Hz",
                c.control_hz, scenario.control_hz
            )));
        }
        // policies written before the `planar` key existed are not checked for it
        if let Some(planar) = c.planar.filter(|p| *p != scenario.planar) {
            let kind = |p: bool| {
                if p {
                    "planar (air-bearing)"
                } else {
                    "free-floating"
                }
            };
            return Err(TrainError::Policy(format!(
                "policy {shown}: trained on a {} scenario, and scenario {} is {}",
                kind(planar),
                scenario.name,
                kind(!planar)
            )));
        }
        let encoding = c.encoding;
        Ok(Self {
            policy: c.policy,
            decimation: c.decimation,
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

/// A policy file read and checked against the robot; what its metadata says of the
/// scenarios it fits.
struct Checked {
    policy: Policy,
    shown: String,
    encoding: AttitudeEncoding,
    control_hz: f64,
    decimation: usize,
    planar: Option<bool>,
}

impl Checked {
    fn read(path: &Path, robot: &Robot) -> Result<Self, TrainError> {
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
                    "policy {shown}: unknown attitude encoding {}",
                    one_line(other)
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
        let control_hz: f64 = get("control_hz")?
            .parse()
            .ok()
            .filter(|hz: &f64| hz.is_finite() && *hz > 0.0)
            .ok_or_else(|| TrainError::Policy(format!("policy {shown}: bad control_hz")))?;
        // policies written before decimation existed act at every control step
        let decimation = match meta.get("decimation") {
            None => 1,
            Some(d) => d.parse::<usize>().ok().filter(|d| *d >= 1).ok_or_else(|| {
                TrainError::Policy(format!("policy {shown}: bad decimation {}", one_line(d)))
            })?,
        };
        let planar = match meta.get("planar").map(String::as_str) {
            None => None,
            Some("true") => Some(true),
            Some("false") => Some(false),
            Some(other) => {
                return Err(TrainError::Policy(format!(
                    "policy {shown}: bad planar {}",
                    one_line(other)
                )))
            }
        };
        Ok(Self {
            policy,
            shown,
            encoding,
            control_hz,
            decimation,
            planar,
        })
    }
}

/// A value from a file, quoted on one line and cut short.
fn one_line(v: &str) -> String {
    let mut q = format!("{v:?}");
    if q.len() > 60 {
        let mut end = 57;
        while !q.is_char_boundary(end) {
            end -= 1;
        }
        q.truncate(end);
        q.push_str("...");
    }
    q
}
