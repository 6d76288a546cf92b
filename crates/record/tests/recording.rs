//! Recordings written by the one runner and read back with Rerun's own loader.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use astrodog_env::{
    run_episode, EpisodeSummary, FrameSink, RewardConfig, ScriptController, StepRecord,
};
use astrodog_record::{layout, LoadedRecording, Output, RecordError, Recorder, RecordingMeta};
use astrodog_sim::{Frame, Robot, Scenario, Script, Sim, JOINT_NAMES};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("astrodog-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

/// Collects what the runner hands its sinks, beside the recorder.
#[derive(Default)]
struct Collect(Vec<(Frame, BTreeMap<String, f64>)>);

impl FrameSink for Collect {
    fn frame(&mut self, _sim: &Sim, rec: &StepRecord<'_>) -> astrodog_sim::Result<()> {
        self.0.push((rec.frame.clone(), rec.reward.clone()));
        Ok(())
    }
}

/// A repository scenario cut to `duration_s`.
fn scenario(name: &str, duration_s: f64) -> Scenario {
    let mut sc =
        Scenario::from_file(repo(&format!("tests/scenarios/{name}.toml"))).expect("scenario loads");
    sc.duration_s = duration_s;
    sc
}

/// Runs `sc` under a repository script with the recorder and a collector as sinks.
fn record(sc: Scenario, script: &str, out: &Path) -> (Collect, EpisodeSummary) {
    let robot = Robot::a1();
    let init = sc.initial_state(&robot).expect("initial state");
    let script_path = repo(&format!("tests/scenarios/scripts/{script}.toml"));
    let mut controller = ScriptController::new(
        Script::from_file(&script_path).expect("script loads"),
        init.joints,
        script,
    );
    let sim = Sim::new(robot, sc.sim_config(None), &init).expect("sim");
    let meta = RecordingMeta {
        scenario_path: format!("tests/scenarios/{}.toml", sc.name),
        controller: astrodog_env::Controller::describe(&controller),
        controller_path: Some(script_path.display().to_string()),
        urdf: "urdf/a1.urdf".into(),
    };
    let mut recorder = Recorder::create(&Output::File(out.to_path_buf()), sim.robot(), &sc, &meta)
        .expect("recorder");
    let mut collect = Collect::default();
    let mut episode = astrodog_env::Episode::new(sim, sc);
    let summary = run_episode(
        &mut episode,
        &mut controller,
        RewardConfig::default(),
        &mut [&mut recorder, &mut collect],
    )
    .expect("episode");
    let stats = recorder.finish(&summary).expect("finish");
    assert_eq!(stats.frames, collect.0.len());
    (collect, summary)
}

fn world(p: &[f64; 7]) -> (Vector3<f64>, UnitQuaternion<f64>) {
    (
        Vector3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6])),
    )
}

