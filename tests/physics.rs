//! Headless physics checks of the simulation core, each asserting numbers.

mod common;

use astrodog_sim::{reference, Fidelity, SelfCollision, Sim, JOINT_NAMES};
use common::*;
use nalgebra::Vector3;

fn v(a: [f64; 3]) -> Vector3<f64> {
    Vector3::from(a)
}

#[test]
fn momentum_is_conserved_without_the_projection_through_leg_contacts() {
    // With the projection on, conservation holds by construction; off, this measures
    // the physics itself. rapier's multibody step leaks momentum at O(dt) through its
    // semi-implicit Coriolis solve, so the check runs at 16 solver substeps per control
    // step; astrodog's contact impulses, limits and speed clamp are internal.
    let robot = robot();
    let sc = scenario("zero_g");
    let cfg = config(&sc, |c| {
        c.momentum_projection = false;
        c.solver_iterations = 16;
        c.self_collision = SelfCollision::Resolve;
    });
    let frames = run(&robot, &sc, Some(&script("vigorous")), cfg);
    let contact_frames = frames
        .iter()
        .filter(|f| !f.self_collisions.is_empty())
        .count();
    assert!(
        contact_frames > 100,
        "the motion must make legs touch (frames in contact: {contact_frames})"
    );
    let l0 = v(frames[0].angular_momentum);
    assert!(l0.norm() < 1e-9, "starts at rest");
    let scale = frames
        .iter()
        .map(|f| f.angular_momentum_scale)
        .fold(0.0, f64::max);
    assert!(scale > 0.5, "the motion is vigorous (scale {scale})");
    let drift = frames
        .iter()
        .map(|f| (v(f.angular_momentum) - l0).norm())
        .fold(0.0, f64::max);
    assert!(
        drift < 1e-2 * scale,
        "angular momentum drift {drift:.3e} over scale {scale:.3}"
    );
    // linear: the natural scale is the sum of |m v| of the links, about M times the
    // speed of the feet; compare with the robot's mass times a 1 m/s speed of its parts
    let m = robot.total_mass();
    let p = frames
        .iter()
        .map(|f| v(f.linear_momentum).norm())
        .fold(0.0, f64::max);
    let com_speed = p / m;
    assert!(
        com_speed < 1e-2 * scale / m * 10.0,
        "linear momentum drift {p:.3e}"
    );
}

#[test]
fn centre_of_mass_stays_put_in_zero_gravity_and_falls_as_half_g_t_squared() {
    let robot = robot();
    let mut sc = scenario("zero_g");
    let frames = run(&robot, &sc, Some(&script("vigorous")), sc.sim_config(None));
    let c0 = v(frames[0].com);
    let moved = frames
        .iter()
        .map(|f| (v(f.com) - c0).norm())
        .fold(0.0, f64::max);
    assert!(moved < 1e-4, "COM moved {moved} m in zero gravity");

    sc.gravity_mps2 = [0.0, 0.0, -0.05];
    let frames = run(&robot, &sc, Some(&script("vigorous")), sc.sim_config(None));
    let c0 = v(frames[0].com);
    for f in frames.iter().step_by(60) {
        let expect = 0.5 * 0.05 * f.t * f.t;
        let fall = c0.z - f.com[2];
        assert!(
            (fall - expect).abs() < 1e-3 * expect.max(1e-3),
            "t {}: fell {fall}, expected {expect}",
            f.t
        );
        assert!((f.com[0] - c0.x).abs() < 1e-4 && (f.com[1] - c0.y).abs() < 1e-4);
    }
    let last = frames.last().unwrap();
    assert!((last.t - 8.0).abs() < 1e-9);
    assert!(
        ((c0.z - last.com[2]) - 1.6).abs() < 1.6e-3,
        "falls 1.6 m in 8 s"
    );
}

