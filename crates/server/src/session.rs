//! One viewer's connection: reads its commands (size- and rate-limited), runs at most
//! one episode for it, and writes its outbox to the socket.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use astrodog_sim::Scenario;
use axum::extract::ws::{CloseFrame, Message, WebSocket};
use futures_util::{SinkExt, StreamExt};

use crate::episode::{self, EpisodePlan, Playback};
use crate::error::{ClientError, ErrorCode};
use crate::outbox::{Outbox, Outgoing};
use crate::protocol::{
    self, check_speed, ClientMessage, EpisodeInfo, LimitsInfo, ServerMessage, StartRequest,
    MAX_SPEED, MAX_STEP_FRAMES, MIN_SPEED,
};
use crate::AppState;

/// WebSocket close codes (RFC 6455).
const CLOSE_GOING_AWAY: u16 = 1001;
const CLOSE_POLICY: u16 = 1008;
const CLOSE_TOO_BIG: u16 = 1009;
const CLOSE_TRY_LATER: u16 = 1013;

/// Token bucket: `rate` messages a second on average, bursts of `burst`.
struct RateLimit {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
    /// When the viewer was last told it is over the limit.
    warned: Option<Instant>,
}

impl RateLimit {
    fn new(rate: f64, burst: f64) -> Self {
        Self {
            rate,
            burst,
            tokens: burst,
            last: Instant::now(),
            warned: None,
        }
    }

    fn allow(&mut self) -> bool {
        let now = Instant::now();
        self.tokens = (self.tokens + (now - self.last).as_secs_f64() * self.rate).min(self.burst);
        self.last = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }

    /// Whether to tell the viewer now (at most once a second).
    fn should_warn(&mut self) -> bool {
        let now = Instant::now();
        if self
            .warned
            .is_some_and(|w| now - w < Duration::from_secs(1))
        {
            return false;
        }
        self.warned = Some(now);
        true
    }
}

/// The episode a viewer is watching.
struct Current {
    id: u64,
    playback: Arc<Playback>,
}

struct Session {
    app: Arc<AppState>,
    outbox: Arc<Outbox>,
    current: Option<Current>,
    last_start: Option<StartRequest>,
}

fn error_text(episode: Option<u64>, e: &ClientError) -> String {
    ServerMessage::Error { episode, error: e }.to_text()
}

impl Session {
    fn send_error(&self, e: &ClientError) {
        self.outbox
            .push_control(error_text(self.current.as_ref().map(|c| c.id), e));
    }

    fn stop_current(&mut self) {
        if let Some(c) = self.current.take() {
            c.playback.cancel();
        }
    }

    /// Checks a start request against the catalog and the scenario's own validation.
    fn plan(&self, req: &StartRequest) -> Result<(String, EpisodePlan, f64), ClientError> {
        let catalog = &self.app.catalog;
        let base = catalog.scenario(&req.scenario)?;
        let policy_id = req
            .policy
            .clone()
            .unwrap_or_else(|| crate::catalog::ZERO_POLICY.into());
        let policy = catalog.policy(&policy_id)?.clone();
        let speed = check_speed(req.speed.unwrap_or(1.0))?;
        let mut sc = base.clone();
        if let Some(a) = req.initial_attitude_deg {
            sc.initial.attitude_deg = a;
        }
        if let Some(a) = req.target_attitude_deg {
            sc.target.attitude_deg = a;
        }
        if let Some(p) = &req.perturb {
            apply_perturb(&mut sc, p)?;
        }
        let sc = revalidate(sc)?;
        let init = sc
            .initial_state(&self.app.robot)
            .map_err(|e| ClientError::new(ErrorCode::OutOfRange, e.to_string()))?;
        // built here rather than on the episode's thread: the episode message carries
        // the rocks it lays (a rough ground's take about 10 ms in a release build)
        let sim = sc
            .build_sim(&self.app.robot, None)
            .map_err(|e| ClientError::new(ErrorCode::SimFailed, e.to_string()))?;
        let id = self.app.next_episode.fetch_add(1, Ordering::Relaxed) + 1;
        Ok((
            policy_id,
            EpisodePlan {
                id,
                scenario: sc,
                init,
                policy,
                sim,
            },
            speed,
        ))
    }

