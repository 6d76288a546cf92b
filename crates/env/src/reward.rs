//! The seed's reward R = R1 + R2, with its sign as intended: R1 grows as the attitude
//! error shrinks.

use std::collections::BTreeMap;

use astrodog_sim::{attitude::Goal, Frame, NUM_JOINTS};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Weights of the reward terms. The seed prints negative attitude weights, which would
/// reward large errors; the intent (and these defaults) is positive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    /// Per-axis weights of `exp(-e^2)` (roll, pitch, yaw).
    pub attitude_weights: [f64; 3],
    /// Added on each step with any self-collision (the seed's r1).
    pub self_collision: f64,
    /// Added per joint whose drive torque reverses direction (the seed's r2).
    pub motor_reversal: f64,
    /// Not in the seed (0, off, by default): `w (|e_before| - |e_after|)` per step, the
    /// rotation toward the target (rad) times this weight. It is potential-based
    /// shaping (Ng, Harada and Russell 1999, potential `-w |e|`): its sum over an
    /// episode is `w (|e_start| - |e_end|)` whatever the path, so it gives credit for
    /// progress at large errors, where `exp(-e^2)` is flat, without changing which
    /// maneuver is best.
    #[serde(default)]
    pub progress: f64,
    /// Landing-ready terms, not in the seed (0, off, by default). Per control step:
    /// `joint_speed` times the mean squared joint speed (rad^2/s^2): a negative weight
    /// asks for still legs.
    #[serde(default)]
    pub joint_speed: f64,
    /// Times the summed squared change of the joint targets at a new decision (rad^2):
    /// a negative weight asks for smooth commands (legged_gym's `action_rate`).
    #[serde(default)]
    pub action_rate: f64,
    /// Times the mechanical power `sum |tau qd|` (W): a negative weight asks for less
    /// work.
    #[serde(default)]
    pub power: f64,
    /// Times the share of the four feet below the trunk's plane (in the trunk frame): a
    /// positive weight asks for the legs under the body, ready to land.
    #[serde(default)]
    pub stance: f64,
    /// Times `exp(-(qd_rms / stillness_scale_radps)^2)`, `qd_rms` the joint speeds' rms:
    /// a positive weight rewards still legs, bounded (at most the weight per step), so
    /// that, unlike `joint_speed`, it cannot outweigh the attitude terms far from rest.
    #[serde(default)]
    pub stillness: f64,
    /// The joint speed rms (rad/s) at which `stillness` has fallen to 1/e of its weight.
    #[serde(default = "default_stillness_scale")]
    pub stillness_scale_radps: f64,
    /// With a positive value (deg), the rest-state terms above (`joint_speed`, `stance`,
    /// `stillness`) act in full only near the goal: each is multiplied by
    /// `exp(-(|e| / gate)^2)`, `|e|` the attitude error, so the maneuver is free to move
    /// the legs and the landing asks for stillness; `action_rate` and `power`, which
    /// price the whole maneuver's effort, are never gated. 0 (the default): no gate.
    #[serde(default)]
    pub landing_gate_deg: f64,
    /// With a positive value (s), the rest-state terms act only in this last stretch
    /// of the episode (time left to the scenario's end at most this), where the
    /// landing verdict is judged: before it the legs are free to move. 0 (the default):
    /// all episode long.
    #[serde(default)]
    pub landing_window_s: f64,
    /// Times the mean squared joint speed (rad^2/s^2) in the landing window only (all
    /// episode long without one), never gated by the attitude: a negative weight asks
    /// for still legs at the landing, and leaving the goal cannot escape it (as it can
    /// a gated penalty). 0 (the default): off.
    #[serde(default)]
    pub landing_joint_speed: f64,
    /// Not in the seed (0, off, by default): times the legs' approach to a strike, per
    /// control step: the sum over the watched link pairs ([`RewardConfig::clearance_pairs`]) of
    /// `max(0, 1 - d / clearance_m)`, `d` the pair's distance (m). A negative weight
    /// prices a leg's approach to the trunk or to another leg before the contact that
    /// `self_collision` prices, so that the price grows as a strike nears. Reported in
    /// the self-collision term.
    #[serde(default)]
    pub clearance: f64,
    /// The distance (m) from which `clearance` counts (0.02 by default: the front
    /// thighs sit 2.3 cm from the trunk in the nominal pose).
    #[serde(default = "default_clearance_m")]
    pub clearance_m: f64,
    /// The distance (m) from which `clearance` counts for the watched pairs with a foot
    /// (`clearance_m` where not given): the feet sit more than 5 cm from every link they
    /// are watched against in the nominal pose, and near a strike fastest, so a wider
    /// margin warns them earlier without pricing the nominal pose.
    #[serde(default)]
    pub clearance_foot_m: Option<f64>,
    /// In training alone (0, off, by default): the `clearance` weight rises linearly
    /// from 0 at the run's first control step to its full value at this many, so that
    /// the policy learns to right the hard starts before it learns to keep its legs
    /// off the trunk. Every other command prices at the full weight.
    #[serde(default)]
    pub clearance_ramp_steps: u64,
    /// Not in the seed (false, off, by default): the `clearance` term watches the rear
    /// legs against each other too ([`CLEARANCE_REAR_PAIRS`]: each of the rear left
    /// leg's thigh, calf and foot against each of the rear right leg's), where a quarter
    /// to nearly half of the robust policies' strikes are.
    #[serde(default)]
    pub clearance_rear_pairs: bool,
    /// Not in the seed (0, off, by default): added once, to the reward of the
    /// scenario's last control step, when the episode ends landing-ready by `eval`'s
    /// verdict: every axis within the scenario's success tolerance of the goal, and over
    /// the last [`crate::LANDING_WINDOW_S`] joint speed rms at most
    /// [`crate::LANDING_MAX_JOINT_SPEED_RMS`], no self-collision, all four feet under
    /// the trunk at the end. A positive weight rewards the verdict itself, where the
    /// attitude terms are nearly flat (`exp(-e^2)` is 0.97 at 10 deg, 0.93 at 15).
    /// Reported in the landing term; no bonus in a scenario without a success tolerance.
    #[serde(default)]
    pub landing_bonus: f64,
    /// Not in the seed (0, off, by default): with it positive, `landing_bonus` is paid
    /// times `exp(-n / landing_bonus_contact_steps)`, `n` the episode's control steps
    /// with leg contact (any contact in the landing window forfeits the bonus anyway):
    /// the verdict is worth less the more the legs struck on the way to it, while a
    /// landing bought with a strike is still worth more than none.
    #[serde(default)]
    pub landing_bonus_contact_steps: f64,
}

