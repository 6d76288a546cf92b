//! The ground (`[ground]` in a scenario): a robot standing on it stays at rest, a landing
//! changes the momentum by the ground's impulse plus gravity, and the flight between
//! contacts keeps the momentum it leaves with. Checked against statics, the impulse
//! balance and conservation, not against rapier.

mod common;

use astrodog_sim::{Frame, Robot, Scenario, Sim};
use common::{astrodog, cli_trajectory, robot};
use nalgebra::Vector3;

/// Height of the trunk's origin above the feet's lowest points, level, in the nominal pose.
fn standing_height(robot: &Robot) -> f64 {
    robot.standing_heights(&robot.nominal_pose()).0
}

fn scenario(robot: &Robot, duration_s: f64, above_m: f64, initial: &str, ground: &str) -> Scenario {
    let z = standing_height(robot) + above_m;
    Scenario::from_toml(
        &format!(
            "name = \"ground\"\nduration_s = {duration_s}\ngravity_mps2 = [0.0, 0.0, -0.05]\n\
             [initial]\nbase_pos_m = [0.0, 0.0, {z}]\n{initial}\n[ground]\n{ground}\n"
        ),
        "ground test",
    )
    .expect("scenario")
}

/// Runs a scenario holding the initial joint angles; every frame (t = 0 first).
fn run(robot: &Robot, sc: &Scenario) -> Vec<Frame> {
    let init = sc.initial_state(robot).expect("initial state");
    let mut sim = Sim::new(robot.clone(), sc.sim_config(None), &init).expect("sim builds");
    let mut frames = vec![sim.frame()];
    for _ in 0..sc.num_steps() {
        sim.step(&init.joints).expect("step");
        frames.push(sim.frame());
    }
    frames
}

/// The trunk's fastest speed (m/s, from its origin's positions) over `frames`.
fn fastest_trunk_speed(frames: &[Frame], dt: f64) -> f64 {
    frames
        .windows(2)
        .map(|w| (Vector3::from(w[1].base_pos) - Vector3::from(w[0].base_pos)).norm() / dt)
        .fold(0.0, f64::max)
}

fn feet(robot: &Robot) -> Vec<usize> {
    let mut f: Vec<usize> = ["FL_foot", "FR_foot", "RL_foot", "RR_foot"]
        .iter()
        .map(|n| robot.link_index(n).unwrap())
        .collect();
    f.sort_unstable();
    f
}

#[test]
fn a_robot_standing_on_the_ground_stays_at_rest_for_a_minute() {
    let robot = robot();
    let sc = scenario(&robot, 61.0, 0.0, "", "friction = 0.8");
    let frames = run(&robot, &sc);
    let dt = 1.0 / sc.control_hz;
    // the first second loads the legs with the weight (they start unloaded); then a minute
    let fastest = fastest_trunk_speed(&frames[240..], dt);
    assert!(fastest < 1e-3, "the trunk moved at up to {fastest} m/s");
    let last = frames.last().unwrap();
    let ground = last
        .ground
        .as_ref()
        .expect("a scenario with a ground reports it");
    assert_eq!(ground.links, feet(&robot), "standing on its four feet");
    // statics: the ground carries the robot's weight
    let weight = robot.total_mass() * 0.05;
    assert!(
        (ground.force_n - weight).abs() < 0.05 * weight,
        "normal force {} N for a weight of {weight} N",
        ground.force_n
    );
}

#[test]
fn a_landing_changes_the_momentum_by_the_ground_impulse_plus_gravity_bouncy_or_not() {
    let robot = robot();
    for restitution in [0.0, 0.6] {
        landing_impulse_balance(&robot, restitution);
    }
}

