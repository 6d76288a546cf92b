//! The seed's reward R = R1 + R2, with its sign as intended: R1 grows as the attitude
//! error shrinks.

use std::collections::BTreeMap;

use astrodog_sim::{attitude, Frame, NUM_JOINTS};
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
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            attitude_weights: [1.0, 1.0, 1.0],
            self_collision: -0.03,
            motor_reversal: -0.001,
            progress: 0.0,
        }
    }
}

/// Per-axis attitude error (rad) of a frame against a target.
pub fn attitude_error(frame: &Frame, target: &UnitQuaternion<f64>) -> Vector3<f64> {
    let [w, x, y, z] = frame.quat_wxyz;
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    attitude::error(&q, target)
}

/// The reward's memory between steps (the previous torque signs).
pub struct RewardState {
    cfg: RewardConfig,
    target: UnitQuaternion<f64>,
    last_sign: [f64; NUM_JOINTS],
    last_error: Option<f64>,
}

impl RewardState {
    /// Starts an episode's reward toward a target attitude.
    pub fn new(cfg: RewardConfig, target: UnitQuaternion<f64>) -> Self {
        Self {
            cfg,
            target,
            last_sign: [0.0; NUM_JOINTS],
            last_error: None,
        }
    }

    /// Notes the episode's first attitude, from which the first step's progress counts
    /// (without it the first step's progress term is 0).
    pub fn start_from(&mut self, attitude: &UnitQuaternion<f64>) {
        self.last_error = Some(attitude::error(attitude, &self.target).norm());
    }

    /// The target attitude.
    pub fn target(&self) -> &UnitQuaternion<f64> {
        &self.target
    }

    /// The reward of one step from the trunk attitude, whether any link pair is in
    /// contact, and the drive torques.
    pub fn compute(
        &mut self,
        attitude: &UnitQuaternion<f64>,
        any_contact: bool,
        tau: &[f64; NUM_JOINTS],
    ) -> RewardTerms {
        let e = attitude::error(attitude, &self.target);
        let w = self.cfg.attitude_weights;
        let attitude_terms = [
            w[0] * (-e.x * e.x).exp(),
            w[1] * (-e.y * e.y).exp(),
            w[2] * (-e.z * e.z).exp(),
        ];
        let self_collision = if any_contact {
            self.cfg.self_collision
        } else {
            0.0
        };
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
        RewardTerms {
            attitude: attitude_terms,
            self_collision,
            motor_reversal,
            progress,
            total: attitude_terms.iter().sum::<f64>() + self_collision + motor_reversal + progress,
        }
    }

    /// The terms for a frame, by name, with their sum under `total`.
    pub fn terms(&mut self, frame: &Frame) -> BTreeMap<String, f64> {
        let [w, x, y, z] = frame.quat_wxyz;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        self.compute(&q, !frame.self_collisions.is_empty(), &frame.tau)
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
            ("total".to_string(), self.total),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use astrodog_sim::{Robot, SelfContact, Sim, SimConfig};

    fn frame_at(rpy_deg: [f64; 3]) -> Frame {
        let robot = Robot::a1();
        let init = astrodog_sim::InitialState {
            attitude_rpy: rpy_deg.map(f64::to_radians),
            body_rate: [0.0; 3],
            joints: robot.nominal_pose(),
        };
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
                let mut r = RewardState::new(RewardConfig::default(), UnitQuaternion::identity());
                let terms = r.terms(&frame_at(rpy));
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
        let mut r = RewardState::new(RewardConfig::default(), UnitQuaternion::identity());
        f.tau = [1.0; 12];
        let t = r.terms(&f);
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
        let t = r.terms(&f);
        assert_eq!(t["r2_self_collision"], -0.03);
        assert!(
            (t["r2_motor_reversal"] + 0.002).abs() < 1e-12,
            "two joints reversed"
        );
        let t = r.terms(&f);
        assert_eq!(t["r2_motor_reversal"], 0.0, "same signs again: no reversal");
        let sum = t["r1_roll"]
            + t["r1_pitch"]
            + t["r1_yaw"]
            + t["r2_self_collision"]
            + t["r2_motor_reversal"];
        assert!((t["total"] - sum).abs() < 1e-12);
    }

    #[test]
    fn the_progress_term_rewards_turning_toward_the_target_and_telescopes() {
        let cfg = RewardConfig {
            progress: 2.0,
            ..RewardConfig::default()
        };
        let mut off = RewardState::new(RewardConfig::default(), UnitQuaternion::identity());
        let mut r = RewardState::new(cfg, UnitQuaternion::identity());
        let start = attitude::from_euler([0.0, 100f64.to_radians(), 0.0]);
        r.start_from(&start);
        let tau = [0.0; NUM_JOINTS];
        let mut sum = 0.0;
        // toward the target, past a detour, and on to 10 deg
        for pitch in [90.0f64, 95.0, 60.0, 20.0, 10.0] {
            let q = attitude::from_euler([0.0, pitch.to_radians(), 0.0]);
            let t = r.compute(&q, false, &tau);
            assert_eq!(off.compute(&q, false, &tau).progress, 0.0, "off by default");
            assert!((t.total - t.attitude.iter().sum::<f64>() - t.progress).abs() < 1e-12);
            sum += t.progress;
        }
        // the sum is the weight times the error removed, whatever the path
        assert!((sum - 2.0 * 90f64.to_radians()).abs() < 1e-9, "{sum}");
        let back = attitude::from_euler([0.0, 30f64.to_radians(), 0.0]);
        assert!(
            r.compute(&back, false, &tau).progress < 0.0,
            "turning away costs"
        );
    }
}
