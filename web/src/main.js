// astrodog's page: connects to `astrodog serve`, runs one episode at a time for this
// viewer, and shows it live (3D view, plots, HUD) or replays the last one from its
// recorded frames without simulating again.
import { RobotView } from './scene.js';
import { Plots } from './plots.js';

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);

const app = {
  ws: null,
  connected: false,
  robot: null,
  scenarios: new Map(),
  policies: [],
  episode: null, // { info, frames, ended, summary, dropped, lastSeq, rewardSum }
  mode: 'idle', // idle | live | done | replay
  paused: false,
  speed: 1,
  replay: null, // { idx, simTime, playing }
  latest: null,
  latestError: null,
  shownSeq: -1,
  framesReceived: 0,
  errors: [],
  rate: { frames: [], renders: [] },
  view: null,
  plots: null,
};

// ---------- helpers ----------
const PLAY_ICON = '<svg viewBox="0 0 16 16" width="14" height="14"><path d="M4 2.5v11l9-5.5z" fill="currentColor"/></svg>';
const PAUSE_ICON = '<svg viewBox="0 0 16 16" width="14" height="14"><rect x="3.5" y="2.5" width="3" height="11" fill="currentColor"/><rect x="9.5" y="2.5" width="3" height="11" fill="currentColor"/></svg>';
const fmtDeg = (v) => (v == null ? '–' : `${v.toFixed(1)}°`);
const speedFromSlider = (v) => Math.pow(10, Number(v));
const sliderFromSpeed = (s) => Math.log10(s);

let toastTimer = null;
function toast(msg) {
  const el = $('toast');
  el.textContent = msg;
  el.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => (el.hidden = true), 6000);
}

function setStatus(text, cls) {
  const el = $('status');
  el.textContent = text;
  el.className = `pill ${cls || ''}`;
}

function send(msg) {
  if (app.ws && app.ws.readyState === WebSocket.OPEN) app.ws.send(JSON.stringify(msg));
}

// ---------- controls ----------
function attitudeFromSliders(prefix) {
  return [0, 1, 2].map((k) => Number($(`${prefix}-${k}`).value));
}

function setSliders(prefix, values) {
  values.forEach((v, k) => {
    $(`${prefix}-${k}`).value = v;
    $(`${prefix}-${k}-out`).textContent = `${Math.round(v)}°`;
  });
}

function selectedScenario() {
  return app.scenarios.get($('scenario').value);
}

function scenarioToSliders() {
  const sc = selectedScenario();
  if (!sc) return;
  setSliders('init', sc.initial.attitude_deg);
  setSliders('target', sc.target.attitude_deg);
  // a planar (air-bearing) scenario turns about pitch only
  for (const p of ['init', 'target']) for (const k of [0, 2]) $(`${p}-${k}`).disabled = !!sc.planar;
}

function run() {
  if (app.replay) stopReplay();
  send({
    type: 'start',
    scenario: $('scenario').value,
    policy: $('policy').value,
    initial_attitude_deg: attitudeFromSliders('init'),
    target_attitude_deg: attitudeFromSliders('target'),
    speed: app.speed,
    perturb: perturbFromControls(),
  });
}

// ---------- perturbation controls ----------
const PERTURB = [
  ['p-tumble', 'tumble_dps', (v) => `${v} °/s`],
  ['p-latency', 'latency_ms', (v) => `${v} ms`],
  ['p-noise', 'attitude_noise_deg', (v) => `${v} °`],
  ['p-mass', 'mass_error_pct', (v) => `${v > 0 ? '+' : ''}${v} %`],
];

function perturbFromControls() {
  const p = { seed: Math.max(0, Math.floor(Number($('p-seed').value) || 0)) };
  for (const [id, key] of PERTURB) p[key] = Number($(id).value);
  return p;
}

function showPerturb() {
  for (const [id, , fmt] of PERTURB) $(`${id}-out`).textContent = fmt(Number($(id).value));
}

function resetPerturb() {
  for (const [id] of PERTURB) $(id).value = 0;
  $('p-seed').value = 0;
  showPerturb();
}


