//! The steered landing: in a flight's last seconds, the joints move the legs into the
//! landing pose while they turn the trunk onto the attitude from which, legs still, the
//! tumble carries it to the goal at the landing; in the last second they are still. The
//! landing pose is the splayed stance ([`landing_pose`]: each foot under its hip and 6
//! cm out to the side) when the scenario has a ground to land on, else the nominal
//! pose (legs clear of each other), as the flight policies were trained.
//!
//! Free flight conserves the angular momentum `L` (world frame). With the trunk's body
//! rate `w`, joint angles `q` and speeds `qd`, `L = R (I_c(q) w + H(q) qd)`
//! ([`centroidal_map`]), so joint motion changes the body rate by `A qd` with
//! `A = -I_c^-1 H`, a 3x12 map: any small correction of the trunk's turn is a joint
//! motion `A^+ w_c` (its least-squares inverse), and a motion in the null space of `A`
//! changes the legs' pose without turning the trunk. Before an aimed hold
//! ([`Steering::aim`]) the flight is shown the attitude from which the hold's drift lands
//! on the goal, the prediction run backwards. The controller's model is the
//! nominal robot; it is told nothing of a scenario's perturbation, and senses what the
//! stepper's sensors report.

use astrodog_sim::{attitude::Goal, reference::centroidal_map, Robot, Scenario, NUM_JOINTS};
use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

use crate::stepper::{Aim, Sensed};
use crate::touchdown::landing_pose;

/// Seconds at the end of a steered landing in which the targets hold still (the
/// landing-ready window).
pub const STILL_S: f64 = 1.0;

/// Time constant (s) of the momentum estimate's low-pass filter.
const MOMENTUM_TAU_S: f64 = 0.25;
/// Time constant (s) in which the predicted landing error is corrected.
const CORRECT_TAU_S: f64 = 0.4;
/// The largest trunk rate (rad/s) a correction asks of the legs.
const MAX_CORRECTION_RADPS: f64 = 0.35;
/// Rate (1/s) at which the null-space motion pulls the legs to the landing pose.
const POSE_GAIN: f64 = 2.0;
/// The fastest joint speed (rad/s) the steering commands.
const MAX_JOINT_SPEED: f64 = 4.0;
/// How far (rad) a correction takes a joint from the landing pose.
const EXCURSION_RAD: f64 = 0.4;
/// Runge-Kutta steps of the landing prediction.
const PREDICT_STEPS: usize = 8;

/// Steps of the landing error's integration over the move into the landing pose.
const MOVE_STEPS: usize = 8;

/// The steering law's state over one episode.
#[derive(Clone, Debug)]
pub struct Steering {
    robot: Robot,
    goal: Goal,
    /// The pose the legs settle into.
    pose: [f64; NUM_JOINTS],
    inertia_pose_inv: Matrix3<f64>,
    /// The drive's `kd / kp` (s): how far a PD target leads a joint moving at speed.
    lead_s: f64,
    /// The momentum estimate (world frame), once a reading exists.
    momentum: Option<Vector3<f64>>,
    /// The joint reference the targets follow, from the first call's joint angles.
    reference: Option<[f64; NUM_JOINTS]>,
    last: [f64; NUM_JOINTS],
    /// Whether the legs have reached the landing pose.
    settled: bool,
    /// The sum of the momentum estimates (world frame) at the flight's decisions before
    /// the hold, and their number ([`Steering::hands_over`]).
    flight_momentum: (Vector3<f64>, usize),
}

impl Steering {
    /// A steering law for a robot, a goal, a drive of gains `kp`, `kd` and the pose
    /// the legs settle into.
    pub fn new(robot: &Robot, goal: Goal, kp: f64, kd: f64, pose: [f64; NUM_JOINTS]) -> Self {
        let (ic, _) = centroidal_map(robot, &pose);
        Self {
            inertia_pose_inv: ic.try_inverse().unwrap_or_else(Matrix3::identity),
            lead_s: if kp > 0.0 { kd / kp } else { 0.0 },
            robot: robot.clone(),
            goal,
            pose,
            momentum: None,
            reference: None,
            last: pose,
            settled: false,
            flight_momentum: (Vector3::zeros(), 0),
        }
    }

