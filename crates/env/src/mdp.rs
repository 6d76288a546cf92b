//! The seed's Markov decision process: observation, action, reward, episodes, and the
//! randomised starts of a training task.

use std::path::{Path, PathBuf};

use astrodog_sim::attitude::{self, Goal};
use astrodog_sim::{
    Fidelity, Perturbation, Robot, Scenario, Sim, SimError, JOINT_NAMES, NUM_JOINTS,
};
use nalgebra::UnitQuaternion;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::reward::{RewardConfig, RewardTerms};
use crate::stepper::{CommandFilter, Hold, HoldPose, Sensed, Stepper};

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

/// What the observation holds: always `q` (12), `qd` (12) and the attitude relative to
/// the goal; optionally the trunk's body rate (a gyro, 3), the previous action (12), the
/// time left to the landing (1) and the attitude predicted at the landing (as the
/// attitude), in that order.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ObservationSpec {
    /// How the attitude is encoded.
    pub attitude: AttitudeEncoding,
    /// The trunk's angular velocity in its own frame (rad/s), as sensed.
    pub body_rate: bool,
    /// The previous decision's normalised action (clipped to [-1, 1]; 0 at the start).
    pub previous_action: bool,
    /// The time left (s) to the scenario's end, the landing ([`Sensed::time_left`]).
    pub time_left: bool,
    /// The attitude relative to the goal that the trunk would have at the landing if it
    /// kept turning at the rate the gyro reads now (`q exp(w t_left)`, body frame): where
    /// the tumble's drift carries a trunk whose legs go still, encoded as the attitude.
    pub landing_attitude: bool,
}

impl ObservationSpec {
    /// The seed's observation with an attitude encoding and nothing more.
    pub fn plain(attitude: AttitudeEncoding) -> Self {
        Self {
            attitude,
            ..Self::default()
        }
    }

    /// Observation length.
    pub fn len(&self) -> usize {
        2 * NUM_JOINTS
            + self.attitude.len()
            + if self.body_rate { 3 } else { 0 }
            + if self.previous_action { NUM_JOINTS } else { 0 }
            + usize::from(self.time_left)
            + if self.landing_attitude {
                self.attitude.len()
            } else {
                0
            }
    }

    /// Always false: an observation has values.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The observation layout, in words, for policy files.
    pub fn layout(&self) -> String {
        let mut s = match self.attitude {
            AttitudeEncoding::Euler => "q[12] rad, qd[12] rad/s, attitude relative to target [roll, pitch, yaw] rad (z-x-y)".to_string(),
            AttitudeEncoding::Rotation6d => "q[12] rad, qd[12] rad/s, attitude relative to target: rotation matrix columns x[3], y[3]".to_string(),
        };
        if self.body_rate {
            s.push_str(", body rate (trunk frame)[3] rad/s");
        }
        if self.previous_action {
            s.push_str(", previous action[12] (normalised, clipped)");
        }
        if self.time_left {
            s.push_str(", time left to the landing[1] s");
        }
        if self.landing_attitude {
            s.push_str(match self.attitude {
                AttitudeEncoding::Euler => ", attitude predicted at the landing, relative to target [roll, pitch, yaw] rad (z-x-y)",
                AttitudeEncoding::Rotation6d => ", attitude predicted at the landing, relative to target: rotation matrix columns x[3], y[3]",
            });
        }
        s
    }

    /// Bounds `(low, high)` of every value, wide enough for anything the stepper
    /// senses: joint angles within their limits and joint speeds within the URDF's
    /// speed limit (both widened by half a radian, and radian a second, for sensor
    /// noise), attitude values within +-pi (Euler) or +-1 (rotation matrix columns), a
    /// gyro within +-100 rad/s, previous actions within +-1, the time left within
    /// [0, 3600] s. For spaces of RL
    /// libraries (Gymnasium's `Box`).
    pub fn bounds(&self, robot: &Robot) -> (Vec<f32>, Vec<f32>) {
        let mut lo = Vec::with_capacity(self.len());
        let mut hi = Vec::with_capacity(self.len());
        for l in &robot.limits {
            lo.push((l.lower - 0.5) as f32);
            hi.push((l.upper + 0.5) as f32);
        }
        for l in &robot.limits {
            lo.push(-(l.velocity + 1.0) as f32);
            hi.push((l.velocity + 1.0) as f32);
        }
        let att = match self.attitude {
            AttitudeEncoding::Euler => std::f32::consts::PI,
            AttitudeEncoding::Rotation6d => 1.0,
        };
        let mut push = |n: usize, low: f32, high: f32| {
            lo.extend(std::iter::repeat_n(low, n));
            hi.extend(std::iter::repeat_n(high, n));
        };
        push(self.attitude.len(), -att, att);
        if self.body_rate {
            push(3, -100.0, 100.0);
        }
        if self.previous_action {
            push(NUM_JOINTS, -1.0, 1.0);
        }
        if self.time_left {
            push(1, 0.0, 3600.0);
        }
        if self.landing_attitude {
            push(self.attitude.len(), -att, att);
        }
        (lo, hi)
    }

