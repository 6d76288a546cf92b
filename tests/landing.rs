//! Touchdown (`astrodog_env::touchdown`): a landing is judged feet first, by its rebound
//! against its impact speed, by what touches the ground and by when the robot is at rest
//! standing; the compliant landing law lands where holding the pose stiffly rebounds.

mod common;

use astrodog_env::touchdown::landing_pose;
use astrodog_env::{
    run_episode, run_stepper, CompliantLanding, Controller, Episode, EpisodeSummary, FrameSink,
    RewardConfig, ScriptController, StepRecord, Stepper, TouchdownSummary,
};
use astrodog_sim::{Fidelity, Phase, Scenario, Script, Sim};
use astrodog_train::PolicyController;
use common::{astrodog, cli_trajectory, repo, robot, tmp_in};
use rayon::prelude::*;

/// A drop in the landing pose (the stance, splayed), `gap_m` above level ground, at
/// `down_mps`.
fn drop(down_mps: f64, gap_m: f64) -> Scenario {
    let q = landing_pose();
    let stance: String = ["FL", "FR", "RL", "RR"]
        .iter()
        .enumerate()
        .map(|(i, l)| {
            format!(
                "{l}_hip_joint = {}\n{l}_thigh_joint = {}\n{l}_calf_joint = {}\n",
                q[3 * i],
                q[3 * i + 1],
                q[3 * i + 2]
            )
        })
        .collect();
    let (standing, _) = robot().standing_heights(&q);
    let height = -standing - gap_m;
    Scenario::from_toml(
        &format!(
            "name = \"drop\"\nduration_s = 8.0\ngravity_mps2 = [0.0, 0.0, -0.05]\n\
             [initial]\nbase_velocity_mps = [0.0, 0.0, {}]\n[initial.joints]\n{stance}\
             [ground]\nheight_m = {height}\n",
            -down_mps
        ),
        "drop",
    )
    .expect("scenario")
}

fn land(sc: &Scenario, controller: &mut dyn Controller, fidelity: Fidelity) -> EpisodeSummary {
    let robot = robot();
    let sim = sc.build_sim(&robot, Some(fidelity)).expect("sim");
    let mut ep = Episode::new(sim, sc.clone());
    run_episode(&mut ep, controller, RewardConfig::default(), &mut []).expect("episode")
}

fn stiff(sc: &Scenario) -> ScriptController {
    let hold = sc.initial_joints(&robot()).expect("joints");
    ScriptController::new(Script::from_toml("", "hold").unwrap(), hold, "hold")
}

fn touchdown(s: &EpisodeSummary) -> &TouchdownSummary {
    s.touchdown.as_ref().expect("the robot touched the ground")
}

#[test]
fn the_compliant_law_lands_where_holding_the_pose_stiffly_rebounds() {
    for down in [0.1, 0.3, 0.5] {
        let sc = drop(down, 0.02);
        let soft = land(&sc, &mut CompliantLanding::default(), Fidelity::Fast);
        let t = touchdown(&soft);
        // free fall to the contact: v0 + g t, not computed by rapier
        let expected = down + 0.05 * t.contact_s;
        assert!(
            (t.impact_speed_mps - expected).abs() < 0.01 * expected,
            "impact at {} m/s, free fall says {expected}",
            t.impact_speed_mps
        );
        assert!(t.feet_first && t.first_links.len() == 4, "{t:?}");
        assert!(t.landed, "{down} m/s: {t:?}");
        assert!(
            t.max_rebound_speed_mps <= 0.2 * t.impact_speed_mps,
            "{down} m/s: {t:?}"
        );
        assert!(t.rest_after_s.is_some_and(|r| r <= 10.0), "{t:?}");
        // the drive's full stiffness is a spring: the trunk leaves the ground again
        let hard = land(&sc, &mut stiff(&sc), Fidelity::Fast);
        let h = touchdown(&hard);
        assert!(
            h.max_rebound_speed_mps > 0.2 * h.impact_speed_mps && !h.landed,
            "{down} m/s, stiff: {h:?}"
        );
    }
}

#[test]
fn a_robot_that_tips_onto_its_hips_or_never_comes_down_has_not_landed() {
    // the nominal pose has its feet 15 cm behind the hips: held stiffly, the landing
    // pitches the trunk over its front feet onto its hips
    let text = "name = \"tip\"\nduration_s = 12.0\ngravity_mps2 = [0.0, 0.0, -0.05]\n\
                [initial]\nbase_velocity_mps = [0.0, 0.0, -0.2]\n[ground]\nheight_m = -0.235\n";
    let sc = Scenario::from_toml(text, "tip").unwrap();
    let s = land(&sc, &mut stiff(&sc), Fidelity::Fast);
    let t = touchdown(&s);
    assert!(t.feet_first, "{t:?}");
    assert!(t.body_contact_steps > 0 && !t.landed, "{t:?}");
    // the zero policy flies in the nominal pose too; the landing law that takes over at
    // the contact moves the feet out under the hips and lands it (measured: rebound 10
    // %, at rest 9.0 s after the contact; with the feet straight under the hips it
    // rebounded 15 % and came to rest only after 10.9 s)
    let mut zero = astrodog_env::ZeroPolicy::new(&robot());
    let s = land(&sc, &mut zero, Fidelity::Fast);
    let t = touchdown(&s);
    assert!(t.landed, "{t:?}");
    // a ground it never reaches: no touchdown to judge
    let far = Scenario::from_toml(&text.replace("-0.235", "-50.0"), "far").unwrap();
    let s = land(&far, &mut zero, Fidelity::Fast);
    assert_eq!(s.touchdown, None);
}

