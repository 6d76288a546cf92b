// astrodog's page: connects to `astrodog serve`, runs one episode at a time for this
// viewer and shows it live (3D view, plots, HUD), replays it or a trajectory file, and
// compares it with a second episode. The modules: app.js (state), socket.js,
// timeline.js (episodes, replay, comparison), hud.js, controls.js (controls, files,
// link), record.js (videos), trajectory.js (files, kinematics), scene.js, plots.js.
import { RobotView } from './scene.js';
import { Plots } from './plots.js';
import { app, $, toast, setStatus } from './app.js';
import { connect } from './socket.js';
import {
  beginEpisode,
  onFrame,
  onEnd,
  onEpisodeError,
  tickReplay,
  seek,
  seekTime,
  setCompare,
  startReplay,
  updateTimeline,
} from './timeline.js';
import { updateHud, compareDiff } from './hud.js';
import {
  setupControls,
  updateButtons,
  run,
  onSpeed,
  scenarioToSliders,
  applyLink,
  openFile,
  openServerTrajectory,
  pinCompare,
  linkParams,
} from './controls.js';
import { recordTick, startRecording, isRecording, renderVideo, decodeWebm } from './record.js';
import { parseTrajectory, linkPoses } from './trajectory.js';

const params = new URLSearchParams(location.search);
let linkPlan = { traj: null, vs: null, t: null };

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
  if (s >= 0.1 && s <= 10) $('speed').value = Math.log10(s);
  onSpeed();
}

// ---------- the page's own cost ----------
const cost = { frames: 0, jsMs: 0, worst: 0 };

function frameLoop() {
  let last = performance.now();
  let lastHud = 0;
  const loop = (now) => {
    requestAnimationFrame(loop);
    if (app.offline) return;
    const t0 = performance.now();
    // a slow renderer (software WebGL) still plays at the chosen speed, up to 4 fps
    const dt = Math.min(0.25, (now - last) / 1000);
    last = now;
    tickReplay(dt);
    if (app.latest && (app.latest.seq !== app.shownSeq || app.latest !== app.shownFrame)) {
      app.view.pose(app.latest);
      app.view.poseSecond(app.latestB);
      app.shownSeq = app.latest.seq;
      app.shownFrame = app.latest;
    }
    app.plots.flush(now);
    if (now - lastHud > 80) {
      updateHud();
      updateTimeline();
      lastHud = now;
    }
    app.view.render();
    recordTick();
    app.rate.renders.push(now);
    const ms = performance.now() - t0;
    cost.frames += 1;
    cost.jsMs += ms;
    cost.worst = Math.max(cost.worst, ms);
  };
  requestAnimationFrame(loop);
}

function onRecord() {
  if (isRecording()) return startRecording({});
  const ep = app.episode;
  const replay = ep && app.mode !== 'live' ? startReplay : null;
  return startRecording({ replay });
}

const handlers = {
  hello: () => {
    if (app.episode || linkPlan.traj) return;
    if (params.get('autoplay') !== '0') {
      run();
      // a link's time: the episode is shown paused there once its frames reach it
      if (linkPlan.t != null) app.pendingTime = linkPlan.t;
    }
  },
  episode: beginEpisode,
  frame: onFrame,
  state: (msg) => {
    if (app.episode && msg.episode === app.episode.info.episode) app.paused = msg.paused;
    updateButtons();
  },
  end: onEnd,
  error: (msg) => {
    app.errors.push(msg);
    toast(`${msg.code}: ${msg.message}`);
    onEpisodeError(msg);
  },
};

async function main() {
  try {
    app.view = new RobotView($('canvas'));
  } catch (e) {
    $('canvas').innerHTML = `<div class="nogl">This page needs WebGL: ${e.message}</div>`;
    throw e;
  }
  const [robot, scenarios, policies, trajectories] = await Promise.all([
    getJson('/api/robot'),
    getJson('/api/scenarios'),
    getJson('/api/policies'),
    getJson('/api/trajectories').catch(() => []),
  ]);
  app.robot = robot;
  for (const s of scenarios) app.scenarios.set(s.id, s);
  app.policies = policies;
  app.trajectories = Array.isArray(trajectories) ? trajectories : [];
  app.view.build(robot);
  app.plots = new Plots({ att: $('plot-att'), q: $('plot-q'), tau: $('plot-tau') }, robot.joint_names);
  fillSelect($('scenario'), scenarios, (s) => `${s.id}  (${s.duration_s} s${s.planar ? ', planar' : ''})`);
  fillSelect($('policy'), policies, (p) => (p.available ? p.id : `${p.id} (unavailable)`));
  chooseDefaults();
  scenarioToSliders();
  linkPlan = applyLink(params);
  setupControls({ onRecord });
  updateButtons();
  frameLoop();
  connect(handlers, () => {
    if (app.mode === 'live') app.mode = app.episode ? 'done' : 'idle';
    updateButtons();
  });
  if (linkPlan.vs) await openServerTrajectory(linkPlan.vs, true);
  if (linkPlan.traj && (await openServerTrajectory(linkPlan.traj, false)) && linkPlan.t != null) seekTime(linkPlan.t);
}