#[test]
fn a_recording_holds_the_runners_frames_under_the_urdf_tree() {
    let sc = scenario("cat_righting", 0.5);
    let (steps, duration) = (sc.num_steps(), sc.duration_s);
    let out = tmp("cat.rrd");
    let (frames, summary) = record(sc, "cat_righting", &out);
    let frames = frames.0;
    assert_eq!(frames.len(), steps + 1);
    assert!(!out.with_file_name("cat.rrd.partial").exists());

    let r = LoadedRecording::open(&out).expect("rerun loads the file");
    // the full time range, one step per frame
    assert_eq!(r.step_range(), Some((0, steps as i64)));
    let (t0, t1) = r.sim_time_range_s().expect("sim_time");
    assert!(t0.abs() < 1e-9 && (t1 - duration).abs() < 1e-6, "{t0} {t1}");

    // the link tree, its shapes, and one transform per frame on every link
    let robot = Robot::a1();
    let paths: Vec<String> = layout::link_paths(&robot)
        .iter()
        .map(|p| p.to_string())
        .collect();
    let have: BTreeSet<String> = r.entity_paths().into_iter().collect();
    for p in &paths {
        assert!(have.contains(p), "no {p}");
        assert!(have.contains(&format!("{p}/visual")), "no {p}/visual");
        assert!(have.contains(&format!("{p}/collision")), "no {p}/collision");
        assert_eq!(r.transforms(p).len(), frames.len(), "{p}");
    }
    assert!(have.contains("/robot/trunk/FL_hip/FL_thigh/FL_calf/FL_foot"));

    // composing the recorded parent-relative transforms gives the frames' world poses
    let foot = robot.link_index("RR_foot").expect("RR_foot");
    let mut chain = vec![foot];
    while let Some(p) = robot.links[*chain.last().expect("nonempty")].parent {
        chain.push(p);
    }
    chain.reverse();
    let tf: Vec<_> = chain.iter().map(|&k| r.transforms(&paths[k])).collect();
    for step in [0, steps / 2, steps] {
        let (mut t, mut q) = (Vector3::zeros(), UnitQuaternion::identity());
        for links in &tf {
            let (_, tr, rq) = links[step];
            let rq = UnitQuaternion::from_quaternion(Quaternion::new(
                rq[3] as f64,
                rq[0] as f64,
                rq[1] as f64,
                rq[2] as f64,
            ));
            t += q * Vector3::new(tr[0] as f64, tr[1] as f64, tr[2] as f64);
            q *= rq;
        }
        let (wt, wq) = world(&frames[step].0.link_poses[foot]);
        assert!((t - wt).norm() < 1e-5, "step {step}: {t} vs {wt}");
        assert!(q.angle_to(&wq) < 1e-5, "step {step}");
    }

    // attitude, its target, joints and reward terms are the runner's values
    for (k, axis) in layout::AXES.iter().enumerate() {
        let actual = r.scalars(&format!("/attitude/{axis}/actual"));
        let want: Vec<(i64, f64)> = frames
            .iter()
            .enumerate()
            .map(|(i, (f, _))| (i as i64, f.euler_deg[k]))
            .collect();
        assert_eq!(actual, want, "{axis}");
        let target = r.scalars(&format!("/attitude/{axis}/target"));
        assert_eq!(target.len(), frames.len());
        assert!(target.iter().all(|(_, v)| *v == 0.0));
    }
    for (j, joint) in JOINT_NAMES.iter().enumerate() {
        for (series, get) in [
            (
                "angle",
                (|f: &Frame, j: usize| f.q[j]) as fn(&Frame, usize) -> f64,
            ),
            ("velocity", |f, j| f.qd[j]),
            ("torque", |f, j| f.tau[j]),
            ("target", |f, j| f.targets[j]),
        ] {
            let got = r.scalars(&format!("/joints/{series}/{joint}"));
            let want: Vec<(i64, f64)> = frames
                .iter()
                .enumerate()
                .map(|(i, (f, _))| (i as i64, get(f, j)))
                .collect();
            assert_eq!(got, want, "{series} {joint}");
        }
    }
    let terms = &frames[1].1;
    assert!(!terms.is_empty());
    for (term, _) in terms.iter() {
        let got = r.scalars(&format!("/reward/{term}"));
        let want: Vec<(i64, f64)> = frames
            .iter()
            .enumerate()
            .map(|(i, (_, rw))| (i as i64, rw[term]))
            .collect();
        assert_eq!(got, want, "reward {term}");
    }

    // properties and the blueprint: the 3D view beside the time series
    assert_eq!(
        r.property("astrodog", "scenario_file").as_deref(),
        Some("tests/scenarios/cat_righting.toml")
    );
    assert_eq!(
        r.property("astrodog", "controller").as_deref(),
        Some("script cat_righting")
    );
    assert!(r
        .property("astrodog", "controller_file")
        .is_some_and(|p| p.ends_with("scripts/cat_righting.toml")));
    assert_eq!(
        r.property("summary", "steps"),
        Some(summary.steps.to_string())
    );
    // the landing metrics and the perturbation in force (none here)
    assert_eq!(
        r.property("summary", "work_j"),
        Some(format!("{:.3}", summary.work_j))
    );
    assert_eq!(
        r.property("summary", "landing_ready"),
        Some(
            summary
                .landing_ready
                .map_or("no criterion".into(), |b| b.to_string())
        )
    );
    let perturb: serde_json::Value =
        serde_json::from_str(&r.property("astrodog", "perturb").expect("perturb")).unwrap();
    assert_eq!(perturb["mass_scale"], 1.0);
    let work = r.scalars("/landing/work_j");
    assert_eq!(work.len(), steps + 1);
    assert!((work.last().unwrap().1 - summary.work_j).abs() < 1e-6 * summary.work_j.max(1.0));
    assert!(work.windows(2).all(|w| w[1].1 >= w[0].1), "work only grows");
    assert!(r.name().is_some_and(|n| n.contains("cat_righting")));
    let views = r.blueprint_views();
    assert_eq!(views.iter().filter(|v| *v == "3D").count(), 1, "{views:?}");
    assert!(
        views.iter().filter(|v| *v == "TimeSeries").count() >= 3,
        "{views:?}"
    );
}

