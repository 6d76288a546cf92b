// The controls: scenario, policy, start and target sliders, perturbations, playback
// buttons and keys, the timeline, opening trajectory files (picker, drop, the server's
// folder), the compared episode, and the page's state in its URL (a link restores it).
import { app, $, toast } from './app.js';
import { send } from './socket.js';
import {
  changed,
  startReplay,
  stopReplay,
  seek,
  seekTime,
  advanceReplay,
  showFileEpisode,
  setCompare,
} from './timeline.js';
import { parseTrajectory, TrajectoryError } from './trajectory.js';

const PLAY_ICON = '<svg viewBox="0 0 16 16" width="14" height="14"><path d="M4 2.5v11l9-5.5z" fill="currentColor"/></svg>';
const PAUSE_ICON = '<svg viewBox="0 0 16 16" width="14" height="14"><rect x="3.5" y="2.5" width="3" height="11" fill="currentColor"/><rect x="9.5" y="2.5" width="3" height="11" fill="currentColor"/></svg>';
const speedFromSlider = (v) => Math.pow(10, Number(v));
const sliderFromSpeed = (s) => Math.log10(s);

// ---------- start, target, perturbation ----------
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

export function scenarioToSliders() {
  const sc = selectedScenario();
  if (!sc) return;
  setSliders('init', sc.initial.attitude_deg);
  setSliders('target', sc.target.attitude_deg);
  // a planar (air-bearing) scenario turns about pitch only
  for (const p of ['init', 'target']) for (const k of [0, 2]) $(`${p}-${k}`).disabled = !!sc.planar;
}

