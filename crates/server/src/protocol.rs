//! The WebSocket protocol: JSON text messages, each with a `type`.
//!
//! Viewer to server: `start`, `restart`, `pause`, `play`, `step`, `speed`, `stop`,
//! `ping`. Server to viewer: `hello`, `episode`, `frame`, `state`, `end`, `error`,
//! `pong`. A `frame` carries one trajectory frame of DESIGN.md's contract.

use astrodog_env::EpisodeSummary;
use astrodog_sim::{FrameRecord, Rock, Scenario, Sim, NUM_JOINTS};
use serde::{Deserialize, Serialize};

use crate::error::{ClientError, ErrorCode};

/// Slowest playback speed (times real time).
pub const MIN_SPEED: f64 = 0.1;
/// Fastest playback speed (times real time).
pub const MAX_SPEED: f64 = 10.0;
/// Most frames one `step` may ask for.
pub const MAX_STEP_FRAMES: u32 = 10_000;

/// A message from a viewer. The messages without fields are empty struct variants, so
/// that an unknown field is refused in them as in `start` (serde lets unit variants of
/// an internally tagged enum ignore every other key).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMessage {
    /// Starts a new episode, ending the viewer's current one.
    Start(StartRequest),
    /// Starts the last `start` again from the beginning.
    Restart {},
    /// Holds playback (the simulation waits).
    Pause {},
    /// Resumes playback.
    Play {},
    /// While paused, advances by `frames` control steps (default 1).
    Step {
        /// Control steps to advance.
        #[serde(default)]
        frames: Option<u32>,
    },
    /// Sets the playback speed (times real time, 0.1 to 10).
    Speed {
        /// The speed.
        value: f64,
    },
    /// Ends the current episode.
    Stop {},
    /// Asks for a `pong`.
    Ping {},
}

/// What to run: a scenario, a policy and optional changes to the start and target.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartRequest {
    /// Scenario id (`/api/scenarios`).
    pub scenario: String,
    /// Policy id (`/api/policies`); the zero policy when absent.
    #[serde(default)]
    pub policy: Option<String>,
    /// Initial `[roll, pitch, yaw]` (deg) instead of the scenario's.
    #[serde(default)]
    pub initial_attitude_deg: Option<[f64; 3]>,
    /// Target `[roll, pitch, yaw]` (deg) instead of the scenario's.
    #[serde(default)]
    pub target_attitude_deg: Option<[f64; 3]>,
    /// Playback speed (default 1).
    #[serde(default)]
    pub speed: Option<f64>,
    /// Start paused at the first frame.
    #[serde(default)]
    pub paused: bool,
    /// A real takeoff's perturbations instead of the scenario's (the page's controls).
    #[serde(default)]
    pub perturb: Option<PagePerturb>,
}

/// The perturbation controls of the page: each becomes the scenario's `[initial]
/// body_rate_dps` or a `[perturb]` value; every one is checked as a scenario's is.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PagePerturb {
    /// Takeoff tumble (deg/s) about each body axis.
    pub tumble_dps: f64,
    /// Latency (ms), rounded up to whole control steps.
    pub latency_ms: f64,
    /// Attitude noise (deg rms per axis).
    pub attitude_noise_deg: f64,
    /// Mass and inertia error (%): every link's mass and inertia times `1 + pct / 100`.
    pub mass_error_pct: f64,
    /// Seed of the noise stream.
    pub seed: u64,
}

/// Parses a viewer's message, telling malformed JSON apart from unknown messages.
pub fn parse(text: &str) -> Result<ClientMessage, ClientError> {
    serde_json::from_str(text).map_err(|e| {
        let code = match e.classify() {
            serde_json::error::Category::Syntax | serde_json::error::Category::Eof => {
                ErrorCode::BadJson
            }
            _ => ErrorCode::BadMessage,
        };
        let what = if code == ErrorCode::BadJson {
            "malformed JSON"
        } else {
            "not a valid message"
        };
        // serde quotes the offending value as sent: escape its control characters so
        // the message stays one line
        ClientError::new(code, astrodog_sim::escape_control(&format!("{what}: {e}")))
    })
}

/// Checks a playback speed.
pub fn check_speed(speed: f64) -> Result<f64, ClientError> {
    if speed.is_finite() && (MIN_SPEED..=MAX_SPEED).contains(&speed) {
        Ok(speed)
    } else {
        Err(ClientError::new(
            ErrorCode::OutOfRange,
            format!("speed {speed} is outside [{MIN_SPEED}, {MAX_SPEED}]"),
        ))
    }
}

