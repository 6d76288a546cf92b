//! The seed's Markov decision process: observation, action, reward, episodes, and the
//! randomised starts of a training task.

use std::path::{Path, PathBuf};

use astrodog_sim::{attitude, Fidelity, Robot, Scenario, Sim, SimError, NUM_JOINTS};
use nalgebra::UnitQuaternion;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::reward::{RewardConfig, RewardState, RewardTerms};

/// How the observation encodes the trunk attitude (relative to the target).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttitudeEncoding {
    /// The seed's: roll, pitch, yaw (rad) of `target^-1 * attitude`, in the z-x-y
    /// convention of [`astrodog_sim::attitude`] (continuous over the seed's maneuvers).
    #[default]
    Euler,
    /// Without any wrap-around: the first two columns of the rotation matrix of
    /// `target^-1 * attitude` (the body x and y axes in the target frame), 6 values.
    #[serde(rename = "rotation_6d")]
    Rotation6d,
}

impl AttitudeEncoding {
    /// Number of observation values the attitude takes.
    pub fn len(self) -> usize {
        match self {
            AttitudeEncoding::Euler => 3,
            AttitudeEncoding::Rotation6d => 6,
        }
    }

    /// Always false: an encoding has values.
    pub fn is_empty(self) -> bool {
        false
    }

    /// Name used in files.
    pub fn name(self) -> &'static str {
        match self {
            AttitudeEncoding::Euler => "euler",
            AttitudeEncoding::Rotation6d => "rotation_6d",
        }
    }
}

/// Observation length: q (12), qd (12), then the attitude.
pub fn observation_len(encoding: AttitudeEncoding) -> usize {
    2 * NUM_JOINTS + encoding.len()
}

/// The observation layout, in words, for policy files.
pub fn observation_layout(encoding: AttitudeEncoding) -> String {
    match encoding {
        AttitudeEncoding::Euler => "q[12] rad, qd[12] rad/s, attitude relative to target [roll, pitch, yaw] rad (z-x-y)".into(),
        AttitudeEncoding::Rotation6d => "q[12] rad, qd[12] rad/s, attitude relative to target: rotation matrix columns x[3], y[3]".into(),
    }
}

/// Writes the observation `[q, qd, attitude]` into `out`.
pub fn observe(
    q: &[f64; NUM_JOINTS],
    qd: &[f64; NUM_JOINTS],
    attitude_now: &UnitQuaternion<f64>,
    target: &UnitQuaternion<f64>,
    encoding: AttitudeEncoding,
    out: &mut [f32],
) {
    for k in 0..NUM_JOINTS {
        out[k] = q[k] as f32;
        out[NUM_JOINTS + k] = qd[k] as f32;
    }
    let rel = target.inverse() * attitude_now;
    let a = &mut out[2 * NUM_JOINTS..];
    match encoding {
        AttitudeEncoding::Euler => {
            let e = attitude::to_euler(&rel);
            for k in 0..3 {
                a[k] = e[k] as f32;
            }
        }
        AttitudeEncoding::Rotation6d => {
            let m = rel.to_rotation_matrix();
            for k in 0..3 {
                a[k] = m[(k, 0)] as f32;
                a[3 + k] = m[(k, 1)] as f32;
            }
        }
    }
}

/// Maps a normalised action (each value clipped to [-1, 1]) onto the joints' ranges:
/// -1 is the lower limit, +1 the upper, 0 the middle (the nominal pose).
pub fn action_to_targets(robot: &Robot, action: &[f32]) -> [f64; NUM_JOINTS] {
    std::array::from_fn(|k| {
        let l = robot.limits[k];
        let a = (action[k] as f64).clamp(-1.0, 1.0);
        0.5 * (l.lower + l.upper) + 0.5 * a * (l.upper - l.lower)
    })
}

/// A closed range `[lo, hi]` (deg or rad as the field says); equal ends fix the value.
pub type Range = [f64; 2];

/// Per-axis ranges of an attitude (deg).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttitudeRange {
    /// Roll range (deg).
    #[serde(default)]
    pub roll: Range,
    /// Pitch range (deg).
    #[serde(default)]
    pub pitch: Range,
    /// Yaw range (deg).
    #[serde(default)]
    pub yaw: Range,
}

