//! A viewer's episode: the one runner ([`run_episode`]) on its own thread, with a sink
//! that paces it to the viewer's playback (speed, pause, step) and hands each frame to
//! the viewer's bounded [`Outbox`].

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use astrodog_env::{attitude_error, run_episode, Episode, FrameSink, RewardConfig, StepRecord};
use astrodog_sim::{attitude, InitialState, Robot, Scenario, Sim, SimError};

use crate::catalog::{PolicyLoader, PolicySource};
use crate::error::{ClientError, ErrorCode};
use crate::outbox::Outbox;
use crate::protocol::{frame_message, ServerMessage};
use crate::stats::Stats;

/// A pacing lag beyond this is not made up in a burst: the clock restarts instead.
const MAX_LAG: Duration = Duration::from_millis(100);

/// Playback state shared by a viewer's socket task and its simulation thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlayState {
    /// Held: the simulation waits for `play` or `step`.
    pub paused: bool,
    /// Times real time.
    pub speed: f64,
    /// Control steps still allowed while paused.
    pub steps_allowed: u32,
    /// The viewer has gone or started another episode: the thread ends.
    pub cancelled: bool,
    /// The episode stopped on an error: playback commands no longer apply to it.
    pub failed: bool,
    /// Bumped on every change, so the sink restarts its clock.
    epoch: u64,
}

/// The playback controls of one episode.
pub struct Playback {
    state: Mutex<PlayState>,
    changed: Condvar,
}