function togglePlay() {
  if (app.mode === 'replay') {
    app.replay.playing = !app.replay.playing;
  } else if (app.mode === 'live') {
    send({ type: app.paused ? 'play' : 'pause' });
  } else if (app.mode === 'done' && app.episode) {
    startReplay();
  } else {
    run();
  }
  updateButtons();
}

function step() {
  if (app.mode === 'replay') {
    app.replay.playing = false;
    advanceReplay(1);
  } else if (app.mode === 'live') {
    send({ type: 'step' });
  }
  updateButtons();
}

let speedTimer = null;
function onSpeed() {
  app.speed = Math.round(speedFromSlider($('speed').value) * 100) / 100;
  $('speed-out').textContent = `${app.speed.toFixed(2)}×`;
  if (app.mode === 'live') {
    // the server allows a few messages a second: send the last value of a drag
    clearTimeout(speedTimer);
    speedTimer = setTimeout(() => send({ type: 'speed', value: app.speed }), 120);
  }
}

function updateButtons() {
  const playing =
    (app.mode === 'live' && !app.paused) || (app.mode === 'replay' && app.replay && app.replay.playing);
  $('play').innerHTML = playing ? PAUSE_ICON : PLAY_ICON;
  $('play').title = playing ? 'Pause (space)' : 'Play (space)';
  $('step').disabled = !(app.mode === 'live' || app.mode === 'replay');
  $('restart').disabled = !app.episode;
  $('replay').disabled = !(app.episode && app.episode.frames.length > 1 && app.mode !== 'live');
  const mode = $('hud-mode');
  const label = app.mode === 'live' ? (app.paused ? 'PAUSED' : 'LIVE') : app.mode === 'replay' ? (playing ? 'REPLAY' : 'REPLAY · PAUSED') : app.mode === 'done' ? 'ENDED' : 'IDLE';
  mode.textContent = label;
  mode.className = `mode ${app.mode === 'live' ? (app.paused ? 'paused' : 'live') : app.mode}`;
}

// ---------- episodes ----------
function beginEpisode(info) {
  const sc = info.scenario;
  app.episode = { info, frames: [], ended: false, summary: null, dropped: 0, lastSeq: -1, rewardSum: 0 };
  app.mode = 'live';
  app.paused = info.paused;
  app.latest = null;
  app.shownSeq = -1;
  app.plots.reset(sc.duration_s, sc.target.attitude_deg, sc.success ? sc.success.tolerance_deg : null);
  app.view.setTarget(info.target_quat_wxyz);
  $('hud-tgt-0').textContent = fmtDeg(sc.target.attitude_deg[0]);
  $('hud-tgt-1').textContent = fmtDeg(sc.target.attitude_deg[1]);
  $('hud-tgt-2').textContent = fmtDeg(sc.target.attitude_deg[2]);
  updateButtons();
}

function onFrame(msg) {
  const ep = app.episode;
  if (!ep || msg.episode !== ep.info.episode) return;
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
  ep.frames.push(f);
  app.framesReceived += 1;
  app.rate.frames.push(performance.now());
  if (app.mode === 'live') {
    app.plots.push(f);
    app.latest = f;
  }
}

function onEnd(msg) {
  const ep = app.episode;
  if (!ep || msg.episode !== ep.info.episode) return;
  ep.ended = true;
  ep.summary = msg.summary;
  ep.serverDropped = msg.dropped;
  if (app.mode === 'live') app.mode = 'done';
  app.plots.flush(performance.now(), true);
  updateButtons();
}

function startReplay() {
  const ep = app.episode;
  if (!ep || !ep.frames.length) return;
  if (app.mode === 'live' && !ep.ended) send({ type: 'stop' });
  const sc = ep.info.scenario;
  app.plots.reset(sc.duration_s, sc.target.attitude_deg, sc.success ? sc.success.tolerance_deg : null);
  app.replay = { idx: 0, simTime: 0, playing: true };
  app.mode = 'replay';
  advanceReplay(1);
  updateButtons();
}

/** Shows recorded frame `i` of the last episode, paused (for tests and debugging). */
function seek(i) {
  const ep = app.episode;
  if (!ep || i < 0 || i >= ep.frames.length) return false;
  if (app.mode === 'live' && !ep.ended) send({ type: 'stop' });
  const sc = ep.info.scenario;
  app.plots.reset(sc.duration_s, sc.target.attitude_deg, sc.success ? sc.success.tolerance_deg : null);
  app.replay = { idx: 0, simTime: 0, playing: false };
  app.mode = 'replay';
  advanceReplay(i + 1);
  app.plots.flush(performance.now(), true);
  updateButtons();
  return true;
}