/// The `[task]` of a training config: what a training episode starts from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Base scenario (path relative to the training config): rate, duration, gravity,
    /// planar platform, fidelity.
    pub scenario: PathBuf,
    /// Initial attitude ranges (deg), drawn uniformly per axis.
    pub initial_attitude_deg: AttitudeRange,
    /// Target attitude ranges (deg).
    #[serde(default)]
    pub target_attitude_deg: AttitudeRange,
    /// Initial joint angles: the nominal pose plus uniform noise of this half-width
    /// (rad), kept inside the ranges.
    #[serde(default)]
    pub initial_joint_noise_rad: f64,
    /// Initial trunk body rates: each component uniform in +-this (deg/s).
    #[serde(default)]
    pub max_body_rate_dps: f64,
    /// Attitude encoding of the observation.
    #[serde(default)]
    pub attitude_encoding: AttitudeEncoding,
    /// Episode length cap in control steps (the seed's 2000).
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
    /// Control steps per policy decision (legged_gym's `decimation`): the policy
    /// chooses joint targets every `decimation` control steps and the PD law holds
    /// them in between, at the scenario's control rate. 1 (the default) is the
    /// seed's policy acting at every control step.
    #[serde(default = "default_decimation")]
    pub decimation: usize,
    /// Share of training episodes simulated in the `accurate` fidelity instead of the
    /// base scenario's (drawn per episode; 0, the default, draws nothing, so the random
    /// streams of configs without it are unchanged). A policy trained in both cannot
    /// lean on how one integrator resolves the joints.
    #[serde(default)]
    pub accurate_fraction: f64,
}

fn default_max_steps() -> usize {
    2000
}

fn default_decimation() -> usize {
    1
}

impl TaskConfig {
    /// Checks every range and value; `base` resolves the scenario path.
    pub fn validate(&self, base: &Path) -> Result<Scenario, SimError> {
        let bad = |m: String| Err(SimError::Config(format!("task: {m}")));
        for (name, r) in [
            ("initial_attitude_deg.roll", self.initial_attitude_deg.roll),
            (
                "initial_attitude_deg.pitch",
                self.initial_attitude_deg.pitch,
            ),
            ("initial_attitude_deg.yaw", self.initial_attitude_deg.yaw),
            ("target_attitude_deg.roll", self.target_attitude_deg.roll),
            ("target_attitude_deg.pitch", self.target_attitude_deg.pitch),
            ("target_attitude_deg.yaw", self.target_attitude_deg.yaw),
        ] {
            let limit = if name.ends_with("roll") { 90.0 } else { 180.0 };
            if !(r[0].is_finite()
                && r[1].is_finite()
                && r[0] <= r[1]
                && r[0] >= -limit
                && r[1] <= limit)
            {
                return bad(format!(
                    "{name} = {r:?} must be finite, ordered and within [-{limit}, {limit}]"
                ));
            }
        }
        if !(self.initial_joint_noise_rad.is_finite()
            && (0.0..=1.0).contains(&self.initial_joint_noise_rad))
        {
            return bad("initial_joint_noise_rad must be in [0, 1]".into());
        }
        if !(self.max_body_rate_dps.is_finite() && (0.0..=360.0).contains(&self.max_body_rate_dps))
        {
            return bad("max_body_rate_dps must be in [0, 360]".into());
        }
        if self.max_steps == 0 {
            return bad("max_steps must be positive".into());
        }
        if !(1..=240).contains(&self.decimation) {
            return bad(format!(
                "decimation = {} must be in [1, 240] control steps per decision",
                self.decimation
            ));
        }
        if !(self.accurate_fraction.is_finite() && (0.0..=1.0).contains(&self.accurate_fraction)) {
            return bad(format!(
                "accurate_fraction = {} must be in [0, 1]",
                self.accurate_fraction
            ));
        }
        let sc = Scenario::from_file(base.join(&self.scenario))?;
        if sc.planar {
            let r = &self.initial_attitude_deg;
            let t = &self.target_attitude_deg;
            if r.roll != [0.0, 0.0]
                || r.yaw != [0.0, 0.0]
                || t.roll != [0.0, 0.0]
                || t.yaw != [0.0, 0.0]
                || self.max_body_rate_dps != 0.0
            {
                return bad("a planar scenario turns about pitch only: roll and yaw ranges must be [0, 0] and max_body_rate_dps 0".into());
            }
        }
        Ok(sc)
    }
}

fn draw(rng: &mut impl Rng, r: Range) -> f64 {
    if r[0] == r[1] {
        r[0]
    } else {
        rng.random_range(r[0]..=r[1])
    }
}