impl Playback {
    /// Playback at `speed`, held at the first frame when `paused`.
    pub fn new(speed: f64, paused: bool) -> Self {
        Self {
            state: Mutex::new(PlayState {
                paused,
                speed,
                steps_allowed: 0,
                cancelled: false,
                failed: false,
                epoch: 0,
            }),
            changed: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, PlayState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Changes the state, calls `announce` with the new state before the simulation
    /// thread can act on it (so a viewer hears of a change before its effect), then
    /// wakes the thread.
    pub fn update(&self, f: impl FnOnce(&mut PlayState), announce: impl FnOnce(&PlayState)) {
        let mut g = self.lock();
        f(&mut g);
        g.epoch += 1;
        announce(&g);
        drop(g);
        self.changed.notify_all();
    }

    /// Ends the episode.
    pub fn cancel(&self) {
        self.update(|s| s.cancelled = true, |_| {});
    }

    /// The state now.
    pub fn get(&self) -> PlayState {
        *self.lock()
    }
}

/// Everything an episode needs, checked before its thread starts.
pub struct EpisodePlan {
    /// Episode id.
    pub id: u64,
    /// The scenario as run.
    pub scenario: Scenario,
    /// Its initial state for the robot.
    pub init: InitialState,
    /// What drives the joints.
    pub policy: PolicySource,
    /// The simulator built for it (`Scenario::build_sim`), before the `episode`
    /// message, which carries its rocks.
    pub sim: Sim,
}

/// A scenario's goal, as the runner computes it.
pub fn target_attitude(sc: &Scenario) -> attitude::Goal {
    sc.goal()
}

/// Returned by the sink to stop the runner when the viewer cancels.
fn cancelled() -> SimError {
    SimError::Config("episode stopped by the viewer".into())
}

struct ViewerSink<'a> {
    episode: u64,
    target: attitude::Goal,
    outbox: &'a Outbox,
    playback: &'a Playback,
    seq: u64,
    last_seq: u64,
    dt: f64,
    /// Wall clock and sim time at the last (re)start of the clock.
    anchor: (Instant, f64),
    epoch: u64,
}

impl ViewerSink<'_> {
    /// Blocks until the frame after `t` is due; Err when cancelled.
    fn wait_for_next(&mut self, t: f64) -> Result<(), SimError> {
        let mut g = self.playback.lock();
        loop {
            if g.cancelled {
                return Err(cancelled());
            }
            if g.epoch != self.epoch {
                self.epoch = g.epoch;
                self.anchor = (Instant::now(), t);
            }
            if g.paused {
                if g.steps_allowed > 0 {
                    g.steps_allowed -= 1;
                    return Ok(());
                }
                g = self
                    .playback
                    .changed
                    .wait(g)
                    .unwrap_or_else(|e| e.into_inner());
                continue;
            }
            let due = self.anchor.0
                + Duration::from_secs_f64(((t + self.dt - self.anchor.1) / g.speed).max(0.0));
            let now = Instant::now();
            if now >= due {
                if now - due > MAX_LAG {
                    // the machine fell behind: go on at the set speed from here
                    self.anchor = (now, t);
                }
                return Ok(());
            }
            g = self
                .playback
                .changed
                .wait_timeout(g, due - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }
}

impl FrameSink for ViewerSink<'_> {
    fn frame(&mut self, sim: &Sim, rec: &StepRecord<'_>) -> astrodog_sim::Result<()> {
        let produced = Instant::now();
        if self.playback.get().cancelled {
            return Err(cancelled());
        }
        let e = attitude_error(rec.frame, &self.target).map(f64::to_degrees);
        let text = frame_message(
            self.episode,
            self.seq,
            [e.x, e.y, e.z],
            &rec.frame.record(sim.robot(), rec.reward),
        );
        if !self.outbox.push_frame(self.episode, text, produced) {
            return Err(cancelled());
        }
        self.seq += 1;
        if self.seq > self.last_seq {
            return Ok(());
        }
        self.wait_for_next(rec.frame.t)
    }
}

/// Starts an episode's thread. It runs the episode through the one runner, sends its
/// frames and then its summary (or the error that stopped it), and ends early when the
/// playback is cancelled. Dropping the returned handle detaches the thread.
pub fn spawn(
    plan: EpisodePlan,
    robot: Arc<Robot>,
    loader: Arc<dyn PolicyLoader>,
    outbox: Arc<Outbox>,
    playback: Arc<Playback>,
    stats: Arc<Stats>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let gauge = stats.episode();
    std::thread::Builder::new()
        .name(format!("episode-{}", plan.id))
        .spawn(move || {
            let _gauge = gauge;
            let id = plan.id;
            let report = |code: ErrorCode, e: String| {
                // marked before the viewer hears of it, so its next command sees the failure
                playback.update(|s| s.failed = true, |_| {});
                let err = ClientError::new(code, e);
                outbox.push_control(
                    ServerMessage::Error {
                        episode: Some(id),
                        error: &err,
                    }
                    .to_text(),
                );
            };
            let mut controller =
                match plan
                    .policy
                    .controller(&robot, &plan.scenario, &plan.init, loader.as_ref())
                {
                    Ok(c) => c,
                    Err(e) => return report(ErrorCode::PolicyUnavailable, e),
                };
            let steps = plan.scenario.num_steps() as u64;
            let mut sink = ViewerSink {
                episode: id,
                target: target_attitude(&plan.scenario),
                outbox: &outbox,
                playback: &playback,
                seq: 0,
                last_seq: steps,
                dt: 1.0 / plan.scenario.control_hz,
                anchor: (Instant::now(), 0.0),
                epoch: playback.get().epoch,
            };
            let mut episode = Episode::new(plan.sim, plan.scenario);
            let result = run_episode(
                &mut episode,
                controller.as_mut(),
                RewardConfig::default(),
                &mut [&mut sink],
            );
            let frames = sink.seq;
            if playback.get().cancelled {
                return;
            }
            match result {
                Ok(summary) => outbox.push_control(
                    ServerMessage::End {
                        episode: id,
                        frames,
                        dropped: outbox.dropped(),
                        summary: &summary,
                    }
                    .to_text(),
                ),
                Err(e) => report(ErrorCode::SimFailed, e.to_string()),
            }
        })
}
