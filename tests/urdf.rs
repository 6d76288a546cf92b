//! The shipped URDF is ROBOT.md's robot, and the single source of its numbers.

mod common;

use astrodog_sim::{Robot, JOINT_NAMES};
use common::robot;

#[test]
fn shipped_urdf_holds_the_seed_numbers_and_the_two_decisions() {
    let r = robot();
    let mass = |n: &str| r.links[r.link_index(n).unwrap()].inertial.mass;
    assert_eq!(mass("trunk"), 4.713);
    for leg in ["FL", "FR", "RL", "RR"] {
        assert_eq!(
            mass(&format!("{leg}_hip")),
            0.605,
            "decision 2: the motor mass is the hip link's"
        );
        assert_eq!(mass(&format!("{leg}_thigh")), 1.013);
        assert_eq!(mass(&format!("{leg}_calf")), 0.166);
        assert_eq!(mass(&format!("{leg}_foot")), 0.06);
    }
    assert!(
        (r.total_mass() - 12.089).abs() < 1e-9,
        "total {}",
        r.total_mass()
    );
    for (k, l) in r.limits.iter().enumerate() {
        assert_eq!(l.effort, 33.5);
        assert_eq!(l.velocity, 21.0);
        let (lo, hi) = match k % 3 {
            0 => (-0.80, 0.80),
            1 => (-1.04, 4.18),
            _ => (-2.69, -0.916), // decision 1: the knee's upper limit is -0.916
        };
        assert_eq!((l.lower, l.upper), (lo, hi), "{}", JOINT_NAMES[k]);
    }
    let text = std::fs::read_to_string(common::repo("urdf/a1.urdf")).unwrap();
    assert!(text.contains("Decision 1") && text.contains("Decision 2"));
}

#[test]
fn legs_mirror_and_the_nominal_pose_is_mid_range() {
    let r = robot();
    let com = |n: &str| r.links[r.link_index(n).unwrap()].inertial.com;
    let (fr, fl, rr) = (com("FR_thigh"), com("FL_thigh"), com("RR_thigh"));
    assert_eq!((fr.x, fr.y, fr.z), (fl.x, -fl.y, fl.z));
    assert_eq!((fr.x, fr.y, fr.z), (-rr.x, rr.y, rr.z));
    let nominal = r.nominal_pose();
    for (k, q) in nominal.iter().enumerate() {
        assert!(*q > r.limits[k].lower && *q < r.limits[k].upper);
    }
}

#[test]
fn the_embedded_robot_is_the_file() {
    let a = Robot::a1();
    let b = robot();
    assert_eq!(a.limits, b.limits);
    assert_eq!(a.link_names(), b.link_names());
}
