//! The learning loop end to end: a few minutes of PPO on a small task (pitch 30 deg to
//! level in 2 s, at 20 Hz) clearly beat the zero policy, judged on evaluated success.

mod common;

use std::path::Path;
use std::sync::atomic::AtomicBool;

use astrodog_env::{run_episode, Controller, Episode, RewardConfig, ZeroPolicy};
use astrodog_sim::Scenario;
use astrodog_train::{read_metrics, train, PolicyController, TrainOptions};
use common::{repo, robot};

fn evaluate(controller: &mut dyn Controller, starts: &[f64]) -> (usize, f64) {
    let robot = robot();
    let mut successes = 0;
    let mut worst = 0.0f64;
    for pitch in starts {
        let mut sc = Scenario::from_file(repo("tests/scenarios/pitch30_2s.toml")).unwrap();
        sc.initial.attitude_deg = [0.0, *pitch, 0.0];
        let sim = sc.build_sim(&robot, None).unwrap();
        let mut ep = Episode::new(sim, sc);
        let s = run_episode(&mut ep, controller, RewardConfig::default(), &mut []).unwrap();
        successes += usize::from(s.success == Some(true));
        worst = worst.max(s.final_error_deg[1].abs());
    }
    (successes, worst)
}

#[test]
fn a_few_minutes_of_ppo_clearly_beat_the_zero_policy() {
    let robot = robot();
    let out = std::env::temp_dir().join(format!("astrodog-learning-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let opts = TrainOptions {
        config: repo("tests/train/pitch30.train.toml"),
        steps: None,
        out: out.clone(),
        resume: false,
        force: false,
    };
    let summary =
        train(&opts, &robot, &AtomicBool::new(false), &mut |_, _| {}).expect("training runs");
    assert!(!summary.interrupted);
    let records = read_metrics(&out);
    assert_eq!(
        records.len() as u64,
        summary.updates,
        "one metrics row per update"
    );
    assert!(out.join("checkpoint.safetensors").exists());

    let starts = [25.0, 28.0, 30.0, 32.0, 35.0];
    let (zero_ok, zero_err) = evaluate(&mut ZeroPolicy::new(&robot), &starts);
    let sc = Scenario::from_file(repo("tests/scenarios/pitch30_2s.toml")).unwrap();
    let mut policy =
        PolicyController::load(Path::new(&summary.policy), &robot, &sc).expect("policy loads");
    let (ok, err) = evaluate(&mut policy, &starts);
    assert_eq!(zero_ok, 0, "the zero policy cannot turn the trunk");
    assert!(ok >= 4, "trained policy succeeds on {ok} of {} starts (final pitch error up to {err:.1} deg; zero policy {zero_err:.1})", starts.len());
    assert!(err < zero_err / 2.0);
    let _ = std::fs::remove_dir_all(&out);
}