/// A message to a viewer (frames are written by [`frame_message`]).
#[derive(Debug, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage<'a> {
    /// First message of a connection.
    Hello {
        /// Server version.
        version: &'static str,
        /// The limits this server enforces.
        limits: LimitsInfo,
    },
    /// An episode starts; its frames follow.
    Episode(Box<EpisodeInfo>),
    /// Playback state after a command.
    State {
        /// Episode id.
        episode: u64,
        /// Whether playback is held.
        paused: bool,
        /// Playback speed.
        speed: f64,
    },
    /// The episode ran to its end.
    End {
        /// Episode id.
        episode: u64,
        /// Frames produced (steps + 1).
        frames: u64,
        /// Frames dropped because the viewer did not keep up.
        dropped: u64,
        /// The runner's summary.
        summary: &'a EpisodeSummary,
    },
    /// A message could not be acted on; the connection stays usable.
    Error {
        /// Episode id, when the error belongs to one.
        #[serde(skip_serializing_if = "Option::is_none")]
        episode: Option<u64>,
        /// What went wrong.
        #[serde(flatten)]
        error: &'a ClientError,
    },
    /// Answer to `ping`.
    Pong,
}

impl ServerMessage<'_> {
    /// As JSON text.
    pub fn to_text(&self) -> String {
        // these types hold only strings, numbers and maps with string keys
        serde_json::to_string(self)
            .unwrap_or_else(|e| format!(r#"{{"type":"error","code":"internal","message":"{e}"}}"#))
    }
}

/// Limits announced in `hello`.
#[derive(Clone, Debug, Serialize)]
pub struct LimitsInfo {
    /// Largest message accepted (bytes).
    pub max_message_bytes: usize,
    /// Messages per second allowed on average.
    pub messages_per_s: f64,
    /// Frames buffered for a viewer before the oldest is dropped.
    pub frame_buffer: usize,
    /// Slowest and fastest playback speed.
    pub speed: [f64; 2],
}

/// Everything a viewer needs to read an episode's frames.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeInfo {
    /// Episode id, unique in this server; every frame carries it.
    pub episode: u64,
    /// Scenario id.
    pub scenario_id: String,
    /// The scenario as run (with the requested start and target).
    pub scenario: Scenario,
    /// Policy id.
    pub policy: String,
    /// Control rate (Hz): frame `seq` is at `t = seq / control_hz`.
    pub control_hz: f64,
    /// Frames to expect (steps + 1).
    pub frames: usize,
    /// Joint names, the order of `q`, `qd`, `tau`.
    pub joint_names: [&'static str; NUM_JOINTS],
    /// Link names, the order of `link_poses`.
    pub link_names: Vec<String>,
    /// The target attitude as a quaternion `[w, x, y, z]` (the scenario's Euler
    /// convention applied here, so the page need not restate it).
    pub target_quat_wxyz: [f64; 4],
    /// Playback speed.
    pub speed: f64,
    /// Whether playback starts held.
    pub paused: bool,
    /// The scenario's ground as the page draws it (absent in free flight).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground_plane: Option<GroundPlane>,
}

/// A scenario's ground as a viewer draws and judges it: the plane worked out from the
/// scenario's `[ground]` (its `normal` or `slope_deg`), so the page need not restate the
/// slope's convention, the rocks of a rough ground as its simulator laid them, and the
/// touchdown verdict's limits.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroundPlane {
    /// The point of the plane under the world origin, along its normal (m).
    pub point: [f64; 3],
    /// The plane's unit upward normal (world frame).
    pub normal: [f64; 3],
    /// Coulomb friction coefficient.
    pub friction: f64,
    /// Newton's coefficient of restitution of an impact on the ground.
    pub restitution: f64,
    /// A landing's largest rebound speed, as a fraction of its impact speed.
    pub max_rebound_fraction: f64,
    /// A landing's longest time from the first contact to rest (s).
    pub rest_within_s: f64,
    /// The rocks of a rough ground (`[ground] roughness_m`), each a half-ellipsoid
    /// standing on the plane: `{"centre": [x, y, z], "radius_m": r, "height_m": h}`, the
    /// centre of its round footprint a world point of the plane, `r` the footprint's
    /// radius in the plane and `h` its height along the normal, in full precision as
    /// the simulator has them. Left out on a bare plane.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub rocks: Vec<Rock>,
}

impl GroundPlane {
    /// The ground of a scenario's episode as its simulator built it, with its rocks
    /// (None without a ground). The rocks depend on the robot's start, so they come
    /// from the built simulator, never from the scenario alone.
    pub fn of_sim(scenario: &Scenario, sim: &Sim) -> Option<Self> {
        Self::of(scenario).map(|g| Self {
            rocks: sim.rocks().to_vec(),
            ..g
        })
    }