#[test]
fn the_public_landing_set_lands_in_both_fidelities() {
    let files = common::files("tests/scenarios/eval/landing", "toml");
    assert_eq!(files.len(), 50);
    for fidelity in [Fidelity::Fast, Fidelity::Accurate] {
        let landed = files
            .par_iter()
            .filter(|f| {
                let sc = Scenario::from_file(f).unwrap();
                let s = land(&sc, &mut CompliantLanding::default(), fidelity);
                s.touchdown.is_some_and(|t| t.landed)
            })
            .count();
        // issue 11's bar for whole hops: 90 % land and come to rest upright
        assert!(landed >= 45, "{fidelity:?}: {landed} of 50 landed");
    }
}

#[test]
fn run_and_eval_report_the_touchdown() {
    let sc = repo("tests/scenarios/eval/landing/landing_s0_000.toml");
    let sc = sc.to_str().unwrap();
    let out = tmp_in("landing", "run.json");
    let file = cli_trajectory(&["run", "--scenario", sc, "--policy", "landing"], &out);
    let t = &file["summary"]["touchdown"];
    assert_eq!(t["landed"], true, "{t}");
    let frames = file["frames"].as_array().unwrap();
    assert_eq!(frames[0]["phase"], "flight");
    assert_eq!(frames.last().unwrap()["phase"], "rest");
    assert!(t["impact_speed_mps"].as_f64().unwrap() > 0.1, "{t}");
    let eval = astrodog(&["eval", "--policy", "landing", "--scenario", sc, "--json"]);
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert_eq!(report["landed_rate"], 1.0, "{report}");
    // a scenario without a ground has no touchdown to report
    let free = astrodog(&[
        "eval",
        "--policy",
        "landing",
        "--scenario",
        repo("tests/scenarios/pitch30_2s.toml").to_str().unwrap(),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_slice(&free.stdout).unwrap();
    assert!(report.get("landed_rate").is_none(), "{report}");
}

/// The phases of an episode's frames, each once, in order.
struct Phases(Vec<Phase>);

impl FrameSink for Phases {
    fn frame(&mut self, _: &Sim, rec: &StepRecord<'_>) -> astrodog_sim::Result<()> {
        let p = rec.frame.ground.as_ref().expect("a ground").phase;
        if self.0.last() != Some(&p) {
            self.0.push(p);
        }
        Ok(())
    }
}

#[test]
fn the_touchdown_comes_when_free_fall_says() {
    // from rest 0.3 m above the ground, legs held in the stance: the ballistic
    // prediction the stepper makes at the start against rapier's first contact
    let sc = drop(0.0, 0.3);
    let robot = robot();
    let stepper = Stepper::new(
        sc.build_sim(&robot, None).unwrap(),
        sc.clone(),
        RewardConfig::default(),
        1,
    );
    // sqrt(2 h / g) for the 0.3 m the centre of mass falls
    let analytic = (2.0 * 0.3 / 0.05f64).sqrt();
    assert!(
        (stepper.landing_s() - analytic).abs() < 1e-6,
        "predicted {} s, free fall {analytic} s",
        stepper.landing_s()
    );
    let s = land(&sc, &mut CompliantLanding::default(), Fidelity::Fast);
    let t = touchdown(&s);
    assert!(
        (t.contact_s - analytic).abs() <= 2.0 / sc.control_hz,
        "first contact at {} s, predicted {analytic} s",
        t.contact_s
    );
}

#[test]
fn a_whole_flight_rights_the_robot_and_lands_it() {
    // the robust policy flies (it observes the time left to the predicted touchdown and
    // steers its landing hold into the stance), the landing law takes over at the
    // first contact
    let robot = robot();
    let sc = Scenario::from_file(repo("tests/scenarios/flight_landing.toml")).unwrap();
    let mut policy =
        PolicyController::load(&repo("policies/robust.stage3.safetensors"), &robot, &sc).unwrap();
    let mut stepper = Stepper::for_controller(
        sc.build_sim(&robot, None).unwrap(),
        sc.clone(),
        RewardConfig::default(),
        &policy,
    );
    let predicted = stepper.landing_s();
    let mut phases = Phases(Vec::new());
    let s = run_stepper(&mut stepper, &mut policy, &mut [&mut phases]).unwrap();
    let t = touchdown(&s);
    assert_eq!(
        phases.0,
        [Phase::Flight, Phase::Landing, Phase::Rest],
        "{t:?}"
    );
    assert!(
        (t.contact_s - predicted).abs() < 0.2,
        "touchdown at {} s, predicted {predicted} s",
        t.contact_s
    );
    let worst = t
        .error_at_contact_deg
        .iter()
        .fold(0.0f64, |a, b| a.max(b.abs()));
    assert!(worst < 10.0, "{t:?}");
    assert!(t.landed, "{t:?}");
}
