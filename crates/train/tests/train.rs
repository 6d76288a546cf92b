//! The training loop's promises: bad configs are refused before any work, a resumed run
//! continues exactly, the same seed gives the same run, and checkpoints are checked.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use astrodog_sim::Robot;
use astrodog_train::{
    read_metrics, snapshot_path, train, PolicyController, TrainConfig, TrainError, TrainOptions,
};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("astrodog-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A tiny config beside the repository's scenarios: 4 envs x 24 steps per update.
fn tiny_config(dir: &Path, extra: &str) -> PathBuf {
    let scenario = repo("tests/scenarios/pitch30_2s.toml");
    let text = format!(
        "[task]\nscenario = {:?}\ninitial_attitude_deg = {{ pitch = [25.0, 35.0] }}\ninitial_joint_noise_rad = 0.05\n\n[ppo]\nminibatch_size = 48\nepochs = 2\n\n[run]\ntotal_steps = 288\nbatch_steps = 96\nenvs = 4\nthreads = 2\nseed = 3\ncheckpoint_every = 1\n{extra}",
        scenario.display().to_string()
    );
    let p = dir.join("tiny.train.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn run(
    config: &Path,
    out: &Path,
    steps: Option<u64>,
    resume: bool,
) -> Result<astrodog_train::TrainSummary, TrainError> {
    let opts = TrainOptions {
        config: config.to_path_buf(),
        steps,
        out: out.to_path_buf(),
        resume,
        force: false,
    };
    train(&opts, &Robot::a1(), &AtomicBool::new(false), &mut |_, _| {})
}

/// Metrics without the columns that measure time.
fn learning_columns(out: &Path) -> Vec<(u64, u64, f64, f64, f64, f64)> {
    read_metrics(out)
        .iter()
        .map(|r| {
            (
                r.update,
                r.steps,
                r.mean_return,
                r.policy_loss,
                r.value_loss,
                r.entropy,
            )
        })
        .collect()
}

fn actions(policy: &Path) -> Vec<f64> {
    let robot = Robot::a1();
    let sc = astrodog_sim::Scenario::from_file(repo("tests/scenarios/pitch30_2s.toml")).unwrap();
    let mut c = PolicyController::load(policy, &robot, &sc).unwrap();
    let sim = sc.build_sim(&robot, None).unwrap();
    let mut stepper = astrodog_env::Stepper::new(sim, sc, Default::default(), 1);
    let sensed = stepper.sensed().clone();
    astrodog_env::Controller::targets(&mut c, &sensed).to_vec()
}

#[test]
fn a_resumed_run_continues_exactly_and_a_seed_repeats_its_run() {
    let dir = tmp("resume");
    let cfg = tiny_config(&dir, "");
    let straight = dir.join("straight");
    let s = run(&cfg, &straight, None, false).unwrap();
    assert_eq!((s.updates, s.steps), (3, 288));
    let split = dir.join("split");
    run(&cfg, &split, Some(192), false).unwrap();
    assert_eq!(read_metrics(&split).len(), 2);
    let s = run(&cfg, &split, None, true).unwrap();
    assert_eq!(s.updates, 3);
    assert_eq!(
        learning_columns(&straight),
        learning_columns(&split),
        "resume continues exactly"
    );
    assert_eq!(
        actions(&straight.join("policy.safetensors")),
        actions(&split.join("policy.safetensors"))
    );
    let again = dir.join("again");
    run(&cfg, &again, None, false).unwrap();
    assert_eq!(
        learning_columns(&straight),
        learning_columns(&again),
        "same seed, same run"
    );
}

#[test]
fn bad_configs_and_foreign_checkpoints_are_refused() {
    let dir = tmp("refuse");
    for (extra, needle) in [
        ("wind = 3\n", "unknown field"),
        ("reward_scale = -1.0\n", "reward_scale"),
        ("init_log_std = -1.6\n", "init_log_std needs init_policy"),
    ] {
        let cfg = tiny_config(&dir, extra);
        let err = TrainConfig::load(&cfg).unwrap_err().to_string();
        assert!(err.contains(needle), "{err}");
    }
    let cfg = tiny_config(&dir, "");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, text.replace("envs = 4", "envs = 5")).unwrap();
    assert!(TrainConfig::load(&cfg)
        .unwrap_err()
        .to_string()
        .contains("multiple of envs"));

    let cfg = tiny_config(&dir, "");
    let out = dir.join("run");
    run(&cfg, &out, Some(96), false).unwrap();
    // the same settings with a comment added, the layout changed and snapshots asked
    // for (what is written, not what is learned) resume it
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(
        &cfg,
        format!(
            "# a note\n{}snapshot_every = 1\n",
            text.replace("seed = 3", "seed    = 3 # same")
        ),
    )
    .unwrap();
    let resumed = run(&cfg, &out, Some(192), true).unwrap();
    assert_eq!(resumed.steps, 192);
    assert!(snapshot_path(&out, 2).exists());
    // another config cannot resume this checkpoint
    let other = tiny_config(&dir, "");
    std::fs::write(
        &other,
        std::fs::read_to_string(&other)
            .unwrap()
            .replace("seed = 3", "seed = 4"),
    )
    .unwrap();
    let err = run(&other, &out, None, true).unwrap_err().to_string();
    assert!(
        err.contains("another training config") || err.contains("config"),
        "{err}"
    );
    // a damaged checkpoint is refused
    let ck = out.join("checkpoint.safetensors");
    let mut bytes = std::fs::read(&ck).unwrap();
    let n = bytes.len();
    bytes[n - 10] ^= 0xff;
    std::fs::write(&ck, bytes).unwrap();
    assert!(run(&cfg, &out, None, true).is_err());
    // resuming where there is no checkpoint
    assert!(run(&cfg, &dir.join("empty"), None, true)
        .unwrap_err()
        .to_string()
        .contains("no checkpoint"));
}

/// Collects the PD targets in force at every frame.
struct Targets(Vec<[f64; 12]>);

impl astrodog_env::FrameSink for Targets {
    fn frame(
        &mut self,
        _: &astrodog_sim::Sim,
        rec: &astrodog_env::StepRecord<'_>,
    ) -> astrodog_sim::Result<()> {
        self.0.push(rec.frame.targets);
        Ok(())
    }
}

#[test]
fn a_decimated_policy_trains_in_control_steps_and_holds_its_targets() {
    let dir = tmp("decimation");
    let cfg = tiny_config(&dir, "");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[ppo]", "decimation = 4\n\n[ppo]");
    std::fs::write(&cfg, &text).unwrap();
    let out = dir.join("run");
    run(&cfg, &out, None, false).unwrap();
    // 96 control steps per update are 4 envs x 6 decisions of 4 steps
    let steps: Vec<u64> = read_metrics(&out).iter().map(|r| r.steps).collect();
    assert_eq!(steps, [96, 192, 288]);
    let robot = Robot::a1();
    let sc = astrodog_sim::Scenario::from_file(repo("tests/scenarios/pitch30_2s.toml")).unwrap();
    let mut c = PolicyController::load(&out.join("policy.safetensors"), &robot, &sc).unwrap();
    assert_eq!(c.metadata()["decimation"], "4");
    let sim = sc.build_sim(&robot, None).unwrap();
    let mut ep = astrodog_env::Episode::new(sim, sc);
    let mut sink = Targets(Vec::new());
    astrodog_env::run_episode(&mut ep, &mut c, Default::default(), &mut [&mut sink]).unwrap();
    // frame i carries the targets chosen at step i - 1; new ones only every 4th step
    let t = &sink.0[1..];
    let changes: Vec<usize> = (1..t.len()).filter(|&i| t[i] != t[i - 1]).collect();
    assert!(!changes.is_empty(), "the policy moves the joints");
    assert!(changes.iter().all(|i| i % 4 == 0), "{changes:?}");
}

#[test]
fn a_policy_trained_with_a_landing_hold_holds_the_nominal_pose_in_every_command() {
    let dir = tmp("hold");
    let cfg = tiny_config(&dir, "");
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "[ppo]",
        "decimation = 4\nobserve_time_left = true\nhold_last_s = 0.5\nhold_pose = \"nominal\"\n\
         action_filter_s = 0.05\n\n[ppo]",
    );
    std::fs::write(&cfg, &text).unwrap();
    let out = dir.join("run");
    run(&cfg, &out, Some(96), false).unwrap();
    let robot = Robot::a1();
    let sc = astrodog_sim::Scenario::from_file(repo("tests/scenarios/pitch30_2s.toml")).unwrap();
    let policy = out.join("policy.safetensors");
    let mut c = PolicyController::load(&policy, &robot, &sc).unwrap();
    let meta = c.metadata();
    assert_eq!(
        (
            meta["hold_last_s"].as_str(),
            meta["hold_pose"].as_str(),
            meta["observe_time_left"].as_str(),
            meta["action_filter_s"].as_str()
        ),
        ("0.5", "nominal", "true", "0.05")
    );
    let sim = sc.build_sim(&robot, None).unwrap();
    let mut ep = astrodog_env::Episode::new(sim, sc.clone());
    let mut sink = Targets(Vec::new());
    astrodog_env::run_episode(&mut ep, &mut c, Default::default(), &mut [&mut sink]).unwrap();
    // the hold's start: half a second before the end; frame i carries the targets of
    // step i - 1
    let from = astrodog_env::hold_start(sc.num_steps(), sc.control_hz, 0.5);
    assert_eq!(from, sc.num_steps() - (0.5 * sc.control_hz) as usize);
    let nominal = robot.nominal_pose();
    assert!(
        sink.0[from + 1..].iter().all(|t| *t == nominal),
        "the nominal pose to the end"
    );
    assert!(
        sink.0[1..=from].iter().any(|t| *t != nominal),
        "the policy acts before it"
    );
    // through the command filter the drive's targets move at every step between the
    // decisions (every 4th), not in steps
    let t = &sink.0[1..=from];
    assert!(
        (5..t.len()).any(|i| i % 4 != 0 && t[i] != t[i - 1]),
        "the filter smooths the decisions"
    );
    // a file whose hold is not understood is refused, naming the key
    let bytes = std::fs::read(&policy).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(bytes[8..8 + n].to_vec()).unwrap();
    let edited = header.replace("\"hold_pose\":\"nominal\"", "\"hold_pose\":\"crouch\" ");
    assert_ne!(edited, header);
    let mut out = (n as u64).to_le_bytes().to_vec();
    out.extend(edited.as_bytes());
    out.extend(&bytes[8 + n..]);
    let bad = dir.join("bad.safetensors");
    std::fs::write(&bad, out).unwrap();
    let err = PolicyController::load(&bad, &robot, &sc)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("hold_pose"), "{err}");
}