    /// The plane of a scenario's ground, without rocks (None without a ground): what
    /// the page draws of a bare plane; [`GroundPlane::of_sim`] for a rough one.
    pub fn of(scenario: &Scenario) -> Option<Self> {
        let g = scenario.ground.as_ref()?;
        let n = g.unit_normal();
        // the world origin moved onto the plane along the normal
        let p = g.foot_of(&nalgebra::Vector3::zeros());
        Some(Self {
            point: [p.x, p.y, p.z],
            normal: [n.x, n.y, n.z],
            friction: g.friction,
            restitution: g.restitution,
            max_rebound_fraction: astrodog_env::touchdown::MAX_REBOUND_FRACTION,
            rest_within_s: astrodog_env::touchdown::REST_WITHIN_S,
            rocks: Vec::new(),
        })
    }
}

/// Significant digits of the numbers in a frame message: 1e-7 relative, far below what a
/// view resolves, and less than half the text of a number written in full.
pub const FRAME_DIGITS: i32 = 7;

/// A frame message: `{"type":"frame","episode":E,"seq":N,"attitude_error_deg":[..],
/// "frame":{...}}`, the frame being the trajectory file's (DESIGN.md's contract) without
/// `link_poses` (the page poses the links by forward kinematics from `base_pos`,
/// `quat_wxyz` and `q`), its numbers, `t` excepted, to [`FRAME_DIGITS`] significant digits,
/// and the error the runner's per-axis attitude error against the target. A live
/// episode's frames are most of what the page parses: the message is a third of the
/// file's frame. The socket writer sends them in batches (`{"type":"frames",
/// "frames":[...]}`, see the session's `write_loop`).
pub fn frame_message(
    episode: u64,
    seq: u64,
    attitude_error_deg: [f64; 3],
    record: &FrameRecord<'_>,
) -> String {
    // serde_json writes a non-finite number as null, so the message stays JSON
    let mut body = serde_json::to_value(record).unwrap_or(serde_json::Value::Null);
    if let Some(map) = body.as_object_mut() {
        map.remove("link_poses");
        for (key, v) in map.iter_mut() {
            if key != "t" {
                round_numbers(v);
            }
        }
    }
    let mut err = serde_json::to_value(attitude_error_deg).unwrap_or(serde_json::Value::Null);
    round_numbers(&mut err);
    format!(
        r#"{{"type":"frame","episode":{episode},"seq":{seq},"attitude_error_deg":{err},"frame":{body}}}"#
    )
}

/// `x` to [`FRAME_DIGITS`] significant digits (the nearest double to the decimal, which
/// serde_json then writes in as few digits); zero, non-finite and extreme values as they are.
fn round_sig(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let k = FRAME_DIGITS - 1 - x.abs().log10().floor() as i32;
    // 10^k is exact as a double for 0 <= k <= 22, so the quotient is correctly rounded
    match k {
        0..=22 => (x * 10f64.powi(k)).round() / 10f64.powi(k),
        -22..=-1 => (x / 10f64.powi(-k)).round() * 10f64.powi(-k),
        _ => x,
    }
}