    /// Writes the observation of a sensed state into `out` (`previous` is the previous
    /// normalised action, read only when the spec observes it). Attitudes are relative
    /// to the goal, or to the sensed aim where an aimed hold gives one
    /// ([`Sensed::aim`]), and the body rate then less the aim's own rate.
    pub fn write(&self, sensed: &Sensed, goal: &Goal, previous: &[f32], out: &mut [f32]) {
        let (goal, body_rate) = match &sensed.aim {
            Some(aim) => (&aim.goal, sensed.body_rate - aim.rate),
            None => (goal, sensed.body_rate),
        };
        observe(
            &sensed.q,
            &sensed.qd,
            &sensed.attitude,
            goal,
            self.attitude,
            out,
        );
        let mut k = 2 * NUM_JOINTS + self.attitude.len();
        if self.body_rate {
            for i in 0..3 {
                out[k + i] = body_rate[i] as f32;
            }
            k += 3;
        }
        if self.previous_action {
            for (o, a) in out[k..k + NUM_JOINTS].iter_mut().zip(previous) {
                *o = a.clamp(-1.0, 1.0);
            }
            k += NUM_JOINTS;
        }
        if self.time_left {
            out[k] = sensed.time_left as f32;
            k += 1;
        }
        if self.landing_attitude {
            let drift = UnitQuaternion::from_scaled_axis(body_rate * sensed.time_left);
            let rel = goal.relative(&(sensed.attitude * drift));
            encode_attitude(&rel, self.attitude, &mut out[k..]);
        }
    }
}

/// Writes the seed's observation `[q, qd, attitude relative to the goal]` into the
/// first values of `out`.
pub fn observe(
    q: &[f64; NUM_JOINTS],
    qd: &[f64; NUM_JOINTS],
    attitude_now: &UnitQuaternion<f64>,
    goal: &Goal,
    encoding: AttitudeEncoding,
    out: &mut [f32],
) {
    for k in 0..NUM_JOINTS {
        out[k] = q[k] as f32;
        out[NUM_JOINTS + k] = qd[k] as f32;
    }
    encode_attitude(
        &goal.relative(attitude_now),
        encoding,
        &mut out[2 * NUM_JOINTS..],
    );
}