#[test]
fn a_folder_holding_a_run_is_refused_unless_resumed_or_moved_aside() {
    let dir = tmp("keep");
    let cfg = tiny_config(&dir, "");
    let out = dir.join("run");
    run(&cfg, &out, Some(96), false).unwrap();
    let metrics = std::fs::read(out.join("metrics.csv")).unwrap();
    let checkpoint = std::fs::read(out.join("checkpoint.safetensors")).unwrap();
    let err = run(&cfg, &out, Some(96), false).unwrap_err().to_string();
    assert!(
        err.contains("--resume") && err.contains("--force") && !err.contains('\n'),
        "{err}"
    );
    assert_eq!(
        std::fs::read(out.join("metrics.csv")).unwrap(),
        metrics,
        "untouched"
    );
    let opts = TrainOptions {
        config: cfg.clone(),
        steps: Some(96),
        out: out.clone(),
        resume: false,
        force: true,
    };
    train(&opts, &Robot::a1(), &AtomicBool::new(false), &mut |_, _| {}).unwrap();
    let aside = dir.join("run.old-1");
    assert_eq!(std::fs::read(aside.join("metrics.csv")).unwrap(), metrics);
    assert_eq!(
        std::fs::read(aside.join("checkpoint.safetensors")).unwrap(),
        checkpoint
    );
    assert_eq!(read_metrics(&out).len(), 1, "a fresh run beside it");
    train(&opts, &Robot::a1(), &AtomicBool::new(false), &mut |_, _| {}).unwrap();
    assert!(
        dir.join("run.old-2").join("metrics.csv").exists(),
        "the next free name"
    );
}

