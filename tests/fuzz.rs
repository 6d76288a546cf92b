//! Fuzzing every file format the command line reads: scenario, script and training
//! config TOML, the robot's URDF, policy files and checkpoints. Random input and
//! mutations of the shipped files (byte edits, truncation, TOML values replaced by
//! extreme ones) never panic a loader, and every refusal is one line. Bounded case counts
//! keep each property to a few seconds in CI. (Trajectory JSON is written by the CLI,
//! never read back by it.)

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use astrodog_ppo::{Ppo, PpoConfig};
use astrodog_sim::{Robot, Scenario, Script, Sim};
use astrodog_train::{PolicyController, TrainConfig};
use common::{files, repo};
use proptest::prelude::*;

/// One edit of a file's bytes.
#[derive(Clone, Debug)]
enum Edit {
    Flip(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    /// The k-th number in the text replaced by another value.
    Number(usize, String),
}

fn odd_value() -> impl Strategy<Value = String> {
    prop_oneof![
        prop::sample::select(vec![
            "nan",
            "inf",
            "-inf",
            "-0.0",
            "0",
            "1e308",
            "-1e308",
            "1e-320",
            "9999999999999999999",
            "-1",
            "\"x\"",
            "[]",
            "{}",
            "true",
            "[1e308, -1e308, nan]",
        ])
        .prop_map(String::from),
        any::<f64>().prop_map(|f| format!("{f:e}")),
        any::<i64>().prop_map(|i| i.to_string()),
    ]
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Flip(i, b)),
        any::<usize>().prop_map(Edit::Truncate),
        (
            any::<usize>(),
            prop_oneof![
                proptest::collection::vec(any::<u8>(), 1..8),
                prop::sample::select(vec![
                    b"\n".to_vec(),
                    b"\n[x]\n".to_vec(),
                    b"\nwind = 1\n".to_vec(),
                    b"\"".to_vec(),
                    b"[".to_vec(),
                    b"=".to_vec(),
                    b"\0".to_vec(),
                    b"\xff\xfe".to_vec(),
                ]),
            ]
        )
            .prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Edit::Delete(i, n)),
        (any::<usize>(), odd_value()).prop_map(|(k, v)| Edit::Number(k, v)),
    ]
}

/// Spans of numbers in a text (runs of digits, signs, dots and exponents).
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b"._-+".contains(&b[i])) {
                i += 1;
            }
            out.push((start, i));
        } else {
            i += 1;
        }
    }
    out
}

fn apply(mut b: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let n = b.len();
        match e {
            Edit::Flip(i, x) if n > 0 => b[i % n] ^= x | 1,
            Edit::Truncate(i) => b.truncate(i % (n + 1)),
            Edit::Insert(i, s) => {
                let at = i % (n + 1);
                b.splice(at..at, s.iter().copied());
            }
            Edit::Delete(i, k) if n > 0 => {
                let at = i % n;
                b.drain(at..(at + k).min(n));
            }
            Edit::Number(k, v) => {
                let spans = numbers(&b);
                if !spans.is_empty() {
                    let (s, e) = spans[k % spans.len()];
                    b.splice(s..e, v.bytes());
                }
            }
            _ => {}
        }
    }
    b
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    proptest::collection::vec(edit(), 1..5)
}

/// A refusal is one line.
fn one_line(e: impl std::fmt::Display) -> Result<(), TestCaseError> {
    let msg = e.to_string();
    prop_assert!(!msg.is_empty());
    prop_assert!(
        !msg.contains('\n') && !msg.contains('\r'),
        "not one line: {msg:?}"
    );
    Ok(())
}

fn robot() -> &'static Robot {
    static R: OnceLock<Robot> = OnceLock::new();
    R.get_or_init(common::robot)
}

fn read(p: &str) -> Vec<u8> {
    std::fs::read(repo(p)).unwrap()
}

/// A scenario as `run` takes it: parsed, its start built, the simulator created.
fn load_scenario(text: &str) -> Result<(), TestCaseError> {
    match Scenario::from_toml(text, "fuzz.toml") {
        Err(e) => one_line(e),
        Ok(sc) => match sc.initial_state(robot()) {
            Err(e) => one_line(e),
            Ok(init) => {
                if let Err(e) = Sim::new(robot().clone(), sc.sim_config(None), &init) {
                    one_line(e)?;
                }
                Ok(())
            }
        },
    }
}

