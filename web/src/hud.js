// The HUD over the 3D view: time, attitude, target and error, reward, self-collision,
// work, joint speed, the landing verdict, the stream's rates, and with a compared
// episode (B) its attitude and the difference B - A.
import { app, $, fmtDeg } from './app.js';
import { angleDiffDeg } from './trajectory.js';

/** Writes text and class only when they change (an unchanged write still costs a layout). */
function setText(id, text, cls) {
  const el = $(id);
  if (el.textContent !== text) el.textContent = text;
  if (cls !== undefined && el.className !== cls) el.className = cls;
}

const fmtDiff = (v) => (v == null ? '–' : `${v > 0 ? '+' : ''}${v.toFixed(1)}°`);

function landingVerdict(ep, atEnd) {
  const s = ep.summary;
  if (atEnd && s && s.landing_ready != null) {
    const tol = ep.info.scenario.success ? ep.info.scenario.success.tolerance_deg : Infinity;
    const why = [
      Array.isArray(s.final_error_deg) && s.final_error_deg.some((e) => Math.abs(e) > tol) ? 'attitude' : null,
      s.joint_speed_rms_end > 0.5 ? `legs ${s.joint_speed_rms_end.toFixed(1)} rad/s` : null,
      s.self_collision_steps_end > 0 ? 'legs touching' : null,
      s.feet_under_trunk_end < 4 ? `${s.feet_under_trunk_end}/4 feet under` : null,
    ].filter(Boolean);
    return s.landing_ready ? ['ready', 'ok'] : [`no (${why.join(', ')})`, 'hit'];
  }
  return [ep.ended ? '–' : 'in flight', ''];
}

export function updateHud() {
  const f = app.latest;
  const ep = app.episode;
  if (f && ep) {
    const sc = ep.info.scenario;
    setText('hud-t', `t = ${f.t.toFixed(2)} / ${sc.duration_s.toFixed(2)} s`);
    const tol = sc.success ? sc.success.tolerance_deg : null;
    for (let k = 0; k < 3; k++) {
      setText(`hud-att-${k}`, fmtDeg(f.euler_deg[k]));
      setText(`hud-tgt-${k}`, ep.info.hasTarget === false ? '–' : fmtDeg(sc.target.attitude_deg[k]));
      const e = f.attitude_error_deg ? f.attitude_error_deg[k] : null;
      setText(`hud-err-${k}`, fmtDeg(e), tol != null && e != null && Math.abs(e) <= tol ? 'ok' : '');
    }
    const total = f.reward && typeof f.reward.total === 'number' ? f.reward.total : null;
    setText('hud-reward', total == null ? '–' : `${total.toFixed(3)}  (Σ ${f.reward_sum.toFixed(1)})`);
    const pairs = f.self_collisions || [];
    setText('hud-coll', pairs.length ? pairs.map((p) => p.join(' ↔ ')).join(', ') : 'none', pairs.length ? 'hit' : '');
    const atLast = ep.ended && f === ep.frames[ep.frames.length - 1];
    // frames a slow viewer lost are missing from the running sum: the end shows the summary's
    const work = atLast && ep.summary && typeof ep.summary.work_j === 'number' ? ep.summary.work_j : f.work_j;
    setText('hud-work', `${work.toFixed(0)} J`);
    const speed = Math.sqrt(f.qd.reduce((s, v) => s + v * v, 0) / f.qd.length);
    setText('hud-speed', `${speed.toFixed(2)} rad/s`);
    const [verdict, cls] = landingVerdict(ep, atLast);
    setText('hud-landing', verdict, cls);
  }
  updateCompareHud();
  const now = performance.now();
  for (const a of [app.rate.frames, app.rate.renders]) while (a.length && now - a[0] > 1000) a.shift();
  const fps = `${app.rate.renders.length} fps`;
  let stream = fps;
  if (ep && ep.source === 'file') {
    stream = `file ${ep.name} · ${ep.frames.length} frames at ${app.speed.toFixed(2)}×${ep.posedByKinematics ? ' · posed from q' : ''} · ${fps}`;
  } else if (ep && app.mode === 'replay') {
    stream = `${ep.info.policy} · replay of ${ep.frames.length} recorded frames at ${app.speed.toFixed(2)}× · ${fps}`;
  } else if (ep) {
    stream = `${ep.info.policy} · ${app.rate.frames.length} frames/s (${ep.info.control_hz} Hz × ${app.speed.toFixed(2)}) · dropped ${ep.dropped} · ${fps}`;
  }
  setText('hud-stream', stream);
}

/** B's attitude at A's time, and B - A per axis. */
function updateCompareHud() {
  const b = app.compare;
  if ($('hud-b').hidden !== !b) $('hud-b').hidden = !b;
  if (!b) return;
  setText('hud-b-name', b.label || b.info.policy);
  const fa = app.latest;
  const fb = app.latestB;
  for (let k = 0; k < 3; k++) {
    setText(`hud-b-att-${k}`, fb ? fmtDeg(fb.euler_deg[k]) : '–');
    setText(`hud-b-diff-${k}`, fa && fb ? fmtDiff(angleDiffDeg(fb.euler_deg[k], fa.euler_deg[k])) : '–');
  }
}

/** B - A per axis (deg) at the shown time, for the tests. */
export function compareDiff() {
  const fa = app.latest;
  const fb = app.latestB;
  return fa && fb ? [0, 1, 2].map((k) => angleDiffDeg(fb.euler_deg[k], fa.euler_deg[k])) : null;
}