#[test]
fn attitude_agrees_with_the_zero_momentum_reference_computed_without_rapier() {
    let robot = robot();
    let sc = scenario("cat_righting");
    let vig = script("vigorous");
    let max = |e: &[f64]| e.iter().copied().fold(0.0, f64::max);

    let fast = run(&robot, &sc, Some(&vig), sc.sim_config(Some(Fidelity::Fast)));
    let (_, e4) = reference::attitude_errors(&robot, &fast, 4);
    let (_, e8) = reference::attitude_errors(&robot, &fast, 8);
    // the reference itself is converged in its own step
    assert!(
        (max(&e4) - max(&e8)).abs() < 5e-3,
        "reference not converged: {} vs {}",
        max(&e4),
        max(&e8)
    );
    let turned = fast
        .iter()
        .map(|f| f.euler_deg.iter().map(|x| x.abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(turned > 20.0, "the motion turns the trunk ({turned} deg)");
    assert!(max(&e4) < 0.05, "fast: {} deg from the reference", max(&e4));

    let accurate = run(
        &robot,
        &sc,
        Some(&vig),
        sc.sim_config(Some(Fidelity::Accurate)),
    );
    let (_, ea) = reference::attitude_errors(&robot, &accurate, 4);
    assert!(
        max(&ea) < 0.12,
        "accurate: {} deg from the reference",
        max(&ea)
    );

    // the check is sensitive: plain rapier (no projection) is far off
    let plain = run(
        &robot,
        &sc,
        Some(&vig),
        config(&sc, |c| c.momentum_projection = false),
    );
    let (_, ep) = reference::attitude_errors(&robot, &plain, 4);
    assert!(
        max(&ep) > 5.0,
        "without the projection the error is large ({} deg)",
        max(&ep)
    );
}

#[test]
fn cat_righting_script_turns_the_trunk_by_tens_of_degrees_of_pitch() {
    let robot = robot();
    let sc = scenario("cat_righting");
    let frames = run(
        &robot,
        &sc,
        Some(&script("cat_righting")),
        sc.sim_config(None),
    );
    let last = frames.last().unwrap();
    let pitch = last.euler_deg[1];
    assert!(pitch.abs() > 20.0, "net pitch {pitch} deg");
    assert!(
        last.euler_deg[0].abs() < 1.0 && last.euler_deg[2].abs() < 1.0,
        "a sagittal motion: {:?}",
        last.euler_deg
    );
}

#[test]
fn joint_limits_torque_clamp_and_speed_limit_hold_in_every_frame() {
    let robot = robot();
    let sc = scenario("zero_g");
    let frames = run(&robot, &sc, Some(&script("limits")), sc.sim_config(None));
    let mut at_limit = [false; 12];
    let (mut saturated, mut fastest) = (false, 0.0f64);
    for f in &frames {
        for k in 0..12 {
            let l = robot.limits[k];
            assert!(
                f.q[k] >= l.lower - 1e-6 && f.q[k] <= l.upper + 1e-6,
                "{} = {} outside [{}, {}] at t {}",
                JOINT_NAMES[k],
                f.q[k],
                l.lower,
                l.upper,
                f.t
            );
            assert!(
                f.qd[k].abs() <= l.velocity + 1e-4,
                "{} speed {} at t {}",
                JOINT_NAMES[k],
                f.qd[k],
                f.t
            );
            assert!(
                f.tau[k].abs() <= l.effort + 1e-9,
                "{} torque {}",
                JOINT_NAMES[k],
                f.tau[k]
            );
            at_limit[k] |= (f.q[k] - l.lower).abs() < 1e-3 || (f.q[k] - l.upper).abs() < 1e-3;
            saturated |= (f.tau[k].abs() - l.effort).abs() < 1e-6;
            fastest = fastest.max(f.qd[k].abs() / l.velocity);
        }
    }
    // the motion really pushes: limits reached, the drive saturated, the speed limit hit
    assert!(at_limit.iter().filter(|x| **x).count() >= 4, "{at_limit:?}");
    assert!(saturated, "the torque clamp was reached");
    assert!(fastest > 0.999, "the speed limit was reached ({fastest})");
}

#[test]
fn crossing_two_legs_reports_their_collision_by_link_name() {
    let robot = robot();
    let sc = scenario("zero_g");
    let frames = run(
        &robot,
        &sc,
        Some(&script("cross_left_legs")),
        sc.sim_config(None),
    );
    let names = |f: &astrodog_sim::Frame| -> Vec<(String, String)> {
        f.self_collisions
            .iter()
            .map(|c| {
                (
                    robot.links[c.links[0]].name.clone(),
                    robot.links[c.links[1]].name.clone(),
                )
            })
            .collect()
    };
    let mut left_pairs = 0;
    for f in &frames {
        for (a, b) in names(f) {
            assert!(
                a.starts_with("FL_") && b.starts_with("RL_")
                    || a.starts_with("RL_") && b.starts_with("FL_"),
                "unexpected pair {a} {b} at t {}",
                f.t
            );
            left_pairs += 1;
        }
        for c in &f.self_collisions {
            assert!(c.depth_m > 0.0 && c.depth_m < 0.02, "depth {} m", c.depth_m);
        }
    }
    assert!(
        left_pairs > 50,
        "the crossing legs touch ({left_pairs} reports)"
    );
    // an episode's summary names the pairs that struck and their frames, most first
    let mut meter = astrodog_env::EpisodeMeter::for_frames(&sc, &robot);
    let mut expected = std::collections::BTreeMap::new();
    for f in &frames {
        meter.add(f, 0.0);
        for (a, b) in names(f) {
            *expected.entry([a, b]).or_insert(0usize) += 1;
        }
    }
    let pairs = meter.summary("cross_left_legs").self_collision_pairs;
    assert_eq!(pairs.len(), expected.len(), "{pairs:?}");
    for p in &pairs {
        assert_eq!(Some(&p.frames), expected.get(&p.links), "{p:?}");
    }
    assert_eq!(pairs.iter().map(|p| p.frames).sum::<usize>(), left_pairs);
    assert!(
        pairs.windows(2).all(|w| w[0].frames >= w[1].frames),
        "{pairs:?}"
    );
}

#[test]
fn link_distance_is_zero_at_a_reported_contact_and_clears_the_nominal_pose() {
    let robot = robot();
    let sc = scenario("zero_g");
    let init = sc.initial_state(&robot).expect("initial state");
    let mut sim = Sim::new(robot.clone(), sc.sim_config(None), &init).expect("sim builds");
    let link = |n: &str| robot.link_index(n).expect(n);
    // the clearance term's pairs sit farther apart than its 2 cm in the nominal pose (the
    // front thighs 2.3 cm from the trunk), the pairs with a foot farther than 5 cm
    for [a, b] in astrodog_env::CLEARANCE_PAIRS {
        let d = sim.link_distance(link(a), link(b), 1.0);
        assert!(d > 0.02 && d < 1.0, "{a}-{b}: {d} m in the nominal pose");
        // and the pairs with a foot farther than 5 cm (room for a wider clearance_foot_m)
        let foot = a.ends_with("_foot") || b.ends_with("_foot");
        assert!(!foot || d > 0.05, "{a}-{b}: {d} m in the nominal pose");
        assert_eq!(sim.link_distance(link(a), link(b), 0.01), 0.01, "{a}-{b}");
    }
    let cross = script("cross_left_legs");
    let mut touching = 0;
    for i in 0..sc.num_steps() {
        sim.step(&cross.targets(i as f64 / sc.control_hz, &init.joints))
            .expect("step");
        for c in sim.self_contacts() {
            let d = sim.link_distance(c.links[0], c.links[1], 1.0);
            // the step's deepest point may have come apart by its end, by a little
            assert!(d < 0.005, "{:?} reported touching, {d} m apart", c.links);
            touching += 1;
        }
    }
    assert!(
        touching > 50,
        "the crossing legs touch ({touching} reports)"
    );
}

#[test]
fn a_clean_motion_and_the_nominal_pose_report_no_collision() {
    let robot = robot();
    let sc = scenario("zero_g");
    let hold = run(&robot, &sc, None, sc.sim_config(None));
    assert!(
        hold.iter().all(|f| f.self_collisions.is_empty()),
        "nominal pose touches"
    );
    let clean = run(
        &robot,
        &sc,
        Some(&script("cat_righting")),
        sc.sim_config(None),
    );
    let touching: Vec<f64> = clean
        .iter()
        .filter(|f| !f.self_collisions.is_empty())
        .map(|f| f.t)
        .collect();
    assert!(
        touching.is_empty(),
        "cat-righting swing touches at {touching:?}"
    );
}

#[test]
fn planar_platform_keeps_the_trunk_in_its_sagittal_plane() {
    let robot = robot();
    let sc = scenario("airbearing");
    let frames = run(&robot, &sc, Some(&script("vigorous")), sc.sim_config(None));
    let y0 = frames[0].base_pos[1];
    let mut pitch_range = (f64::MAX, f64::MIN);
    for f in &frames {
        assert!(
            (f.base_pos[1] - y0).abs() < 1e-5,
            "left the plane: y = {}",
            f.base_pos[1]
        );
        assert!(
            f.euler_deg[0].abs() < 1e-3 && f.euler_deg[2].abs() < 1e-3,
            "roll/yaw {:?}",
            f.euler_deg
        );
        pitch_range = (
            pitch_range.0.min(f.euler_deg[1]),
            pitch_range.1.max(f.euler_deg[1]),
        );
    }
    assert!(
        (frames[0].euler_deg[1] + 90.0).abs() < 1e-3,
        "starts at -90 deg pitch"
    );
    assert!(
        pitch_range.1 - pitch_range.0 > 5.0,
        "the legs pitch the trunk ({pitch_range:?})"
    );
    // only the in-plane angular momentum (about y) is conserved on the platform
    let ly: Vec<f64> = frames.iter().map(|f| f.angular_momentum[1]).collect();
    let scale = frames
        .iter()
        .map(|f| f.angular_momentum_scale)
        .fold(0.0, f64::max);
    assert!(
        ly.iter().all(|l| l.abs() < 1e-6 * scale.max(1.0)),
        "in-plane angular momentum drifted"
    );
}

#[test]
fn the_same_scenario_twice_is_bit_identical() {
    let robot = robot();
    let sc = scenario("zero_g");
    let a = run(&robot, &sc, Some(&script("vigorous")), sc.sim_config(None));
    let b = run(&robot, &sc, Some(&script("vigorous")), sc.sim_config(None));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x, y, "frames differ at t {}", x.t);
    }
}