/// What one step of the MDP returns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// The reward terms.
    pub reward: RewardTerms,
    /// The episode ended after this step (time limit or blow-up).
    pub done: bool,
    /// It ended by the time limit (the next state's value should be bootstrapped).
    pub truncated: bool,
    /// It ended by a physics blow-up (reported, never silently trained on).
    pub blew_up: bool,
}

/// One environment: a simulator in an episode of the task.
pub struct MdpEnv {
    robot: Robot,
    scenario: Scenario,
    task: TaskConfig,
    reward_cfg: RewardConfig,
    sim: Sim,
    reward: RewardState,
    steps: usize,
    max_steps: usize,
    /// The start and target of the current episode, `[roll, pitch, yaw]` deg.
    pub start_deg: [f64; 3],
    /// The target of the current episode (deg).
    pub target_deg: [f64; 3],
}

impl MdpEnv {
    /// An environment with its first episode drawn from `rng`.
    pub fn new(
        robot: &Robot,
        scenario: &Scenario,
        task: &TaskConfig,
        reward: &RewardConfig,
        rng: &mut impl Rng,
    ) -> Result<Self, SimError> {
        let (sim, start_deg, target_deg) = Self::draw_episode(robot, scenario, task, rng)?;
        let target = attitude::from_euler(target_deg.map(f64::to_radians));
        let max_steps = scenario.num_steps().min(task.max_steps);
        let mut reward_state = RewardState::new(reward.clone(), target);
        reward_state.start_from(&sim.attitude());
        Ok(Self {
            robot: robot.clone(),
            scenario: scenario.clone(),
            task: task.clone(),
            reward_cfg: reward.clone(),
            sim,
            reward: reward_state,
            steps: 0,
            max_steps,
            start_deg,
            target_deg,
        })
    }

    fn draw_episode(
        robot: &Robot,
        scenario: &Scenario,
        task: &TaskConfig,
        rng: &mut impl Rng,
    ) -> Result<(Sim, [f64; 3], [f64; 3]), SimError> {
        let a = &task.initial_attitude_deg;
        let t = &task.target_attitude_deg;
        let start = [draw(rng, a.roll), draw(rng, a.pitch), draw(rng, a.yaw)];
        let target = [draw(rng, t.roll), draw(rng, t.pitch), draw(rng, t.yaw)];
        let nominal = robot.nominal_pose();
        let noise = task.initial_joint_noise_rad;
        let joints = std::array::from_fn(|k| {
            let l = robot.limits[k];
            let d = if noise > 0.0 {
                rng.random_range(-noise..=noise)
            } else {
                0.0
            };
            (nominal[k] + d).clamp(l.lower, l.upper)
        });
        let rate = task.max_body_rate_dps;
        let body_rate = std::array::from_fn(|_| {
            if rate > 0.0 {
                rng.random_range(-rate..=rate).to_radians()
            } else {
                0.0
            }
        });
        let init = astrodog_sim::InitialState {
            attitude_rpy: start.map(f64::to_radians),
            body_rate,
            joints,
        };
        let fidelity = (task.accurate_fraction > 0.0 && rng.random_bool(task.accurate_fraction))
            .then_some(Fidelity::Accurate);
        let sim = Sim::new(robot.clone(), scenario.sim_config(fidelity), &init)?;
        Ok((sim, start, target))
    }

    /// Starts a new episode drawn from `rng`.
    pub fn reset(&mut self, rng: &mut impl Rng) -> Result<(), SimError> {
        let (sim, start, target) =
            Self::draw_episode(&self.robot, &self.scenario, &self.task, rng)?;
        self.sim = sim;
        self.start_deg = start;
        self.target_deg = target;
        self.reward = RewardState::new(
            self.reward_cfg.clone(),
            attitude::from_euler(target.map(f64::to_radians)),
        );
        self.reward.start_from(&self.sim.attitude());
        self.steps = 0;
        Ok(())
    }

    /// The observation now.
    pub fn observe(&self, out: &mut [f32]) {
        observe(
            &self.sim.joint_positions(),
            &self.sim.joint_velocities(),
            &self.sim.attitude(),
            self.reward.target(),
            self.task.attitude_encoding,
            out,
        );
    }

