// The HUD over the 3D view: time, attitude, target and error, reward, self-collision,
// work, joint speed, the landing verdict, the stream's rates, and with a compared
// episode (B) its attitude and the difference B - A. In a scenario with a ground: the
// phase, the links on the ground and its force, and the touchdown verdict.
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

const pct = (x) => `${(100 * x).toFixed(0)} %`;

/**
 * The touchdown verdict at frame `f`: [verdict, class, detail]. The summary's once the
 * episode has ended (the server's `touchdown`, astrodog_env's TouchdownSummary), with
 * what failed against the plane's limits; before that, whether the ground was touched.
 */
export function touchdownVerdict(ep, f, plane) {
  const s = ep.ended ? ep.summary : null;
  if (!s) {
    const t0 = ep.contactT;
    if (t0 == null || f.t < t0) return ['in flight', '', ''];
    return ['touched down', '', `at ${t0.toFixed(2)} s · the verdict comes at the end`];
  }
  const td = s.touchdown;
  if (!td) return ['no touchdown', 'hit', ''];
  if (f.t < td.contact_s - 1e-9) return ['in flight', '', `touches down at ${td.contact_s.toFixed(2)} s`];
  const impact = td.impact_speed_mps;
  const rebound = impact > 0 ? pct(td.max_rebound_speed_mps / impact) : `${td.max_rebound_speed_mps.toFixed(2)} m/s`;
  const err = Math.max(...td.error_at_contact_deg.map(Math.abs));
  const rest = td.rest_after_s == null ? 'never at rest' : `at rest after ${td.rest_after_s.toFixed(1)} s`;
  const detail = `impact ${impact.toFixed(2)} m/s · rebound ${rebound} · error ${err.toFixed(1)}° at contact · ${rest}`;
  if (td.landed) return ['landed', 'ok', detail];
  const why = [
    td.feet_first ? null : `first ${td.first_links.join(', ')}`,
    td.max_rebound_speed_mps > plane.max_rebound_fraction * impact ? `rebound ${rebound} > ${pct(plane.max_rebound_fraction)}` : null,
    td.body_contact_steps > 0 ? 'body on the ground' : null,
    td.self_collision_steps > 0 ? 'legs touching' : null,
    td.rest_after_s == null ? 'never at rest' : td.rest_after_s > plane.rest_within_s ? `rest after ${td.rest_after_s.toFixed(1)} s` : null,
  ].filter(Boolean);
  return [`no (${why.join(', ')})`, 'hit', detail];
}

function updateGroundHud(ep, f) {
  const plane = ep.info.ground_plane;
  if ($('hud-ground').hidden !== !plane) $('hud-ground').hidden = !plane;
  if (!plane) return;
  setText('hud-phase', f.phase || '–', f.phase === 'rest' ? 'ok' : '');
  const on = f.ground_contacts || [];
  const force = typeof f.ground_force_n === 'number' ? `${f.ground_force_n.toFixed(2)} N` : '–';
  setText('hud-contacts', on.length ? `${on.length > 4 ? `${on.length} links` : on.join(' ')} · ${force}` : 'none', on.length ? 'touch' : '');
  const [verdict, cls, detail] = touchdownVerdict(ep, f, plane);
  setText('hud-touchdown', verdict, cls);
  setText('hud-touchdown-detail', detail);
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
    updateGroundHud(ep, f);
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