/// The link pairs whose distance the `clearance` term watches: the trunk against each
/// leg's thigh, calf and foot, and on each side a foot against the other leg's thigh
/// and calf (where the shipped policies' strikes are).
pub const CLEARANCE_PAIRS: [[&str; 2]; 20] = [
    ["trunk", "FL_thigh"],
    ["trunk", "FL_calf"],
    ["trunk", "FL_foot"],
    ["trunk", "FR_thigh"],
    ["trunk", "FR_calf"],
    ["trunk", "FR_foot"],
    ["trunk", "RL_thigh"],
    ["trunk", "RL_calf"],
    ["trunk", "RL_foot"],
    ["trunk", "RR_thigh"],
    ["trunk", "RR_calf"],
    ["trunk", "RR_foot"],
    ["FL_foot", "RL_thigh"],
    ["FL_foot", "RL_calf"],
    ["RL_foot", "FL_thigh"],
    ["RL_foot", "FL_calf"],
    ["FR_foot", "RR_thigh"],
    ["FR_foot", "RR_calf"],
    ["RR_foot", "FR_thigh"],
    ["RR_foot", "FR_calf"],
];

/// The rear legs' left-right link pairs, which the `clearance` term watches besides
/// [`CLEARANCE_PAIRS`] with [`RewardConfig::clearance_rear_pairs`]: each of the rear
/// left leg's thigh, calf and foot against each of the rear right leg's (13 cm or more
/// apart in the nominal pose).
pub const CLEARANCE_REAR_PAIRS: [[&str; 2]; 9] = [
    ["RL_thigh", "RR_thigh"],
    ["RL_thigh", "RR_calf"],
    ["RL_thigh", "RR_foot"],
    ["RL_calf", "RR_thigh"],
    ["RL_calf", "RR_calf"],
    ["RL_calf", "RR_foot"],
    ["RL_foot", "RR_thigh"],
    ["RL_foot", "RR_calf"],
    ["RL_foot", "RR_foot"],
];

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            attitude_weights: [1.0, 1.0, 1.0],
            self_collision: -0.03,
            motor_reversal: -0.001,
            progress: 0.0,
            joint_speed: 0.0,
            action_rate: 0.0,
            power: 0.0,
            stance: 0.0,
            stillness: 0.0,
            stillness_scale_radps: default_stillness_scale(),
            landing_gate_deg: 0.0,
            landing_window_s: 0.0,
            landing_joint_speed: 0.0,
            clearance: 0.0,
            clearance_m: default_clearance_m(),
            clearance_foot_m: None,
            clearance_ramp_steps: 0,
            clearance_rear_pairs: false,
            landing_bonus: 0.0,
            landing_bonus_contact_steps: 0.0,
        }
    }
}

fn default_stillness_scale() -> f64 {
    1.0
}

fn default_clearance_m() -> f64 {
    0.02
}

impl RewardConfig {
    /// Checks every weight is finite.
    pub fn validate(&self) -> Result<(), String> {
        let all = [
            self.attitude_weights[0],
            self.attitude_weights[1],
            self.attitude_weights[2],
            self.self_collision,
            self.motor_reversal,
            self.progress,
            self.joint_speed,
            self.action_rate,
            self.power,
            self.stance,
            self.stillness,
            self.stillness_scale_radps,
            self.landing_gate_deg,
            self.landing_window_s,
            self.landing_joint_speed,
            self.clearance,
            self.clearance_m,
            self.clearance_foot_m.unwrap_or(1.0),
            self.landing_bonus,
            self.landing_bonus_contact_steps,
        ];
        if !all.iter().all(|w| w.is_finite()) {
            return Err("reward: every weight must be finite".into());
        }
        if self.stillness_scale_radps <= 0.0 {
            return Err("reward: stillness_scale_radps must be positive".into());
        }
        if self.landing_gate_deg < 0.0 {
            return Err("reward: landing_gate_deg must be at least 0".into());
        }
        if self.landing_window_s < 0.0 {
            return Err("reward: landing_window_s must be at least 0".into());
        }
        if self.clearance_m <= 0.0 {
            return Err("reward: clearance_m must be positive".into());
        }
        if self.clearance_foot_m.is_some_and(|m| m <= 0.0) {
            return Err("reward: clearance_foot_m must be positive".into());
        }
        if self.landing_bonus_contact_steps < 0.0 {
            return Err("reward: landing_bonus_contact_steps must be at least 0".into());
        }
        Ok(())
    }

