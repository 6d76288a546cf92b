// Episodes and their timeline: a live episode's frames as they arrive, the replay of
// recorded frames (a finished live episode or a trajectory file), seeking, and the
// compared episode (B) shown at the same time as the shown one (A).
import { app, $ } from './app.js';
import { send } from './socket.js';
import { frameAt } from './trajectory.js';

/** Listeners for changes the controls show (buttons, link); set by controls.js. */
export const changed = { buttons: () => {}, link: () => {} };

function resetPlots(ep) {
  const sc = ep.info.scenario;
  app.plots.reset(sc.duration_s, sc.target.attitude_deg, sc.success ? sc.success.tolerance_deg : null);
  app.view.resetTrail();
}

/** B's frame at A's frame's time. */
export function compareFrameFor(f) {
  return app.compare && f ? frameAt(app.compare.frames, f.t) : null;
}

function show(f) {
  const b = compareFrameFor(f);
  app.plots.push(f, b);
  app.view.pushTrail(f.base_pos);
  app.latest = f;
  app.latestB = b;
}

// ---------- a live episode ----------
export function beginEpisode(info) {
  // contactT: the time of the first frame received with a link on the ground
  app.episode = { source: 'live', info, frames: [], ended: false, summary: null, dropped: 0, lastSeq: -1, rewardSum: 0, contactT: null };
  app.replay = null;
  app.mode = 'live';
  app.paused = info.paused;
  app.latest = null;
  app.latestB = null;
  app.shownSeq = -1;
  resetPlots(app.episode);
  app.view.setTarget(info.target_quat_wxyz);
  app.view.setGround(info.ground_plane || null);
  changed.buttons();
}

export function onFrame(msg) {
  const ep = app.episode;
  if (!ep || ep.source !== 'live' || msg.episode !== ep.info.episode) return;
  if (msg.seq !== ep.lastSeq + 1) ep.dropped += msg.seq - ep.lastSeq - 1;
  ep.lastSeq = msg.seq;
  const f = msg.frame;
  f.attitude_error_deg = msg.attitude_error_deg;
  f.seq = msg.seq;
  if (msg.seq > 0) ep.rewardSum += f.reward.total;
  f.reward_sum = ep.rewardSum;
  // the drive's work so far, sum |tau qd| dt, as eval reports it
  const prev = ep.frames[ep.frames.length - 1];
  let power = 0;
  for (let k = 0; k < f.tau.length; k++) power += Math.abs(f.tau[k] * f.qd[k]);
  f.work_j = prev && msg.seq > 0 ? prev.work_j + power / ep.info.control_hz : 0;
  f.index = ep.frames.length;
  if (ep.contactT == null && f.ground_contacts && f.ground_contacts.length) ep.contactT = f.t;
  ep.frames.push(f);
  app.framesReceived += 1;
  app.rate.frames.push(performance.now());
  if (app.mode === 'live') show(f);
  if (app.pendingTime != null && f.t >= app.pendingTime - 1e-9) {
    const t = app.pendingTime;
    app.pendingTime = null;
    seekTime(t);
  }
}

export function onEnd(msg) {
  const ep = app.episode;
  if (!ep || ep.source !== 'live' || msg.episode !== ep.info.episode) return;
  ep.ended = true;
  ep.summary = msg.summary;
  ep.serverDropped = msg.dropped;
  if (app.mode === 'live') app.mode = 'done';
  if (app.pendingTime != null) {
    const t = app.pendingTime;
    app.pendingTime = null;
    seekTime(t);
  }
  app.plots.flush(performance.now(), true);
  changed.buttons();
  changed.link();
}

/** An episode the server could not run is over. */
export function onEpisodeError(msg) {
  if (app.episode && app.episode.source === 'live' && msg.episode === app.episode.info.episode && app.mode === 'live') {
    app.episode.ended = true;
    app.mode = 'done';
    changed.buttons();
  }
}

// ---------- replay ----------
/** Plays the shown episode's recorded frames from the start. */
export function startReplay() {
  const ep = app.episode;
  if (!ep || !ep.frames.length) return;
  if (app.mode === 'live' && !ep.ended) send({ type: 'stop' });
  resetPlots(ep);
  app.replay = { idx: 0, simTime: 0, playing: true };
  app.mode = 'replay';
  advanceReplay(1);
  changed.buttons();
}