fn landing_impulse_balance(robot: &Robot, restitution: f64) {
    // frictionless: the ground's impulse is its normal impulse, straight up
    let sc = scenario(
        robot,
        4.0,
        0.05,
        "base_velocity_mps = [0.0, 0.0, -0.2]",
        &format!("friction = 0.0\nrestitution = {restitution}"),
    );
    let frames = run(robot, &sc);
    let dt = 1.0 / sc.control_hz;
    let m = robot.total_mass();
    let impulse: f64 = frames[1..]
        .iter()
        .map(|f| f.ground.as_ref().unwrap().force_n * dt)
        .sum();
    let first = frames
        .iter()
        .position(|f| !f.ground.as_ref().unwrap().links.is_empty())
        .expect("the robot lands");
    assert!(first > 10, "in flight before the landing");
    assert!(
        impulse > 0.5 * 0.2 * m,
        "the landing stops the fall: {impulse} N s"
    );
    let (p0, p1) = (
        frames[0].linear_momentum,
        frames.last().unwrap().linear_momentum,
    );
    let t = frames.last().unwrap().t - frames[0].t;
    let expected = impulse - m * 0.05 * t;
    let change = p1[2] - p0[2];
    assert!(
        (change - expected).abs() < 0.01 * impulse,
        "momentum changed by {change} N s, ground impulse plus gravity {expected}"
    );
    // (what is left sideways is rapier's own multibody step, which is not projected
    // while the ground acts)
    assert!(
        p1[0].hypot(p1[1]) < 0.01 * impulse,
        "a frictionless level ground pushes straight up: {p1:?}"
    );
    if restitution > 0.0 {
        // it bounced: more impulse than stopping the fall takes
        assert!(impulse > 1.2 * 0.2 * m, "{impulse} N s");
    }
    // before the landing, free flight: momentum changes by gravity alone
    for w in frames[..first].windows(2) {
        let dp = w[1].linear_momentum[2] - w[0].linear_momentum[2];
        assert!((dp + m * 0.05 * dt).abs() < 1e-6, "{dp}");
    }
}

#[test]
fn the_flight_after_a_bounce_keeps_the_momentum_it_leaves_with() {
    // the legs' drive is a spring: the robot bounces off its feet
    let robot = robot();
    let sc = scenario(
        &robot,
        6.0,
        0.02,
        "base_velocity_mps = [0.05, 0.0, -0.3]\nbody_rate_dps = [3.0, -4.0, 2.0]",
        "friction = 0.5",
    );
    let frames = run(&robot, &sc);
    let touching: Vec<bool> = frames
        .iter()
        .map(|f| {
            !f.ground.as_ref().unwrap().links.is_empty() || f.ground.as_ref().unwrap().force_n > 0.0
        })
        .collect();
    let first = touching.iter().position(|t| *t).expect("lands");
    let left = first
        + touching[first..]
            .iter()
            .position(|t| !*t)
            .expect("bounces off");
    let back = touching[left..]
        .iter()
        .position(|t| *t)
        .map_or(frames.len(), |k| left + k);
    assert!(
        back - left > 24,
        "a flight of {} steps after the bounce",
        back - left
    );
    let l0 = Vector3::from(frames[left].angular_momentum);
    let scale = frames[left].angular_momentum_scale.max(1e-9);
    for f in &frames[left..back] {
        let drift = (Vector3::from(f.angular_momentum) - l0).norm() / scale;
        assert!(
            drift < 1e-5,
            "angular momentum drifted by {drift} at t {}",
            f.t
        );
    }
    // and the landing changed it: the ground's impulses act off the centre of mass
    let before = Vector3::from(frames[first - 1].angular_momentum);
    assert!(
        (l0 - before).norm() > 1e-4,
        "the bounce changed the angular momentum"
    );
}

fn tmp(name: &str) -> std::path::PathBuf {
    common::tmp_in("ground", name)
}

