//! Trained policies as controllers for the runner: loaded from their safetensors file,
//! checked against the robot and the observation layout, acting on each frame.

use std::path::Path;

use astrodog_env::{
    action_to_targets, AttitudeEncoding, CommandFilter, CompliantLanding, Controller, Hold,
    HoldPose, ObservationSpec, ScriptController, Sensed, ZeroPolicy,
};
use astrodog_ppo::Policy;
use astrodog_sim::{attitude::Goal, Robot, Scenario, Script, JOINT_NAMES, NUM_JOINTS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::TrainError;

/// A policy driving the robot toward a scenario's target.
pub struct PolicyController {
    policy: Policy,
    robot: Robot,
    goal: Goal,
    spec: ObservationSpec,
    name: String,
    sample: Option<ChaCha8Rng>,
    obs: Vec<f32>,
    /// The previous decision's normalised action (0 before the first).
    previous: [f32; NUM_JOINTS],
    /// Control steps per decision (the stepper holds the targets in between).
    decimation: usize,
    /// The landing hold: no decision in the episode's last seconds.
    hold: Hold,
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
        let spec = c.spec;
        Ok(Self {
            policy: c.policy,
            decimation: c.decimation,
            hold: c.hold,
            robot: robot.clone(),
            goal: scenario.goal(),
            spec,
            name: shown,
            sample: None,
            obs: vec![0.0; spec.len()],
            previous: [0.0; NUM_JOINTS],
        })
    }

    /// Samples actions (seeded) instead of acting with the mean.
    pub fn sampling(mut self, seed: u64) -> Self {
        self.sample = Some(ChaCha8Rng::seed_from_u64(seed));
        self
    }

    /// What the policy observes, as its file says.
    pub fn observation_spec(&self) -> ObservationSpec {
        self.spec
    }

    /// The policy file's header.
    pub fn metadata(&self) -> &std::collections::BTreeMap<String, String> {
        self.policy.metadata()
    }
}

impl Controller for PolicyController {
    fn targets(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS] {
        self.decide(sensed)
    }

    fn describe(&self) -> String {
        format!("policy {}", self.name)
    }

    fn decimation(&self) -> usize {
        self.decimation
    }

    fn hold(&self) -> Hold {
        self.hold
    }
}

impl PolicyController {
    /// The policy's targets for a sensed state.
    fn decide(&mut self, sensed: &Sensed) -> [f64; NUM_JOINTS] {
        self.spec
            .write(sensed, &self.goal, &self.previous, &mut self.obs);
        let action = match &mut self.sample {
            Some(rng) => self.policy.act_sample(&self.obs, 1, rng),
            None => self.policy.act_mean(&self.obs, 1),
        };
        match action {
            Ok(a) => {
                for (p, v) in self.previous.iter_mut().zip(&a) {
                    *p = v.clamp(-1.0, 1.0);
                }
                action_to_targets(&self.robot, &a)
            }
            // a loaded, checked network does not fail on a finite observation; hold still if it does
            Err(_) => self.robot.nominal_pose(),
        }
    }
}

/// What drives the joints in an episode, as a command names it.
#[derive(Clone, Debug, PartialEq)]
pub enum ControllerSpec {
    /// The built-in zero-action policy.
    Zero,
    /// The built-in compliant landing law ([`CompliantLanding`]), named `landing`.
    Landing,
    /// A trained policy file; `sample` seeds sampled actions instead of the mean.
    Policy {
        /// The safetensors file.
        path: std::path::PathBuf,
        /// Seed for sampled actions, or None for the mean action.
        sample: Option<u64>,
    },
    /// Scripted joint targets from a TOML file.
    Script(std::path::PathBuf),
}