#[test]
fn self_collisions_are_marked_on_the_colliding_links() {
    // the vigorous script makes the legs touch within its first seconds
    let sc = scenario("zero_g", 2.0);
    let out = tmp("vigorous.rrd");
    let (frames, _) = record(sc, "vigorous", &out);
    let frames = frames.0;
    let robot = Robot::a1();
    let paths = layout::link_paths(&robot);
    let mut touching: BTreeMap<usize, BTreeSet<i64>> = BTreeMap::new();
    let mut pairs_per_step = Vec::new();
    for (i, (f, _)) in frames.iter().enumerate() {
        let pairs: BTreeSet<[usize; 2]> = f.self_collisions.iter().map(|c| c.links).collect();
        pairs_per_step.push((i as i64, pairs.len() as f64));
        for c in &f.self_collisions {
            for l in c.links {
                touching.entry(l).or_default().insert(i as i64);
            }
        }
    }
    assert!(
        !touching.is_empty(),
        "the test motion should make links touch"
    );

    let r = LoadedRecording::open(&out).expect("rerun loads the file");
    assert_eq!(r.scalars("/self_collision/pairs"), pairs_per_step);
    for (k, p) in paths.iter().enumerate() {
        let marker = format!("{p}/self_collision");
        let shown: BTreeSet<i64> = r.markers(&marker).into_iter().map(|(t, _)| t).collect();
        let want = touching.get(&k).cloned().unwrap_or_default();
        assert_eq!(shown, want, "{marker}");
        // cleared at each step that ends a run of contact
        let cleared: Vec<i64> = r.clears(&marker);
        let ends: Vec<i64> = want
            .iter()
            .filter(|t| !want.contains(&(**t + 1)) && (**t as usize) + 1 < frames.len())
            .map(|t| t + 1)
            .collect();
        assert_eq!(cleared, ends, "{marker}");
    }
    // labels name the other link
    let (&link, steps) = touching.iter().next().expect("a touching link");
    let first = *steps.iter().next().expect("a step");
    let labels = r
        .markers(&format!("{}/self_collision", paths[link]))
        .into_iter()
        .find(|(t, _)| *t == first)
        .map(|(_, l)| l.join(" "))
        .unwrap_or_default();
    let other = frames[first as usize]
        .0
        .self_collisions
        .iter()
        .find_map(|c| match c.links {
            [a, b] if a == link => Some(b),
            [a, b] if b == link => Some(a),
            _ => None,
        })
        .expect("a partner");
    assert!(
        labels.contains(&robot.links[other].name),
        "{labels:?} does not name {}",
        robot.links[other].name
    );
    // every contact's start is in the event log
    let onsets = frames
        .iter()
        .enumerate()
        .map(|(i, (f, _))| {
            let before: BTreeSet<[usize; 2]> = if i == 0 {
                BTreeSet::new()
            } else {
                frames[i - 1]
                    .0
                    .self_collisions
                    .iter()
                    .map(|c| c.links)
                    .collect()
            };
            f.self_collisions
                .iter()
                .filter(|c| !before.contains(&c.links))
                .count()
        })
        .sum::<usize>();
    let log = r.text_log("/self_collision/events");
    assert_eq!(
        log.iter().filter(|(_, s)| s.contains("touches")).count(),
        onsets
    );
}

#[test]
fn an_unwritable_output_is_a_one_line_error_before_the_episode() {
    let robot = Robot::a1();
    let sc = scenario("cat_righting", 0.1);
    let meta = RecordingMeta::default();
    let bad = PathBuf::from("/nonexistent/dir/x.rrd");
    let e = Recorder::create(&Output::File(bad.clone()), &robot, &sc, &meta)
        .err()
        .expect("no directory");
    assert!(matches!(e, RecordError::Create { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("/nonexistent/dir/x.rrd") && !msg.contains('\n'),
        "{msg}"
    );

    let dir = tmp("a_directory.rrd");
    std::fs::create_dir_all(&dir).expect("dir");
    let e = Recorder::create(&Output::File(dir), &robot, &sc, &meta)
        .err()
        .expect("a directory");
    assert!(e.to_string().contains("is a directory"), "{e}");

    let e = Recorder::create(&Output::Connect("no-port".into()), &robot, &sc, &meta)
        .err()
        .expect("not an address");
    assert!(matches!(e, RecordError::BadAddress { .. }), "{e:?}");
}

#[test]
fn an_unfinished_recording_leaves_no_file() {
    let robot = Robot::a1();
    let sc = scenario("cat_righting", 0.1);
    let out = tmp("unfinished.rrd");
    let rec = Recorder::create(
        &Output::File(out.clone()),
        &robot,
        &sc,
        &RecordingMeta::default(),
    )
    .expect("recorder");
    assert!(out.with_file_name("unfinished.rrd.partial").exists());
    drop(rec);
    assert!(!out.exists());
    assert!(!out.with_file_name("unfinished.rrd.partial").exists());
}

#[test]
fn a_file_that_is_not_a_recording_is_a_read_error() {
    let p = tmp("not.rrd");
    std::fs::write(&p, "not a recording").expect("write");
    let e = LoadedRecording::open(&p).err().expect("not rrd");
    assert!(matches!(e, RecordError::Read { .. }), "{e:?}");
    assert!(!e.to_string().contains('\n'));
    let e = LoadedRecording::open(tmp("missing.rrd"))
        .err()
        .expect("missing");
    assert!(matches!(e, RecordError::Read { .. }), "{e:?}");
}

#[test]
fn streaming_to_no_viewer_fails_before_the_episode() {
    // a loopback port with nothing listening: bind one, then free it
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("free port")
        .port();
    let robot = Robot::a1();
    let sc = scenario("cat_righting", 0.1);
    let e = Recorder::create(
        &Output::Connect(format!("127.0.0.1:{port}")),
        &robot,
        &sc,
        &RecordingMeta::default(),
    )
    .err()
    .expect("nobody listens");
    assert!(matches!(e, RecordError::Viewer { .. }), "{e:?}");
    assert!(!e.to_string().contains('\n'), "{e}");
}