    /// The weights in force `steps` control steps into a training run: `clearance`
    /// times `min(1, steps / clearance_ramp_steps)` while a ramp is set, the ramp then
    /// spent (so that applying this twice changes nothing more), the rest as written.
    pub fn at_training_step(&self, steps: u64) -> RewardConfig {
        let mut cfg = self.clone();
        if cfg.clearance_ramp_steps > 0 {
            let k = (steps as f64 / cfg.clearance_ramp_steps as f64).min(1.0);
            cfg.clearance *= k;
            cfg.clearance_ramp_steps = 0;
        }
        cfg
    }

    /// The link pairs (by name) the `clearance` term watches: [`CLEARANCE_PAIRS`], and
    /// [`CLEARANCE_REAR_PAIRS`] with `clearance_rear_pairs`; none where the term is off.
    pub fn clearance_pairs(&self) -> Vec<[&'static str; 2]> {
        if self.clearance == 0.0 {
            return Vec::new();
        }
        let rear: &[[&str; 2]] = if self.clearance_rear_pairs {
            &CLEARANCE_REAR_PAIRS
        } else {
            &[]
        };
        CLEARANCE_PAIRS.iter().chain(rear).copied().collect()
    }

    /// The distance (m) from which the `clearance` term counts for a watched pair of
    /// links (by name): `clearance_foot_m` where one is a foot, else `clearance_m`.
    pub fn clearance_margin_m(&self, pair: [&str; 2]) -> f64 {
        match self.clearance_foot_m {
            Some(m) if pair.iter().any(|l| l.ends_with("_foot")) => m,
            _ => self.clearance_m,
        }
    }
}

/// What one control step's reward is computed from.
#[derive(Clone, Copy, Debug)]
pub struct RewardInput<'a> {
    /// The trunk's true attitude.
    pub attitude: &'a UnitQuaternion<f64>,
    /// Time left (s) to the landing after this step.
    pub time_left: f64,
    /// Time left (s) to the scenario's end after this step, where the landing verdict
    /// of `landing_bonus` is judged (infinite: no judging).
    pub to_end_s: f64,
    /// Whether any link pair is in contact.
    pub any_contact: bool,
    /// Drive torques (N m).
    pub tau: &'a [f64; NUM_JOINTS],
    /// Joint speeds (rad/s).
    pub qd: &'a [f64; NUM_JOINTS],
    /// How many of the four feet are below the trunk's plane.
    pub feet_under: usize,
    /// Summed squared change of the targets decided at this step (rad^2), 0 without a
    /// new decision.
    pub action_change: f64,
    /// The summed approach of the watched link pairs, `sum max(0, 1 - d / clearance_m)`
    /// (0 where the `clearance` term is off).
    pub approach: f64,
}

/// Whether a step `to_end_s` s before the scenario's end is its last, where the landing
/// verdict of `landing_bonus` is judged.
pub(crate) fn at_scenario_end(to_end_s: f64) -> bool {
    to_end_s <= 1e-6
}

/// Per-axis attitude error (rad) of a frame against a goal.
pub fn attitude_error(frame: &Frame, goal: &Goal) -> Vector3<f64> {
    let [w, x, y, z] = frame.quat_wxyz;
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    goal.error(&q)
}

/// The reward's memory between steps (the previous torque signs).
pub struct RewardState {
    cfg: RewardConfig,
    goal: Goal,
    /// What the attitude terms measure against instead of the goal (a drifting aim).
    aim: Option<Goal>,
    last_sign: [f64; NUM_JOINTS],
    last_error: Option<f64>,
    /// The scenario's success tolerance (deg), which `landing_bonus` judges by.
    tolerance_deg: Option<f64>,
    /// The landing window's steps so far: how many, summed mean squared joint speed,
    /// and with contact.
    window: (usize, f64, usize),
    /// Whether the landing verdict has been judged.
    judged: bool,
    /// The episode's control steps with leg contact so far.
    contact_steps: usize,
}

impl RewardState {
    /// Starts an episode's reward toward a goal.
    pub fn new(cfg: RewardConfig, goal: Goal) -> Self {
        Self {
            cfg,
            goal,
            aim: None,
            last_sign: [0.0; NUM_JOINTS],
            last_error: None,
            tolerance_deg: None,
            window: (0, 0.0, 0),
            judged: false,
            contact_steps: 0,
        }
    }

    /// The success tolerance (deg) by which `landing_bonus` judges the landing (none:
    /// no bonus).
    pub fn judging_within(mut self, tolerance_deg: Option<f64>) -> Self {
        self.tolerance_deg = tolerance_deg;
        self
    }

    /// Notes the episode's first attitude, from which the first step's progress counts
    /// (without it the first step's progress term is 0).
    pub fn start_from(&mut self, attitude: &UnitQuaternion<f64>) {
        self.last_error = Some(self.reference().error(attitude).norm());
    }

    /// From the next step on, the attitude terms (and the progress) measure against
    /// `aim` instead of the goal; None: the goal again. A drifting aimed hold
    /// ([`crate::HoldPose::Drift`]) sets its moving aim so every step.
    pub fn aim(&mut self, aim: Option<Goal>) {
        self.aim = aim;
    }

    /// What the attitude terms measure against now: the aim, else the goal.
    fn reference(&self) -> &Goal {
        self.aim.as_ref().unwrap_or(&self.goal)
    }

    /// The goal.
    pub fn goal(&self) -> &Goal {
        &self.goal
    }

    /// The weights.
    pub fn config(&self) -> &RewardConfig {
        &self.cfg
    }