/// A rigid box: the trunk's box (0.3 x 0.2 x 0.1 m, 10 kg) carrying the 12 joints on
/// legs of 1 g each without collision shapes, so that only the box meets the ground
/// and the joints cannot carry the impact's energy away.
fn rigid_box() -> Robot {
    let mut urdf = String::from(
        "<robot name=\"box\">\n<link name=\"trunk\"><inertial><mass value=\"10\"/>\
         <inertia ixx=\"0.04167\" iyy=\"0.08333\" izz=\"0.10833\" ixy=\"0\" ixz=\"0\" iyz=\"0\"/>\
         </inertial><collision><geometry><box size=\"0.3 0.2 0.1\"/></geometry></collision></link>\n",
    );
    for leg in ["FL", "FR", "RL", "RR"] {
        let mut parent = "trunk".to_string();
        for part in ["hip", "thigh", "calf"] {
            let link = format!("{leg}_{part}");
            urdf += &format!(
                "<joint name=\"{link}_joint\" type=\"revolute\"><parent link=\"{parent}\"/>\
                 <child link=\"{link}\"/><origin xyz=\"0 0 0.01\"/><axis xyz=\"0 1 0\"/>\
                 <limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"20\"/></joint>\
                 <link name=\"{link}\"><inertial><mass value=\"0.001\"/>\
                 <inertia ixx=\"1e-7\" iyy=\"1e-7\" izz=\"1e-7\" ixy=\"0\" ixz=\"0\" iyz=\"0\"/>\
                 </inertial></link>\n"
            );
            parent = link;
        }
    }
    urdf += "</robot>\n";
    Robot::from_str(&urdf).expect("the box's URDF loads")
}

#[test]
fn a_rigid_drop_rebounds_to_the_height_its_restitution_gives() {
    // Newton's law of impact on a rigid body landing flat: it leaves at e times its
    // impact speed and rises to e^2 v^2 / (2 g) above where it touched
    let robot = rigid_box();
    let (g, v0, gap): (f64, f64, f64) = (0.05, 0.1, 0.01);
    let v = (v0 * v0 + 2.0 * g * gap).sqrt();
    let touch_z = 0.05;
    for e in [0.0, 0.3, 0.6, 0.9] {
        let sc = Scenario::from_toml(
            &format!(
                "name = \"drop\"\nduration_s = 2.5\ngravity_mps2 = [0.0, 0.0, -{g}]\n\
                 [initial]\nbase_pos_m = [0.0, 0.0, {}]\nbase_velocity_mps = [0.0, 0.0, -{v0}]\n\
                 [ground]\nrestitution = {e}\n",
                touch_z + gap
            ),
            "drop",
        )
        .expect("scenario");
        let frames = run(&robot, &sc);
        let first = frames
            .iter()
            .position(|f| f.ground.as_ref().unwrap().force_n > 0.0)
            .expect("the box lands");
        let apex = frames[first..]
            .iter()
            .map(|f| f.base_pos[2])
            .fold(f64::MIN, f64::max)
            - touch_z;
        let expected = e * e * v * v / (2.0 * g);
        assert!(
            (apex - expected).abs() < 0.015 * expected + 1e-4,
            "restitution {e}: rebound of {apex} m, Newton's law gives {expected} m"
        );
        // it bounces straight up, level
        let last = frames.last().unwrap();
        assert!(
            last.base_pos[0].hypot(last.base_pos[1]) < 3e-3
                && last.euler_deg[..2].iter().all(|a| a.abs() < 0.1),
            "restitution {e}: it ends at {:?}, attitude {:?} deg",
            last.base_pos,
            last.euler_deg
        );
    }
}