#[test]
fn forward_kinematics_of_the_urdf_matches_rapier_link_poses() {
    let robot = robot();
    let sc = scenario("zero_g");
    let frames = run(&robot, &sc, Some(&script("vigorous")), sc.sim_config(None));
    for f in frames.iter().step_by(97) {
        let poses = robot.forward_kinematics(&f.q);
        let [w, x, y, z] = f.quat_wxyz;
        let root_q =
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let root_p = v(f.base_pos);
        for (i, p) in poses.iter().enumerate() {
            let lp = f.link_poses[i];
            let want_p = root_p + root_q * p.translation;
            let got_p = Vector3::new(lp[0], lp[1], lp[2]);
            assert!(
                (want_p - got_p).norm() < 1e-5,
                "link {} position {got_p} vs {want_p}",
                robot.links[i].name
            );
            let got_q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                lp[3], lp[4], lp[5], lp[6],
            ));
            assert!(
                (root_q * p.rotation).angle_to(&got_q) < 1e-4,
                "link {} rotation",
                robot.links[i].name
            );
        }
    }
}

#[test]
fn a_tumbling_start_keeps_its_angular_momentum_and_matches_the_reference() {
    let robot = robot();
    let mut sc = scenario("zero_g");
    sc.initial.attitude_deg = [20.0, -35.0, 60.0];
    sc.initial.body_rate_dps = [15.0, -30.0, 10.0];
    let frames = run(&robot, &sc, Some(&script("vigorous")), sc.sim_config(None));
    let l0 = v(frames[0].angular_momentum);
    assert!(l0.norm() > 0.05, "the start tumbles (|L| = {})", l0.norm());
    for f in &frames {
        assert!(
            (v(f.angular_momentum) - l0).norm() < 1e-6 * l0.norm().max(1.0),
            "L drifted at t {}",
            f.t
        );
    }
    // the initial rate is the trunk's, in body axes
    let [w, x, y, z] = frames[0].quat_wxyz;
    let q0 = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let body_rate = q0.inverse() * v(frames[0].base_angvel);
    let want = v([15f64.to_radians(), -30f64.to_radians(), 10f64.to_radians()]);
    assert!((body_rate - want).norm() < 1e-5, "{body_rate} vs {want}");
    let (_, e) = reference::attitude_errors(&robot, &frames, 4);
    let worst = e.iter().copied().fold(0.0, f64::max);
    assert!(worst < 0.05, "{worst} deg from the reference");
}

