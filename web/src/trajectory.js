// Trajectory files (DESIGN.md's contract, as `astrodog run --out` writes them): checked
// against the contract and the robot, then turned into the episode the page replays.
// Frames without `link_poses` (files from other writers) are posed by forward kinematics
// from the base pose and the joint angles, with the robot's joints from /api/robot.

/** A trajectory that cannot be shown: one sentence for the page. */
export class TrajectoryError extends Error {}

const isNum = (v) => typeof v === 'number' && Number.isFinite(v);
const isVec = (v, n) => Array.isArray(v) && v.length === n && v.every(isNum);

// ---------- quaternions [w, x, y, z] ----------
export function qmul(a, b) {
  const [aw, ax, ay, az] = a;
  const [bw, bx, by, bz] = b;
  return [
    aw * bw - ax * bx - ay * by - az * bz,
    aw * bx + ax * bw + ay * bz - az * by,
    aw * by - ax * bz + ay * bw + az * bx,
    aw * bz + ax * by - ay * bx + az * bw,
  ];
}
const qconj = ([w, x, y, z]) => [w, -x, -y, -z];
function qrot(q, v) {
  const p = qmul(qmul(q, [0, v[0], v[1], v[2]]), qconj(q));
  return [p[1], p[2], p[3]];
}
function qaxis(axis, angle) {
  const s = Math.sin(angle / 2);
  return [Math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s];
}
function qnormalize(q) {
  const n = Math.hypot(...q) || 1;
  return q.map((v) => v / n);
}

/** The attitude of `[roll, pitch, yaw]` (deg), R = Rz(yaw) Rx(roll) Ry(pitch) as in astrodog-sim. */
export function quatFromEulerDeg([roll, pitch, yaw]) {
  const d = Math.PI / 180;
  return qmul(qmul(qaxis([0, 0, 1], yaw * d), qaxis([1, 0, 0], roll * d)), qaxis([0, 1, 0], pitch * d));
}

/**
 * Per-axis attitude error (deg): the rotation vector of target^-1 q in the target's axes,
 * with a free yaw less the twist about the target's up axis (astrodog-sim's Goal::error).
 */
export function attitudeErrorDeg(quatWxyz, targetWxyz, freeYaw = false) {
  let r = qmul(qconj(targetWxyz), qnormalize(quatWxyz));
  if (freeYaw) {
    const k = Math.hypot(r[0], r[3]);
    if (k > 1e-12) r = qmul(qconj([r[0] / k, 0, 0, r[3] / k]), r);
  }
  if (r[0] < 0) r = r.map((v) => -v);
  const s = Math.hypot(r[1], r[2], r[3]);
  if (s < 1e-15) return [0, 0, 0];
  const angle = 2 * Math.atan2(s, r[0]);
  return [r[1], r[2], r[3]].map((v) => ((v / s) * angle * 180) / Math.PI);
}

/** `a - b` for angles in degrees, wrapped to (-180, 180]. */
export function angleDiffDeg(a, b) {
  let d = (a - b) % 360;
  if (d > 180) d -= 360;
  if (d <= -180) d += 360;
  return d;
}

// ---------- forward kinematics ----------
/**
 * Every link's world pose `[x, y, z, qw, qx, qy, qz]` from the root's pose and the joint
 * angles, in the order of the robot description's links (the order of `link_poses`).
 */
export function linkPoses(robot, basePos, baseQuat, q) {
  const out = new Array(robot.links.length);
  const place = (i) => {
    if (out[i]) return out[i];
    const link = robot.links[i];
    if (link.parent == null) {
      out[i] = { p: basePos, r: qnormalize(baseQuat) };
      return out[i];
    }
    const parent = place(link.parent);
    const j = link.joint;
    let r = qmul(parent.r, j.origin.quat_wxyz);
    const off = qrot(parent.r, j.origin.xyz);
    const p = [parent.p[0] + off[0], parent.p[1] + off[1], parent.p[2] + off[2]];
    if (j.axis && j.actuated != null) r = qmul(r, qaxis(j.axis, q[j.actuated]));
    out[i] = { p, r };
    return out[i];
  };
  return robot.links.map((_, i) => {
    const { p, r } = place(i);
    return [p[0], p[1], p[2], r[0], r[1], r[2], r[3]];
  });
}