/// Writes a relative attitude into the first values of `a` in an encoding.
fn encode_attitude(rel: &UnitQuaternion<f64>, encoding: AttitudeEncoding, a: &mut [f32]) {
    match encoding {
        AttitudeEncoding::Euler => {
            let e = attitude::to_euler(rel);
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
    /// Draw the initial attitude uniformly over all of SO(3) (upside down included)
    /// instead of from `initial_attitude_deg`.
    #[serde(default)]
    pub initial_attitude_uniform: bool,
    /// Any heading about the target's up axis will do (the scenario's
    /// `[target] free_yaw`): a landing site's slope matters, not the heading on it.
    #[serde(default)]
    pub target_free_yaw: bool,
    /// Ranges of the perturbations, drawn per episode (none by default).
    #[serde(default)]
    pub perturb: PerturbRanges,
    /// Observe the trunk's body rate (a gyro, with the episode's gyro noise) after the
    /// attitude (off by default: the seed's observation).
    #[serde(default)]
    pub observe_body_rate: bool,
    /// Observe the previous decision's action after the gyro (off by default).
    #[serde(default)]
    pub observe_previous_action: bool,
    /// Observe the time left to the landing (the scenario's end, s) after everything
    /// else (off by default). With it, the episode's end is part of what the policy
    /// sees, so the MDP ends there (terminal, not a time limit to bootstrap through;
    /// Pardo et al. 2018, "Time limits in reinforcement learning").
    #[serde(default)]
    pub observe_time_left: bool,
    /// Observe, after the time left, the attitude relative to the goal predicted at the
    /// landing from the gyro ([`ObservationSpec::landing_attitude`]; off by default).
    #[serde(default)]
    pub observe_landing_attitude: bool,
    /// The landing hold (s, 0 by default: none): in the episode's last this many
    /// seconds the policy makes no new decision and the drive holds `hold_pose`, legs
    /// still for the touchdown; the policy's last decision before it is one transition
    /// that lasts to the end (its reward the hold's, summed per decision). The policy
    /// file records it, and every command holds the same way.
    #[serde(default)]
    pub hold_last_s: f64,
    /// What the landing hold holds: `"last"` (the default), the last decision's
    /// targets, `"nominal"`, the nominal pose (legs under the body), `"steer"`, the
    /// steered landing ([`crate::landing::Steering`]: into the nominal pose while the
    /// legs turn the trunk onto its landing attitude, still in the last second), or
    /// `"aim"`, the steered landing with the policy shown, before it, the attitude from
    /// which the hold's drift lands on the goal ([`crate::HoldPose::Aim`]), or
    /// `"drift"`, aimed along the whole flight's drift onto the goal, the policy shown
    /// its body rate less the drift's and paid for its attitude against the same aim
    /// ([`crate::HoldPose::Drift`]).
    #[serde(default)]
    pub hold_pose: HoldPose,
    /// The landing hold's early handover (deg, 0 by default: none): with a steered
    /// hold, the hold also starts at the first decision from which the trunk would land
    /// within this angle of the goal were the legs to move into the landing pose now
    /// (meant for `"drift"`, whose aim is right at any time; [`Hold::handover_deg`]).
    #[serde(default)]
    pub hold_handover_deg: f64,
    /// The flight policy's command filter (s, 0 by default: none): its targets reach
    /// the drive through a first-order low-pass filter of this time constant
    /// ([`Hold::filter_s`]), which smooths the steps between decisions that would
    /// otherwise cost work. The policy file records it, and every command filters the
    /// same way.
    #[serde(default)]
    pub action_filter_s: f64,
}

impl TaskConfig {
    /// The landing hold of this task's episodes.
    pub fn hold(&self) -> Hold {
        Hold {
            seconds: self.hold_last_s,
            pose: self.hold_pose,
            handover_deg: self.hold_handover_deg,
            filter_s: self.action_filter_s,
        }
    }
}

impl TaskConfig {
    /// What this task's observation holds.
    pub fn observation(&self) -> ObservationSpec {
        ObservationSpec {
            attitude: self.attitude_encoding,
            body_rate: self.observe_body_rate,
            previous_action: self.observe_previous_action,
            time_left: self.observe_time_left,
            landing_attitude: self.observe_landing_attitude,
        }
    }
}

/// The `[task.perturb]` of a training config: each of a scenario's `[perturb]` values
/// as a range, drawn uniformly per episode; the latency in whole control steps. The
/// defaults perturb nothing and draw nothing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbRanges {
    /// Latency (s), drawn in whole control steps.
    pub latency_s: Range,
    /// Attitude noise standard deviation (deg).
    pub attitude_noise_deg: Range,
    /// Attitude bias: each axis uniform in +-this (deg).
    pub attitude_bias_deg: f64,
    /// Joint angle noise standard deviation (rad).
    pub joint_noise_rad: Range,
    /// Joint speed noise standard deviation (rad/s).
    pub joint_speed_noise_radps: Range,
    /// PD stiffness scale.
    pub kp_scale: Range,
    /// PD damping scale.
    pub kd_scale: Range,
    /// Torque limit scale.
    pub torque_limit_scale: Range,
    /// Mass scale of every link.
    pub mass_scale: Range,
    /// Inertia scale of every link.
    pub inertia_scale: Range,
    /// Trunk COM offset: each axis uniform in +-this (m).
    pub trunk_com_offset_m: f64,
    /// Payload at the trunk's origin (kg).
    pub payload_kg: Range,
    /// Gyro noise standard deviation (deg/s).
    pub body_rate_noise_dps: Range,
}

impl Default for PerturbRanges {
    fn default() -> Self {
        Self {
            latency_s: [0.0, 0.0],
            attitude_noise_deg: [0.0, 0.0],
            attitude_bias_deg: 0.0,
            joint_noise_rad: [0.0, 0.0],
            joint_speed_noise_radps: [0.0, 0.0],
            kp_scale: [1.0, 1.0],
            kd_scale: [1.0, 1.0],
            torque_limit_scale: [1.0, 1.0],
            mass_scale: [1.0, 1.0],
            inertia_scale: [1.0, 1.0],
            trunk_com_offset_m: 0.0,
            payload_kg: [0.0, 0.0],
            body_rate_noise_dps: [0.0, 0.0],
        }
    }
}

impl PerturbRanges {
    /// The realistic level of a real A1 takeoff (README, "Real takeoffs"), less the
    /// tumble: latency up to five control steps at 240 Hz (20.8 ms, the first whole
    /// number of steps past 20 ms), attitude noise 2 deg rms plus a bias up to 2 deg
    /// per axis, joint noise 0.005 rad and 0.05 rad/s, mass, inertia and PD gains
    /// within +-20 %, payload up to 1 kg.
    pub fn realistic() -> Self {
        Self {
            latency_s: [0.0, 0.021],
            attitude_noise_deg: [2.0, 2.0],
            attitude_bias_deg: 2.0,
            joint_noise_rad: [0.005, 0.005],
            joint_speed_noise_radps: [0.05, 0.05],
            kp_scale: [0.8, 1.2],
            kd_scale: [0.8, 1.2],
            mass_scale: [0.8, 1.2],
            inertia_scale: [0.8, 1.2],
            payload_kg: [0.0, 1.0],
            ..Self::default()
        }
    }

    /// Checks the ranges: ordered, and both ends valid as a scenario's value.
    pub fn validate(&self, control_hz: f64) -> Result<(), String> {
        let ranges = [
            ("latency_s", self.latency_s),
            ("attitude_noise_deg", self.attitude_noise_deg),
            ("joint_noise_rad", self.joint_noise_rad),
            ("joint_speed_noise_radps", self.joint_speed_noise_radps),
            ("kp_scale", self.kp_scale),
            ("kd_scale", self.kd_scale),
            ("torque_limit_scale", self.torque_limit_scale),
            ("mass_scale", self.mass_scale),
            ("inertia_scale", self.inertia_scale),
            ("payload_kg", self.payload_kg),
            ("body_rate_noise_dps", self.body_rate_noise_dps),
        ];
        for (name, r) in ranges {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1]) {
                return Err(format!(
                    "task.perturb.{name} = {r:?} must be finite and ordered"
                ));
            }
        }
        for end in [0, 1] {
            let p = Perturbation {
                latency_s: 0.0,
                attitude_noise_deg: self.attitude_noise_deg[end],
                attitude_bias_deg: [self.attitude_bias_deg; 3],
                joint_noise_rad: self.joint_noise_rad[end],
                joint_speed_noise_radps: self.joint_speed_noise_radps[end],
                kp_scale: self.kp_scale[end],
                kd_scale: self.kd_scale[end],
                torque_limit_scale: self.torque_limit_scale[end],
                mass_scale: self.mass_scale[end],
                inertia_scale: self.inertia_scale[end],
                trunk_com_offset_m: [self.trunk_com_offset_m; 3],
                payload_kg: self.payload_kg[end],
                body_rate_noise_dps: self.body_rate_noise_dps[end],
                seed: 0,
            };
            p.validate(control_hz).map_err(|e| format!("task.{e}"))?;
        }
        if !(self.attitude_bias_deg >= 0.0 && self.trunk_com_offset_m >= 0.0) {
            return Err("task.perturb: attitude_bias_deg and trunk_com_offset_m are half-widths, at least 0".into());
        }
        let (lo, hi) = self.latency_steps(control_hz);
        if self.latency_s[0] < 0.0 || lo > hi || hi as f64 / control_hz > 1.0 {
            return Err(format!(
                "task.perturb.latency_s = {:?} must lie in [0, 1] s and hold a whole number of control steps at {control_hz} Hz",
                self.latency_s
            ));
        }
        Ok(())
    }

    /// Whether any range perturbs anything.
    pub fn is_nominal(&self) -> bool {
        *self == Self::default()
    }

    /// The whole control steps of latency inside the range.
    fn latency_steps(&self, hz: f64) -> (usize, usize) {
        let lo = (self.latency_s[0] * hz - 0.01).ceil().max(0.0) as usize;
        let hi = (self.latency_s[1] * hz + 0.01).floor().max(0.0) as usize;
        (lo, hi)
    }

    /// One episode's perturbation.
    pub fn draw(&self, rng: &mut impl Rng, control_hz: f64) -> Perturbation {
        let (lo, hi) = self.latency_steps(control_hz);
        let steps = if lo == hi {
            lo
        } else {
            rng.random_range(lo..=hi)
        };
        let sym = |rng: &mut dyn rand::RngCore, h: f64| -> [f64; 3] {
            std::array::from_fn(|_| {
                if h > 0.0 {
                    rng.random_range(-h..=h)
                } else {
                    0.0
                }
            })
        };
        Perturbation {
            latency_s: steps as f64 / control_hz,
            attitude_noise_deg: draw(rng, self.attitude_noise_deg),
            attitude_bias_deg: sym(rng, self.attitude_bias_deg),
            joint_noise_rad: draw(rng, self.joint_noise_rad),
            joint_speed_noise_radps: draw(rng, self.joint_speed_noise_radps),
            kp_scale: draw(rng, self.kp_scale),
            kd_scale: draw(rng, self.kd_scale),
            torque_limit_scale: draw(rng, self.torque_limit_scale),
            mass_scale: draw(rng, self.mass_scale),
            inertia_scale: draw(rng, self.inertia_scale),
            trunk_com_offset_m: sym(rng, self.trunk_com_offset_m),
            payload_kg: draw(rng, self.payload_kg),
            seed: rng.random(),
            // drawn last, so that ranges without it draw what they drew before
            body_rate_noise_dps: draw(rng, self.body_rate_noise_dps),
        }
    }
}