const PERTURB = [
  ['p-tumble', 'tumble_dps', (v) => `${v} °/s`, 'tumble'],
  ['p-latency', 'latency_ms', (v) => `${v} ms`, 'latency'],
  ['p-noise', 'attitude_noise_deg', (v) => `${v} °`, 'noise'],
  ['p-mass', 'mass_error_pct', (v) => `${v > 0 ? '+' : ''}${v} %`, 'mass'],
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

/** Asks the server for a live episode with what the controls say. */
export function run() {
  if (app.replay) stopReplay();
  app.pendingTime = null;
  send({
    type: 'start',
    scenario: $('scenario').value,
    policy: $('policy').value,
    initial_attitude_deg: attitudeFromSliders('init'),
    target_attitude_deg: attitudeFromSliders('target'),
    speed: app.speed,
    perturb: perturbFromControls(),
  });
  updateLink();
}

// ---------- playback ----------
export function togglePlay() {
  if (app.mode === 'replay') {
    const r = app.replay;
    // at the end, play again from the start
    if (!r.playing && app.episode.ended && r.idx >= app.episode.frames.length) return startReplay();
    r.playing = !r.playing;
  } else if (app.mode === 'live') {
    send({ type: app.paused ? 'play' : 'pause' });
  } else if (app.mode === 'done' && app.episode) {
    startReplay();
  } else {
    run();
  }
  updateButtons();
  updateLink();
}

function step() {
  if (app.mode === 'replay') {
    app.replay.playing = false;
    advanceReplay(1);
  } else if (app.mode === 'live') {
    send({ type: 'step' });
  }
  updateButtons();
  updateLink();
}

function restart() {
  if (app.episode && app.episode.source === 'file') startReplay();
  else if (app.episode) send({ type: 'restart' });
  else run();
}

let speedTimer = null;
export function onSpeed() {
  app.speed = Math.round(speedFromSlider($('speed').value) * 100) / 100;
  $('speed-out').textContent = `${app.speed.toFixed(2)}×`;
  if (app.mode === 'live') {
    // the server allows a few messages a second: send the last value of a drag
    clearTimeout(speedTimer);
    speedTimer = setTimeout(() => send({ type: 'speed', value: app.speed }), 120);
  }
  updateLink();
}

export function isPlaying() {
  return (app.mode === 'live' && !app.paused) || (app.mode === 'replay' && app.replay && app.replay.playing);
}

export function updateButtons() {
  const playing = isPlaying();
  $('play').innerHTML = playing ? PAUSE_ICON : PLAY_ICON;
  $('play').title = playing ? 'Pause (space)' : 'Play (space)';
  $('step').disabled = !(app.mode === 'live' || app.mode === 'replay');
  $('restart').disabled = !app.episode;
  $('replay').disabled = !(app.episode && app.episode.frames.length > 1 && app.mode !== 'live');
  $('compare-pin').disabled = !(app.episode && app.episode.frames.length > 1);
  $('compare-clear').disabled = !app.compare;
  $('record').disabled = !(app.episode && app.episode.frames.length > 1);
  const mode = $('hud-mode');
  const label =
    app.mode === 'live'
      ? app.paused
        ? 'PAUSED'
        : 'LIVE'
      : app.mode === 'replay'
        ? app.episode.source === 'file'
          ? playing
            ? 'FILE'
            : 'FILE · PAUSED'
          : playing
            ? 'REPLAY'
            : 'REPLAY · PAUSED'
        : app.mode === 'done'
          ? 'ENDED'
          : 'IDLE';
  mode.textContent = label;
  mode.className = `mode ${app.mode === 'live' ? (app.paused ? 'paused' : 'live') : app.mode}`;
}

// ---------- trajectory files ----------
/** Reads a file's text into an episode, or says in the page why it cannot be shown. */
function episodeFromText(text, name) {
  try {
    return parseTrajectory(text, app.robot, app.scenarios, name);
  } catch (e) {
    const why = e instanceof TrajectoryError ? e.message : `cannot read it: ${e.message}`;
    toast(`${name}: ${why}`);
    app.errors.push({ code: 'bad_trajectory', message: `${name}: ${why}` });
    return null;
  }
}

/** Opens a File (picker or drop) as A, or as B with `asCompare`. */
export async function openFile(file, asCompare = false) {
  if (file.size > 512 * 1024 * 1024) {
    toast(`${file.name}: ${(file.size / 1e6).toFixed(0)} MB is too large to open here`);
    return false;
  }
  const ep = episodeFromText(await file.text(), file.name);
  if (!ep) return false;
  useEpisode(ep, asCompare, null);
  return true;
}

/** Opens a trajectory of the server's folder by its listed name. */
export async function openServerTrajectory(name, asCompare = false) {
  const entry = app.trajectories.find((t) => t.name === name);
  if (!entry) {
    toast(`no trajectory ${JSON.stringify(name)} on the server`);
    return false;
  }
  let text;
  try {
    const r = await fetch(entry.url);
    if (!r.ok) throw new Error(`HTTP ${r.status}`);
    text = await r.text();
  } catch (e) {
    toast(`${name}: cannot fetch it: ${e.message}`);
    return false;
  }
  const ep = episodeFromText(text, name);
  if (!ep) return false;
  useEpisode(ep, asCompare, name);
  return true;
}

function useEpisode(ep, asCompare, serverName) {
  ep.serverName = serverName;
  if (asCompare) {
    ep.label = ep.name;
    setCompare(ep);
  } else {
    showFileEpisode(ep);
  }
  updateButtons();
  updateLink();
}

/** Keeps the shown episode as B, to compare the next one with it. */
export function pinCompare() {
  const ep = app.episode;
  if (!ep || ep.frames.length < 2) return;
  const b = { ...ep, frames: ep.frames.slice() };
  b.label = ep.source === 'file' ? ep.name : `${ep.info.policy} (${ep.info.scenario_id || ep.info.scenario.name})`;
  setCompare(b);
  updateButtons();
}

function fillTrajectoryList() {
  for (const id of ['traj-list', 'compare-list']) {
    const el = $(id);
    el.hidden = app.trajectories.length === 0;
    el.innerHTML = `<option value="">${id === 'traj-list' ? 'server files…' : 'B from server…'}</option>`;
    for (const t of app.trajectories) {
      const o = document.createElement('option');
      o.value = t.name;
      o.textContent = `${t.name} (${(t.bytes / 1e6).toFixed(1)} MB)`;
      el.appendChild(o);
    }
  }
}

// ---------- the link ----------
const round = (v) => Math.round(v * 1000) / 1000;

/** The page's state as URL parameters. */
export function linkParams() {
  const p = new URLSearchParams();
  const ep = app.episode;
  if (ep && ep.source === 'file' && ep.serverName) p.set('traj', ep.serverName);
  p.set('scenario', $('scenario').value);
  p.set('policy', $('policy').value);
  p.set('start', attitudeFromSliders('init').join(','));
  p.set('target', attitudeFromSliders('target').join(','));
  for (const [id, , , key] of PERTURB) if (Number($(id).value) !== 0) p.set(key, $(id).value);
  if (Number($('p-seed').value)) p.set('seed', $('p-seed').value);
  p.set('speed', String(app.speed));
  if (app.compare && app.compare.serverName) p.set('vs', app.compare.serverName);
  // a still picture keeps its time; a playing one starts from the beginning
  if (app.latest && !isPlaying() && app.mode !== 'idle') p.set('t', String(round(app.latest.t)));
  const params = new URLSearchParams(location.search);
  if (params.get('autoplay') === '0') p.set('autoplay', '0');
  return p;
}

let linkTimer = null;
export function updateLink() {
  clearTimeout(linkTimer);
  linkTimer = setTimeout(() => {
    if (!app.robot) return;
    const url = `${location.pathname}?${linkParams()}`;
    if (url !== `${location.pathname}${location.search}`) history.replaceState(null, '', url);
  }, 150);
}

const triple = (s) => {
  if (!s) return null;
  const v = s.split(',').map(Number);
  return v.length === 3 && v.every(Number.isFinite) ? v : null;
};

/**
 * Sets the controls from the URL (after the scenario's defaults) and says what to do
 * next: `{ traj, vs, t }`.
 */
export function applyLink(params) {
  const start = triple(params.get('start'));
  const target = triple(params.get('target'));
  if (start) setSliders('init', start);
  if (target) setSliders('target', target);
  for (const [id, , , key] of PERTURB) {
    const v = params.get(key);
    if (v != null && Number.isFinite(Number(v))) $(id).value = v;
  }
  if (params.get('seed') != null) $('p-seed').value = String(Math.max(0, Math.floor(Number(params.get('seed')) || 0)));
  showPerturb();
  const t = Number(params.get('t'));
  return {
    traj: params.get('traj'),
    vs: params.get('vs'),
    t: params.get('t') != null && Number.isFinite(t) && t >= 0 ? t : null,
  };
}

/** Copies the link to the clipboard (where the browser allows) and shows it. */
async function copyLink() {
  const url = `${location.origin}${location.pathname}?${linkParams()}`;
  history.replaceState(null, '', url);
  try {
    await navigator.clipboard.writeText(url);
    toast(`link copied: ${url}`, 4000);
  } catch {
    toast(`link: ${url}`, 8000);
  }
}

// ---------- wiring ----------
export function setupControls({ onRecord }) {
  changed.buttons = updateButtons;
  changed.link = updateLink;
  $('run').onclick = run;
  $('play').onclick = togglePlay;
  $('step').onclick = step;
  $('restart').onclick = restart;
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

  // the timeline: scrubbing shows a recorded frame, paused
  $('timeline').oninput = () => seek(Number($('timeline').value), { stopLive: false });

  // files: the picker, the server's folder, dropping onto the page
  $('open-file').onclick = () => $('file-input').click();
  $('file-input').onchange = async () => {
    const f = $('file-input').files[0];
    if (f) await openFile(f, false);
    $('file-input').value = '';
  };
  $('compare-file').onclick = () => $('compare-input').click();
  $('compare-input').onchange = async () => {
    const f = $('compare-input').files[0];
    if (f) await openFile(f, true);
    $('compare-input').value = '';
  };
  $('traj-list').onchange = () => {
    const name = $('traj-list').value;
    $('traj-list').value = '';
    if (name) openServerTrajectory(name, false);
  };
  $('compare-list').onchange = () => {
    const name = $('compare-list').value;
    $('compare-list').value = '';
    if (name) openServerTrajectory(name, true);
  };
  $('compare-pin').onclick = pinCompare;
  $('compare-clear').onclick = () => {
    setCompare(null);
    updateButtons();
  };
  $('link').onclick = copyLink;
  $('record').onclick = onRecord;
  setupDrop();
  fillTrajectoryList();

  window.addEventListener('keydown', (e) => {
    if (e.target.tagName === 'SELECT' || e.target.tagName === 'INPUT') return;
    if (e.code === 'Space') {
      e.preventDefault();
      togglePlay();
    } else if (e.code === 'ArrowRight') step();
    else if (e.key === 'r') restart();
  });
  updateButtons();
}

/** Dropping one file shows it (A); two files: the first is A, the second B; onto B's zone: B. */
function setupDrop() {
  const zone = $('drop');
  let depth = 0;
  window.addEventListener('dragenter', (e) => {
    if (![...(e.dataTransfer?.types || [])].includes('Files')) return;
    depth += 1;
    zone.hidden = false;
  });
  window.addEventListener('dragleave', () => {
    depth = Math.max(0, depth - 1);
    if (!depth) zone.hidden = true;
  });
  window.addEventListener('dragover', (e) => e.preventDefault());
  window.addEventListener('drop', async (e) => {
    e.preventDefault();
    depth = 0;
    zone.hidden = true;
    const files = [...(e.dataTransfer?.files || [])];
    if (!files.length) return;
    const toB = e.target && e.target.closest && e.target.closest('#drop-b');
    if (toB) return openFile(files[0], true);
    if (await openFile(files[0], false)) if (files[1]) await openFile(files[1], true);
  });
}

export { seekTime };