/// A scratch folder for files the loaders read from disk.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("astrodog-fuzz-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `n` cases a property, no regression files (the failing input is printed instead).
fn cases(n: u32) -> ProptestConfig {
    ProptestConfig {
        cases: n,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(cases(128))]

    #[test]
    fn mutated_scenarios_never_panic(which in any::<prop::sample::Index>(), e in edits()) {
        let all = files("tests/scenarios", "toml");
        let text = std::fs::read(which.get(&all)).unwrap();
        load_scenario(&String::from_utf8_lossy(&apply(text, &e)))?;
    }

    #[test]
    fn random_text_is_never_a_panicking_scenario(text in "(name|duration_s|control_hz|planar|\\[initial\\]|attitude_deg|=|\\[|\\]|[0-9.e-]{1,6}|,|\"|\n| ){0,40}") {
        load_scenario(&text)?;
    }

    #[test]
    fn mutated_scripts_never_panic(which in any::<prop::sample::Index>(), e in edits()) {
        let all = files("tests/scenarios/scripts", "toml");
        let text = std::fs::read(which.get(&all)).unwrap();
        if let Err(err) = Script::from_toml(&String::from_utf8_lossy(&apply(text, &e)), "fuzz.toml") {
            one_line(err)?;
        }
    }

    #[test]
    fn mutated_training_configs_never_panic(which in any::<prop::sample::Index>(), e in edits()) {
        let mut all = files("policies", "toml");
        all.push(repo("tests/train/pitch30.train.toml"));
        let path = which.get(&all);
        // the config names its scenario relative to itself: make that absolute first
        let base = path.parent().unwrap();
        let text = std::fs::read_to_string(path).unwrap();
        let text: String = text
            .lines()
            .map(|l| match l.strip_prefix("scenario = \"") {
                Some(rest) => format!("scenario = {:?}", base.join(rest.trim_end_matches('"')).display().to_string()),
                None => l.to_string(),
            })
            .collect::<Vec<_>>()
            .join("\n");
        let file = scratch("config").join(format!("{}.train.toml", rand_name(&e)));
        std::fs::write(&file, apply(text.into_bytes(), &e)).unwrap();
        if let Err(err) = TrainConfig::load(&file) {
            one_line(err)?;
        }
        let _ = std::fs::remove_file(file);
    }

    #[test]
    fn mutated_urdfs_never_panic(e in edits()) {
        let text = read("urdf/a1.urdf");
        if let Err(err) = Robot::from_str(&String::from_utf8_lossy(&apply(text, &e))) {
            one_line(err)?;
        }
    }
}

/// A file name for one case, so parallel cases do not share a file.
fn rand_name(e: &[Edit]) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    format!("{e:?}").hash(&mut h);
    format!("{:x}", h.finish())
}

/// Edits aimed at a safetensors file: its 8-byte length, its JSON header (where a flip is
/// not caught by the checksum of the tensors) or anywhere.
fn safetensors_edit(len: usize) -> impl Strategy<Value = Vec<Edit>> {
    let header = (0usize..8, any::<u8>()).prop_map(|(i, b)| Edit::Flip(i, b));
    let in_json = (8usize..len.min(4096), any::<u8>()).prop_map(|(i, b)| Edit::Flip(i, b));
    proptest::collection::vec(prop_oneof![2 => header, 4 => in_json, 3 => edit()], 1..4)
}

/// The policy's JSON header with one metadata value replaced, the length fixed up.
fn with_metadata(bytes: &[u8], key: &str, value: &str) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    header["__metadata__"][key] = serde_json::Value::from(value);
    let mut h = serde_json::to_vec(&header).unwrap();
    while h.len() % 8 != 0 {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(&bytes[8 + n..]);
    out
}

fn check_policy(bytes: &[u8], name: &str) -> Result<(), TestCaseError> {
    let file = scratch("policy").join(format!("{name}.safetensors"));
    std::fs::write(&file, bytes).unwrap();
    let sc = Scenario::from_file(repo("tests/scenarios/pitch.toml")).unwrap();
    if let Err(e) = PolicyController::check(&file, robot()) {
        one_line(e)?;
    }
    if let Err(e) = PolicyController::load(&file, robot(), &sc) {
        one_line(e)?;
    }
    let _ = std::fs::remove_file(file);
    Ok(())
}