// what the browser tests and scripts/video.mjs read
window.astrodog = {
  get state() {
    const ep = app.episode;
    return {
      connected: app.connected,
      mode: app.mode,
      paused: app.paused,
      source: ep ? ep.source : null,
      episode: ep ? ep.info.episode : null,
      framesReceived: app.framesReceived,
      framesInEpisode: ep ? ep.frames.length : 0,
      droppedInEpisode: ep ? ep.dropped : 0,
      ended: ep ? ep.ended : false,
      playing: !!((app.mode === 'live' && !app.paused) || (app.mode === 'replay' && app.replay && app.replay.playing)),
      t: app.latest ? app.latest.t : null,
      pitch: app.latest ? app.latest.euler_deg[1] : null,
      trunkPosition: app.view && app.view.links[0] ? app.view.links[0].group.position.toArray() : null,
      trunkQuaternion: app.view && app.view.links[0] ? app.view.links[0].group.quaternion.toArray() : null,
      linkPositions: app.view ? app.view.links.map((l) => l.group.position.toArray()) : [],
      renderCount: app.view ? app.view.renderCount : 0,
      plotPoints: app.plots ? app.plots.points() : 0,
      plotPointsB: app.plots ? app.plots.pointsB() : 0,
      plotUpdates: app.plots ? app.plots.updates : 0,
      fps: app.rate.renders.length,
      errors: app.errors.slice(),
      messages: app.messages.slice(),
      shownCollisions: app.latest ? (app.latest.self_collisions || []).flat() : [],
      highlighted: app.view && app.view.highlighted ? [...app.view.highlighted] : [],
      workJ: app.latest ? app.latest.work_j : null,
      landing: $('hud-landing').textContent,
      ground: app.view ? app.view.groundDrawn() : null,
      gridShown: app.view ? app.view.grid.visible : null,
      phase: app.latest && app.latest.phase !== undefined ? app.latest.phase : null,
      groundContacts: app.latest && app.latest.ground_contacts ? app.latest.ground_contacts.slice() : null,
      groundForce: app.latest && typeof app.latest.ground_force_n === 'number' ? app.latest.ground_force_n : null,
      touching: app.view ? [...app.view.touching] : [],
      trailPoints: app.view ? app.view.trailCount : 0,
      hudGround: $('hud-ground').hidden
        ? null
        : { phase: $('hud-phase').textContent, contacts: $('hud-contacts').textContent, touchdown: $('hud-touchdown').textContent, detail: $('hud-touchdown-detail').textContent },
      perturb: ep ? ep.info.scenario.perturb || null : null,
      bodyRate: ep && ep.info.scenario.initial ? ep.info.scenario.initial.body_rate_dps : null,
      initialAttitude: ep && ep.info.scenario.initial ? ep.info.scenario.initial.attitude_deg : null,
      targetAttitude: ep ? ep.info.scenario.target.attitude_deg : null,
      summary: ep ? ep.summary : null,
      speed: app.speed,
      compare: app.compare ? { label: app.compare.label, frames: app.compare.frames.length, source: app.compare.source } : null,
      secondRobot: !!(app.view && app.view.secondShown),
      secondTrunkQuaternion: app.view && app.view.secondShown ? app.view.second[0].group.quaternion.toArray() : null,
      diff: compareDiff(),
      bT: app.latestB ? app.latestB.t : null,
      posedByKinematics: ep ? !!ep.posedByKinematics : false,
      recording: isRecording(),
      lastRecording: app.lastRecording ? { size: app.lastRecording.size, framesDrawn: app.lastRecording.framesDrawn, wallMs: app.lastRecording.wallMs, mime: app.lastRecording.mime, name: app.lastRecording.name } : null,
      link: `?${linkParams()}`,
    };
  },
  /** Indices of recorded frames with a self-collision. */
  collisionFrames: () => (app.episode ? app.episode.frames.flatMap((f, i) => (f.self_collisions.length ? [i] : [])) : []),
  /** A rough ground's rocks as drawn (world base centre, radius, height, axis). */
  rocksDrawn: () => (app.view ? app.view.rocksDrawn() : []),
  /** Indices of recorded frames with a link on the ground. */
  groundContactFrames: () => (app.episode ? app.episode.frames.flatMap((f, i) => (f.ground_contacts && f.ground_contacts.length ? [i] : [])) : []),
  seek,
  seekTime,
  /** Opens a trajectory from its text, as a dropped file (A) or as B. */
  openText: (text, name = 'trajectory.json', asCompare = false) => openFile(new File([text], name, { type: 'application/json' }), asCompare),
  openServerTrajectory,
  pinCompare,
  clearCompare: () => setCompare(null),
  renderVideo,
  decodeWebm,
  lastRecordingBytes: () => (app.lastRecording ? app.lastRecording.bytes : null),
  /** The page's JavaScript time per rendered frame, measured around the frame callback. */
  cost: () => ({ ...cost, perFrameMs: cost.frames ? cost.jsMs / cost.frames : 0 }),
  resetCost: () => Object.assign(cost, { frames: 0, jsMs: 0, worst: 0 }),
  /** Forward kinematics against a frame's own link poses (largest position difference, m). */
  kinematicsCheck: (frame) => {
    const poses = linkPoses(app.robot, frame.base_pos, frame.quat_wxyz, frame.q);
    let worst = 0;
    poses.forEach((p, i) => {
      for (let k = 0; k < 3; k++) worst = Math.max(worst, Math.abs(p[k] - frame.link_poses[i][k]));
    });
    return worst;
  },
  parseTrajectory: (text) => parseTrajectory(text, app.robot, app.scenarios, 'x'),
};

main().catch((e) => {
  setStatus(`failed: ${e.message}`, 'bad');
  console.error(e);
});