/// A rotation drawn uniformly over SO(3) (Shoemake's unit quaternion method).
pub fn uniform_rotation(rng: &mut impl Rng) -> UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
        b * (tau * u3).cos(),
    ))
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
        if !(self.hold_last_s.is_finite() && self.hold_last_s >= 0.0) {
            return bad(format!(
                "hold_last_s = {} must be at least 0",
                self.hold_last_s
            ));
        }
        if !Hold::valid_handover_deg(self.hold_handover_deg) {
            return bad(format!(
                "hold_handover_deg = {} must be in [0, 180]",
                self.hold_handover_deg
            ));
        }
        if !CommandFilter::valid(self.action_filter_s) {
            return bad(format!(
                "action_filter_s = {} must be in [0, {}]",
                self.action_filter_s,
                CommandFilter::MAX_S
            ));
        }
        if self.hold_handover_deg > 0.0 && !(self.hold_pose.steers() && self.hold_last_s > 0.0) {
            return bad(format!(
                "hold_handover_deg = {} needs a steered hold (hold_pose \"steer\", \"aim\" or \"drift\", hold_last_s > 0)",
                self.hold_handover_deg
            ));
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
        self.perturb
            .validate(sc.control_hz)
            .map_err(SimError::Config)?;
        if sc.planar && self.initial_attitude_uniform {
            return bad(
                "a planar scenario turns about pitch only: initial_attitude_uniform must be false"
                    .into(),
            );
        }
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

/// One environment: a simulator in an episode of the task, stepped through the same
/// [`Stepper`] as every other command.
pub struct MdpEnv {
    robot: Robot,
    scenario: Scenario,
    task: TaskConfig,
    reward_cfg: RewardConfig,
    stepper: Stepper,
    max_steps: usize,
    /// The latest normalised action (0 at an episode's start).
    previous_action: [f32; NUM_JOINTS],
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
        let (episode, fidelity) = Self::draw_episode(robot, scenario, task, rng)?;
        let sim = episode.build_sim(robot, fidelity)?;
        let max_steps = scenario.num_steps().min(task.max_steps);
        Ok(Self {
            robot: robot.clone(),
            scenario: scenario.clone(),
            task: task.clone(),
            reward_cfg: reward.clone(),
            start_deg: episode.initial.attitude_deg,
            target_deg: episode.target.attitude_deg,
            stepper: Stepper::new(sim, episode, reward.clone(), task.decimation)
                .holding(task.hold()),
            max_steps,
            previous_action: [0.0; NUM_JOINTS],
        })
    }

    /// One episode of the task as a scenario (start, target, joints, rates and
    /// perturbation drawn), and its fidelity.
    pub fn draw_episode(
        robot: &Robot,
        scenario: &Scenario,
        task: &TaskConfig,
        rng: &mut impl Rng,
    ) -> Result<(Scenario, Option<Fidelity>), SimError> {
        let a = &task.initial_attitude_deg;
        let t = &task.target_attitude_deg;
        let mut start = [draw(rng, a.roll), draw(rng, a.pitch), draw(rng, a.yaw)];
        let target = [draw(rng, t.roll), draw(rng, t.pitch), draw(rng, t.yaw)];
        let nominal = robot.nominal_pose();
        let noise = task.initial_joint_noise_rad;
        let joints: [f64; NUM_JOINTS] = std::array::from_fn(|k| {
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
                rng.random_range(-rate..=rate)
            } else {
                0.0
            }
        });
        let fidelity = (task.accurate_fraction > 0.0 && rng.random_bool(task.accurate_fraction))
            .then_some(Fidelity::Accurate);
        // drawn after everything configs without them draw, so their streams are unchanged
        if task.initial_attitude_uniform {
            start = attitude::to_euler(&uniform_rotation(rng)).map(f64::to_degrees);
        }
        let mut episode = scenario.clone();
        if !task.perturb.is_nominal() {
            episode.perturb = task.perturb.draw(rng, scenario.control_hz);
        }
        episode.initial.attitude_deg = start;
        episode.initial.body_rate_dps = body_rate;
        episode.initial.joints = JOINT_NAMES
            .iter()
            .zip(joints)
            .map(|(n, q)| (n.to_string(), q))
            .collect();
        episode.target.attitude_deg = target;
        episode.target.free_yaw = task.target_free_yaw;
        Ok((episode, fidelity))
    }

    /// Starts a new episode drawn from `rng`.
    pub fn reset(&mut self, rng: &mut impl Rng) -> Result<(), SimError> {
        let (episode, fidelity) = Self::draw_episode(&self.robot, &self.scenario, &self.task, rng)?;
        let sim = episode.build_sim(&self.robot, fidelity)?;
        self.start_deg = episode.initial.attitude_deg;
        self.target_deg = episode.target.attitude_deg;
        self.stepper = Stepper::new(sim, episode, self.reward_cfg.clone(), self.task.decimation)
            .holding(self.task.hold());
        self.previous_action = [0.0; NUM_JOINTS];
        Ok(())
    }

    /// The observation now: what the sensors report (with the episode's noise).
    pub fn observe(&mut self, out: &mut [f32]) {
        let spec = self.task.observation();
        let goal = *self.stepper.goal();
        let s = self.stepper.sensed();
        spec.write(s, &goal, &self.previous_action, out);
    }

    /// Applies a normalised action for one policy decision: `decimation` control steps
    /// (fewer if the episode ends first, to the end in the landing hold) with the
    /// targets held. The reward is the mean of those steps' rewards, so its scale does
    /// not depend on the decimation; a decision that lasts through the landing hold
    /// earns the hold's rewards summed per `decimation` steps (as the decisions it
    /// replaces would have).
    pub fn step(&mut self, action: &[f32]) -> StepOutcome {
        self.stepper.decide(action_to_targets(&self.robot, action));
        for (p, a) in self.previous_action.iter_mut().zip(action) {
            *p = a.clamp(-1.0, 1.0);
        }
        let mut sum = RewardTerms::default();
        let mut n = 0usize;
        loop {
            match self.stepper.advance() {
                Ok(r) => sum = sum.add(&r),
                Err(_) => {
                    return StepOutcome {
                        reward: RewardTerms::default(),
                        done: true,
                        truncated: false,
                        blew_up: true,
                    }
                }
            }
            n += 1;
            if self.stepper.decision_due() || self.stepper.steps() >= self.max_steps {
                break;
            }
        }
        let reward = sum.scale(1.0 / n.min(self.task.decimation.max(1)) as f64);
        let done = self.stepper.steps() >= self.max_steps;
        // the landing: the scenario's end, which a policy observing the time sees coming
        let landed =
            self.task.observe_time_left && self.stepper.steps() >= self.scenario.num_steps();
        StepOutcome {
            reward,
            done,
            truncated: done && !landed,
            blew_up: false,
        }
    }

    /// Per-axis attitude error now (deg).
    pub fn attitude_error_deg(&self) -> [f64; 3] {
        let e = self.stepper.goal().error(&self.stepper.sim().attitude());
        [e.x.to_degrees(), e.y.to_degrees(), e.z.to_degrees()]
    }

    /// The simulator.
    pub fn sim(&self) -> &Sim {
        self.stepper.sim()
    }

    /// The stepper of the current episode.
    pub fn stepper(&self) -> &Stepper {
        &self.stepper
    }

    /// Control steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.stepper.steps()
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
        let mut out = vec![0.0f32; ObservationSpec::plain(AttitudeEncoding::Euler).len()];
        observe(
            &q,
            &qd,
            &att,
            &Goal {
                target,
                free_yaw: false,
            },
            AttitudeEncoding::Euler,
            &mut out,
        );
        assert_eq!(out.len(), 27);
        for k in 0..NUM_JOINTS {
            assert_eq!(out[k], q[k] as f32);
            assert_eq!(out[12 + k], qd[k] as f32);
        }
        assert!(out[24].abs() < 1e-6 && (out[25] - 0.2).abs() < 1e-6 && out[26].abs() < 1e-6);
        let mut out6 = vec![0.0f32; ObservationSpec::plain(AttitudeEncoding::Rotation6d).len()];
        observe(
            &q,
            &qd,
            &target,
            &Goal {
                target,
                free_yaw: false,
            },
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
    fn the_body_rate_and_the_previous_action_follow_the_attitude_when_asked_for() {
        let sensed = Sensed {
            t: 0.0,
            time_left: 2.5,
            q: std::array::from_fn(|k| k as f64 * 0.1),
            qd: std::array::from_fn(|k| -(k as f64)),
            attitude: UnitQuaternion::identity(),
            body_rate: nalgebra::Vector3::new(0.1, -0.2, 0.3),
            touching_ground: false,
            com_velocity: None,
            aim: None,
        };
        let goal = Goal::from_euler([0.0; 3], false);
        let previous: [f32; NUM_JOINTS] = std::array::from_fn(|k| k as f32 * 0.25 - 1.0);
        let plain = ObservationSpec::plain(AttitudeEncoding::Rotation6d);
        let full = ObservationSpec {
            body_rate: true,
            previous_action: true,
            ..plain
        };
        assert_eq!((plain.len(), full.len()), (30, 45));
        assert!(full.layout().contains("body rate") && full.layout().contains("previous action"));
        let (mut a, mut b) = (vec![0.0f32; 30], vec![0.0f32; 45]);
        plain.write(&sensed, &goal, &previous, &mut a);
        full.write(&sensed, &goal, &previous, &mut b);
        assert_eq!(&b[..30], &a[..], "the seed's layout first");
        assert_eq!(&b[30..33], &[0.1, -0.2, 0.3]);
        // the previous action as it acted: clipped to [-1, 1]
        let clipped: Vec<f32> = previous.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
        assert_eq!(&b[33..], &clipped[..]);
        let only_action = ObservationSpec {
            previous_action: true,
            ..plain
        };
        let mut c = vec![0.0f32; 42];
        only_action.write(&sensed, &goal, &previous, &mut c);
        assert_eq!(&c[30..], &clipped[..]);
        let timed = ObservationSpec {
            time_left: true,
            ..full
        };
        assert_eq!(timed.len(), 46);
        assert!(timed.layout().ends_with("time left to the landing[1] s"));
        let mut d = vec![0.0f32; 46];
        timed.write(&sensed, &goal, &previous, &mut d);
        assert_eq!(&d[..45], &b[..], "the time after everything else");
        assert_eq!(d[45], 2.5);
        let (lo, hi) = timed.bounds(&Robot::a1());
        assert_eq!((lo.len(), lo[45], hi[45]), (46, 0.0, 3600.0));
        // the attitude the gyro's rate carries the trunk to by the landing
        let landing = ObservationSpec {
            landing_attitude: true,
            ..timed
        };
        assert_eq!(
            (landing.len(), landing.bounds(&Robot::a1()).0.len()),
            (52, 52)
        );
        assert!(landing.layout().contains("predicted at the landing"));
        let mut e = vec![0.0f32; 52];
        landing.write(&sensed, &goal, &previous, &mut e);
        assert_eq!(&e[..46], &d[..]);
        let m = UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(0.25, -0.5, 0.75))
            .to_rotation_matrix();
        for k in 0..3 {
            assert!(
                (e[46 + k] - m[(k, 0)] as f32).abs() < 1e-6
                    && (e[49 + k] - m[(k, 1)] as f32).abs() < 1e-6
            );
        }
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
                &Goal::from_euler([0.0; 3], false),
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
            initial_attitude_uniform: false,
            target_free_yaw: false,
            perturb: PerturbRanges::default(),
            observe_body_rate: false,
            observe_previous_action: false,
            observe_time_left: false,
            observe_landing_attitude: false,
            hold_last_s: 0.0,
            hold_pose: HoldPose::Last,
            hold_handover_deg: 0.0,
            action_filter_s: 0.0,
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
    fn a_task_observing_the_time_left_sees_it_fall_and_ends_at_the_landing() {
        use rand::SeedableRng;
        let robot = Robot::a1();
        let rc = RewardConfig::default();
        for observe in [false, true] {
            let (sc, mut task) = short_task(4);
            task.observe_time_left = observe;
            let spec = task.observation();
            assert_eq!(spec.len(), 27 + usize::from(observe));
            let mut env = MdpEnv::new(
                &robot,
                &sc,
                &task,
                &rc,
                &mut rand_chacha::ChaCha8Rng::seed_from_u64(3),
            )
            .unwrap();
            let mut obs = vec![0.0f32; spec.len()];
            let action = [0.2f32; NUM_JOINTS];
            for k in 0..6 {
                env.observe(&mut obs);
                if observe {
                    // 0.1 s, one decision (4 steps at 240 Hz) each
                    let left = 0.1 - k as f64 * 4.0 / 240.0;
                    assert!(
                        (obs[27] as f64 - left).abs() < 1e-6,
                        "{} at decision {k}",
                        obs[27]
                    );
                }
                let out = env.step(&action);
                assert_eq!(out.done, k == 5);
                // the time limit is a truncation unless the policy sees it coming
                assert_eq!(out.truncated, k == 5 && !observe);
            }
        }
    }

    #[test]
    fn the_landing_hold_is_one_last_transition_earning_the_holds_rewards() {
        use rand::SeedableRng;
        let robot = Robot::a1();
        let rc = RewardConfig::default();
        let (sc, plain) = short_task(4);
        let held = TaskConfig {
            hold_last_s: 0.05,
            ..plain.clone()
        };
        let rng = || rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut a = MdpEnv::new(&robot, &sc, &plain, &rc, &mut rng()).unwrap();
        let mut b = MdpEnv::new(&robot, &sc, &held, &rc, &mut rng()).unwrap();
        let act: [f32; NUM_JOINTS] = std::array::from_fn(|k| (k as f32 * 0.3).cos() * 0.5);
        // 24 steps, the hold from step 12: decisions at steps 0 and 4 as without it,
        // then the one at step 8 lasts to the end
        for _ in 0..2 {
            assert_eq!(a.step(&act).reward, b.step(&act).reward);
        }
        let mut rest = RewardTerms::default();
        for _ in 0..4 {
            rest = rest.add(&a.step(&act).reward);
        }
        let out = b.step(&act);
        assert!(out.done && b.steps() == 24);
        assert_eq!(
            a.sim().joint_positions(),
            b.sim().joint_positions(),
            "the same targets held"
        );
        assert!(
            (out.reward.total - rest.total).abs() < 1e-9,
            "{} against {}",
            out.reward.total,
            rest.total
        );
        let bad = TaskConfig {
            hold_last_s: -1.0,
            ..plain.clone()
        };
        let err = bad.validate(Path::new(".")).unwrap_err().to_string();
        assert!(err.contains("hold_last_s"), "{err}");
        for deg in [-1.0, f64::NAN, 200.0] {
            let bad = TaskConfig {
                hold_handover_deg: deg,
                ..plain.clone()
            };
            let err = bad.validate(Path::new(".")).unwrap_err().to_string();
            assert!(err.contains("hold_handover_deg"), "{err}");
        }
        for s in [-0.01, f64::NAN, f64::INFINITY, 11.0] {
            let bad = TaskConfig {
                action_filter_s: s,
                ..plain.clone()
            };
            let err = bad.validate(Path::new(".")).unwrap_err().to_string();
            assert!(err.contains("action_filter_s"), "{err}");
        }
        let unsteered = TaskConfig {
            hold_last_s: 1.0,
            hold_handover_deg: 5.0,
            ..plain.clone()
        };
        let err = unsteered.validate(Path::new(".")).unwrap_err().to_string();
        assert!(err.contains("needs a steered hold"), "{err}");
        let steered = TaskConfig {
            hold_pose: HoldPose::Drift,
            ..unsteered
        };
        // a steered hold passes the check (the test's scenario file does not exist)
        let err = steered.validate(Path::new(".")).unwrap_err().to_string();
        assert!(err.contains("unused.toml"), "{err}");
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

    /// Replays fixed normalised actions as a controller of the runner.
    struct Replay {
        robot: Robot,
        actions: Vec<Vec<f32>>,
        next: usize,
    }

    impl crate::Controller for Replay {
        fn targets(&mut self, _: &crate::Sensed) -> [f64; NUM_JOINTS] {
            let a = &self.actions[self.next.min(self.actions.len() - 1)];
            self.next += 1;
            action_to_targets(&self.robot, a)
        }
        fn describe(&self) -> String {
            "replay".into()
        }
        fn decimation(&self) -> usize {
            4
        }
    }

    #[test]
    fn a_perturbed_training_episode_is_its_drawn_scenario_run_by_the_runner() {
        use rand::SeedableRng;
        let robot = Robot::a1();
        let (sc, mut task) = short_task(4);
        task.initial_attitude_uniform = true;
        task.max_body_rate_dps = 10.0;
        task.perturb = PerturbRanges::realistic();
        task.perturb.body_rate_noise_dps = [0.5, 1.0];
        task.perturb.validate(240.0).unwrap();
        task.observe_body_rate = true;
        task.observe_previous_action = true;
        let spec = task.observation();
        let rc = RewardConfig::default();
        let rng = || rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (drawn, fidelity) = MdpEnv::draw_episode(&robot, &sc, &task, &mut rng()).unwrap();
        assert!(!drawn.perturb.is_nominal() && drawn.perturb.changes_model());
        let mut env = MdpEnv::new(&robot, &sc, &task, &rc, &mut rng()).unwrap();
        let actions: Vec<Vec<f32>> = (0..6)
            .map(|i| {
                (0..12)
                    .map(|k| ((i * 12 + k) as f32 * 0.61).sin())
                    .collect()
            })
            .collect();
        let mut obs = vec![0.0f32; spec.len()];
        let mut observed = vec![];
        for a in &actions {
            env.observe(&mut obs);
            observed.push(obs.clone());
            env.step(a);
        }
        // the same scenario through the runner's path: the same sensing, the same motion
        let sim = drawn.build_sim(&robot, fidelity).unwrap();
        let mut stepper = crate::Stepper::new(sim, drawn, rc, 4);
        let mut replay = Replay {
            robot: robot.clone(),
            actions,
            next: 0,
        };
        for (k, seen) in observed.iter().enumerate() {
            let s = stepper.sensed().clone();
            let mut o = vec![0.0f32; spec.len()];
            let previous = if k == 0 {
                vec![0.0; 12]
            } else {
                replay.actions[k - 1].clone()
            };
            spec.write(&s, stepper.goal(), &previous, &mut o);
            assert_eq!(&o, seen, "decision {k} senses the same");
            for _ in 0..4 {
                stepper.control_step(&mut replay).unwrap();
            }
        }
        assert_eq!(stepper.sim().joint_positions(), env.sim().joint_positions());
        assert_eq!(stepper.sim().attitude(), env.sim().attitude());
    }

    #[test]
    fn uniform_starts_cover_so3_upside_down_included() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let n = 4000;
        let mut upside_down = 0;
        let mut mean_z = 0.0;
        for _ in 0..n {
            let q = uniform_rotation(&mut rng);
            let up = q * nalgebra::Vector3::z();
            mean_z += up.z / n as f64;
            upside_down += usize::from(up.z < 0.0);
        }
        // the body's up axis is uniform on the sphere: half point down, mean zero
        assert!(
            (upside_down as f64 / n as f64 - 0.5).abs() < 0.03,
            "{upside_down}"
        );
        assert!(mean_z.abs() < 0.03, "{mean_z}");
    }

    #[test]
    fn perturbation_ranges_are_checked_and_draw_whole_latency_steps() {
        use rand::SeedableRng;
        let bad = PerturbRanges {
            mass_scale: [1.2, 0.8],
            ..Default::default()
        };
        assert!(bad.validate(240.0).unwrap_err().contains("mass_scale"));
        let bad = PerturbRanges {
            kp_scale: [0.0, 1.0],
            ..Default::default()
        };
        assert!(bad.validate(240.0).unwrap_err().contains("kp_scale"));
        let r = PerturbRanges {
            latency_s: [0.0, 0.021],
            ..Default::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..200 {
            let p = r.draw(&mut rng, 240.0);
            assert!(p.validate(240.0).is_ok(), "{p:?}");
            seen.insert(p.latency_steps(240.0));
        }
        assert_eq!(seen.into_iter().collect::<Vec<_>>(), vec![0, 1, 2, 3, 4, 5]);
        assert!(PerturbRanges::default().is_nominal());
    }
}