#[test]
fn snapshots_keep_the_policy_of_every_nth_update() {
    let dir = tmp("snapshots");
    let cfg = tiny_config(&dir, "snapshot_every = 2\n");
    let out = dir.join("run");
    assert_eq!(run(&cfg, &out, None, false).unwrap().updates, 3);
    let mut kept: Vec<_> = std::fs::read_dir(out.join("snapshots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    kept.sort();
    assert_eq!(kept, ["policy.00002.safetensors"]);
    assert_eq!(
        snapshot_path(&out, 2),
        out.join("snapshots/policy.00002.safetensors")
    );
    // the snapshot is the policy a run stopped at that update ends with, and not the last
    let stopped = dir.join("stopped");
    run(&cfg, &stopped, Some(192), false).unwrap();
    let at_two = actions(&snapshot_path(&out, 2));
    assert_eq!(at_two, actions(&stopped.join("policy.safetensors")));
    assert_ne!(at_two, actions(&out.join("policy.safetensors")));
    // without the setting, nothing more is written
    let plain = dir.join("plain");
    run(&tiny_config(&dir, ""), &plain, None, false).unwrap();
    assert!(!plain.join("snapshots").exists());
}

/// A shipped scenario with `planar` switched.
fn switched(scenario: &str, dir: &Path) -> astrodog_sim::Scenario {
    let text = std::fs::read_to_string(repo(scenario)).unwrap();
    let text = if text.contains("planar = true") {
        text.replace("planar = true", "planar = false")
    } else {
        text.replace("planar = false", "planar = true")
    };
    let p = dir.join("switched.toml");
    std::fs::write(&p, text).unwrap();
    astrodog_sim::Scenario::from_file(&p).unwrap()
}

#[test]
fn planar_and_free_floating_policies_refuse_each_others_scenarios() {
    let dir = tmp("planar");
    let robot = Robot::a1();
    for (policy, scenario, kind) in [
        (
            "policies/airbearing.safetensors",
            "tests/scenarios/airbearing.toml",
            "free-floating",
        ),
        (
            "policies/pitch.safetensors",
            "tests/scenarios/pitch.toml",
            "planar",
        ),
    ] {
        let own = astrodog_sim::Scenario::from_file(repo(scenario)).unwrap();
        assert!(
            PolicyController::load(&repo(policy), &robot, &own).is_ok(),
            "{policy}"
        );
        let other = switched(scenario, &dir);
        assert_eq!(other.control_hz, own.control_hz, "same rate");
        let err = PolicyController::load(&repo(policy), &robot, &other)
            .err()
            .unwrap_or_else(|| panic!("{policy} ran on a {kind} scenario"))
            .to_string();
        assert!(err.contains(&format!("is {kind}")), "{err}");
    }
}

#[test]
fn a_run_with_a_stream_per_environment_is_the_same_on_any_number_of_threads() {
    let dir = tmp("threads");
    let text = std::fs::read_to_string(tiny_config(&dir, "")).unwrap();
    let config = |name: &str, threads: usize, extra: &str| {
        let p = dir.join(format!("{name}.train.toml"));
        let t = text.replace("threads = 2\n", &format!("threads = {threads}\n{extra}"));
        std::fs::write(&p, t).unwrap();
        p
    };
    let mut runs = Vec::new();
    for threads in [1, 2, 3] {
        let out = dir.join(format!("env{threads}"));
        run(
            &config(&format!("env{threads}"), threads, ""),
            &out,
            None,
            false,
        )
        .unwrap();
        runs.push((
            learning_columns(&out),
            actions(&out.join("policy.safetensors")),
        ));
    }
    assert_eq!(runs[0], runs[1], "1 and 2 threads");
    assert_eq!(runs[0], runs[2], "1 and 3 threads");
    // a stream per worker: the thread count changes the run
    let mut worker = Vec::new();
    for threads in [1, 2] {
        let out = dir.join(format!("worker{threads}"));
        let cfg = config(
            &format!("worker{threads}"),
            threads,
            "streams = \"worker\"\n",
        );
        run(&cfg, &out, None, false).unwrap();
        worker.push(learning_columns(&out));
    }
    assert_ne!(worker[0], worker[1]);
    assert_ne!(worker[0], runs[0].0, "the two schemes draw differently");
}

#[test]
fn a_clearance_ramp_starts_the_run_unpriced_and_prices_in_part_on_the_way() {
    let dir = tmp("ramp");
    // a margin wide enough that the nominal pose is priced
    let priced = "[reward]\nattitude_weights = [1.0, 1.0, 1.0]\nself_collision = -0.03\nmotor_reversal = -0.001\nclearance = -5.0\nclearance_m = 0.1\n";
    let losses = |name: &str, extra: &str| {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        let out = d.join("run");
        run(&tiny_config(&d, extra), &out, None, false).unwrap();
        learning_columns(&out)
            .iter()
            .map(|r| (r.3, r.4))
            .collect::<Vec<_>>()
    };
    let plain = losses("plain", "");
    let full = losses("full", priced);
    // 96 control steps per update: update 0 at 0, update 1 at half the weight
    let ramped = losses("ramped", &format!("{priced}clearance_ramp_steps = 192\n"));
    assert_ne!(full[0], plain[0], "the price acts on the first update");
    assert_eq!(ramped[0], plain[0], "a ramp's first update is unpriced");
    assert_ne!(ramped[1], plain[1], "and its second priced");
    assert_ne!(ramped[1], full[1], "in part");
}

#[test]
fn every_recipe_in_policies_loads_and_finds_the_policy_it_starts_from() {
    // a recipe's typo or a missing starting policy would otherwise surface only when
    // someone trains it, minutes or hours later
    let dir = repo("policies");
    let mut recipes: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".train.toml"))
        .collect();
    recipes.sort();
    assert!(recipes.len() >= 5, "the five shipped recipes at least");
    for p in &recipes {
        let loaded = TrainConfig::load(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        if let Some(init) = &loaded.config.run.init_policy {
            let from = dir.join(init);
            assert!(
                astrodog_ppo::Policy::load(&from).is_ok(),
                "{}: init_policy {} does not load",
                p.display(),
                from.display()
            );
        }
    }
}