#[test]
fn the_momentum_check_passes_under_mass_inertia_com_and_payload_error() {
    let nominal = robot();
    let mut sc = scenario("zero_g");
    sc.initial.attitude_deg = [10.0, 25.0, -40.0];
    sc.initial.body_rate_dps = [5.0, -8.0, 3.0];
    sc.initial.base_velocity_mps = [0.05, -0.02, 0.1];
    sc.perturb = astrodog_sim::Perturbation {
        mass_scale: 1.2,
        inertia_scale: 0.8,
        trunk_com_offset_m: [0.02, -0.01, 0.01],
        payload_kg: 1.0,
        ..Default::default()
    };
    let mut sim = sc.build_sim(&nominal, None).expect("perturbed sim builds");
    let perturbed = sim.robot().clone();
    assert!((perturbed.total_mass() - (1.2 * nominal.total_mass() + 1.0)).abs() < 1e-9);
    let script = script("vigorous");
    let hold = sc.initial_joints(&nominal).unwrap();
    let mut frames = vec![sim.frame()];
    for i in 0..sc.num_steps() {
        sim.step(&script.targets(i as f64 / sc.control_hz, &hold))
            .unwrap();
        frames.push(sim.frame());
    }
    // the takeoff's linear velocity is the centre of mass's
    let m = perturbed.total_mass();
    let p0 = v(frames[0].linear_momentum) / m;
    assert!((p0 - v([0.05, -0.02, 0.1])).norm() < 1e-6, "{p0}");
    let worst = |r: &astrodog_sim::Robot| {
        reference::attitude_errors(r, &frames, 4)
            .1
            .into_iter()
            .fold(0.0, f64::max)
    };
    let with_model = worst(&perturbed);
    assert!(
        with_model < 0.05,
        "{with_model} deg from the perturbed reference"
    );
    // the check sees the model error: the nominal robot's reference disagrees
    let with_nominal = worst(&nominal);
    assert!(
        with_nominal > 10.0 * with_model.max(0.01),
        "nominal reference {with_nominal} deg vs perturbed {with_model} deg"
    );
}
