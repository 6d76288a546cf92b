//! `astrodog record`: a scripted scenario written as a Rerun recording and read back
//! with Rerun's own loader; bad inputs and outputs refused in one line.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use astrodog_record::{layout, LoadedRecording};
use common::{astrodog, astrodog_env, repo};

fn tmp(name: &str) -> PathBuf {
    common::tmp_in("record-cli", name)
}

/// The repository's cat-righting scenario, cut to `seconds` (a copy in a temp dir).
fn short_cat_righting(seconds: f64) -> PathBuf {
    shortened("cat_righting", seconds)
}

/// A scenario of `tests/scenarios/`, cut to `seconds` (a copy in a temp dir).
fn shortened(name: &str, seconds: f64) -> PathBuf {
    let text =
        std::fs::read_to_string(repo(&format!("tests/scenarios/{name}.toml"))).expect("read");
    let mut replaced = 0;
    let lines: Vec<String> = text
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("duration_s") {
                replaced += 1;
                format!("duration_s = {seconds:?}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert_eq!(replaced, 1, "one duration_s line");
    let p = tmp(&format!("{name}_{seconds}s.toml"));
    std::fs::write(&p, lines.join("\n")).expect("write");
    p
}

/// Asserts a clean failure: non-zero exit, one line on stderr naming `needle`, no panic.
fn fails_with(out: Output, what: &str, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{what} succeeded");
    assert_ne!(out.status.code(), Some(101), "{what} panicked: {err}");
    assert!(!err.contains("panicked"), "{what} panicked: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{what}: not one line: {err}"
    );
    assert!(err.starts_with("error: "), "{what}: {err}");
    assert!(
        err.to_lowercase().contains(&needle.to_lowercase()),
        "{what}: {err:?} does not mention {needle:?}"
    );
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn record_writes_a_recording_of_the_same_episode_as_run() {
    let seconds = 0.5;
    let scenario = short_cat_righting(seconds);
    let script = "tests/scenarios/scripts/cat_righting.toml";
    let rrd = tmp("cat.rrd");
    let o = astrodog(&[
        "record",
        "--scenario",
        s(&scenario),
        "--script",
        script,
        "--out",
        s(&rrd),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains(s(&rrd)));
    assert!(!tmp("cat.rrd.partial").exists());

    // the trajectory of `astrodog run` on the same inputs, frame by frame
    let json = tmp("cat.json");
    let o = astrodog(&[
        "run",
        "--scenario",
        s(&scenario),
        "--script",
        script,
        "--out",
        s(&json),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let traj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("read")).expect("json");
    let frames = traj["frames"].as_array().expect("frames");
    let hz = traj["control_hz"].as_f64().expect("control_hz");
    assert_eq!(frames.len() as f64, seconds * hz + 1.0);

    let r = LoadedRecording::open(&rrd).expect("rerun loads the recording");
    let n = frames.len() as i64;
    assert_eq!(r.step_range(), Some((0, n - 1)));
    let (t0, t1) = r.sim_time_range_s().expect("sim_time");
    let last_t = frames[frames.len() - 1]["t"].as_f64().expect("t");
    assert!(t0.abs() < 1e-9 && (t1 - last_t).abs() < 1e-6, "{t0}..{t1}");
    let paths = r.entity_paths();
    for p in [
        "/robot/trunk",
        "/robot/trunk/visual",
        "/robot/trunk/FL_hip/FL_thigh/FL_calf/FL_foot",
        "/robot/trunk/RR_hip/RR_thigh/RR_calf/collision",
        "/attitude/pitch/actual",
        "/attitude/pitch/target",
        "/joints/torque/RL_calf_joint",
        "/reward/total",
        "/self_collision/pairs",
    ] {
        assert!(paths.iter().any(|q| q == p), "no {p} in {paths:?}");
    }
    for (k, axis) in layout::AXES.iter().enumerate() {
        let got = r.scalars(&format!("/attitude/{axis}/actual"));
        assert_eq!(got.len(), frames.len(), "{axis}");
        for (i, (step, v)) in got.iter().enumerate() {
            assert_eq!(*step, i as i64);
            let want = frames[i]["euler_deg"][k].as_f64().expect("euler");
            assert!((v - want).abs() < 1e-9, "{axis} at {i}: {v} vs {want}");
        }
    }
    let trunk = r.transforms("/robot/trunk");
    assert_eq!(trunk.len(), frames.len());
    assert_eq!(
        r.property("astrodog", "scenario_file").as_deref(),
        Some(s(&scenario))
    );
    assert_eq!(
        r.property("astrodog", "controller_file").as_deref(),
        Some(script)
    );
    let _ = std::fs::remove_file(&rrd);
    let _ = std::fs::remove_file(&json);
}

#[test]
fn a_landing_records_the_ground_its_contacts_force_phase_and_touchdown() {
    // a landing onto an 18 deg slope, flown by the compliant landing law
    let scenario = shortened("landing_slope", 3.0);
    let rrd = tmp("landing.rrd");
    let json = tmp("landing.json");
    for (cmd, out) in [("record", &rrd), ("run", &json)] {
        let o = astrodog(&[
            cmd,
            "--scenario",
            s(&scenario),
            "--policy",
            "landing",
            "--out",
            s(out),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let traj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("read")).expect("json");
    let frames = traj["frames"].as_array().expect("frames");
    let touchdown = &traj["summary"]["touchdown"];
    assert!(touchdown.is_object(), "the robot touched down: {touchdown}");

    let r = LoadedRecording::open(&rrd).expect("rerun loads the recording");
    let paths = r.entity_paths();
    for p in [
        "/robot/ground_plane",
        "/robot/ground_plane/grid",
        "/ground/force_n",
        "/ground/contacts",
        "/ground/phase",
        "/ground/touchdown",
    ] {
        assert!(paths.iter().any(|q| q == p), "no {p} in {paths:?}");
    }
    assert!(
        !paths
            .iter()
            .any(|q| q.starts_with("/robot/ground_plane/rock")),
        "a bare slope has no rocks: {paths:?}"
    );
    // the plane, logged once: its z axis is the slope's normal, its origin on the plane
    let (rot, t, q) = ground_plane_pose(&r);
    let slope = 18.16f64.to_radians();
    let n = nalgebra::Vector3::new(-slope.sin(), 0.0, slope.cos());
    assert!((rot * nalgebra::Vector3::z() - n).norm() < 1e-6, "{q:?}");
    let on_plane = (nalgebra::Vector3::new(t[0] as f64, t[1] as f64, t[2] as f64)
        - nalgebra::Vector3::new(0.0, 0.0, -0.2817))
    .dot(&n);
    assert!(on_plane.abs() < 1e-6, "{t:?}");

    // force and contacts frame by frame as `run` wrote them
    let force = r.scalars("/ground/force_n");
    let contacts = r.scalars("/ground/contacts");
    assert_eq!(force.len(), frames.len());
    assert_eq!(contacts.len(), frames.len());
    for (i, f) in frames.iter().enumerate() {
        let want = f["ground_force_n"].as_f64().expect("ground_force_n");
        assert!(
            (force[i].1 - want).abs() <= 1e-9 * want.abs().max(1.0),
            "force at {i}"
        );
        let on = f["ground_contacts"].as_array().expect("ground_contacts");
        assert_eq!(contacts[i].1, on.len() as f64, "contacts at {i}");
    }
    assert!(force.iter().any(|(_, v)| *v > 0.0), "the ground pushed");
    // a marker on each foot exactly while it touches the ground
    let names: Vec<String> = traj["link_names"]
        .as_array()
        .expect("link_names")
        .iter()
        .map(|v| v.as_str().expect("name").to_string())
        .collect();
    let foot = "/robot/trunk/FL_hip/FL_thigh/FL_calf/FL_foot";
    assert!(names.iter().any(|n| n == "FL_foot"));
    let marked: Vec<i64> = r
        .markers(&format!("{foot}/ground_contact"))
        .into_iter()
        .map(|(step, _)| step)
        .collect();
    let want: Vec<i64> = frames
        .iter()
        .enumerate()
        .filter(|(_, f)| {
            f["ground_contacts"]
                .as_array()
                .is_some_and(|a| a.iter().any(|l| l == "FL_foot"))
        })
        .map(|(i, _)| i as i64)
        .collect();
    assert!(!want.is_empty(), "FL_foot touches the ground");
    assert_eq!(marked, want);
    // the phase log: one line per change, starting in flight
    let phases = r.text_log("/ground/phase");
    let mut changes = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let p = f["phase"].as_str().expect("phase");
        if i == 0 || frames[i - 1]["phase"] != f["phase"] {
            changes.push((i as i64, p.to_string()));
        }
    }
    assert_eq!(phases.len(), changes.len(), "{phases:?}");
    for ((step, line), (want_step, want)) in phases.iter().zip(&changes) {
        assert_eq!(step, want_step);
        assert!(line.starts_with(want.as_str()), "{line:?} at {step}");
    }
    assert_eq!(changes[0].1, "flight");
    // the touchdown summary as a property and a document at the last step
    for key in ["contact_s", "impact_speed_mps", "landed", "feet_first"] {
        let got = r
            .property("touchdown", key)
            .unwrap_or_else(|| panic!("{key}"));
        let want = &touchdown[key];
        match want.as_f64() {
            Some(x) => assert!((got.parse::<f64>().expect(key) - x).abs() < 1e-9, "{key}"),
            None => assert_eq!(got, want.to_string(), "{key}"),
        }
    }
    let docs = r.text_documents("/ground/touchdown");
    assert_eq!(docs.len(), 1, "{docs:?}");
    assert_eq!(docs[0].0, frames.len() as i64 - 1);
    let verdict = if touchdown["landed"] == true {
        "# Touchdown: landed"
    } else {
        "# Touchdown: not landed"
    };
    assert!(docs[0].1.starts_with(verdict), "{}", docs[0].1);
    let _ = std::fs::remove_file(&rrd);
    let _ = std::fs::remove_file(&json);
}

#[test]
fn record_refuses_bad_inputs_in_one_line() {
    let scenario = short_cat_righting(0.1);
    let sc = s(&scenario);
    let out = tmp("never.rrd");
    let o = s(&out);
    fails_with(
        astrodog(&["record", "--scenario", "nope.toml", "--out", o]),
        "missing scenario",
        "nope.toml",
    );
    fails_with(
        astrodog(&[
            "record",
            "--scenario",
            sc,
            "--policy",
            "nope.safetensors",
            "--out",
            o,
        ]),
        "missing policy",
        "nope.safetensors",
    );
    fails_with(
        astrodog(&[
            "record",
            "--scenario",
            sc,
            "--script",
            "nope_script.toml",
            "--out",
            o,
        ]),
        "missing script",
        "nope_script.toml",
    );
    fails_with(
        astrodog(&[
            "record",
            "--scenario",
            sc,
            "--out",
            "/nonexistent/dir/x.rrd",
        ]),
        "unwritable output",
        "/nonexistent/dir/x.rrd",
    );
    let dir = tmp("a_dir.rrd");
    std::fs::create_dir_all(&dir).expect("dir");
    fails_with(
        astrodog(&["record", "--scenario", sc, "--out", s(&dir)]),
        "output is a directory",
        "is a directory",
    );
    fails_with(
        astrodog(&["record", "--scenario", sc, "--connect", "not an address"]),
        "bad viewer address",
        "invalid viewer address",
    );
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("free port")
        .port();
    fails_with(
        astrodog(&[
            "record",
            "--scenario",
            sc,
            "--connect",
            &format!("127.0.0.1:{port}"),
        ]),
        "no viewer listening",
        "nothing listening",
    );
    // no `rerun` executable on PATH: the viewer cannot be spawned
    let empty = tmp("empty_path");
    std::fs::create_dir_all(&empty).expect("dir");
    fails_with(
        astrodog_env(
            &["record", "--scenario", sc, "--spawn"],
            &[("PATH", s(&empty))],
        ),
        "spawn without a viewer",
        "cannot spawn a rerun viewer",
    );
    assert!(!out.exists());
    assert!(!tmp("never.rrd.partial").exists());
}

#[test]
fn record_of_a_trajectory_file_logs_what_simulating_it_logs() {
    // a file of `astrodog run`, and the same file as another simulator writes it:
    // without link poses (posed by forward kinematics), Euler angles, targets, momentum
    let seconds = 0.5;
    let scenario = short_cat_righting(seconds);
    let script = "tests/scenarios/scripts/cat_righting.toml";
    let (json, bare) = (tmp("traj_run.json"), tmp("traj_bare.json"));
    let o = astrodog(&[
        "run",
        "--scenario",
        s(&scenario),
        "--script",
        script,
        "--out",
        s(&json),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("read")).expect("json");
    for f in doc["frames"].as_array_mut().expect("frames") {
        let f = f.as_object_mut().expect("frame");
        for key in [
            "link_poses",
            "euler_deg",
            "targets",
            "com",
            "linear_momentum",
            "angular_momentum",
            "angular_momentum_scale",
            "base_angvel",
        ] {
            assert!(f.remove(key).is_some(), "{key}");
        }
    }
    std::fs::write(&bare, doc.to_string()).expect("write");

    let (sim_rrd, run_rrd, bare_rrd) = (tmp("t_sim.rrd"), tmp("t_run.rrd"), tmp("t_bare.rrd"));
    let o = astrodog(&[
        "record",
        "--scenario",
        s(&scenario),
        "--script",
        script,
        "--out",
        s(&sim_rrd),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for (file, rrd) in [(&json, &run_rrd), (&bare, &bare_rrd)] {
        let o = astrodog(&[
            "record",
            "--scenario",
            s(&scenario),
            "--trajectory",
            s(file),
            "--out",
            s(rrd),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let sim = LoadedRecording::open(&sim_rrd).expect("simulated recording");
    let n = doc["frames"].as_array().expect("frames").len();
    for rrd in [&run_rrd, &bare_rrd] {
        let r = LoadedRecording::open(rrd).expect("recording of a file");
        assert_eq!(r.step_range(), sim.step_range());
        assert_eq!(
            r.property("astrodog", "controller_file").as_deref(),
            Some(s(if rrd == &run_rrd { &json } else { &bare }))
        );
        for entity in [
            "/robot/trunk",
            "/robot/trunk/FL_hip/FL_thigh/FL_calf",
            "/robot/trunk/RR_hip/RR_thigh/RR_calf/RR_foot",
        ] {
            let (a, b) = (sim.transforms(entity), r.transforms(entity));
            assert_eq!(a.len(), n, "{entity}");
            assert_eq!(b.len(), n, "{entity}");
            for ((_, ta, qa), (_, tb, qb)) in a.iter().zip(&b) {
                for k in 0..3 {
                    assert!((ta[k] - tb[k]).abs() < 1e-5, "{entity}: {ta:?} vs {tb:?}");
                }
                let dot: f32 = qa.iter().zip(qb).map(|(x, y)| x * y).sum();
                assert!(dot.abs() > 1.0 - 1e-5, "{entity}: {qa:?} vs {qb:?}");
            }
        }
        for axis in layout::AXES {
            let p = format!("/attitude/{axis}/actual");
            for ((_, a), (_, b)) in sim.scalars(&p).iter().zip(&r.scalars(&p)) {
                assert!((a - b).abs() < 1e-6, "{p}: {a} vs {b}");
            }
        }
        for field in [
            "final_error_deg",
            "work_j",
            "joint_speed_rms_end",
            "success",
        ] {
            assert_eq!(
                r.property("summary", field),
                sim.property("summary", field),
                "{field}"
            );
        }
    }

    // a file that is not one, of another scenario, or beside --script: one line
    let other = tmp("other.toml");
    std::fs::write(
        &other,
        std::fs::read_to_string(&scenario)
            .expect("read")
            .replace("name = \"cat_righting\"", "name = \"other\""),
    )
    .expect("write");
    let out = tmp("never_t.rrd");
    let never = s(&out);
    fails_with(
        astrodog(&[
            "record",
            "--scenario",
            s(&other),
            "--trajectory",
            s(&json),
            "--out",
            never,
        ]),
        "another scenario's trajectory",
        "not of \"other\"",
    );
    let broken = tmp("broken.json");
    std::fs::write(
        &broken,
        r#"{"format":"astrodog-trajectory/1","control_hz":240.0,"frames":[]}"#,
    )
    .expect("write");
    fails_with(
        astrodog(&[
            "record",
            "--scenario",
            s(&scenario),
            "--trajectory",
            s(&broken),
            "--out",
            never,
        ]),
        "no frames",
        "no frames",
    );
    // (clap's own usage error)
    let o = astrodog(&[
        "record",
        "--scenario",
        s(&scenario),
        "--trajectory",
        s(&json),
        "--script",
        script,
        "--out",
        never,
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot be used with"));
    assert!(!out.exists());
    for p in [&json, &bare, &sim_rrd, &run_rrd, &bare_rrd, &other, &broken] {
        let _ = std::fs::remove_file(p);
    }
}

/// The ground plane's pose as a recording logs it, once: its rotation, its translation
/// and the quaternion as logged (x, y, z, w).
fn ground_plane_pose(r: &LoadedRecording) -> (nalgebra::UnitQuaternion<f64>, [f32; 3], [f32; 4]) {
    let plane = r.transforms("/robot/ground_plane");
    assert_eq!(plane.len(), 1, "{plane:?}");
    let (_, t, q) = plane[0];
    let rot = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[3] as f64,
        q[0] as f64,
        q[1] as f64,
        q[2] as f64,
    ));
    (rot, t, q)
}

/// Asserts that a recording shows `want`, the rocks a simulator laid: one ellipsoid a
/// rock under the ground plane's entity, centred on the plane at the rock's centre, of
/// half-sizes (radius, radius, height) along the plane's axes (z the normal), and the
/// bed that hides their lower halves.
fn assert_rocks_recorded(rrd: &Path, want: &[astrodog_sim::Rock], n: nalgebra::Vector3<f64>) {
    let r = LoadedRecording::open(rrd).expect("rerun loads the recording");
    let paths = r.entity_paths();
    for p in [
        "/robot/ground_plane",
        "/robot/ground_plane/rocks",
        "/robot/ground_plane/rock_bed",
    ] {
        assert!(paths.iter().any(|q| q == p), "no {p} in {paths:?}");
    }
    let (rot, t, q) = ground_plane_pose(&r);
    assert!((rot * nalgebra::Vector3::z() - n).norm() < 1e-6, "{q:?}");
    let origin = nalgebra::Vector3::new(t[0] as f64, t[1] as f64, t[2] as f64);
    let rows = r.ellipsoids("/robot/ground_plane/rocks");
    assert_eq!(rows.len(), 1, "the rocks logged once");
    let got = &rows[0].1;
    assert_eq!(got.len(), want.len(), "one ellipsoid a rock");
    for (k, ((c, half), w)) in got.iter().zip(want).enumerate() {
        assert!(c[2].abs() < 1e-6, "rock {k} centred on the plane: {c:?}");
        let world = origin + rot * nalgebra::Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64);
        assert!(
            (world - nalgebra::Vector3::from(w.centre)).norm() < 1e-5,
            "rock {k}: recorded at {world:?}, laid at {:?}",
            w.centre
        );
        let (radius, height) = (w.radius_m as f32, w.height_m as f32);
        assert_eq!(*half, [radius, radius, height], "rock {k}");
    }
}

#[test]
fn a_rough_ground_records_its_rocks_simulated_and_from_a_trajectory_file() {
    let scenario = shortened("hop_rough", 0.25);
    let sc = astrodog_sim::Scenario::from_file(&scenario).expect("loads");
    let sim = sc
        .build_sim(&astrodog_sim::Robot::a1(), None)
        .expect("builds");
    let want = sim.rocks().to_vec();
    assert!(want.len() > 100, "a rough ground: {} rocks", want.len());
    let n = sc.ground.as_ref().expect("a ground").unit_normal();

    // an episode simulated by `astrodog record`: the simulator's own rocks
    let rrd = tmp("rough.rrd");
    let o = astrodog(&[
        "record",
        "--scenario",
        s(&scenario),
        "--policy",
        "zero",
        "--out",
        s(&rrd),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_rocks_recorded(&rrd, &want, n);

    // a trajectory file of `astrodog run`: the rocks of a simulator built from the scenario
    let json = tmp("rough.json");
    let from_file = tmp("rough_file.rrd");
    let o = astrodog(&["run", "--scenario", s(&scenario), "--out", s(&json)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = astrodog(&[
        "record",
        "--scenario",
        s(&scenario),
        "--trajectory",
        s(&json),
        "--out",
        s(&from_file),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_rocks_recorded(&from_file, &want, n);
    for f in [&rrd, &json, &from_file] {
        let _ = std::fs::remove_file(f);
    }
}