    fn start(&mut self, req: StartRequest) {
        let (policy_id, plan, speed) = match self.plan(&req) {
            Ok(p) => p,
            Err(e) => return self.send_error(&e),
        };
        self.stop_current();
        let id = plan.id;
        self.outbox.begin_episode(id);
        let info = EpisodeInfo {
            episode: id,
            scenario_id: req.scenario.clone(),
            scenario: plan.scenario.clone(),
            policy: policy_id,
            control_hz: plan.scenario.control_hz,
            frames: plan.scenario.num_steps() + 1,
            joint_names: astrodog_sim::JOINT_NAMES,
            link_names: self.app.robot.link_names(),
            target_quat_wxyz: {
                let q = episode::target_attitude(&plan.scenario).target;
                [q.w, q.i, q.j, q.k]
            },
            speed,
            paused: req.paused,
            ground_plane: protocol::GroundPlane::of_sim(&plan.scenario, &plan.sim),
        };
        self.outbox
            .push_control(ServerMessage::Episode(Box::new(info)).to_text());
        let playback = Arc::new(Playback::new(speed, req.paused));
        match episode::spawn(
            plan,
            self.app.robot.clone(),
            self.app.policy_loader.clone(),
            self.outbox.clone(),
            playback.clone(),
            self.app.stats.clone(),
        ) {
            Ok(_) => {
                self.current = Some(Current { id, playback });
                self.last_start = Some(req);
            }
            Err(e) => self.send_error(&ClientError::new(
                ErrorCode::Busy,
                format!("cannot start a simulation thread: {e}"),
            )),
        }
    }

    /// Applies a playback command to the current episode and reports the new state.
    fn control(&mut self, f: impl FnOnce(&mut episode::PlayState)) {
        let Some(c) = &self.current else {
            return self.send_error(&ClientError::new(
                ErrorCode::NoEpisode,
                "no episode: send a start message first",
            ));
        };
        if c.playback.get().failed {
            return self.send_error(&ClientError::new(
                ErrorCode::NoEpisode,
                format!("episode {} failed: start another", c.id),
            ));
        }
        let outbox = &self.outbox;
        c.playback.update(f, |s| {
            outbox.push_control(
                ServerMessage::State {
                    episode: c.id,
                    paused: s.paused,
                    speed: s.speed,
                }
                .to_text(),
            )
        });
    }

    fn handle(&mut self, msg: ClientMessage) {
        match msg {
            ClientMessage::Start(req) => self.start(req),
            ClientMessage::Restart {} => match self.last_start.clone() {
                Some(req) => self.start(req),
                None => self.send_error(&ClientError::new(
                    ErrorCode::NoEpisode,
                    "nothing to restart: send a start message first",
                )),
            },
            ClientMessage::Pause {} => self.control(|s| s.paused = true),
            ClientMessage::Play {} => self.control(|s| {
                s.paused = false;
                s.steps_allowed = 0;
            }),
            ClientMessage::Step { frames } => {
                let n = frames.unwrap_or(1);
                if n == 0 || n > MAX_STEP_FRAMES {
                    return self.send_error(&ClientError::new(
                        ErrorCode::OutOfRange,
                        format!("step frames {n} is outside [1, {MAX_STEP_FRAMES}]"),
                    ));
                }
                self.control(|s| {
                    s.paused = true;
                    s.steps_allowed = s.steps_allowed.saturating_add(n).min(MAX_STEP_FRAMES);
                })
            }
            ClientMessage::Speed { value } => match check_speed(value) {
                Ok(v) => self.control(|s| s.speed = v),
                Err(e) => self.send_error(&e),
            },
            ClientMessage::Stop {} => {
                if self.current.is_none() {
                    return self.send_error(&ClientError::new(
                        ErrorCode::NoEpisode,
                        "no episode to stop",
                    ));
                }
                self.stop_current();
            }
            ClientMessage::Ping {} => self.outbox.push_control(ServerMessage::Pong.to_text()),
        }
    }
}

/// A scenario changed by a viewer, checked by the scenario file's own validation.
fn revalidate(sc: Scenario) -> Result<Scenario, ClientError> {
    let text = toml::to_string(&sc)
        .map_err(|e| ClientError::new(ErrorCode::OutOfRange, format!("invalid start: {e}")))?;
    Scenario::from_toml(&text, "(start request)").map_err(|e| {
        let reason = match e {
            astrodog_sim::SimError::Scenario { reason, .. } => reason,
            other => other.to_string(),
        };
        ClientError::new(ErrorCode::OutOfRange, reason)
    })
}

/// Frame messages are gathered into one `frames` message at most this often: a live
/// episode at 10x makes 2,400 frames a second, and the page's cost is per message.
pub const FRAME_BATCH_INTERVAL: Duration = Duration::from_millis(16);
/// Frames in one `frames` message at most.
pub const FRAME_BATCH_MAX: usize = 256;