    /// Applies a normalised action for one policy decision: `decimation` control steps
    /// (fewer if the episode ends first) with the targets held. The reward is the mean
    /// of those steps' rewards, so its scale does not depend on the decimation.
    pub fn step(&mut self, action: &[f32]) -> StepOutcome {
        let targets = action_to_targets(&self.robot, action);
        let mut sum = RewardTerms::default();
        let mut n = 0usize;
        loop {
            self.steps += 1;
            if self.sim.step(&targets).is_err() {
                return StepOutcome {
                    reward: RewardTerms::default(),
                    done: true,
                    truncated: false,
                    blew_up: true,
                };
            }
            let r = self.reward.compute(
                &self.sim.attitude(),
                !self.sim.self_contacts().is_empty(),
                &self.sim.pd_torques(),
            );
            sum = sum.add(&r);
            n += 1;
            if n >= self.task.decimation || self.steps >= self.max_steps {
                break;
            }
        }
        let reward = sum.scale(1.0 / n as f64);
        let truncated = self.steps >= self.max_steps;
        StepOutcome {
            reward,
            done: truncated,
            truncated,
            blew_up: false,
        }
    }

    /// Per-axis attitude error now (deg).
    pub fn attitude_error_deg(&self) -> [f64; 3] {
        let e = attitude::error(&self.sim.attitude(), self.reward.target());
        [e.x.to_degrees(), e.y.to_degrees(), e.z.to_degrees()]
    }

