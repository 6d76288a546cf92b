//! The command line as outside scripts use it: DESIGN.md's contracts and clear errors.

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::{astrodog, cli_trajectory, repo};

fn tmp(name: &str) -> PathBuf {
    common::tmp_in("cli", name)
}

fn write(name: &str, text: &str) -> String {
    let p = tmp(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// Asserts a clean failure: non-zero exit, one line on stderr naming `needle`, no panic.
fn fails_with(args: &[&str], needle: &str) {
    let out = astrodog(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} succeeded");
    assert_ne!(out.status.code(), Some(101), "{args:?} panicked: {err}");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{args:?}: not one line: {err}"
    );
    assert!(err.starts_with("error: "), "{args:?}: {err}");
    assert!(
        err.to_lowercase().contains(&needle.to_lowercase()),
        "{args:?}: {err:?} does not mention {needle:?}"
    );
}

#[test]
fn run_writes_the_trajectory_contract() {
    let out = tmp("pitch.json");
    let v = cli_trajectory(
        &[
            "run",
            "--scenario",
            "tests/scenarios/cat_righting.toml",
            "--script",
            "tests/scenarios/scripts/cat_righting.toml",
        ],
        &out,
    );
    assert_eq!(v["format"], "astrodog-trajectory/1");
    assert_eq!(v["control_hz"], 240.0);
    let names: Vec<&str> = v["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(names, astrodog_sim::JOINT_NAMES.to_vec());
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(
        frames.len(),
        8 * 240 + 1,
        "one frame per control step, the first at t = 0"
    );
    assert_eq!(frames[0]["t"], 0.0);
    for (i, f) in frames.iter().enumerate().step_by(101) {
        assert!((f["t"].as_f64().unwrap() - i as f64 / 240.0).abs() < 1e-9);
        for (key, len) in [
            ("base_pos", 3),
            ("quat_wxyz", 4),
            ("euler_deg", 3),
            ("q", 12),
            ("qd", 12),
            ("tau", 12),
        ] {
            assert_eq!(f[key].as_array().map(|a| a.len()), Some(len), "{key}");
        }
        assert!(f["self_collisions"].is_array());
        assert!(f["reward"]["total"].is_number());
        let q = f["quat_wxyz"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap().powi(2))
            .sum::<f64>();
        assert!((q - 1.0).abs() < 1e-6, "unit quaternion");
    }
    let last = frames.last().unwrap();
    assert!(
        last["euler_deg"][1].as_f64().unwrap() < -20.0,
        "the script pitches the trunk"
    );
    assert!(v["summary"]["final_error_deg"].is_array());
}

#[test]
fn run_defaults_to_the_zero_policy_and_accepts_fidelity() {
    let out = tmp("zero.json");
    let o = astrodog(&[
        "run",
        "--scenario",
        "tests/scenarios/roll.toml",
        "--policy",
        "zero",
        "--fidelity",
        "accurate",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let last = v["frames"].as_array().unwrap().last().unwrap().clone();
    // the zero policy holds the nominal pose: no motion, no rotation
    assert!((last["euler_deg"][0].as_f64().unwrap() - 90.0).abs() < 0.01);
    assert_eq!(v["summary"]["success"], false);
}

#[test]
fn bench_json_reports_steps_per_second() {
    let o = astrodog(&["bench", "--json", "--seconds", "0.25"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.trim().lines().count(), 1, "one JSON object");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert!(v["steps_per_s"].as_f64().unwrap() > 0.0);
    assert!(v["steps_per_s_no_self_collision"].as_f64().unwrap() > 0.0);
    assert!(v["max_attitude_error_deg"].as_f64().unwrap() >= 0.0);
    assert!(v["curve"].as_array().unwrap().len() >= 8);
    // on the ground: standing all the time on it, the whole jump part of the time
    let ground = v["ground"].as_array().unwrap();
    assert_eq!(ground.len(), 3, "{ground:?}");
    assert!(ground
        .iter()
        .all(|g| g["steps_per_s"].as_f64().unwrap() > 0.0));
    assert_eq!(ground[0]["on_ground_share"].as_f64(), Some(1.0));
    let jump = ground[2]["on_ground_share"].as_f64().unwrap();
    assert!(jump > 0.0 && jump < 1.0, "{jump}");
}

#[test]
fn bad_robot_files_fail_cleanly() {
    let sc = "tests/scenarios/pitch.toml";
    let out = tmp("x.json");
    let out = out.to_str().unwrap();
    fails_with(
        &[
            "run",
            "--scenario",
            sc,
            "--urdf",
            "/nonexistent/robot.urdf",
            "--out",
            out,
        ],
        "cannot read",
    );
    let bad = write("bad.urdf", "<robot name='a1'><link name='trunk'>");
    fails_with(
        &["run", "--scenario", sc, "--urdf", &bad, "--out", out],
        "malformed URDF",
    );
    let a1 = std::fs::read_to_string(repo("urdf/a1.urdf")).unwrap();
    let eleven = write(
        "eleven.urdf",
        &a1.replace(
            "\"RR_calf_joint\" type=\"revolute\"",
            "\"RR_calf_joint\" type=\"fixed\"",
        ),
    );
    fails_with(
        &["run", "--scenario", sc, "--urdf", &eleven, "--out", out],
        "12 revolute joints",
    );
    let renamed = write(
        "renamed.urdf",
        &a1.replace("FL_hip_joint", "front_left_hip"),
    );
    fails_with(
        &["run", "--scenario", sc, "--urdf", &renamed, "--out", out],
        "FL_hip_joint",
    );
}

#[test]
fn bad_scenarios_fail_cleanly() {
    let out = tmp("x.json");
    let out = out.to_str().unwrap();
    let base = std::fs::read_to_string(repo("tests/scenarios/pitch.toml")).unwrap();
    let cases = [
        (
            "types",
            base.replace("duration_s = 8.0", "duration_s = \"eight\""),
            "duration_s",
        ),
        (
            "unknown",
            base.replace("planar = false", "planar = false\nwind = 3"),
            "unknown field",
        ),
        (
            "range",
            base.replace(
                "attitude_deg = [0.0, 140.0, 0.0]",
                "attitude_deg = [0.0, 240.0, 0.0]",
            ),
            "within [-180, 180]",
        ),
        (
            "nan",
            base.replace("duration_s = 8.0", "duration_s = nan"),
            "duration_s",
        ),
        (
            "nan gravity",
            base.replace("[0.0, 0.0, -0.05]", "[0.0, nan, -0.05]"),
            "gravity",
        ),
        (
            "joint",
            base.replace("[target]", "joints = { FL_knee = 0.1 }\n\n[target]"),
            "unknown joint",
        ),
        (
            "joint range",
            base.replace("[target]", "joints = { FL_calf_joint = 0.5 }\n\n[target]"),
            "outside its range",
        ),
        (
            "rate",
            base.replace("control_hz = 240.0", "control_hz = -1.0"),
            "control_hz",
        ),
    ];
    for (name, text, needle) in cases {
        let p = write(&format!("{}.toml", name.replace(' ', "_")), &text);
        fails_with(&["run", "--scenario", &p, "--out", out], needle);
    }
    fails_with(
        &["run", "--scenario", "/nonexistent.toml", "--out", out],
        "cannot read",
    );
    fails_with(
        &[
            "run",
            "--scenario",
            "tests/scenarios/pitch.toml",
            "--fidelity",
            "ultra",
            "--out",
            out,
        ],
        "fidelity",
    );
}

#[test]
fn bad_scripts_and_policies_fail_cleanly() {
    let out = tmp("x.json");
    let out = out.to_str().unwrap();
    let sc = "tests/scenarios/pitch.toml";
    let unknown = write(
        "unknown_joint_script.toml",
        "[[joint]]\nname = \"FL_elbow\"\noffset = 0.0\n",
    );
    fails_with(
        &["run", "--scenario", sc, "--script", &unknown, "--out", out],
        "unknown joint",
    );
    let nan = write(
        "nan_script.toml",
        "[[joint]]\nname = \"FL_hip_joint\"\noffset = nan\n",
    );
    fails_with(
        &["run", "--scenario", sc, "--script", &nan, "--out", out],
        "finite",
    );
    fails_with(
        &[
            "run",
            "--scenario",
            sc,
            "--policy",
            "/nonexistent/policy.safetensors",
            "--out",
            out,
        ],
        "cannot read policy",
    );
    let corrupt = write("corrupt.safetensors", "this is not a policy");
    fails_with(
        &["run", "--scenario", sc, "--policy", &corrupt, "--out", out],
        "corrupt policy",
    );
    fails_with(
        &[
            "run",
            "--scenario",
            sc,
            "--out",
            "/nonexistent/dir/out.json",
        ],
        "cannot write",
    );
}

#[test]
fn a_failed_run_leaves_no_partial_file() {
    let out = tmp("partial.json");
    let _ = std::fs::remove_file(&out);
    let unknown = write(
        "unknown2.toml",
        "[[joint]]\nname = \"FL_elbow\"\noffset = 0.0\n",
    );
    let o = astrodog(&[
        "run",
        "--scenario",
        "tests/scenarios/pitch.toml",
        "--script",
        &unknown,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(!out.exists());
    assert!(!out.with_extension("json.partial").exists());
}

#[test]
fn train_writes_a_policy_that_run_and_eval_load_and_refuse_where_it_does_not_fit() {
    let dir = tmp("train");
    let scenario = repo("tests/scenarios/pitch30_2s.toml");
    let cfg = format!(
        "[task]\nscenario = {:?}\ninitial_attitude_deg = {{ pitch = [25.0, 35.0] }}\n\n[ppo]\nminibatch_size = 48\nepochs = 1\n\n[run]\ntotal_steps = 96\nbatch_steps = 96\nenvs = 4\nseed = 1\n",
        scenario.display().to_string()
    );
    let cfg_path = write("tiny.train.toml", &cfg);
    let out = dir.with_extension("run");
    let o = astrodog(&[
        "train",
        "--config",
        &cfg_path,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "policy.safetensors",
        "checkpoint.safetensors",
        "metrics.csv",
        "training_curve.png",
    ] {
        assert!(out.join(f).exists(), "{f} written");
    }
    let policy = out.join("policy.safetensors");
    let policy = policy.to_str().unwrap();
    let traj = tmp("policy.json");
    let o = astrodog(&[
        "run",
        "--scenario",
        "tests/scenarios/pitch30_2s.toml",
        "--policy",
        policy,
        "--out",
        traj.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = astrodog(&[
        "eval",
        "--policy",
        policy,
        "--scenario",
        "tests/scenarios/pitch30_2s.toml",
        "--episodes",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"].as_array().unwrap().len(), 2);
    assert!(v["success_rate"].as_f64().is_some());
    assert!(v["episodes"][0]["max_error_deg"].is_array());
    // trained at 20 Hz: a 240 Hz scenario is refused
    fails_with(
        &[
            "run",
            "--scenario",
            "tests/scenarios/pitch.toml",
            "--policy",
            policy,
            "--out",
            traj.to_str().unwrap(),
        ],
        "20 Hz",
    );
    fails_with(
        &[
            "train",
            "--config",
            &write(
                "bad.train.toml",
                &cfg.replace("envs = 4", "envs = 4\nwind = 1"),
            ),
            "--out",
            out.to_str().unwrap(),
        ],
        "unknown field",
    );
    fails_with(
        &[
            "train",
            "--config",
            &cfg_path,
            "--out",
            dir.join("none").to_str().unwrap(),
            "--resume",
        ],
        "no checkpoint",
    );
}

#[test]
fn eval_runs_a_set_and_reports_the_success_rate() {
    let o = astrodog(&[
        "eval",
        "--policy",
        "zero",
        "--scenario",
        "tests/scenarios/eval/pitch",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let eps = v["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 15, "pitch -140..140 in steps of 20");
    // the zero policy holds still: only the level start succeeds
    assert!((v["success_rate"].as_f64().unwrap() - 1.0 / 15.0).abs() < 1e-9);
}

/// A tiny training config on the 20 Hz pitch scenario.
fn tiny_train_config(name: &str, run: &str) -> String {
    let scenario = repo("tests/scenarios/pitch30_2s.toml");
    write(
        name,
        &format!(
            "[task]\nscenario = {:?}\ninitial_attitude_deg = {{ pitch = [25.0, 35.0] }}\n\n[ppo]\nminibatch_size = 48\nepochs = 1\n\n[run]\n{run}\nenvs = 4\nseed = 1\n",
            scenario.display().to_string()
        ),
    )
}

#[test]
fn train_refuses_a_folder_holding_a_run_and_force_moves_it_aside() {
    let cfg = tiny_train_config("keep.train.toml", "total_steps = 96\nbatch_steps = 96");
    let out = tmp("keep-run");
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(out.with_file_name("keep-run.old-1"));
    let args = ["train", "--config", &cfg, "--out", out.to_str().unwrap()];
    let o = astrodog(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let metrics = std::fs::read(out.join("metrics.csv")).unwrap();
    fails_with(&args, "--resume");
    fails_with(&args, "--force");
    assert_eq!(
        std::fs::read(out.join("metrics.csv")).unwrap(),
        metrics,
        "untouched"
    );
    let o = astrodog(&[&args[..], &["--force"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let aside = out.with_file_name("keep-run.old-1");
    assert_eq!(
        std::fs::read(aside.join("metrics.csv")).unwrap(),
        metrics,
        "moved, not deleted"
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("keep-run.old-1"));
}

/// Starts `astrodog train` in the background.
fn spawn_train(cfg: &str, out: &std::path::Path) -> std::process::Child {
    let _ = std::fs::remove_dir_all(out);
    Command::new(env!("CARGO_BIN_EXE_astrodog"))
        .args(["train", "--config", cfg, "--out", out.to_str().unwrap()])
        .current_dir(repo(""))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("binary runs")
}

/// Waits until the run's metrics.csv has `lines` lines (the header is the first).
fn wait_for_metrics(child: &mut std::process::Child, out: &std::path::Path, lines: usize) {
    loop {
        let n = std::fs::read_to_string(out.join("metrics.csv")).map_or(0, |t| t.lines().count());
        if n >= lines {
            return;
        }
        assert!(child.try_wait().unwrap().is_none(), "training ended early");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

fn signal(child: &std::process::Child, sig: &str, times: usize) {
    let pid = child.id();
    let cmd = vec![format!("kill -{sig} {pid}"); times].join("; ");
    assert!(Command::new("sh")
        .args(["-c", &cmd])
        .status()
        .unwrap()
        .success());
}

#[test]
fn sigterm_saves_a_checkpoint_like_ctrl_c() {
    let cfg = tiny_train_config(
        "term.train.toml",
        "total_steps = 960000\nbatch_steps = 96\ncheckpoint_every = 100000",
    );
    let out = tmp("term-run");
    let mut child = spawn_train(&cfg, &out);
    wait_for_metrics(&mut child, &out, 2);
    signal(&child, "TERM", 1);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("stopped at"), "{err}");
    assert!(out.join("checkpoint.safetensors").exists(), "{err}");
}

#[test]
fn a_second_ctrl_c_stops_training_at_once() {
    use std::io::BufRead;
    let cfg = tiny_train_config(
        "int.train.toml",
        "total_steps = 960000\nbatch_steps = 19200\ncheckpoint_every = 100000",
    );
    let out = tmp("int-run");
    let mut child = spawn_train(&cfg, &out);
    wait_for_metrics(&mut child, &out, 1);
    signal(&child, "INT", 1);
    // a second signal sent before the first is handled would merge with it
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    while !seen.contains("stopping after this update") {
        assert!(err.read_line(&mut seen).unwrap() > 0, "{seen}");
    }
    signal(&child, "INT", 1);
    let status = child.wait().unwrap();
    std::io::Read::read_to_string(&mut err, &mut seen).unwrap();
    assert_eq!(status.code(), Some(130), "{seen}");
    assert!(seen.contains("at once"), "{seen}");
    assert!(!out.join("checkpoint.safetensors").exists(), "{seen}");
}

#[test]
fn a_busy_address_is_reported_once() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let args = ["serve", "--addr", &addr];
    fails_with(&args, "in use");
    let err = String::from_utf8_lossy(&astrodog(&args).stderr).to_lowercase();
    assert_eq!(err.matches("in use").count(), 1, "{err}");
}

#[test]
fn eval_never_prints_a_negative_zero_time() {
    let o = astrodog(&[
        "eval",
        "--policy",
        "zero",
        "--scenario",
        "tests/scenarios/pitch.toml",
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("0.00 s on average"), "{text}");
    assert!(!text.contains("-0.00"), "{text}");
}

#[test]
fn export_writes_an_onnx_model_and_refuses_bad_inputs_in_one_line() {
    let out = tmp("pitch.onnx");
    let o = astrodog(&[
        "export",
        "--policy",
        "policies/pitch.safetensors",
        "--onnx",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&out).unwrap();
    // a protobuf ModelProto: field 1 (ir_version, varint 8) first, the graph's tensor
    // names and the policy header inside
    assert_eq!(&bytes[..2], &[0x08, 8]);
    let text = String::from_utf8_lossy(&bytes);
    for needle in [
        "actor.0.weight",
        "obs_mean",
        "Gemm",
        "Tanh",
        "decimation",
        "FL_hip_joint",
    ] {
        assert!(text.contains(needle), "{needle} in the model");
    }
    fails_with(
        &[
            "export",
            "--policy",
            "no/such.safetensors",
            "--onnx",
            out.to_str().unwrap(),
        ],
        "no/such.safetensors",
    );
    let junk = write("junk.safetensors", "not a policy");
    fails_with(
        &["export", "--policy", &junk, "--onnx", out.to_str().unwrap()],
        "junk.safetensors",
    );
    fails_with(
        &[
            "export",
            "--policy",
            "policies/pitch.safetensors",
            "--onnx",
            "/no/such/dir/p.onnx",
        ],
        "/no/such/dir",
    );
}