fn round_numbers(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64().filter(|_| n.is_f64()) {
                if let Some(r) = serde_json::Number::from_f64(round_sig(x)) {
                    *n = r;
                }
            }
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(round_numbers),
        serde_json::Value::Object(m) => m.values_mut().for_each(round_numbers),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_numbers_keep_seven_significant_digits_and_write_short() {
        for (x, want) in [
            (0.123_456_789_012_f64, "0.1234568"),
            (-140.000_000_123_4, "-140.0"),
            (1.234_567_89e-9, "1.234568e-9"),
            (12_345_678.9, "12345680.0"),
            (0.0, "0.0"),
        ] {
            let r = round_sig(x);
            assert_eq!(serde_json::to_string(&r).unwrap(), want, "{x}");
            assert!((r - x).abs() <= 5e-7 * x.abs(), "{x} -> {r}");
        }
        assert!(round_sig(f64::NAN).is_nan());
    }

    #[test]
    fn a_sloped_ground_is_sent_as_its_plane_and_free_flight_as_none() {
        let mut sc = Scenario::from_toml(
            "name = \"g\"\nduration_s = 1.0\n[ground]\nheight_m = -0.5\nslope_deg = 30.0\n",
            "test",
        )
        .unwrap();
        let g = GroundPlane::of(&sc).expect("a ground");
        let n = nalgebra::Vector3::from(g.normal);
        assert!((n.norm() - 1.0).abs() < 1e-12);
        // the plane rises along +x: its normal leans back towards -x
        assert!(n.x < 0.0 && (n.z - 30f64.to_radians().cos()).abs() < 1e-12);
        let ground = sc.ground.as_ref().unwrap();
        let p = nalgebra::Vector3::from(g.point);
        assert!(
            ground.height_of(&p).abs() < 1e-12,
            "the point lies on the plane"
        );
        assert!(
            p.cross(&n).norm() < 1e-12,
            "under the origin along the normal"
        );
        assert_eq!(g.friction, 0.8);
        assert_eq!(g.restitution, 0.0);
        sc.ground = None;
        assert_eq!(GroundPlane::of(&sc), None);
    }

    #[test]
    fn a_rough_ground_carries_its_simulators_rocks_and_a_bare_one_none() {
        let robot = astrodog_sim::Robot::a1();
        let text = "name = \"g\"\nduration_s = 1.0\n[ground]\nroughness_m = 0.05\nseed = 3\n";
        let sc = Scenario::from_toml(text, "test").unwrap();
        let sim = sc.build_sim(&robot, None).unwrap();
        assert!(!sim.rocks().is_empty());
        let g = GroundPlane::of_sim(&sc, &sim).expect("a ground");
        assert_eq!(g.rocks, sim.rocks());
        let json = serde_json::to_value(&g).unwrap();
        let first = &json["rocks"][0];
        assert_eq!(first["radius_m"], sim.rocks()[0].radius_m);
        assert_eq!(first["height_m"], sim.rocks()[0].height_m);
        assert_eq!(first["centre"][2], sim.rocks()[0].centre[2]);
        // the plane is the bare plane's
        assert_eq!(
            GroundPlane {
                rocks: Vec::new(),
                ..g
            },
            GroundPlane::of(&sc).unwrap()
        );

        let bare =
            Scenario::from_toml("name = \"g\"\nduration_s = 1.0\n[ground]\n", "test").unwrap();
        let sim = bare.build_sim(&robot, None).unwrap();
        let g = GroundPlane::of_sim(&bare, &sim).expect("a ground");
        assert!(g.rocks.is_empty());
        assert!(serde_json::to_value(&g).unwrap().get("rocks").is_none());
    }

    #[test]
    fn malformed_json_and_unknown_messages_get_different_codes() {
        assert_eq!(parse("{nope").unwrap_err().code, ErrorCode::BadJson);
        assert_eq!(parse("").unwrap_err().code, ErrorCode::BadJson);
        assert_eq!(
            parse(r#"{"type":"fly"}"#).unwrap_err().code,
            ErrorCode::BadMessage
        );
        assert_eq!(
            parse(r#"{"type":"start"}"#).unwrap_err().code,
            ErrorCode::BadMessage
        );
        assert_eq!(
            parse(r#"{"type":"start","scenario":"a","extra":1}"#)
                .unwrap_err()
                .code,
            ErrorCode::BadMessage
        );
        assert_eq!(
            parse(r#"{"type":"speed","value":"fast"}"#)
                .unwrap_err()
                .code,
            ErrorCode::BadMessage
        );
        assert_eq!(
            parse(r#"{"type":"pause"}"#).unwrap(),
            ClientMessage::Pause {}
        );
        assert_eq!(
            parse(r#"{"type":"step","frames":3}"#).unwrap(),
            ClientMessage::Step { frames: Some(3) }
        );
        assert!(matches!(
            parse(r#"{"type":"start","scenario":"pitch","policy":"zero","speed":2}"#).unwrap(),
            ClientMessage::Start(StartRequest { speed: Some(s), .. }) if s == 2.0
        ));
    }

    #[test]
    fn a_refusal_quoting_a_newline_stays_one_line() {
        let e = parse(r#"{"type":"fly\nx"}"#).unwrap_err();
        assert!(!e.message.contains('\n'), "{:?}", e.message);
        assert!(e.message.contains("fly\\nx"), "{:?}", e.message);
    }

    #[test]
    fn messages_without_fields_refuse_unknown_fields_like_start() {
        for ty in ["restart", "pause", "play", "stop", "ping"] {
            let e = parse(&format!(r#"{{"type":"{ty}","x":1}}"#)).unwrap_err();
            assert_eq!(e.code, ErrorCode::BadMessage, "{ty}: {e:?}");
            assert!(e.message.contains("unknown field"), "{ty}: {e:?}");
            assert!(parse(&format!(r#"{{"type":"{ty}"}}"#)).is_ok(), "{ty}");
        }
        let e = parse(r#"{"type":"step","frames":2,"x":1}"#).unwrap_err();
        assert_eq!(e.code, ErrorCode::BadMessage);
    }

    #[test]
    fn speeds_outside_a_tenth_to_ten_times_are_refused() {
        assert!(check_speed(0.1).is_ok());
        assert!(check_speed(10.0).is_ok());
        for s in [0.0, 0.05, 10.5, -1.0, f64::NAN] {
            assert_eq!(check_speed(s).unwrap_err().code, ErrorCode::OutOfRange);
        }
    }
}