    /// The simulator.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Control steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observation_layout_is_q_qd_then_attitude_relative_to_the_target() {
        let q: [f64; NUM_JOINTS] = std::array::from_fn(|k| k as f64 * 0.1);
        let qd: [f64; NUM_JOINTS] = std::array::from_fn(|k| -(k as f64));
        let att = attitude::from_euler([0.0, 0.3, 0.0]);
        let target = attitude::from_euler([0.0, 0.1, 0.0]);
        let mut out = vec![0.0f32; observation_len(AttitudeEncoding::Euler)];
        observe(&q, &qd, &att, &target, AttitudeEncoding::Euler, &mut out);
        assert_eq!(out.len(), 27);
        for k in 0..NUM_JOINTS {
            assert_eq!(out[k], q[k] as f32);
            assert_eq!(out[12 + k], qd[k] as f32);
        }
        assert!(out[24].abs() < 1e-6 && (out[25] - 0.2).abs() < 1e-6 && out[26].abs() < 1e-6);
        let mut out6 = vec![0.0f32; observation_len(AttitudeEncoding::Rotation6d)];
        observe(
            &q,
            &qd,
            &target,
            &target,
            AttitudeEncoding::Rotation6d,
            &mut out6,
        );
        assert_eq!(out6.len(), 30);
        assert_eq!(
            &out6[24..],
            &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            "identity: body x and y axes"
        );
    }

    #[test]
    fn pitch_observation_is_continuous_through_140_degrees() {
        let mut out = vec![0.0f32; 27];
        let mut last: Option<f32> = None;
        for i in -1400..=1400 {
            let p = (i as f64 / 10.0).to_radians();
            let att = attitude::from_euler([0.0, p, 0.0]);
            observe(
                &[0.0; 12],
                &[0.0; 12],
                &att,
                &UnitQuaternion::identity(),
                AttitudeEncoding::Euler,
                &mut out,
            );
            assert!(
                (out[25] as f64 - p).abs() < 1e-5 && out[24].abs() < 1e-5 && out[26].abs() < 1e-5
            );
            if let Some(l) = last {
                assert!((out[25] - l).abs() < 0.01, "jump at {p}");
            }
            last = Some(out[25]);
        }
    }

    fn short_task(decimation: usize) -> (Scenario, TaskConfig) {
        let sc = Scenario::from_toml(
            "name = \"d\"\nduration_s = 0.1\ncontrol_hz = 240.0\n\
             [initial]\nattitude_deg = [0.0, 40.0, 0.0]\n[target]\nattitude_deg = [0.0, 0.0, 0.0]\n",
            "test",
        )
        .unwrap();
        let task = TaskConfig {
            scenario: "unused.toml".into(),
            initial_attitude_deg: AttitudeRange {
                pitch: [30.0, 50.0],
                ..Default::default()
            },
            target_attitude_deg: AttitudeRange::default(),
            initial_joint_noise_rad: 0.1,
            max_body_rate_dps: 0.0,
            attitude_encoding: AttitudeEncoding::Euler,
            max_steps: 2000,
            decimation,
            accurate_fraction: 0.0,
        };
        (sc, task)
    }

    #[test]
    fn a_decimated_step_holds_the_targets_and_averages_the_rewards() {
        use rand::SeedableRng;
        let robot = Robot::a1();
        let (sc, t1) = short_task(1);
        let (_, t4) = short_task(4);
        let rc = RewardConfig::default();
        let rng = || rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut fine = MdpEnv::new(&robot, &sc, &t1, &rc, &mut rng()).unwrap();
        let mut coarse = MdpEnv::new(&robot, &sc, &t4, &rc, &mut rng()).unwrap();
        let action: Vec<f32> = (0..12).map(|k| (k as f32 * 0.37).sin()).collect();
        let mut rewards = Vec::new();
        for _ in 0..4 {
            rewards.push(fine.step(&action).reward.total);
        }
        let out = coarse.step(&action);
        assert_eq!(coarse.steps(), 4, "one decision is four control steps");
        assert_eq!(fine.sim().joint_positions(), coarse.sim().joint_positions());
        let mean = rewards.iter().sum::<f64>() / 4.0;
        assert!((out.reward.total - mean).abs() < 1e-12);
        assert!(rewards.windows(2).any(|w| w[0] != w[1]), "the state moved");
        // 0.1 s at 240 Hz is 24 control steps: 6 decisions, the last one ends the episode
        let mut n = 1;
        loop {
            n += 1;
            if coarse.step(&action).done {
                break;
            }
        }
        assert_eq!((n, coarse.steps()), (6, 24));
    }

    #[test]
    fn encodings_parse_by_the_names_files_carry() {
        for e in [AttitudeEncoding::Euler, AttitudeEncoding::Rotation6d] {
            let v: AttitudeEncoding = serde_json::from_str(&format!("{:?}", e.name())).unwrap();
            assert_eq!(v, e);
        }
    }

    #[test]
    fn accurate_fraction_draws_the_fidelity_per_episode_and_zero_draws_nothing() {
        use rand::SeedableRng;
        let robot = Robot::a1();
        let rc = RewardConfig::default();
        let (sc, plain) = short_task(1);
        let iterations = |f: f64| {
            let mut task = plain.clone();
            task.accurate_fraction = f;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            let mut env = MdpEnv::new(&robot, &sc, &task, &rc, &mut rng).unwrap();
            let mut seen = vec![(env.sim().config().solver_iterations, env.start_deg)];
            for _ in 0..40 {
                env.reset(&mut rng).unwrap();
                seen.push((env.sim().config().solver_iterations, env.start_deg));
            }
            seen
        };
        let (fast, accurate) = (Fidelity::Fast.substeps().1, Fidelity::Accurate.substeps().1);
        let none = iterations(0.0);
        assert!(none.iter().all(|s| s.0 == fast));
        assert!(iterations(1.0).iter().all(|s| s.0 == accurate));
        let half = iterations(0.5);
        let n = half.iter().filter(|s| s.0 == accurate).count();
        assert!((10..=31).contains(&n), "{n} of 41 episodes accurate");
        // the first episode's start is drawn before the fidelity: the same as without it
        assert_eq!(half[0].1, none[0].1);
        let mut bad = plain.clone();
        bad.accurate_fraction = 1.5;
        let err = bad.validate(Path::new(".")).unwrap_err().to_string();
        assert!(err.contains("accurate_fraction"), "{err}");
    }

    #[test]
    fn a_decimation_outside_its_range_is_refused() {
        for d in [0, 241] {
            let (_, task) = short_task(d);
            let err = task.validate(Path::new(".")).unwrap_err().to_string();
            assert!(err.contains("decimation"), "{err}");
        }
    }

    #[test]
    fn actions_map_onto_the_urdf_ranges_and_are_clipped() {
        let robot = Robot::a1();
        let lo = action_to_targets(&robot, &[-1.0; 12]);
        let hi = action_to_targets(&robot, &[1.0; 12]);
        let mid = action_to_targets(&robot, &[0.0; 12]);
        let beyond = action_to_targets(&robot, &[7.0; 12]);
        for k in 0..NUM_JOINTS {
            let l = robot.limits[k];
            assert!((lo[k] - l.lower).abs() < 1e-12 && (hi[k] - l.upper).abs() < 1e-12);
            assert!((mid[k] - robot.nominal_pose()[k]).abs() < 1e-12);
            assert_eq!(beyond[k], hi[k], "actions are clipped to [-1, 1]");
        }
    }
}