/**
 * Shows recorded frame `i`, paused. `stopLive` ends a live episode still running (the
 * default, for tests and debugging); the timeline and links keep it running so that
 * the replay can go on past what has arrived.
 */
export function seek(i, { stopLive = true } = {}) {
  const ep = app.episode;
  if (!ep || i < 0 || i >= ep.frames.length) return false;
  if (stopLive && app.mode === 'live' && !ep.ended) send({ type: 'stop' });
  resetPlots(ep);
  app.replay = { idx: 0, simTime: 0, playing: false };
  app.mode = 'replay';
  advanceReplay(i + 1);
  app.plots.flush(performance.now(), true);
  changed.buttons();
  changed.link();
  return true;
}

/** Shows the last frame at or before time `t` (s), paused. */
export function seekTime(t) {
  const ep = app.episode;
  if (!ep || !ep.frames.length) return false;
  const f = frameAt(ep.frames, t);
  return seek(ep.frames.indexOf(f), { stopLive: false });
}

export function stopReplay() {
  app.replay = null;
  app.mode = app.episode ? 'done' : 'idle';
}

/** Shows the next `n` recorded frames. */
export function advanceReplay(n) {
  const r = app.replay;
  const ep = app.episode;
  const frames = ep.frames;
  for (let i = 0; i < n && r.idx < frames.length; i++) {
    const f = frames[r.idx++];
    show(f);
    r.simTime = f.t;
  }
  if (r.idx >= frames.length && ep.ended) {
    r.playing = false;
    app.plots.flush(performance.now(), true);
  }
}

/** Advances a playing replay by `dt` seconds of wall time at the chosen speed. */
export function tickReplay(dt) {
  const r = app.replay;
  if (!r || !r.playing) return;
  const ep = app.episode;
  const frames = ep.frames;
  r.simTime += dt * app.speed;
  while (r.idx < frames.length && frames[r.idx].t <= r.simTime) show(frames[r.idx++]);
  if (r.idx >= frames.length) {
    if (ep.ended) {
      r.playing = false;
      app.plots.flush(performance.now(), true);
      changed.buttons();
      changed.link();
    } else {
      r.simTime = Math.min(r.simTime, frames.length ? frames[frames.length - 1].t : 0);
    }
  }
}

// ---------- files and the compared episode ----------
/** Shows an episode read from a trajectory file, replaying it from the start. */
export function showFileEpisode(ep) {
  if (app.episode && app.episode.source === 'live' && app.mode === 'live' && !app.episode.ended) send({ type: 'stop' });
  app.episode = ep;
  app.paused = false;
  app.latest = null;
  app.latestB = null;
  app.shownSeq = -1;
  app.view.setTarget(ep.info.target_quat_wxyz);
  app.view.setGround(ep.info.ground_plane || null);
  startReplay();
  changed.link();
}

/** Sets (or clears, with null) the compared episode, B; A's plots are redrawn with it. */
export function setCompare(ep) {
  app.compare = ep;
  app.view.setSecond(!!ep);
  app.plots.setCompare(!!ep);
  app.latestB = null;
  // redraw what A has shown so far with B beside it
  const a = app.episode;
  if (a && a.frames.length) {
    const upto = app.mode === 'replay' && app.replay ? app.replay.idx : a.frames.length;
    resetPlots(a);
    for (let i = 0; i < upto; i++) show(a.frames[i]);
    app.plots.flush(performance.now(), true);
  }
  if (ep && !app.latestB && ep.frames.length) app.latestB = ep.frames[0];
  app.shownSeq = -1;
  changed.buttons();
  changed.link();
}

/** The current time shown (s), or null. */
export function shownTime() {
  return app.latest ? app.latest.t : null;
}

/** Keeps the timeline slider at the shown frame. */
export function updateTimeline() {
  const el = $('timeline');
  const ep = app.episode;
  const n = ep ? ep.frames.length : 0;
  el.disabled = n < 2;
  el.max = String(Math.max(0, n - 1));
  if (document.activeElement !== el && app.latest) el.value = String(app.latest.index ?? 0);
  $('timeline-out').textContent = app.latest ? `${app.latest.t.toFixed(2)} s` : '–';
}