impl ControllerSpec {
    /// From a command line's `--script` and `--policy` (a file, `zero` or `landing`): the script
    /// wins, then the policy, then the zero policy.
    pub fn from_args(script: Option<&Path>, policy: Option<&str>) -> Self {
        match (script, policy) {
            (Some(p), _) => ControllerSpec::Script(p.to_path_buf()),
            (None, Some("zero")) | (None, None) => ControllerSpec::Zero,
            (None, Some("landing")) => ControllerSpec::Landing,
            (None, Some(p)) => ControllerSpec::Policy {
                path: p.into(),
                sample: None,
            },
        }
    }
}

/// The one place a controller is built, for every command: a policy checked against
/// the robot and the scenario, a script from the scenario's initial joint angles, or
/// the zero policy.
pub fn build_controller(
    spec: &ControllerSpec,
    robot: &Robot,
    scenario: &Scenario,
) -> Result<Box<dyn Controller + Send>, TrainError> {
    Ok(match spec {
        ControllerSpec::Zero => Box::new(ZeroPolicy::new(robot)),
        ControllerSpec::Landing => Box::new(CompliantLanding::default()),
        ControllerSpec::Policy { path, sample } => {
            let c = PolicyController::load(path, robot, scenario)?;
            Box::new(match sample {
                Some(seed) => c.sampling(*seed),
                None => c,
            })
        }
        ControllerSpec::Script(path) => {
            let script = Script::from_file(path).map_err(|e| TrainError::Policy(e.to_string()))?;
            let hold = scenario
                .initial_joints(robot)
                .map_err(|e| TrainError::Policy(e.to_string()))?;
            Box::new(ScriptController::new(
                script,
                hold,
                path.display().to_string(),
            ))
        }
    })
}

/// A policy file read and checked against the robot; what its metadata says of the
/// scenarios it fits.
struct Checked {
    policy: Policy,
    shown: String,
    spec: ObservationSpec,
    control_hz: f64,
    decimation: usize,
    hold: Hold,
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
        // policies written before these keys existed observe none of them
        let flag = |k: &str| match meta.get(k).map(String::as_str) {
            None | Some("false") => Ok(false),
            Some("true") => Ok(true),
            Some(other) => Err(TrainError::Policy(format!(
                "policy {shown}: bad {k} {}",
                one_line(other)
            ))),
        };
        let spec = ObservationSpec {
            attitude: encoding,
            body_rate: flag("observe_body_rate")?,
            previous_action: flag("observe_previous_action")?,
            time_left: flag("observe_time_left")?,
            landing_attitude: flag("observe_landing_attitude")?,
        };
        if policy.obs_dim() != spec.len() || policy.act_dim() != NUM_JOINTS {
            return Err(TrainError::Policy(format!(
                "policy {shown}: network takes {} observations and gives {} actions; the layout needs {} and {NUM_JOINTS}",
                policy.obs_dim(),
                policy.act_dim(),
                spec.len()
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
        // an optional number (0 without it) that `ok` accepts
        let optional = |key: &str, ok: fn(f64) -> bool| match meta.get(key) {
            None => Ok(0.0),
            Some(h) => h.parse::<f64>().ok().filter(|h| ok(*h)).ok_or_else(|| {
                TrainError::Policy(format!("policy {shown}: bad {key} {}", one_line(h)))
            }),
        };
        let non_negative = |h: f64| h.is_finite() && h >= 0.0;
        // policies written before the landing hold existed decide to the end
        let hold_last_s = optional("hold_last_s", non_negative)?;
        let hold_pose = match meta.get("hold_pose") {
            None => HoldPose::Last,
            Some(p) => HoldPose::from_name(p).ok_or_else(|| {
                TrainError::Policy(format!("policy {shown}: bad hold_pose {}", one_line(p)))
            })?,
        };
        let handover_deg = optional("hold_handover_deg", Hold::valid_handover_deg)?;
        // held to the training config's bound (0 to CommandFilter::MAX_S)
        let filter_s = optional("action_filter_s", CommandFilter::valid)?;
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
            spec,
            control_hz,
            decimation,
            hold: Hold {
                seconds: hold_last_s,
                pose: hold_pose,
                handover_deg,
                filter_s,
            },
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