    /// The steering of a scenario's episode: its goal, the nominal drive (the
    /// controller's model is not told of a `[perturb]` drive error), and the stance on
    /// a ground, else the nominal pose.
    pub fn for_scenario(robot: &Robot, scenario: &Scenario) -> Self {
        let (cfg, p) = (scenario.sim_config(None), &scenario.perturb);
        let pose = if scenario.ground.is_some() {
            landing_pose()
        } else {
            robot.nominal_pose()
        };
        Self::new(
            robot,
            scenario.goal(),
            cfg.kp / p.kp_scale,
            cfg.kd / p.kd_scale,
            pose,
        )
    }

    /// The attitude the trunk reaches at the landing, `t` seconds on, if the legs hold
    /// the landing pose from now: the torque-free motion of a rigid body of the nominal
    /// robot's inertia in that pose with momentum `l` (world frame), integrated with
    /// classical Runge-Kutta (backwards in time for a negative `t`).
    pub fn predict(&self, q: UnitQuaternion<f64>, l: &Vector3<f64>, t: f64) -> UnitQuaternion<f64> {
        let deriv = |x: &nalgebra::Quaternion<f64>| {
            let r = UnitQuaternion::from_quaternion(*x);
            let w = self.inertia_pose_inv * (r.inverse() * l);
            x * nalgebra::Quaternion::from_parts(0.0, w * 0.5)
        };
        let h = t / PREDICT_STEPS as f64;
        let mut x = *q.quaternion();
        for _ in 0..PREDICT_STEPS {
            let k1 = deriv(&x);
            let k2 = deriv(&(x + k1 * (h / 2.0)));
            let k3 = deriv(&(x + k2 * (h / 2.0)));
            let k4 = deriv(&(x + k3 * h));
            x = (x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)).normalize();
        }
        UnitQuaternion::from_quaternion(x)
    }

    /// The angular momentum (world frame) of a sensed state, `R (I_c w + H qd)` through
    /// the nominal robot's centroidal map, with the map's `I_c` and `H` at its joints.
    fn sensed_momentum(
        &self,
        s: &Sensed,
    ) -> (Vector3<f64>, Matrix3<f64>, SMatrix<f64, 3, NUM_JOINTS>) {
        let (ic, hm) = centroidal_map(&self.robot, &s.q);
        let qd = SVector::<f64, NUM_JOINTS>::from_column_slice(&s.qd);
        (s.attitude * (ic * s.body_rate + hm * qd), ic, hm)
    }

    /// The attitude the flight should reach before a hold of `lead_s` seconds (the
    /// aimed hold, [`crate::HoldPose::Aim`]): the one from which the tumble, the legs
    /// holding the landing pose, carries the trunk onto the goal in `lead_s` (the
    /// prediction of [`Steering::predict`] run backwards from the goal, at the heading
    /// the drift from the present attitude ends in when the goal's heading is free).
    /// The momentum is the sensed state's, through the nominal robot's centroidal map.
    pub fn aim(&self, s: &Sensed, lead_s: f64) -> Goal {
        let (l, _, _) = self.sensed_momentum(s);
        // the goal at the heading the drift brings
        let landing = self.goal.nearest(&self.predict(s.attitude, &l, lead_s));
        Goal {
            target: self.predict(landing, &l, -lead_s),
            free_yaw: self.goal.free_yaw,
        }
    }

    /// The aim of a drifting aimed hold ([`crate::HoldPose::Drift`]): the attitude on the
    /// torque-free drift (legs in the landing pose) that ends on the goal at the
    /// landing, `s.time_left` on ([`Steering::aim`] with the whole time left as its
    /// lead), and the rate at which the trunk turns now with its legs still,
    /// `I_c(q)^-1 R^T L` of the sensed momentum `L` through the nominal robot's map.
    pub fn drift_aim(&self, s: &Sensed) -> Aim {
        let (l, ic, _) = self.sensed_momentum(s);
        let rate = ic.try_inverse().unwrap_or_else(Matrix3::identity) * (s.attitude.inverse() * l);
        Aim {
            goal: self.drift_goal(s),
            rate,
        }
    }

    /// The attitude of [`Steering::drift_aim`]: [`Steering::aim`] over the time left,
    /// its heading fixed (the one the drift from the present attitude lands nearest): a
    /// turn about the aim's up axis is not free, since it changes where the drift lands.
    pub fn drift_goal(&self, s: &Sensed) -> Goal {
        Goal {
            free_yaw: false,
            ..self.aim(s, s.time_left)
        }
    }

    /// Whether an early handover ([`crate::Hold::handover_deg`]) takes the flight now,
    /// asked at each of the flight's decisions before the hold: whether the trunk would
    /// land within `within_deg` of the goal were the legs to move into the landing pose
    /// now ([`Steering::landing_error`]). The momentum it predicts with is the mean of
    /// the estimates at every decision so far, since each is off by the model's error
    /// times the legs' own momentum, which the mean over their cycles cancels.
    pub fn hands_over(&mut self, s: &Sensed, within_deg: f64) -> bool {
        let l = self.sensed_momentum(s).0;
        let (sum, n) = &mut self.flight_momentum;
        *sum += l;
        *n += 1;
        let mean = *sum / *n as f64;
        self.landing_error(s, &mean).to_degrees() <= within_deg
    }

    /// How far (rad) from the goal the trunk lands if the legs move into the landing
    /// pose now, as the hold moves them (a straight line in joint space at
    /// [`MAX_JOINT_SPEED`]), and stay there: the trunk turned by the move (the centroidal
    /// map along the path, `MOVE_STEPS` steps) and drifting with the momentum `l` (world
    /// frame) for the rest of the time left ([`Steering::predict`]).
    pub fn landing_error(&self, s: &Sensed, l: &Vector3<f64>) -> f64 {
        self.goal.error(&self.landing_after_move(s, l)).norm()
    }

    /// The angular momentum (world frame) of a sensed state, through the nominal
    /// robot's centroidal map.
    pub fn momentum(&self, s: &Sensed) -> Vector3<f64> {
        self.sensed_momentum(s).0
    }

    /// The landing attitude of [`Steering::landing_error`].
    pub fn landing_after_move(&self, s: &Sensed, l: &Vector3<f64>) -> UnitQuaternion<f64> {
        let l = *l;
        let dq = SVector::<f64, NUM_JOINTS>::from_fn(|k, _| self.pose[k] - s.q[k]);
        let move_s = (dq.amax() / MAX_JOINT_SPEED).min(s.time_left);
        let mut r = s.attitude;
        if move_s > 0.0 {
            let h = move_s / MOVE_STEPS as f64;
            let qd = dq / move_s;
            for i in 0..MOVE_STEPS {
                let q: [f64; NUM_JOINTS] =
                    std::array::from_fn(|k| s.q[k] + dq[k] * (i as f64 + 0.5) / MOVE_STEPS as f64);
                let (ic, hm) = centroidal_map(&self.robot, &q);
                let inv = ic.try_inverse().unwrap_or_else(Matrix3::identity);
                let w = inv * (r.inverse() * l - hm * qd);
                r *= UnitQuaternion::from_scaled_axis(w * h);
            }
        }
        self.predict(r, &l, s.time_left - move_s)
    }

    /// The targets for a sensed state, the decision lasting `dt` seconds. In the last
    /// [`STILL_S`] the previous targets hold.
    pub fn targets(&mut self, s: &Sensed, dt: f64) -> [f64; NUM_JOINTS] {
        if s.time_left <= STILL_S + 1e-9 && self.reference.is_some() {
            return self.last;
        }
        let (l_meas, ic, hm) = self.sensed_momentum(s);
        let a = dt / (MOMENTUM_TAU_S + dt);
        let l = match self.momentum {
            Some(l) => l + (l_meas - l) * a,
            None => l_meas,
        };
        self.momentum = Some(l);
        let mut reference = self.reference.unwrap_or(s.q);

        let landing = self.predict(s.attitude, &l, s.time_left);
        let err = self.goal.error(&landing);
        // a turn of the trunk now by d (body axes) turns the landing by D^-1 d
        let d = s.attitude.inverse() * landing;
        let available = (s.time_left - STILL_S).max(dt);
        let mut wc = -(d * err) / CORRECT_TAU_S.max(0.5 * available).min(available);
        if wc.norm() > MAX_CORRECTION_RADPS {
            wc *= MAX_CORRECTION_RADPS / wc.norm();
        }
        let inv_ic = ic.try_inverse().unwrap_or_else(Matrix3::identity);
        let mut am: SMatrix<f64, 3, NUM_JOINTS> = -(inv_ic * hm);
        if self.goal.free_yaw {
            // a turn about the goal's up axis (in body axes now) is no error: neither
            // ask for it nor spend joint motion on it (the legs turn the trunk least
            // about its own up axis)
            let up = (s.attitude.inverse() * (self.goal.target * Vector3::z())).normalize();
            let keep = Matrix3::identity() - up * up.transpose();
            am = keep * am;
            wc = keep * wc;
        }
        let aat = am * am.transpose();
        let damped = aat + Matrix3::identity() * (1e-4 * aat.trace() / 3.0).max(1e-12);
        let pinv: SMatrix<f64, NUM_JOINTS, 3> =
            am.transpose() * damped.try_inverse().unwrap_or_else(Matrix3::zeros);
        let pose = SVector::<f64, NUM_JOINTS>::from_fn(|k, _| self.pose[k] - reference[k]);
        let null = SMatrix::<f64, NUM_JOINTS, NUM_JOINTS>::identity() - pinv * am;
        let mut cmd = if self.settled {
            pinv * wc + null * pose * POSE_GAIN
        } else {
            // first into the landing pose, in a straight line at a bounded speed
            self.settled = pose.amax() <= MAX_JOINT_SPEED * dt;
            pose / dt
        };
        let fastest = cmd.amax();
        if fastest > MAX_JOINT_SPEED {
            cmd *= MAX_JOINT_SPEED / fastest;
        }
        let mut out = [0.0; NUM_JOINTS];
        for k in 0..NUM_JOINTS {
            let lim = self.robot.limits[k];
            let (lo, hi) = (
                lim.lower.max(self.pose[k] - EXCURSION_RAD),
                lim.upper.min(self.pose[k] + EXCURSION_RAD),
            );
            reference[k] = (reference[k] + cmd[k] * dt).clamp(lim.lower, lim.upper);
            if self.settled {
                reference[k] = reference[k].clamp(lo, hi);
            }
            out[k] = (reference[k] + self.lead_s * cmd[k]).clamp(lim.lower, lim.upper);
            if self.settled && k % 3 == 0 {
                // a hip's target, its lead included, turns it inwards (a left leg's,
                // FL or RL, to -y, a right one's to +y) no further than the reference
                // goes: a lead past that bound rests a pair of feet on each other under
                // the trunk (the A1's rear feet, 0.45 rad inwards of the nominal pose)
                out[k] = if (k / 3) % 2 == 0 {
                    out[k].max(lo)
                } else {
                    out[k].min(hi)
                };
            }
        }
        self.reference = Some(reference);
        self.last = out;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward::RewardConfig;
    use crate::stepper::{Hold, Stepper};
    use astrodog_sim::{InitialState, Scenario, Sim};

    fn scenario(extra: &str) -> Scenario {
        Scenario::from_toml(
            &format!(
                "name = \"s\"\nduration_s = 5.0\ncontrol_hz = 240.0\n\
                 gravity_mps2 = [0.0, 0.0, -0.05]\n{extra}"
            ),
            "test",
        )
        .unwrap()
    }

    #[test]
    fn the_centroidal_map_gives_the_trunk_rate_the_simulator_shows() {
        // from rest (zero momentum), joint motion alone turns the trunk: by
        // -I_c^-1 H qd if the map is right
        let robot = Robot::a1();
        let sc = scenario("[initial]\nattitude_deg = [10.0, -20.0, 30.0]\n");
        let mut sim = sc.build_sim(&robot, None).unwrap();
        let mut targets = robot.nominal_pose();
        for (k, t) in targets.iter_mut().enumerate() {
            *t += if k % 2 == 0 { 0.3 } else { -0.2 };
        }
        let mut worst: f64 = 0.0;
        for _ in 0..60 {
            sim.step(&targets).unwrap();
            let (ic, hm) = centroidal_map(&robot, &sim.joint_positions());
            let qd = SVector::<f64, NUM_JOINTS>::from_column_slice(&sim.joint_velocities());
            let want = -(ic.try_inverse().unwrap() * hm * qd);
            let got = sim.body_rate();
            assert!(got.norm() > 1e-3, "the legs' motion turns the trunk");
            worst = worst.max((got - want).norm() / got.norm());
        }
        assert!(
            worst < 0.02,
            "trunk rate off the map's by {worst:.4} of itself"
        );
    }

    #[test]
    fn the_landing_prediction_follows_a_tumble_with_the_legs_still() {
        let robot = Robot::a1();
        let sc = scenario(
            "[initial]\nattitude_deg = [40.0, 20.0, -10.0]\nbody_rate_dps = [6.0, -6.0, 4.0]\n",
        );
        let goal = sc.goal();
        let st = Steering::new(&robot, goal, 1.0, 0.1, crate::touchdown::stance_pose());
        // the legs still in the stance the prediction assumes
        let still = crate::touchdown::stance_pose();
        let mut sim = Sim::new(
            robot.clone(),
            sc.sim_config(None),
            &InitialState {
                joints: still,
                ..sc.initial_state(&robot).unwrap()
            },
        )
        .unwrap();
        let (ic, _) = centroidal_map(&robot, &still);
        let l = sim.attitude() * (ic * sim.body_rate());
        let start = sim.attitude();
        let predicted = st.predict(start, &l, 4.0);
        for _ in 0..(4.0 * 240.0) as usize {
            sim.step(&still).unwrap();
        }
        let off = (predicted.inverse() * sim.attitude()).angle().to_degrees();
        let turned = (start.inverse() * sim.attitude()).angle().to_degrees();
        assert!(
            turned > 20.0,
            "the tumble turns the trunk ({turned:.1} deg)"
        );
        assert!(
            off < 0.5,
            "prediction {off:.3} deg off the simulated landing"
        );
    }

    /// A tumbling flight of the A1, its legs to be held still in the nominal pose (the
    /// free flight's landing pose).
    fn still_tumble() -> (Robot, Sim, [f64; NUM_JOINTS]) {
        let robot = Robot::a1();
        let sc = scenario(
            "[initial]\nattitude_deg = [30.0, -20.0, 10.0]\nbody_rate_dps = [8.0, 5.0, -6.0]\n",
        );
        let sim = sc.build_sim(&robot, None).unwrap();
        let still = robot.nominal_pose();
        (robot, sim, still)
    }

    /// What exact sensors report of a simulator, `time_left` before the landing.
    fn sensed_exactly(sim: &Sim, time_left: f64) -> Sensed {
        Sensed {
            t: sim.time(),
            time_left,
            q: sim.joint_positions(),
            qd: sim.joint_velocities(),
            attitude: sim.attitude(),
            body_rate: sim.body_rate(),
            touching_ground: false,
            com_velocity: None,
            aim: None,
        }
    }

    #[test]
    fn the_landing_error_predicts_the_turn_of_the_move_into_the_landing_pose() {
        // legs held still away from the landing pose, no tumble: only the move turns
        // the trunk, which the prediction integrates along the path
        let robot = Robot::a1();
        let sc = scenario("[initial]\nattitude_deg = [10.0, -20.0, 30.0]\n");
        let mut sim = sc.build_sim(&robot, None).unwrap();
        let mut away = robot.nominal_pose();
        for (k, t) in away.iter_mut().enumerate() {
            *t += if k % 2 == 0 { 0.5 } else { -0.4 };
        }
        for _ in 0..240 {
            sim.step(&away).unwrap();
        }
        let start = sensed_exactly(&sim, 3.0);
        let goal = Goal {
            target: start.attitude,
            free_yaw: false,
        };
        let mut st = Steering::new(&robot, goal, 10.0, 1.0, robot.nominal_pose());
        let l = st.momentum(&start);
        let predicted = st.landing_after_move(&start, &l);
        let mut k = 0;
        while !st.settled {
            let s = sensed_exactly(&sim, 3.0 - k as f64 / 240.0);
            let t = st.targets(&s, 8.0 / 240.0);
            for _ in 0..8 {
                sim.step(&t).unwrap();
                k += 1;
            }
        }
        // the joints come to rest in the pose
        for _ in 0..120 {
            sim.step(&robot.nominal_pose()).unwrap();
        }
        let turned = (start.attitude.inverse() * sim.attitude())
            .angle()
            .to_degrees();
        let off = (predicted.inverse() * sim.attitude()).angle().to_degrees();
        assert!(turned > 3.0, "the move turns the trunk ({turned:.2} deg)");
        assert!(
            off < 0.1 * turned,
            "prediction {off:.2} deg off a turn of {turned:.2} deg"
        );
        assert!((st.landing_error(&start, &l) - goal.error(&predicted).norm()).abs() < 1e-12);
    }

    #[test]
    fn a_hips_target_turns_it_no_further_inwards_than_the_excursion() {
        // a large landing error drives the correction to its bounds: the hips' targets,
        // the lead towards the PD's motion included, stay on the outer side of
        // pose -/+ EXCURSION_RAD (left legs inwards to -y, right ones to +y)
        let robot = Robot::a1();
        let sc = scenario("[initial]\nattitude_deg = [25.0, -20.0, 0.0]\n");
        let mut sim = sc.build_sim(&robot, None).unwrap();
        let goal = Goal {
            target: UnitQuaternion::identity(),
            free_yaw: true,
        };
        let pose = robot.nominal_pose();
        let mut st = Steering::new(&robot, goal, 20.0, 2.0, pose);
        let (decide, n) = (8, 3 * 240);
        let (mut reached, mut k) = (0, 0);
        let mut t = pose;
        while k < n {
            if k % decide == 0 {
                t = st.targets(
                    &sensed_exactly(&sim, (n - k) as f64 / 240.0),
                    decide as f64 / 240.0,
                );
                if st.settled {
                    for leg in 0..4 {
                        let j = 3 * leg;
                        let inward = if leg % 2 == 0 {
                            pose[j] - t[j]
                        } else {
                            t[j] - pose[j]
                        };
                        assert!(
                            inward <= EXCURSION_RAD + 1e-12,
                            "hip {j} {inward:.3} rad inwards"
                        );
                        reached += usize::from(inward > EXCURSION_RAD - 1e-9);
                    }
                }
            }
            sim.step(&t).unwrap();
            k += 1;
        }
        assert!(
            reached > 0,
            "no hip at its inward bound: the test does not reach it"
        );
    }

    #[test]
    fn the_aim_of_a_still_tumble_is_where_it_started() {
        // legs still, a tumble carries the trunk from `start` to `end` in 3 s: aimed at
        // `end` 3 s ahead, the flight must be at `start` now
        let (robot, mut sim, still) = still_tumble();
        let sensed = sensed_exactly(&sim, 3.0);
        let start = sim.attitude();
        for _ in 0..(3.0 * 240.0) as usize {
            sim.step(&still).unwrap();
        }
        let end = sim.attitude();
        for free_yaw in [false, true] {
            let goal = Goal {
                target: end,
                free_yaw,
            };
            let st = Steering::new(&robot, goal, 1.0, 0.1, still);
            let aim = st.aim(&sensed, 3.0);
            let off = aim.error(&start).norm().to_degrees();
            assert!(
                (start.inverse() * end).angle().to_degrees() > 20.0,
                "the tumble turns the trunk"
            );
            assert!(
                off < 0.5,
                "aim {off:.3} deg off the start (free yaw {free_yaw})"
            );
        }
    }

    #[test]
    fn the_drifting_aim_of_a_free_heading_fixes_its_own_heading() {
        // a turn about the aim's own up axis changes where the drift lands, so it counts
        let (robot, sim, still) = still_tumble();
        let goal = Goal {
            target: UnitQuaternion::identity(),
            free_yaw: true,
        };
        let st = Steering::new(&robot, goal, 1.0, 0.1, still);
        let aim = st.drift_aim(&sensed_exactly(&sim, 3.0)).goal;
        assert!(!aim.free_yaw);
        let turned = aim.target * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        assert!((aim.error(&turned).norm() - 0.3).abs() < 1e-9);
    }

    #[test]
    fn a_still_tumble_rides_its_drifting_aim_and_sees_no_rate() {
        // legs still, the tumble carries the trunk onto `end` at the landing, 3 s on:
        // aimed along the drift at `end`, the trunk is on its aim all the way, and its
        // rate is the aim's own
        let (robot, mut sim, still) = still_tumble();
        let steps = (3.0 * 240.0) as usize;
        let mut path = Vec::with_capacity(steps);
        for k in 0..steps {
            path.push(sensed_exactly(&sim, 3.0 - k as f64 / 240.0));
            sim.step(&still).unwrap();
        }
        let end = sim.attitude();
        assert!((path[0].attitude.inverse() * end).angle().to_degrees() > 20.0);
        let goal = Goal {
            target: end,
            free_yaw: false,
        };
        let st = Steering::new(&robot, goal, 1.0, 0.1, still);
        for s in path.iter().step_by(60) {
            let aim = st.drift_aim(s);
            let off = aim.goal.error(&s.attitude).norm().to_degrees();
            assert!(
                off < 0.5,
                "at {:.2} s the aim is {off:.3} deg off the trunk",
                s.t
            );
            let seen = (s.body_rate - aim.rate).norm().to_degrees();
            assert!(
                s.body_rate.norm().to_degrees() > 5.0 && seen < 0.05,
                "at {:.2} s the trunk turns at {:.2} deg/s, {seen:.4} deg/s relative to its aim",
                s.t,
                s.body_rate.norm().to_degrees()
            );
        }
    }

    /// Steps a steered episode of a scenario; returns the final attitude error (deg)
    /// and the joint speed rms over the last second (rad/s).
    fn steered(sc: Scenario, hold_s: f64) -> (f64, f64) {
        let robot = Robot::a1();
        let sim = sc.build_sim(&robot, None).unwrap();
        let goal = sc.goal();
        let mut s = Stepper::new(sim, sc.clone(), RewardConfig::default(), 8).holding(Hold {
            seconds: hold_s,
            pose: crate::stepper::HoldPose::Steer,
            handover_deg: 0.0,
            filter_s: 0.0,
        });
        let n = (sc.duration_s * sc.control_hz).round() as usize;
        let last = (STILL_S * sc.control_hz) as usize;
        let (mut sq, mut count) = (0.0, 0);
        let q0 = robot.nominal_pose();
        for k in 0..n {
            if s.decision_due() && k < n - (hold_s * sc.control_hz) as usize {
                s.decide(q0);
            }
            s.advance().unwrap();
            if k >= n - last {
                sq += s
                    .sim()
                    .joint_velocities()
                    .iter()
                    .map(|v| v * v)
                    .sum::<f64>();
                count += NUM_JOINTS;
            }
        }
        let err = goal.error(&s.sim().attitude()).norm().to_degrees();
        (err, (sq / count as f64).sqrt())
    }

    #[test]
    fn steering_lands_a_small_error_level_with_the_legs_still_at_the_end() {
        // still, 8 deg off level in roll and pitch: the legs turn the trunk onto the goal
        let sc =
            scenario("[initial]\nattitude_deg = [6.0, -5.0, 0.0]\n[target]\nfree_yaw = true\n");
        let start = sc.build_sim(&Robot::a1(), None).unwrap().attitude();
        let before = sc.goal().error(&start).norm().to_degrees();
        let (after, speed) = steered(sc, 4.0);
        assert!(before > 7.0);
        assert!(
            after < 0.1 * before,
            "landing error {after:.2} deg from {before:.2}"
        );
        assert!(
            speed < 0.05,
            "joints at {speed:.3} rad/s rms in the last second"
        );
    }

    #[test]
    fn steering_compensates_a_slow_tumble_that_holding_still_would_not() {
        // legs held still, this tumble carries the trunk some 9 deg off level by the end
        let start = "[initial]\nattitude_deg = [0.0, 0.0, 0.0]\nbody_rate_dps = [1.5, -1.0, 0.0]\n[target]\nfree_yaw = true\n";
        let (drifted, _) = steered(scenario(start), 0.0);
        let (after, speed) = steered(scenario(start), 4.0);
        assert!(drifted > 5.0, "the tumble alone ends {drifted:.2} deg off");
        assert!(
            after < 0.1 * drifted,
            "steered to {after:.2} deg, still: {drifted:.2}"
        );
        assert!(
            speed < 0.05,
            "joints at {speed:.3} rad/s rms in the last second"
        );
    }
}