    /// The attitude terms of a state that no step earned (an episode's first frame),
    /// with nothing remembered.
    pub fn peek(&self, attitude: &UnitQuaternion<f64>) -> RewardTerms {
        let a = self.attitude_terms(&self.reference().error(attitude));
        RewardTerms {
            attitude: a,
            total: a.iter().sum(),
            ..RewardTerms::default()
        }
    }

    /// R1: `w_i exp(-e_i^2)` per axis for an error `e` (rad).
    fn attitude_terms(&self, e: &Vector3<f64>) -> [f64; 3] {
        let w = self.cfg.attitude_weights;
        [
            w[0] * (-e.x * e.x).exp(),
            w[1] * (-e.y * e.y).exp(),
            w[2] * (-e.z * e.z).exp(),
        ]
    }

    /// The reward of one control step.
    pub fn compute(&mut self, input: &RewardInput<'_>) -> RewardTerms {
        let RewardInput {
            attitude,
            time_left,
            to_end_s,
            any_contact,
            tau,
            qd,
            feet_under,
            action_change,
            approach,
        } = *input;
        let e = self.reference().error(attitude);
        let attitude_terms = self.attitude_terms(&e);
        let self_collision = if any_contact {
            self.cfg.self_collision
        } else {
            0.0
        } + self.cfg.clearance * approach;
        let mut reversals = 0;
        for (last, t) in self.last_sign.iter_mut().zip(tau) {
            let s = if *t > 0.0 {
                1.0
            } else if *t < 0.0 {
                -1.0
            } else {
                0.0
            };
            if s != 0.0 && *last != 0.0 && s != *last {
                reversals += 1;
            }
            if s != 0.0 {
                *last = s;
            }
        }
        let motor_reversal = self.cfg.motor_reversal * reversals as f64;
        let now = e.norm();
        let progress = match self.last_error.replace(now) {
            Some(before) => self.cfg.progress * (before - now),
            None => 0.0,
        };
        self.contact_steps += usize::from(any_contact);
        let c = &self.cfg;
        let judging = self.tolerance_deg.filter(|_| c.landing_bonus != 0.0);
        let judges = judging.is_some();
        let mean_sq =
            if c.joint_speed != 0.0 || c.stillness != 0.0 || c.landing_joint_speed != 0.0 || judges
            {
                qd.iter().map(|v| v * v).sum::<f64>() / NUM_JOINTS as f64
            } else {
                0.0
            };
        let joint_speed = c.joint_speed * mean_sq;
        let stillness = if c.stillness != 0.0 {
            c.stillness * (-mean_sq / (c.stillness_scale_radps * c.stillness_scale_radps)).exp()
        } else {
            0.0
        };
        let power = if c.power != 0.0 {
            c.power * tau.iter().zip(qd).map(|(t, v)| (t * v).abs()).sum::<f64>()
        } else {
            0.0
        };
        let action_rate = c.action_rate * action_change;
        let stance = c.stance * feet_under as f64 / 4.0;
        let in_window = c.landing_window_s <= 0.0 || time_left <= c.landing_window_s + 1e-9;
        let window_speed = if in_window {
            c.landing_joint_speed * mean_sq
        } else {
            0.0
        };
        let gate = if !in_window {
            0.0
        } else if c.landing_gate_deg > 0.0 {
            let x = e.norm() / c.landing_gate_deg.to_radians();
            (-x * x).exp()
        } else {
            1.0
        };
        let bonus = match judging {
            Some(tol) => self.judge(tol, attitude, to_end_s, mean_sq, any_contact, feet_under),
            None => 0.0,
        };
        let landing =
            (joint_speed + stance + stillness) * gate + window_speed + power + action_rate + bonus;
        RewardTerms {
            attitude: attitude_terms,
            self_collision,
            motor_reversal,
            progress,
            landing,
            total: attitude_terms.iter().sum::<f64>()
                + self_collision
                + motor_reversal
                + progress
                + landing,
        }
    }

    /// `landing_bonus` (less for the strikes on the way, by
    /// `landing_bonus_contact_steps`) at the scenario's last step if the episode ends
    /// landing-ready within `tol` (deg) of the goal (as [`crate::EpisodeMeter`] judges
    /// it), else 0; the landing window's steps are noted on the way.
    fn judge(
        &mut self,
        tol: f64,
        attitude: &UnitQuaternion<f64>,
        to_end_s: f64,
        mean_sq: f64,
        any_contact: bool,
        feet_under: usize,
    ) -> f64 {
        if self.judged || to_end_s > crate::LANDING_WINDOW_S + 1e-9 {
            return 0.0;
        }
        let w = &mut self.window;
        w.0 += 1;
        w.1 += mean_sq;
        w.2 += usize::from(any_contact);
        if !at_scenario_end(to_end_s) {
            return 0.0;
        }
        self.judged = true;
        let e = self.goal.error(attitude).map(f64::to_degrees);
        let (n, speed_sq, contacts) = self.window;
        let ready = e.iter().all(|x| x.abs() <= tol)
            && (speed_sq / n.max(1) as f64).sqrt() <= crate::LANDING_MAX_JOINT_SPEED_RMS
            && contacts == 0
            && feet_under == crate::FEET.len();
        if !ready {
            return 0.0;
        }
        let k = self.cfg.landing_bonus_contact_steps;
        if k > 0.0 {
            self.cfg.landing_bonus * (-(self.contact_steps as f64) / k).exp()
        } else {
            self.cfg.landing_bonus
        }
    }