/**
 * A frame's link poses: its own `link_poses`, or (live frames, which the server sends
 * without them) forward kinematics, computed once when the frame is first drawn.
 */
export function posesOf(robot, f) {
  if (!f.link_poses) f.link_poses = linkPoses(robot, f.base_pos, f.quat_wxyz, f.q);
  return f.link_poses;
}

// ---------- files ----------
/** The fields every frame must carry, with their lengths (0: a number). */
const FRAME_FIELDS = [
  ['t', 0],
  ['base_pos', 3],
  ['quat_wxyz', 4],
  ['euler_deg', 3],
  ['q', 12],
  ['qd', 12],
  ['tau', 12],
];

function checkFrame(f, i, nJoints) {
  if (!f || typeof f !== 'object' || Array.isArray(f)) throw new TrajectoryError(`frame ${i} is not an object`);
  for (const [key, n0] of FRAME_FIELDS) {
    const n = n0 === 12 ? nJoints : n0;
    const v = f[key];
    if (v === undefined) throw new TrajectoryError(`frame ${i} has no "${key}"`);
    const ok = n === 0 ? isNum(v) : isVec(v, n);
    if (!ok) {
      const got = Array.isArray(v) ? `${v.length} values${v.every(isNum) ? '' : ' (not all numbers)'}` : JSON.stringify(v).slice(0, 40);
      throw new TrajectoryError(`frame ${i}: "${key}" should be ${n === 0 ? 'a number' : `${n} numbers`}, got ${got}`);
    }
  }
}

/**
 * Checks a parsed trajectory against the contract and the robot and returns it as an
 * episode for the page; throws a TrajectoryError with one sentence otherwise.
 * `scenarios` (id -> scenario) supplies the target and tolerance of a named scenario.
 */