#[test]
fn a_trajectory_names_the_links_on_the_ground_and_bad_ground_is_refused() {
    let robot = robot();
    let z = standing_height(&robot) + 0.02;
    let text = format!(
        "name = \"landing\"\nduration_s = 2.0\n[initial]\nbase_pos_m = [0.0, 0.0, {z}]\n\
         base_velocity_mps = [0.0, 0.0, -0.1]\n[ground]\nfriction = 0.8\n"
    );
    let sc = tmp("landing.toml");
    std::fs::write(&sc, &text).unwrap();
    let out = tmp("landing.json");
    let json = cli_trajectory(&["run", "--scenario", sc.to_str().unwrap()], &out);
    let frames = json["frames"].as_array().unwrap();
    let on_ground: Vec<&str> = frames.last().unwrap()["ground_contacts"]
        .as_array()
        .expect("every frame of a grounded scenario lists its contacts")
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(
        !on_ground.is_empty() && on_ground.iter().all(|n| n.ends_with("_foot")),
        "landed on its feet: {on_ground:?}"
    );
    assert!(frames
        .iter()
        .all(|f| f["ground_force_n"].as_f64().unwrap() >= 0.0));
    assert!(frames[0]["ground_contacts"].as_array().unwrap().is_empty());
    // read back: the same contacts
    let file = astrodog_env::TrajectoryFile::read(&out, &robot).expect("reads");
    let last = file.frames.last().unwrap().ground.as_ref().unwrap();
    let names: Vec<&str> = last
        .links
        .iter()
        .map(|&l| robot.links[l].name.as_str())
        .collect();
    assert_eq!(names, on_ground);
    // and a bad value is one line naming the field
    std::fs::write(&sc, text.replace("friction = 0.8", "friction = -0.1")).unwrap();
    let bad = astrodog(&[
        "run",
        "--scenario",
        sc.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        !bad.status.success() && err.contains("ground.friction") && err.trim().lines().count() == 1,
        "{err}"
    );
    // a scenario without a ground writes no ground fields
    let free = tmp("free.json");
    let json = cli_trajectory(&["run", "--scenario", "tests/scenarios/pitch.toml"], &free);
    assert!(json["frames"][0].get("ground_contacts").is_none());
}

/// The robot standing on a slope rising along +x by `slope_deg`, with friction `mu`:
/// the trunk pitched with the plane, its feet on it. Returns the frames.
fn on_slope(robot: &Robot, slope_deg: f64, mu: f64, seconds: f64) -> Vec<Frame> {
    let s = slope_deg.to_radians();
    let n = Vector3::new(-s.sin(), 0.0, s.cos());
    let p = n * standing_height(robot);
    let sc = Scenario::from_toml(
        &format!(
            "name = \"slope\"\nduration_s = {seconds}\ngravity_mps2 = [0.0, 0.0, -0.05]\n\
             [initial]\nattitude_deg = [0.0, {}, 0.0]\nbase_pos_m = [{}, 0.0, {}]\n\
             [ground]\nslope_deg = {slope_deg}\nfriction = {mu}\n",
            -slope_deg, p.x, p.z
        ),
        "slope test",
    )
    .expect("scenario");
    run(robot, &sc)
}

#[test]
fn on_a_slope_the_feet_hold_when_friction_exceeds_its_tangent_and_slide_as_coulomb_says_below() {
    let robot = robot();
    let g = 0.05;
    let slope = 10.0f64;
    let s = slope.to_radians();
    // along the slope, downhill
    let down = Vector3::new(-s.cos(), 0.0, -s.sin());
    let m = robot.total_mass();
    // mu = 0.8 > tan 10 deg = 0.18: it stands
    let frames = on_slope(&robot, slope, 0.8, 6.0);
    let dt = 1.0 / 240.0;
    let fastest = fastest_trunk_speed(&frames[240..], dt);
    assert!(
        fastest < 1e-3,
        "on a 10 deg slope with friction 0.8 the trunk moved at {fastest} m/s"
    );
    assert_eq!(
        frames.last().unwrap().ground.as_ref().unwrap().links,
        feet(&robot)
    );
    // below the tangent it slides with g (sin - mu cos) down the slope
    for mu in [0.0, 0.05] {
        let frames = on_slope(&robot, slope, mu, 6.0);
        let v = |f: &Frame| Vector3::from(f.linear_momentum).dot(&down) / m;
        let (a, b) = (&frames[240], frames.last().unwrap());
        let measured = (v(b) - v(a)) / (b.t - a.t);
        let coulomb = g * (s.sin() - mu * s.cos());
        assert!(
            (measured - coulomb).abs() < 0.01 * coulomb,
            "friction {mu}: slides at {measured} m/s^2, Coulomb says {coulomb}"
        );
        assert_eq!(
            b.ground.as_ref().unwrap().links,
            feet(&robot),
            "on its feet"
        );
    }
}

/// The distance (m) from `p` to a rough ground's surface as its rocks describe it
/// analytically (sampled on a 1 mm grid within 4 cm of the point under `p`).
fn distance_to_rocks(
    ground: &astrodog_sim::Ground,
    rocks: &[astrodog_sim::Rock],
    p: &Vector3<f64>,
) -> f64 {
    let ((eu, ew), n) = (ground.plane_axes(), ground.unit_normal());
    let under = ground.foot_of(p);
    let mut best = f64::INFINITY;
    for i in -40..=40 {
        for j in -40..=40 {
            let q = under + eu * (i as f64 * 1e-3) + ew * (j as f64 * 1e-3);
            let s = q + n * astrodog_sim::rock_height(ground, rocks, &q);
            best = best.min((p - s).norm());
        }
    }
    best
}

#[test]
fn on_rough_ground_the_feet_come_to_rest_on_the_rocks_the_seed_laid() {
    let robot = robot();
    let foot_radius = 0.02;
    let mut on_rocks = 0;
    for seed in 0..6 {
        let sc = scenario(
            &robot,
            20.0,
            0.25,
            // the landing stance: feet under the hips, so that the robot does not tip
            "[initial.joints]\nFL_thigh_joint = 1.047\nFR_thigh_joint = 1.047\n\
             RL_thigh_joint = 1.047\nRR_thigh_joint = 1.047\nFL_calf_joint = -2.094\n\
             FR_calf_joint = -2.094\nRL_calf_joint = -2.094\nRR_calf_joint = -2.094\n",
            &format!("roughness_m = 0.06\nseed = {seed}\n"),
        );
        let init = sc.initial_state(&robot).unwrap();
        let mut sim = Sim::new(robot.clone(), sc.sim_config(None), &init).unwrap();
        let ground = sc.ground.clone().unwrap();
        let rocks = sim.rocks().to_vec();
        // the same seed lays the same rocks; the rocks stand within the roughness
        assert_eq!(
            rocks,
            Sim::new(robot.clone(), sc.sim_config(None), &init)
                .unwrap()
                .rocks()
        );
        assert!(
            !rocks.is_empty()
                && rocks
                    .iter()
                    .all(|r| r.height_m <= 0.06 && r.radius_m > r.height_m)
        );
        for _ in 0..sc.num_steps() {
            sim.step(&init.joints).unwrap();
        }
        for f in feet(&robot) {
            if !sim.ground_links().contains(&f) {
                continue;
            }
            let p = sim.link_pose(f).0;
            let gap = distance_to_rocks(&ground, &rocks, &p) - foot_radius;
            let up = ground.height_of(&p) - foot_radius;
            // a foot on the ground rests on the surface the rocks describe: within 2.5 mm
            // (measured: 0.2 mm on a rock, 1.6 mm at worst for one rolling off a rim; the
            // heightfield's 2 cm triangles lie just under the half-ellipsoids)
            assert!(
                gap.abs() < 2.5e-3,
                "seed {seed}, foot {f}: {:.2} mm from the rocks' surface, {:.2} mm above the plane",
                gap * 1e3,
                up * 1e3
            );
            on_rocks += usize::from(up > 0.005);
        }
    }
    // the rocks are felt: some feet rest on them, well above the plane (measured: 5)
    assert!(on_rocks >= 2, "{on_rocks} feet on rocks");
}