    /// The terms for a frame, by name, with their sum under `total`; `feet_under` and
    /// `action_change` as in [`RewardInput`], the frame taken as in the landing window.
    pub fn terms(
        &mut self,
        frame: &Frame,
        feet_under: usize,
        action_change: f64,
    ) -> BTreeMap<String, f64> {
        let [w, x, y, z] = frame.quat_wxyz;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        self.compute(&RewardInput {
            attitude: &q,
            // a frame on its own: as if in the landing window, no verdict judged
            time_left: 0.0,
            to_end_s: f64::INFINITY,
            any_contact: !frame.self_collisions.is_empty(),
            tau: &frame.tau,
            qd: &frame.qd,
            feet_under,
            action_change,
            // a frame holds no distances: no clearance term
            approach: 0.0,
        })
        .to_map()
    }
}

/// One step's reward terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardTerms {
    /// `w_i exp(-e_i^2)` for roll, pitch, yaw.
    pub attitude: [f64; 3],
    /// The self-collision penalty (0 without contact).
    pub self_collision: f64,
    /// The motor-reversal penalty.
    pub motor_reversal: f64,
    /// The progress term (0 unless its weight is set).
    pub progress: f64,
    /// The landing-ready terms together: joint speed, action rate, power, stance and
    /// stillness (0 unless their weights are set).
    pub landing: f64,
    /// Their sum.
    pub total: f64,
}

impl RewardTerms {
    /// Every term of `self` plus the same term of `o`.
    pub fn add(&self, o: &RewardTerms) -> RewardTerms {
        RewardTerms {
            attitude: std::array::from_fn(|k| self.attitude[k] + o.attitude[k]),
            self_collision: self.self_collision + o.self_collision,
            motor_reversal: self.motor_reversal + o.motor_reversal,
            progress: self.progress + o.progress,
            landing: self.landing + o.landing,
            total: self.total + o.total,
        }
    }

    /// Every term times `k`.
    pub fn scale(&self, k: f64) -> RewardTerms {
        RewardTerms {
            attitude: self.attitude.map(|x| x * k),
            self_collision: self.self_collision * k,
            motor_reversal: self.motor_reversal * k,
            progress: self.progress * k,
            landing: self.landing * k,
            total: self.total * k,
        }
    }