export function episodeFromTrajectory(doc, robot, scenarios, name) {
  if (!doc || typeof doc !== 'object' || Array.isArray(doc)) throw new TrajectoryError('not a trajectory: the file is not a JSON object');
  if (doc.format !== 'astrodog-trajectory/1') {
    throw new TrajectoryError(
      doc.format === undefined
        ? 'not a trajectory: no "format" (astrodog-trajectory/1 expected)'
        : `unsupported format ${JSON.stringify(doc.format).slice(0, 60)} (astrodog-trajectory/1 expected)`,
    );
  }
  const names = doc.joint_names;
  if (!Array.isArray(names)) throw new TrajectoryError('no "joint_names" in the file');
  const want = robot.joint_names;
  if (names.length !== want.length) {
    throw new TrajectoryError(`the file's robot has ${names.length} joints, this robot (${robot.name}) has ${want.length}`);
  }
  const k = names.findIndex((n, i) => n !== want[i]);
  if (k >= 0) {
    throw new TrajectoryError(`joint ${k + 1} of the file is ${JSON.stringify(String(names[k])).slice(0, 60)}, this robot's is "${want[k]}"`);
  }
  const hz = doc.control_hz;
  if (!isNum(hz) || hz <= 0) throw new TrajectoryError('"control_hz" should be a positive number');
  if (!Array.isArray(doc.frames) || doc.frames.length === 0) throw new TrajectoryError('the file has no frames');
  const nLinks = robot.links.length;
  const ownPoses = Array.isArray(doc.link_names) && doc.link_names.length === nLinks && doc.link_names.every((n, i) => n === robot.links[i].name);

  // the scenario named in the header, for the target and tolerance
  const sc = scenarios.get(doc.scenario) || [...scenarios.values()].find((s) => s.name === doc.scenario) || null;
  const targetDeg = isVec(doc.summary?.target_deg, 3) ? doc.summary.target_deg : sc ? sc.target.attitude_deg : null;
  const freeYaw = !!(sc && sc.target.free_yaw);
  const targetQuat = targetDeg ? quatFromEulerDeg(targetDeg) : [1, 0, 0, 0];

  const frames = [];
  let rewardSum = 0;
  let work = 0;
  let lastT = -Infinity;
  doc.frames.forEach((f0, i) => {
    checkFrame(f0, i, want.length);
    if (f0.t < lastT) throw new TrajectoryError(`frame ${i}: time goes back (${f0.t} after ${lastT})`);
    lastT = f0.t;
    const f = { ...f0 };
    f.seq = i;
    f.index = i;
    f.self_collisions = Array.isArray(f.self_collisions) ? f.self_collisions : [];
    f.reward = f.reward && typeof f.reward === 'object' ? f.reward : {};
    const poses = ownPoses && Array.isArray(f.link_poses) && f.link_poses.length === nLinks && f.link_poses.every((p) => isVec(p, 7));
    if (!poses) f.link_poses = linkPoses(robot, f.base_pos, f.quat_wxyz, f.q);
    f.attitude_error_deg = targetDeg ? attitudeErrorDeg(f.quat_wxyz, targetQuat, freeYaw) : null;
    if (i > 0 && isNum(f.reward.total)) rewardSum += f.reward.total;
    f.reward_sum = rewardSum;
    let power = 0;
    for (let j = 0; j < f.tau.length; j++) power += Math.abs(f.tau[j] * f.qd[j]);
    if (i > 0) work += power / hz;
    f.work_j = work;
    frames.push(f);
  });

  const duration = frames[frames.length - 1].t;
  const scenario = {
    name: doc.scenario || name,
    duration_s: sc ? Math.max(sc.duration_s, duration) : duration,
    initial: sc ? sc.initial : { attitude_deg: frames[0].euler_deg, body_rate_dps: [0, 0, 0] },
    target: { attitude_deg: targetDeg || [0, 0, 0], free_yaw: freeYaw },
    success: sc && sc.success ? sc.success : null,
    perturb: doc.perturb || null,
  };
  return {
    source: 'file',
    name,
    info: {
      episode: `file:${name}`,
      scenario_id: sc ? sc.id : null,
      scenario,
      policy: name,
      control_hz: hz,
      target_quat_wxyz: targetQuat,
      hasTarget: !!targetDeg,
      ground_plane: sc && sc.ground_plane ? sc.ground_plane : null,
    },
    frames,
    ended: true,
    summary: doc.summary && typeof doc.summary === 'object' ? doc.summary : null,
    dropped: 0,
    contactT: frames.find((f) => Array.isArray(f.ground_contacts) && f.ground_contacts.length)?.t ?? null,
    lastSeq: frames.length - 1,
    rewardSum,
    posedByKinematics: !ownPoses || !Array.isArray(doc.frames[0].link_poses),
  };
}

/** Parses a file's text as a trajectory (JSON errors become a TrajectoryError). */
export function parseTrajectory(text, robot, scenarios, name) {
  let doc;
  try {
    doc = JSON.parse(text);
  } catch (e) {
    throw new TrajectoryError(`not JSON: ${e.message}`);
  }
  return episodeFromTrajectory(doc, robot, scenarios, name);
}

/** The last frame at or before time `t` (binary search over frames sorted by time). */
export function frameAt(frames, t) {
  if (!frames.length) return null;
  let lo = 0;
  let hi = frames.length - 1;
  if (t <= frames[0].t) return frames[0];
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (frames[mid].t <= t + 1e-9) lo = mid;
    else hi = mid - 1;
  }
  return frames[lo];
}