/// Writes the outbox to the socket until it closes or a write stalls for too long.
/// Frames go out as `{"type":"frames","frames":[frame message, ...]}`: those queued
/// one after another, at most one such message per [`FRAME_BATCH_INTERVAL`].
async fn write_loop(
    mut tx: futures_util::stream::SplitSink<WebSocket, Message>,
    outbox: Arc<Outbox>,
    app: Arc<AppState>,
) {
    let timeout = app.limits.send_timeout;
    let mut next_batch = tokio::time::Instant::now();
    while let Some(m) = outbox.pop().await {
        let mut produced = Vec::new();
        let (msg, last) = match m {
            Outgoing::Frame { text, produced: p } => {
                // let the frames of the next few milliseconds join this one
                tokio::time::sleep_until(next_batch).await;
                next_batch = tokio::time::Instant::now() + FRAME_BATCH_INTERVAL;
                let mut body = String::with_capacity(text.len() * 8);
                body.push_str(r#"{"type":"frames","frames":["#);
                body.push_str(&text);
                produced.push(p);
                for (text, p) in outbox.take_frames(FRAME_BATCH_MAX - 1) {
                    body.push(',');
                    body.push_str(&text);
                    produced.push(p);
                }
                body.push_str("]}");
                (Message::Text(body.into()), false)
            }
            Outgoing::Control(text) => (Message::Text(text.into()), false),
            Outgoing::Close(code, reason) => (
                Message::Close(Some(CloseFrame {
                    code,
                    reason: reason.into(),
                })),
                true,
            ),
        };
        match tokio::time::timeout(timeout, tx.send(msg)).await {
            Ok(Ok(())) => {
                for p in produced {
                    app.stats.frame_sent(p.elapsed());
                }
            }
            // the viewer is gone, or has not read for `timeout`: give up on it
            _ => break,
        }
        if last {
            break;
        }
    }
    outbox.close();
}

/// Serves one viewer until it leaves or the server shuts down.
pub async fn run(socket: WebSocket, app: Arc<AppState>) {
    let _viewer = app.stats.viewer();
    let limits = &app.limits;
    let outbox = Arc::new(Outbox::new(limits.frame_buffer, app.stats.clone()));
    let (tx, mut rx) = socket.split();
    let mut writer = tokio::spawn(write_loop(tx, outbox.clone(), app.clone()));
    if app.stats.viewers() > limits.max_viewers {
        let e = ClientError::new(
            ErrorCode::Busy,
            format!(
                "the server already has {} viewers; try again later",
                limits.max_viewers
            ),
        );
        outbox.push_control(error_text(None, &e));
        outbox.push_close(CLOSE_TRY_LATER, "server busy");
        let _ = tokio::time::timeout(Duration::from_secs(2), writer).await;
        return;
    }
    outbox.push_control(
        ServerMessage::Hello {
            version: env!("CARGO_PKG_VERSION"),
            limits: LimitsInfo {
                max_message_bytes: limits.max_message_bytes,
                messages_per_s: limits.messages_per_s,
                frame_buffer: limits.frame_buffer,
                speed: [MIN_SPEED, MAX_SPEED],
            },
        }
        .to_text(),
    );
    let mut session = Session {
        app: app.clone(),
        outbox: outbox.clone(),
        current: None,
        last_start: None,
    };
    let mut rate = RateLimit::new(limits.messages_per_s, limits.message_burst);
    let mut shutdown = app.shutdown.clone();
    loop {
        let msg = tokio::select! {
            m = rx.next() => m,
            _ = &mut writer => break,
            _ = shutdown.changed() => {
                outbox.push_close(CLOSE_GOING_AWAY, "server shutting down");
                break;
            }
        };
        let text = match msg {
            None | Some(Ok(Message::Close(_))) => break,
            Some(Err(e)) => {
                // tungstenite refuses a message above the protocol limit and stops reading
                let reason = format!("message refused: {e}");
                let code = if reason.contains("too long") || reason.contains("too big") {
                    CLOSE_TOO_BIG
                } else {
                    CLOSE_POLICY
                };
                let mut r = reason;
                r.truncate(120);
                outbox.push_close(code, r);
                break;
            }
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            Some(Ok(Message::Binary(b))) => Err(b.len()),
            Some(Ok(Message::Text(t))) => Ok(t),
        };
        if !rate.allow() {
            if rate.should_warn() {
                session.send_error(&ClientError::new(
                    ErrorCode::RateLimited,
                    format!(
                        "too many messages: at most {} a second (bursts of {}); the excess is ignored",
                        limits.messages_per_s, limits.message_burst
                    ),
                ));
            }
            continue;
        }
        let text = match text {
            Ok(t) => t,
            Err(_) => {
                session.send_error(&ClientError::new(
                    ErrorCode::BadMessage,
                    "binary messages are not understood: send JSON text",
                ));
                continue;
            }
        };
        if text.len() > limits.max_message_bytes {
            session.send_error(&ClientError::new(
                ErrorCode::TooLarge,
                format!(
                    "message of {} bytes is over the limit of {} bytes",
                    text.len(),
                    limits.max_message_bytes
                ),
            ));
            continue;
        }
        match protocol::parse(text.as_str()) {
            Ok(m) => session.handle(m),
            Err(e) => session.send_error(&e),
        }
    }
    // a closed tab frees its episode
    session.stop_current();
    outbox.close();
    if !writer.is_finished() {
        // let a queued close frame go out, then drop the connection
        let _ = tokio::time::timeout(Duration::from_secs(1), &mut writer).await;
        writer.abort();
    }
}

/// The page's perturbation controls as the scenario's values; the scenario's own
/// validation then checks them like any scenario file's.
fn apply_perturb(
    sc: &mut astrodog_sim::Scenario,
    p: &crate::protocol::PagePerturb,
) -> Result<(), ClientError> {
    let bad = |m: String| Err(ClientError::new(ErrorCode::OutOfRange, m));
    let finite = [
        p.tumble_dps,
        p.latency_ms,
        p.attitude_noise_deg,
        p.mass_error_pct,
    ];
    if finite.iter().any(|v| !v.is_finite()) {
        return bad("perturb: every value must be finite".into());
    }
    if !(0.0..=90.0).contains(&p.tumble_dps) {
        return bad(format!(
            "perturb.tumble_dps = {} must be in [0, 90]",
            p.tumble_dps
        ));
    }
    if !(0.0..=500.0).contains(&p.latency_ms) {
        return bad(format!(
            "perturb.latency_ms = {} must be in [0, 500]",
            p.latency_ms
        ));
    }
    if !(-50.0..=50.0).contains(&p.mass_error_pct) {
        return bad(format!(
            "perturb.mass_error_pct = {} must be in [-50, 50]",
            p.mass_error_pct
        ));
    }
    if sc.planar {
        sc.initial.body_rate_dps = [0.0, p.tumble_dps, 0.0];
    } else {
        sc.initial.body_rate_dps = [p.tumble_dps; 3];
    }
    let hz = sc.control_hz;
    let steps = (p.latency_ms / 1000.0 * hz - 1e-9).ceil().max(0.0);
    sc.perturb.latency_s = steps / hz;
    sc.perturb.attitude_noise_deg = p.attitude_noise_deg;
    sc.perturb.mass_scale = 1.0 + p.mass_error_pct / 100.0;
    sc.perturb.inertia_scale = 1.0 + p.mass_error_pct / 100.0;
    sc.perturb.seed = p.seed;
    Ok(())
}

#[cfg(test)]
mod perturb_tests {
    use super::*;
    use crate::protocol::PagePerturb;

    fn pitch() -> astrodog_sim::Scenario {
        astrodog_sim::Scenario::from_toml(
            "name = \"p\"\nduration_s = 1.0\n[initial]\nattitude_deg = [0.0, 40.0, 0.0]\n",
            "test",
        )
        .unwrap()
    }

    #[test]
    fn the_page_controls_become_the_scenarios_tumble_and_perturbation() {
        let mut sc = pitch();
        let p = PagePerturb {
            tumble_dps: 10.0,
            latency_ms: 20.0,
            attitude_noise_deg: 2.0,
            mass_error_pct: -20.0,
            seed: 9,
        };
        apply_perturb(&mut sc, &p).unwrap();
        assert_eq!(sc.initial.body_rate_dps, [10.0; 3]);
        // 20 ms at 240 Hz is 4.8 steps: rounded up to five whole steps
        assert!((sc.perturb.latency_s - 5.0 / 240.0).abs() < 1e-15);
        assert!((sc.perturb.mass_scale - 0.8).abs() < 1e-15);
        assert!((sc.perturb.inertia_scale - 0.8).abs() < 1e-15);
        assert_eq!((sc.perturb.attitude_noise_deg, sc.perturb.seed), (2.0, 9));
        let sc = revalidate(sc).expect("a valid scenario");
        assert!(sc.perturb.validate(sc.control_hz).is_ok());
        for bad in [
            PagePerturb {
                tumble_dps: -1.0,
                ..Default::default()
            },
            PagePerturb {
                latency_ms: f64::NAN,
                ..Default::default()
            },
            PagePerturb {
                mass_error_pct: 80.0,
                ..Default::default()
            },
        ] {
            let e = apply_perturb(&mut pitch(), &bad).unwrap_err();
            assert_eq!(e.code, ErrorCode::OutOfRange);
        }
        let mut sc = pitch();
        apply_perturb(
            &mut sc,
            &PagePerturb {
                attitude_noise_deg: 200.0,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            revalidate(sc).is_err(),
            "the scenario's own check refuses 200 deg of noise"
        );
    }
}