function stopReplay() {
  app.replay = null;
  app.mode = app.episode ? 'done' : 'idle';
}

/** Shows the next `n` recorded frames. */
function advanceReplay(n) {
  const r = app.replay;
  const frames = app.episode.frames;
  for (let i = 0; i < n && r.idx < frames.length; i++) {
    const f = frames[r.idx++];
    app.plots.push(f);
    app.latest = f;
    r.simTime = f.t;
  }
  if (r.idx >= frames.length) {
    r.playing = false;
    app.plots.flush(performance.now(), true);
  }
}

function tickReplay(dt) {
  const r = app.replay;
  if (!r || !r.playing) return;
  r.simTime += dt * app.speed;
  const frames = app.episode.frames;
  while (r.idx < frames.length && frames[r.idx].t <= r.simTime) {
    const f = frames[r.idx++];
    app.plots.push(f);
    app.latest = f;
  }
  if (r.idx >= frames.length) {
    r.playing = false;
    app.plots.flush(performance.now(), true);
    updateButtons();
  }
}

// ---------- HUD ----------
function updateHud() {
  const f = app.latest;
  const ep = app.episode;
  if (f && ep) {
    $('hud-t').textContent = `t = ${f.t.toFixed(2)} / ${ep.info.scenario.duration_s.toFixed(2)} s`;
    for (let k = 0; k < 3; k++) {
      $(`hud-att-${k}`).textContent = fmtDeg(f.euler_deg[k]);
      const e = f.attitude_error_deg ? f.attitude_error_deg[k] : null;
      const el = $(`hud-err-${k}`);
      el.textContent = fmtDeg(e);
      const tol = ep.info.scenario.success ? ep.info.scenario.success.tolerance_deg : null;
      el.className = tol != null && e != null && Math.abs(e) <= tol ? 'ok' : '';
    }
    $('hud-reward').textContent = `${f.reward.total.toFixed(3)}  (Σ ${f.reward_sum.toFixed(1)})`;
    const pairs = f.self_collisions || [];
    const coll = $('hud-coll');
    coll.textContent = pairs.length ? pairs.map((p) => p.join(' ↔ ')).join(', ') : 'none';
    coll.className = pairs.length ? 'hit' : '';
    const atLast = ep.ended && ep.summary && f === ep.frames[ep.frames.length - 1];
    // frames a slow viewer lost are missing from the running sum: the end shows the summary's
    $('hud-work').textContent = `${(atLast ? ep.summary.work_j : f.work_j).toFixed(0)} J`;
    const speed = Math.sqrt(f.qd.reduce((s, v) => s + v * v, 0) / f.qd.length);
    $('hud-speed').textContent = `${speed.toFixed(2)} rad/s`;
    const verdict = $('hud-landing');
    const s = ep.summary;
    const atEnd = atLast;
    if (atEnd && s && s.landing_ready != null) {
      verdict.textContent = s.landing_ready
        ? 'ready'
        : `no (${[
          s.final_error_deg.some((e) => Math.abs(e) > ep.info.scenario.success.tolerance_deg) ? 'attitude' : null,
          s.joint_speed_rms_end > 0.5 ? `legs ${s.joint_speed_rms_end.toFixed(1)} rad/s` : null,
          s.self_collision_steps_end > 0 ? 'legs touching' : null,
          s.feet_under_trunk_end < 4 ? `${s.feet_under_trunk_end}/4 feet under` : null,
        ].filter(Boolean).join(', ')})`;
      verdict.className = s.landing_ready ? 'ok' : 'hit';
    } else {
      verdict.textContent = ep.ended ? '–' : 'in flight';
      verdict.className = '';
    }
  }
  const now = performance.now();
  for (const a of [app.rate.frames, app.rate.renders]) while (a.length && now - a[0] > 1000) a.shift();
  const ctl = ep ? ep.info.control_hz : 0;
  const dropped = ep ? ep.dropped : 0;
  const policy = ep ? ep.info.policy : '';
  const fps = `${app.rate.renders.length} fps`;
  let stream = fps;
  if (ep && app.mode === 'replay') {
    stream = `${policy} · replay of ${ep.frames.length} recorded frames at ${app.speed.toFixed(2)}× · ${fps}`;
  } else if (ep) {
    stream = `${policy} · ${app.rate.frames.length} frames/s (${ctl} Hz × ${app.speed.toFixed(2)}) · dropped ${dropped} · ${fps}`;
  }
  $('hud-stream').textContent = stream;
}

