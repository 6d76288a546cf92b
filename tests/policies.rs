//! The shipped policies on the public evaluation sets (tests/scenarios/eval/): each
//! reaches its success target in the `fast` fidelity it trained in, and loses no more
//! than 5 points when the same set runs in `accurate` (the robust policy: landing-ready,
//! no more than 3 points).

mod common;

use astrodog_env::{run_episode, Controller, Episode, RewardConfig, ZeroPolicy};
use astrodog_sim::{Fidelity, Scenario};
use astrodog_train::PolicyController;
use common::{repo, robot};
use rayon::prelude::*;

/// What an episode is judged by.
#[derive(Clone, Copy)]
enum Outcome {
    Success,
    LandingReady,
}

/// Episodes with the outcome, and episodes, of a policy on an evaluation set.
fn evaluate(policy: &str, set: &str, fidelity: Fidelity, outcome: Outcome) -> (usize, usize) {
    let robot = robot();
    let files = common::files(&format!("tests/scenarios/eval/{set}"), "toml");
    assert!(!files.is_empty(), "no scenarios in the {set} set");
    let path = repo(&format!("policies/{policy}.safetensors"));
    let wins = files
        .par_iter()
        .filter(|f| {
            let sc = Scenario::from_file(f).unwrap();
            let mut c = PolicyController::load(&path, &robot, &sc).unwrap();
            let sim = sc.build_sim(&robot, Some(fidelity)).unwrap();
            let mut ep = Episode::new(sim, sc);
            let s = run_episode(&mut ep, &mut c, RewardConfig::default(), &mut []).unwrap();
            match outcome {
                Outcome::Success => s.success == Some(true),
                Outcome::LandingReady => s.landing_ready == Some(true),
            }
        })
        .count();
    (wins, files.len())
}

/// Asserts the targets of a policy on its set: `target` in fast, within `points` of
/// that in accurate.
fn check_by(policy: &str, set: &str, outcome: Outcome, target: f64, points: f64) {
    let (fast, n) = evaluate(policy, set, Fidelity::Fast, outcome);
    let (accurate, _) = evaluate(policy, set, Fidelity::Accurate, outcome);
    let rate = |k: usize| k as f64 / n as f64;
    assert!(
        rate(fast) >= target,
        "{policy}: {fast} of {n} in fast, below the target {target}"
    );
    assert!(
        rate(accurate) >= rate(fast) - points - 1e-9,
        "{policy}: {accurate} of {n} in accurate against {fast} in fast"
    );
}

/// Asserts a policy's success target on its set, within 5 points in accurate.
fn check(policy: &str, set: &str, target: f64) {
    check_by(policy, set, Outcome::Success, target, 0.05);
}

#[test]
fn pitch_policy_rights_the_robot_from_every_start_of_its_set() {
    check("pitch", "pitch", 0.95);
}

#[test]
fn roll_policy_levels_the_robot_with_small_cross_axis_errors() {
    check("roll", "roll", 0.95);
}

#[test]
fn yaw_policy_turns_the_heading_with_pitch_and_roll_held() {
    check("yaw", "yaw", 0.95);
}

#[test]
fn airbearing_policy_levels_the_planar_platform() {
    check("airbearing", "airbearing", 0.95);
}

#[test]
fn attitude_policy_levels_the_robot_from_three_axis_starts() {
    check("attitude", "attitude", 0.90);
}

#[test]
fn robust_policy_lands_ready_from_perturbed_tumbling_takeoffs() {
    check_by("robust", "robust", Outcome::LandingReady, 0.95, 0.03);
}

#[test]
fn the_landing_bonus_is_paid_for_the_landing_verdict_and_for_nothing_else() {
    // the robust policy and a still robot on the first public robust starts: the
    // episode's reward with a bonus less that without is the bonus exactly where `eval`
    // finds the episode landing-ready, nothing where it does not; scaled by the strikes
    // on the way, `exp(-n / k)` of it, with `n` the frames of leg contact `eval` counts
    let robot = robot();
    let files = common::files("tests/scenarios/eval/robust", "toml");
    let path = repo("policies/robust.safetensors");
    let bonus = 40.0;
    let priced = RewardConfig {
        landing_bonus: bonus,
        ..RewardConfig::default()
    };
    let k = 20.0;
    let scaled = RewardConfig {
        landing_bonus_contact_steps: k,
        ..priced.clone()
    };
    let outcomes: Vec<(bool, usize)> = files[..3]
        .par_iter()
        .flat_map_iter(|f| {
            let sc = Scenario::from_file(f).unwrap();
            [true, false].map(|policy| {
                let run = |reward: RewardConfig| {
                    let mut c: Box<dyn Controller> = if policy {
                        Box::new(PolicyController::load(&path, &robot, &sc).unwrap())
                    } else {
                        Box::new(ZeroPolicy::new(&robot))
                    };
                    let sim = sc.build_sim(&robot, Some(Fidelity::Fast)).unwrap();
                    let mut ep = Episode::new(sim, sc.clone());
                    run_episode(&mut ep, c.as_mut(), reward, &mut []).unwrap()
                };
                let plain = run(RewardConfig::default());
                let paid = run(priced.clone());
                let ready = plain.landing_ready == Some(true);
                assert_eq!(paid.landing_ready, plain.landing_ready);
                let got = paid.total_reward - plain.total_reward;
                let want = if ready { bonus } else { 0.0 };
                assert!(
                    (got - want).abs() < 1e-6,
                    "{}: paid {got} for a landing-ready verdict of {ready}",
                    sc.name
                );
                let struck = plain.self_collision_steps;
                let got = run(scaled.clone()).total_reward - plain.total_reward;
                let want = want * (-(struck as f64) / k).exp();
                assert!(
                    (got - want).abs() < 1e-6,
                    "{}: paid {got} after {struck} frames of contact, ready {ready}",
                    sc.name
                );
                (ready, struck)
            })
        })
        .collect();
    assert!(outcomes.iter().any(|o| !o.0));
    // a landing after strikes, so that the scaling is tried
    assert!(outcomes.iter().any(|&(ready, struck)| ready && struck > 0));
}