proptest! {
    #![proptest_config(cases(96))]

    #[test]
    fn mutated_policy_files_never_panic(e in safetensors_edit(155_000)) {
        check_policy(&apply(read("policies/pitch.safetensors"), &e), &rand_name(&e))?;
    }

    #[test]
    fn odd_policy_metadata_never_panics(
        key in prop::sample::select(vec![
            "policy.actor_layers", "policy.activation", "policy.obs_clip", "policy.obs_epsilon",
            "policy.obs_normalization", "attitude_encoding", "control_hz", "decimation",
            "planar", "joint_names", "joint_ranges", "format", "checksum",
            "observe_time_left", "hold_last_s", "hold_pose", "hold_handover_deg",
            "action_filter_s",
        ]),
        value in prop_oneof![odd_value(), ".{0,16}", Just("27,0,12".to_string()), Just("27,128,128,128,12,1".to_string())],
    ) {
        let bytes = with_metadata(&read("policies/pitch.safetensors"), key, &value);
        check_policy(&bytes, &format!("meta-{}", rand_name(&[Edit::Number(0, format!("{key}{value}"))])))?;
    }
}

#[test]
fn a_policy_files_command_filter_and_handover_are_held_to_the_configs_bounds() {
    let sc = Scenario::from_file(repo("tests/scenarios/pitch.toml")).unwrap();
    let dir = scratch("filter");
    let load = |key: &str, value: &str| {
        let file = dir.join(format!("{key}-{value}.safetensors"));
        std::fs::write(
            &file,
            with_metadata(&read("policies/pitch.safetensors"), key, value),
        )
        .unwrap();
        PolicyController::load(&file, robot(), &sc).map(|c| astrodog_env::Controller::hold(&c))
    };
    let filter = |v: &str| load("action_filter_s", v).map(|h| h.filter_s);
    assert_eq!(filter("0.04").unwrap(), 0.04);
    assert_eq!(filter("10").unwrap(), astrodog_env::CommandFilter::MAX_S);
    let handover = |v: &str| load("hold_handover_deg", v).map(|h| h.handover_deg);
    assert_eq!(handover("12").unwrap(), 12.0);
    assert_eq!(handover("180").unwrap(), 180.0);
    for (key, bad) in [
        ("action_filter_s", "10.5"),
        ("action_filter_s", "1e9"),
        ("action_filter_s", "-0.01"),
        ("action_filter_s", "NaN"),
        ("action_filter_s", "inf"),
        ("hold_handover_deg", "180.5"),
        ("hold_handover_deg", "-1"),
        ("hold_handover_deg", "NaN"),
    ] {
        let err = load(key, bad)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains(key), "{key} {bad}: {err:?}");
        assert!(!err.contains('\n'), "{err}");
    }
}

/// A small checkpoint to damage.
fn checkpoint() -> &'static (Vec<u8>, PpoConfig) {
    static C: OnceLock<(Vec<u8>, PpoConfig)> = OnceLock::new();
    C.get_or_init(|| {
        let cfg = PpoConfig {
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            ..PpoConfig::default()
        };
        let ppo = Ppo::new(5, 3, cfg.clone(), 1).unwrap();
        let path = scratch("checkpoint").join("valid.safetensors");
        ppo.save_checkpoint(&path, &serde_json::json!({"update": 1}))
            .unwrap();
        (std::fs::read(&path).unwrap(), cfg)
    })
}

proptest! {
    #![proptest_config(cases(128))]

    #[test]
    fn mutated_checkpoints_never_panic(e in safetensors_edit(2_000)) {
        let (bytes, cfg) = checkpoint();
        let path = scratch("checkpoint").join(format!("{}.safetensors", rand_name(&e)));
        std::fs::write(&path, apply(bytes.clone(), &e)).unwrap();
        if let Err(err) = Ppo::load_checkpoint(Path::new(&path), cfg) {
            one_line(err)?;
        }
        let _ = std::fs::remove_file(path);
    }
}