// ---------- socket ----------
let backoff = 500;
function connect() {
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`;
  const ws = new WebSocket(url);
  app.ws = ws;
  ws.onopen = () => {
    app.connected = true;
    backoff = 500;
    setStatus('connected', 'ok');
  };
  ws.onmessage = (ev) => {
    let msg;
    try {
      msg = JSON.parse(ev.data);
    } catch {
      return;
    }
    switch (msg.type) {
      case 'hello':
        if (!app.episode && params.get('autoplay') !== '0') run();
        break;
      case 'episode':
        beginEpisode(msg);
        break;
      case 'frame':
        onFrame(msg);
        break;
      case 'state':
        if (app.episode && msg.episode === app.episode.info.episode) app.paused = msg.paused;
        updateButtons();
        break;
      case 'end':
        onEnd(msg);
        break;
      case 'error':
        app.errors.push(msg);
        toast(`${msg.code}: ${msg.message}`);
        // an episode that could not run (its policy did not load, the physics failed) is over
        if (app.episode && msg.episode === app.episode.info.episode && app.mode === 'live') {
          app.episode.ended = true;
          app.mode = 'done';
          updateButtons();
        }
        break;
    }
  };
  ws.onclose = () => {
    app.connected = false;
    setStatus('disconnected · retrying', 'bad');
    if (app.mode === 'live') app.mode = app.episode ? 'done' : 'idle';
    updateButtons();
    setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 5000);
  };
}

// ---------- start-up ----------
async function getJson(path) {
  const r = await fetch(path);
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status}`);
  return r.json();
}

function fillSelect(el, items, label) {
  el.innerHTML = '';
  for (const it of items) {
    const o = document.createElement('option');
    o.value = it.id;
    o.textContent = label(it);
    if (it.available === false) {
      o.disabled = true;
      o.title = it.reason || '';
    }
    el.appendChild(o);
  }
}

function chooseDefaults() {
  const trained = app.policies.filter((p) => p.kind === 'trained' && p.available);
  const has = (id) => app.scenarios.has(id);
  const hasPolicy = (id) => app.policies.some((p) => p.id === id && p.available);
  let scenario = params.get('scenario');
  if (!has(scenario)) scenario = trained.length && has('pitch') ? 'pitch' : has('cat_righting') ? 'cat_righting' : [...app.scenarios.keys()][0];
  let policy = params.get('policy');
  if (!hasPolicy(policy)) {
    // the scenario's own trained policy (policy/pitch for pitch), else any trained one
    policy = hasPolicy(`policy/${scenario}`)
      ? `policy/${scenario}`
      : trained.length
        ? trained[0].id
        : hasPolicy(`script/${scenario}`)
          ? `script/${scenario}`
          : 'zero';
  }
  $('scenario').value = scenario;
  $('policy').value = policy;
  const s = Number(params.get('speed'));
  if (s >= 0.1 && s <= 10) {
    $('speed').value = sliderFromSpeed(s);
  }
  onSpeed();
}

function frameLoop() {
  let last = performance.now();
  let lastHud = 0;
  const loop = (now) => {
    const dt = Math.min(0.1, (now - last) / 1000);
    last = now;
    tickReplay(dt);
    if (app.latest && app.latest.seq !== app.shownSeq) {
      app.view.pose(app.latest);
      app.shownSeq = app.latest.seq;
    }
    app.plots.flush(now);
    if (now - lastHud > 80) {
      updateHud();
      lastHud = now;
    }
    app.view.render();
    app.rate.renders.push(now);
    requestAnimationFrame(loop);
  };
  requestAnimationFrame(loop);
}