    /// The terms by name, as frames carry them.
    pub fn to_map(&self) -> BTreeMap<String, f64> {
        BTreeMap::from([
            ("r1_roll".to_string(), self.attitude[0]),
            ("r1_pitch".to_string(), self.attitude[1]),
            ("r1_yaw".to_string(), self.attitude[2]),
            ("r2_self_collision".to_string(), self.self_collision),
            ("r2_motor_reversal".to_string(), self.motor_reversal),
            ("shaping_progress".to_string(), self.progress),
            ("landing".to_string(), self.landing),
            ("total".to_string(), self.total),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use astrodog_sim::{attitude, Robot, SelfContact, Sim, SimConfig};

    fn frame_at(rpy_deg: [f64; 3]) -> Frame {
        let robot = Robot::a1();
        let init = astrodog_sim::InitialState::at_rest(
            rpy_deg.map(f64::to_radians),
            [0.0; 3],
            robot.nominal_pose(),
        );
        Sim::new(robot, SimConfig::default(), &init)
            .unwrap()
            .frame()
    }

    #[test]
    fn smaller_attitude_error_gives_larger_reward_on_every_axis() {
        for axis in 0..3 {
            let mut last = f64::NEG_INFINITY;
            for err in [120.0f64, 60.0, 30.0, 10.0, 1.0, 0.0] {
                let mut rpy = [0.0; 3];
                rpy[axis] = if axis == 0 { err.min(85.0) } else { err };
                let mut r =
                    RewardState::new(RewardConfig::default(), Goal::from_euler([0.0; 3], false));
                let terms = r.terms(&frame_at(rpy), 0, 0.0);
                let key = ["r1_roll", "r1_pitch", "r1_yaw"][axis];
                assert!(
                    terms[key] > last,
                    "axis {axis}: error {err} gives {} after {last}",
                    terms[key]
                );
                last = terms[key];
            }
            assert!(
                (last - 1.0).abs() < 1e-9,
                "zero error gives the full weight"
            );
        }
    }

    #[test]
    fn penalties_fire_exactly_when_they_should() {
        let mut f = frame_at([0.0; 3]);
        let mut r = RewardState::new(RewardConfig::default(), Goal::from_euler([0.0; 3], false));
        f.tau = [1.0; 12];
        let t = r.terms(&f, 0, 0.0);
        assert_eq!(t["r2_self_collision"], 0.0);
        assert_eq!(
            t["r2_motor_reversal"], 0.0,
            "first step: nothing to reverse from"
        );
        f.tau[3] = -1.0;
        f.tau[7] = -0.5;
        f.self_collisions = vec![SelfContact {
            links: [0, 5],
            depth_m: 0.001,
        }];
        let t = r.terms(&f, 0, 0.0);
        assert_eq!(t["r2_self_collision"], -0.03);
        assert!(
            (t["r2_motor_reversal"] + 0.002).abs() < 1e-12,
            "two joints reversed"
        );
        let t = r.terms(&f, 0, 0.0);
        assert_eq!(t["r2_motor_reversal"], 0.0, "same signs again: no reversal");
        let sum = t["r1_roll"]
            + t["r1_pitch"]
            + t["r1_yaw"]
            + t["r2_self_collision"]
            + t["r2_motor_reversal"];
        assert!((t["total"] - sum).abs() < 1e-12);
    }

    #[test]
    fn the_clearance_term_prices_an_approach_in_the_self_collision_term() {
        let cfg = RewardConfig {
            self_collision: -0.5,
            clearance: -0.2,
            ..RewardConfig::default()
        };
        let mut r = RewardState::new(cfg.clone(), Goal::from_euler([0.0; 3], false));
        let (q, tau) = (UnitQuaternion::identity(), [0.0; NUM_JOINTS]);
        let mut term = |any_contact: bool, approach: f64| {
            r.compute(&RewardInput {
                attitude: &q,
                time_left: 0.0,
                to_end_s: f64::INFINITY,
                any_contact,
                tau: &tau,
                qd: &tau,
                feet_under: 0,
                action_change: 0.0,
                approach,
            })
            .self_collision
        };
        assert_eq!(term(false, 0.0), 0.0, "nothing near: no price");
        assert!(
            (term(false, 1.5) + 0.3).abs() < 1e-12,
            "1.5 pairs' approach"
        );
        assert!(
            (term(true, 1.0) + 0.7).abs() < 1e-12,
            "a strike and its approach"
        );
        for bad in [0.0, -0.01, f64::NAN] {
            let cfg = RewardConfig {
                clearance_m: bad,
                ..cfg.clone()
            };
            assert!(cfg.validate().is_err(), "clearance_m {bad}");
            let cfg = RewardConfig {
                clearance_foot_m: Some(bad),
                ..cfg.clone()
            };
            assert!(cfg.validate().is_err(), "clearance_foot_m {bad}");
        }
        // the feet's margin holds for every pair with a foot, the other for the rest
        assert_eq!(cfg.clearance_margin_m(["trunk", "FL_foot"]), 0.02);
        let cfg = RewardConfig {
            clearance_foot_m: Some(0.05),
            ..cfg
        };
        assert!(cfg.validate().is_ok());
        for [a, b] in CLEARANCE_PAIRS {
            let foot = a.ends_with("_foot") || b.ends_with("_foot");
            let m = cfg.clearance_margin_m([a, b]);
            assert_eq!(m, if foot { 0.05 } else { 0.02 }, "{a}-{b}");
        }
    }

    #[test]
    fn the_rear_pairs_join_the_watched_pairs_only_when_asked_and_only_with_the_term_on() {
        let on = RewardConfig {
            clearance: -1.0,
            ..RewardConfig::default()
        };
        assert_eq!(on.clearance_pairs(), CLEARANCE_PAIRS.to_vec());
        let rear = RewardConfig {
            clearance_rear_pairs: true,
            ..on.clone()
        };
        let watched = rear.clearance_pairs();
        assert_eq!(
            watched.len(),
            CLEARANCE_PAIRS.len() + CLEARANCE_REAR_PAIRS.len()
        );
        for [a, b] in CLEARANCE_REAR_PAIRS {
            assert!(a.starts_with("RL_") && b.starts_with("RR_"), "{a}-{b}");
            assert!(watched.contains(&[a, b]), "{a}-{b}");
            assert!(!CLEARANCE_PAIRS.contains(&[a, b]) && !CLEARANCE_PAIRS.contains(&[b, a]));
        }
        // each of the rear left leg's three links against each of the rear right leg's
        for l in ["RL_thigh", "RL_calf", "RL_foot"] {
            for r in ["RR_thigh", "RR_calf", "RR_foot"] {
                assert!(CLEARANCE_REAR_PAIRS.contains(&[l, r]), "{l}-{r}");
            }
        }
        let off = RewardConfig {
            clearance: 0.0,
            ..rear
        };
        assert!(
            off.clearance_pairs().is_empty(),
            "the term off watches nothing"
        );
    }

    #[test]
    fn a_clearance_ramp_grows_the_price_over_training_and_is_spent_once_applied() {
        let cfg = RewardConfig {
            clearance: -1.0,
            clearance_ramp_steps: 1000,
            power: -0.0004,
            ..RewardConfig::default()
        };
        let at = |s| cfg.at_training_step(s);
        assert_eq!(at(0).clearance, 0.0);
        assert!((at(250).clearance + 0.25).abs() < 1e-12);
        assert_eq!(at(1000).clearance, -1.0);
        assert_eq!(at(5000).clearance, -1.0);
        // only the clearance weight moves
        assert_eq!(at(250).power, -0.0004);
        // applied twice, the ramp acts once
        assert_eq!(at(250).at_training_step(250), at(250));
        // without a ramp, the weights are as written at every step
        let flat = RewardConfig {
            clearance_ramp_steps: 0,
            ..cfg.clone()
        };
        assert_eq!(flat.at_training_step(0), flat);
    }

    #[test]
    fn the_progress_term_rewards_turning_toward_the_target_and_telescopes() {
        let cfg = RewardConfig {
            progress: 2.0,
            ..RewardConfig::default()
        };
        let mut off = RewardState::new(RewardConfig::default(), Goal::from_euler([0.0; 3], false));
        let mut r = RewardState::new(cfg, Goal::from_euler([0.0; 3], false));
        let start = attitude::from_euler([0.0, 100f64.to_radians(), 0.0]);
        r.start_from(&start);
        let tau = [0.0; NUM_JOINTS];
        fn input<'a>(q: &'a UnitQuaternion<f64>, tau: &'a [f64; NUM_JOINTS]) -> RewardInput<'a> {
            RewardInput {
                attitude: q,
                time_left: 0.0,
                to_end_s: f64::INFINITY,
                any_contact: false,
                tau,
                qd: tau,
                feet_under: 0,
                action_change: 0.0,
                approach: 0.0,
            }
        }
        let mut sum = 0.0;
        // toward the target, past a detour, and on to 10 deg
        for pitch in [90.0f64, 95.0, 60.0, 20.0, 10.0] {
            let q = attitude::from_euler([0.0, pitch.to_radians(), 0.0]);
            let t = r.compute(&input(&q, &tau));
            assert_eq!(
                off.compute(&input(&q, &tau)).progress,
                0.0,
                "off by default"
            );
            assert!((t.total - t.attitude.iter().sum::<f64>() - t.progress).abs() < 1e-12);
            sum += t.progress;
        }
        // the sum is the weight times the error removed, whatever the path
        assert!((sum - 2.0 * 90f64.to_radians()).abs() < 1e-9, "{sum}");
        let back = attitude::from_euler([0.0, 30f64.to_radians(), 0.0]);
        assert!(
            r.compute(&input(&back, &tau)).progress < 0.0,
            "turning away costs"
        );
    }

    #[test]
    fn landing_terms_are_off_by_default_and_push_the_way_their_weights_say() {
        let tau = [2.0; NUM_JOINTS];
        let qd = [3.0; NUM_JOINTS];
        let q = UnitQuaternion::identity();
        let input = RewardInput {
            attitude: &q,
            time_left: 0.0,
            to_end_s: f64::INFINITY,
            any_contact: false,
            tau: &tau,
            qd: &qd,
            feet_under: 3,
            action_change: 0.5,
            approach: 0.0,
        };
        let mut off = RewardState::new(RewardConfig::default(), Goal::from_euler([0.0; 3], false));
        assert_eq!(off.compute(&input).landing, 0.0);
        let cfg = RewardConfig {
            joint_speed: -0.01,
            action_rate: -0.1,
            power: -0.001,
            stance: 0.2,
            ..RewardConfig::default()
        };
        let mut on = RewardState::new(cfg, Goal::from_euler([0.0; 3], false));
        let t = on.compute(&input);
        let expected = -0.01 * 9.0 - 0.1 * 0.5 - 0.001 * 72.0 + 0.2 * 0.75;
        assert!((t.landing - expected).abs() < 1e-12, "{}", t.landing);
        assert!((t.total - t.attitude.iter().sum::<f64>() - t.landing).abs() < 1e-12);
        let still = RewardInput {
            qd: &[0.0; NUM_JOINTS],
            feet_under: 4,
            action_change: 0.0,
            approach: 0.0,
            ..input
        };
        assert!(
            on.compute(&still).landing > t.landing,
            "still legs under the body pay more"
        );
        // gated, the landing terms fade with the attitude error
        let gated = RewardConfig {
            joint_speed: -0.01,
            landing_gate_deg: 20.0,
            ..RewardConfig::default()
        };
        let mut g = RewardState::new(gated, Goal::from_euler([0.0; 3], false));
        let at_goal = g.compute(&input).landing;
        assert!(
            (at_goal + 0.09).abs() < 1e-12,
            "full strength at the goal: {at_goal}"
        );
        let tilted = attitude::from_euler([0.0, 20f64.to_radians(), 0.0]);
        let off = g
            .compute(&RewardInput {
                attitude: &tilted,
                ..input
            })
            .landing;
        assert!((off - at_goal * (-1.0f64).exp()).abs() < 1e-9, "{off}");
        // effort terms are never gated
        let effort = RewardConfig {
            power: -0.001,
            action_rate: -0.1,
            landing_gate_deg: 20.0,
            ..RewardConfig::default()
        };
        let mut e = RewardState::new(effort, Goal::from_euler([0.0; 3], false));
        let far = attitude::from_euler([0.0, 90f64.to_radians(), 0.0]);
        let t = e.compute(&RewardInput {
            attitude: &far,
            ..input
        });
        assert!((t.landing - (-0.001 * 72.0 - 0.1 * 0.5)).abs() < 1e-12);
        // with a landing window, the rest-state terms wait for the last stretch; the
        // effort terms price the whole episode
        let windowed = RewardConfig {
            stance: 0.2,
            power: -0.001,
            landing_window_s: 1.0,
            ..RewardConfig::default()
        };
        let mut w = RewardState::new(windowed, Goal::from_euler([0.0; 3], false));
        let early = w.compute(&RewardInput {
            time_left: 1.5,
            to_end_s: f64::INFINITY,
            ..input
        });
        assert!(
            (early.landing + 0.001 * 72.0).abs() < 1e-12,
            "{}",
            early.landing
        );
        let late = w.compute(&RewardInput {
            time_left: 1.0,
            to_end_s: f64::INFINITY,
            ..input
        });
        assert!(
            (late.landing - (0.2 * 0.75 - 0.001 * 72.0)).abs() < 1e-12,
            "{}",
            late.landing
        );
        // the window's joint speed penalty is not gated by the attitude
        let still_at_landing = RewardConfig {
            landing_joint_speed: -0.1,
            landing_gate_deg: 10.0,
            landing_window_s: 1.0,
            ..RewardConfig::default()
        };
        let mut j = RewardState::new(still_at_landing, Goal::from_euler([0.0; 3], false));
        for (a, left, want) in [(&q, 2.0, 0.0), (&q, 0.5, -0.9), (&far, 0.5, -0.9)] {
            let got = j
                .compute(&RewardInput {
                    attitude: a,
                    time_left: left,
                    to_end_s: f64::INFINITY,
                    ..input
                })
                .landing;
            // before the window nothing; in it, at the goal and far from it alike
            assert!((got - want).abs() < 1e-12, "{got} at {left} s left");
        }
        assert!(RewardConfig {
            landing_window_s: -1.0,
            ..RewardConfig::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn stillness_is_bounded_by_its_weight_and_falls_with_joint_speed() {
        let tau = [0.0; NUM_JOINTS];
        let q = UnitQuaternion::identity();
        let cfg = RewardConfig {
            stillness: 1.5,
            stillness_scale_radps: 2.0,
            ..RewardConfig::default()
        };
        let mut r = RewardState::new(cfg, Goal::from_euler([0.0; 3], false));
        let mut at = |v: f64| {
            r.compute(&RewardInput {
                attitude: &q,
                time_left: 0.0,
                to_end_s: f64::INFINITY,
                any_contact: false,
                tau: &tau,
                qd: &[v; NUM_JOINTS],
                feet_under: 0,
                action_change: 0.0,
                approach: 0.0,
            })
            .landing
        };
        assert!((at(0.0) - 1.5).abs() < 1e-12, "the weight at rest");
        assert!(
            (at(2.0) - 1.5 * (-1.0f64).exp()).abs() < 1e-12,
            "1/e at the scale"
        );
        assert!(at(20.0) >= 0.0 && at(20.0) < 1e-12, "never below 0");
        let bad = RewardConfig {
            stillness_scale_radps: 0.0,
            ..RewardConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn the_landing_bonus_is_paid_once_at_the_end_for_the_landing_verdict_alone() {
        let tau = [0.0; NUM_JOINTS];
        let level = UnitQuaternion::identity();
        let off = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 15f64.to_radians());
        let cfg = RewardConfig {
            landing_bonus: 50.0,
            ..RewardConfig::default()
        };
        let goal = Goal::from_euler([0.0; 3], false);
        // a step `left` s before the end: (off the goal, in contact, joint speed, feet under)
        type Step = fn(f64) -> (bool, bool, f64, usize);
        let nominal: Step = |_| (false, false, 0.0, 4);
        // an episode's last 1.5 s in quarter seconds and one step after: the bonus (in
        // the landing term) of each step
        let episode = |tol: Option<f64>, step: Step| {
            let mut r = RewardState::new(cfg.clone(), goal).judging_within(tol);
            (0..=7)
                .map(|k| {
                    let left = (1.5 - 0.25 * k as f64).max(0.0);
                    let (away, any_contact, speed, feet_under) = step(left);
                    r.compute(&RewardInput {
                        attitude: if away { &off } else { &level },
                        time_left: left,
                        to_end_s: left,
                        any_contact,
                        tau: &tau,
                        qd: &[speed; NUM_JOINTS],
                        feet_under,
                        action_change: 0.0,
                        approach: 0.0,
                    })
                    .landing
                })
                .collect::<Vec<_>>()
        };
        // paid at the last step, once
        let ready = episode(Some(10.0), nominal);
        assert_eq!(ready, vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 50.0, 0.0]);
        // a contact before the window does not spoil the verdict
        let early_contact = episode(Some(10.0), |left| (false, left > 1.2, 0.0, 4));
        assert_eq!(early_contact[6], 50.0);
        // each part of the verdict missed: no bonus
        let misses: [(&str, Step); 4] = [
            ("off the goal at the end", |left| {
                (left == 0.0, false, 0.0, 4)
            }),
            ("a contact in the window", |left| {
                (false, left == 0.5, 0.0, 4)
            }),
            ("legs moving in the window", |left| {
                (false, false, if left <= 1.0 { 0.6 } else { 0.0 }, 4)
            }),
            ("a foot above the trunk", |left| {
                (false, false, 0.0, if left == 0.0 { 3 } else { 4 })
            }),
        ];
        for (what, step) in misses {
            let got = episode(Some(10.0), step);
            assert!(got.iter().all(|&b| b == 0.0), "{what}: {got:?}");
        }
        // no success tolerance: no bonus
        assert!(episode(None, nominal).iter().all(|&b| b == 0.0));
        assert!(RewardConfig {
            landing_bonus: f64::NAN,
            ..RewardConfig::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn the_strikes_on_the_way_scale_the_landing_bonus_down_and_never_below_zero() {
        let tau = [0.0; NUM_JOINTS];
        let level = UnitQuaternion::identity();
        let goal = Goal::from_euler([0.0; 3], false);
        // a landing-ready episode of 2 s in tenths, in contact for its first `struck`
        // steps (all before the last second): the bonus paid at its end
        let paid = |contact_steps: f64, struck: usize| {
            let cfg = RewardConfig {
                landing_bonus: 50.0,
                landing_bonus_contact_steps: contact_steps,
                ..RewardConfig::default()
            };
            let mut r = RewardState::new(cfg, goal).judging_within(Some(10.0));
            (0..=20)
                .map(|k| {
                    let left = 2.0 - 0.1 * k as f64;
                    r.compute(&RewardInput {
                        attitude: &level,
                        time_left: left.max(0.0),
                        to_end_s: if k == 20 { 0.0 } else { left },
                        any_contact: k < struck,
                        tau: &tau,
                        qd: &[0.0; NUM_JOINTS],
                        feet_under: 4,
                        action_change: 0.0,
                        approach: 0.0,
                    })
                    .landing
                })
                .sum::<f64>()
        };
        // off: the strikes before the window cost nothing
        assert_eq!(paid(0.0, 5), 50.0);
        // on: no strike, the whole bonus; n strikes, exp(-n / k) of it
        assert_eq!(paid(4.0, 0), 50.0);
        for n in [1, 4, 8] {
            let want = 50.0 * (-(n as f64) / 4.0).exp();
            assert!((paid(4.0, n) - want).abs() < 1e-9, "{n} strikes");
        }
        assert!(paid(4.0, 8) > 0.0);
        assert!(RewardConfig {
            landing_bonus_contact_steps: -1.0,
            ..RewardConfig::default()
        }
        .validate()
        .is_err());
    }
}