async function main() {
  try {
    app.view = new RobotView($('canvas'));
  } catch (e) {
    $('canvas').innerHTML = `<div class="nogl">This page needs WebGL: ${e.message}</div>`;
    throw e;
  }
  const [robot, scenarios, policies] = await Promise.all([
    getJson('/api/robot'),
    getJson('/api/scenarios'),
    getJson('/api/policies'),
  ]);
  app.robot = robot;
  for (const s of scenarios) app.scenarios.set(s.id, s);
  app.policies = policies;
  app.view.build(robot);
  app.plots = new Plots({ att: $('plot-att'), q: $('plot-q'), tau: $('plot-tau') }, robot.joint_names);
  fillSelect($('scenario'), scenarios, (s) => `${s.id}  (${s.duration_s} s${s.planar ? ', planar' : ''})`);
  fillSelect($('policy'), policies, (p) => (p.available ? p.id : `${p.id} (unavailable)`));
  chooseDefaults();
  scenarioToSliders();

  $('run').onclick = run;
  $('play').onclick = togglePlay;
  $('step').onclick = step;
  $('restart').onclick = () => (app.episode ? send({ type: 'restart' }) : run());
  $('replay').onclick = startReplay;
  $('speed').oninput = onSpeed;
  $('scenario').onchange = () => {
    scenarioToSliders();
    run();
  };
  $('policy').onchange = run;
  $('reset-att').onclick = () => {
    scenarioToSliders();
    run();
  };
  for (const p of ['init', 'target']) {
    for (let k = 0; k < 3; k++) {
      const el = $(`${p}-${k}`);
      el.oninput = () => ($(`${p}-${k}-out`).textContent = `${el.value}°`);
      el.onchange = run;
    }
  }
  for (const [id] of PERTURB) {
    $(id).oninput = showPerturb;
    $(id).onchange = run;
  }
  $('p-seed').onchange = run;
  $('reset-perturb').onclick = () => {
    resetPerturb();
    run();
  };
  showPerturb();
  window.addEventListener('keydown', (e) => {
    if (e.target.tagName === 'SELECT' || e.target.tagName === 'INPUT') return;
    if (e.code === 'Space') {
      e.preventDefault();
      togglePlay();
    } else if (e.code === 'ArrowRight') step();
    else if (e.key === 'r') $('restart').onclick();
  });
  updateButtons();
  frameLoop();
  connect();
}

// what the browser test reads
window.astrodog = {
  get state() {
    return {
      connected: app.connected,
      mode: app.mode,
      paused: app.paused,
      episode: app.episode ? app.episode.info.episode : null,
      framesReceived: app.framesReceived,
      framesInEpisode: app.episode ? app.episode.frames.length : 0,
      droppedInEpisode: app.episode ? app.episode.dropped : 0,
      ended: app.episode ? app.episode.ended : false,
      t: app.latest ? app.latest.t : null,
      pitch: app.latest ? app.latest.euler_deg[1] : null,
      trunkPosition: app.view && app.view.links[0] ? app.view.links[0].group.position.toArray() : null,
      trunkQuaternion: app.view && app.view.links[0] ? app.view.links[0].group.quaternion.toArray() : null,
      renderCount: app.view ? app.view.renderCount : 0,
      plotPoints: app.plots ? app.plots.points() : 0,
      plotUpdates: app.plots ? app.plots.updates : 0,
      fps: app.rate.renders.length,
      errors: app.errors.slice(),
      shownCollisions: app.latest ? (app.latest.self_collisions || []).flat() : [],
      highlighted: app.view && app.view.highlighted ? [...app.view.highlighted] : [],
      workJ: app.latest ? app.latest.work_j : null,
      landing: $('hud-landing').textContent,
      perturb: app.episode ? app.episode.info.scenario.perturb || null : null,
      bodyRate: app.episode ? app.episode.info.scenario.initial.body_rate_dps : null,
      summary: app.episode ? app.episode.summary : null,
    };
  },
  /** Indices of recorded frames with a self-collision. */
  collisionFrames: () => (app.episode ? app.episode.frames.flatMap((f, i) => (f.self_collisions.length ? [i] : [])) : []),
  seek,
};

main().catch((e) => {
  setStatus(`failed: ${e.message}`, 'bad');
  console.error(e);
});
