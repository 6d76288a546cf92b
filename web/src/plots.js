// Live plots (uPlot): attitude against time with the target and tolerance band, joint
// angles and joint torques. Data arrive per frame (the attitude chart keeps every second, the joint charts every
// sixth); the attitude chart redraws at most 10 times a second, the joint charts 5.
import uPlot from 'uplot';

const AXIS = { stroke: '#8391a9', grid: { stroke: '#1c2538', width: 1 }, ticks: { stroke: '#243049', width: 1 } };
const ATT_COLORS = ['#ff6b6b', '#5fd47a', '#5aa9ff'];
const LEG_COLORS = { FL: '#ffb347', FR: '#5aa9ff', RL: '#c38bff', RR: '#5fd47a' };
const NO_B = [null, null, null];
const JOINT_DASH = { hip: [], thigh: [6, 3], calf: [2, 2] };

function jointStyle(name) {
  const [leg, kind] = name.split('_');
  return { stroke: LEG_COLORS[leg] || '#ccc', dash: JOINT_DASH[kind] || [] };
}

function sizeOf(el) {
  const r = el.getBoundingClientRect();
  return { width: Math.max(200, Math.floor(r.width)), height: Math.max(90, Math.floor(r.height) - 34) };
}

class Chart {
  constructor(el, series, opts = {}) {
    this.el = el;
    this.n = series.length;
    this.data = [[], ...series.map(() => [])];
    this.xmax = 8;
    const self = this;
    this.plot = new uPlot(
      {
        ...sizeOf(el),
        series: [{ label: 't (s)', value: (u, v) => (v == null ? '–' : v.toFixed(2)) }, ...series],
        scales: { x: { time: false, range: () => [0, self.xmax] }, y: opts.yRange ? { range: opts.yRange } : {} },
        axes: [{ ...AXIS }, { ...AXIS, size: 46 }],
        legend: opts.legend === false ? { show: false } : { live: true },
        cursor: { drag: { x: false, y: false } },
        hooks: opts.hooks || {},
      },
      this.data,
      el,
    );
    this.dirty = false;
    new ResizeObserver(() => this.plot.setSize(sizeOf(el))).observe(el);
  }

  reset(xmax) {
    this.xmax = xmax;
    this.data = [[], ...Array.from({ length: this.n }, () => [])];
    this.provisional = false;
    this.plot.setData(this.data);
  }

  /** A point; a `provisional` one (the newest frame between kept ones) is replaced by the next. */
  push(t, values, provisional = false) {
    if (this.provisional) for (const col of this.data) col.pop();
    this.provisional = provisional;
    this.data[0].push(t);
    for (let i = 0; i < this.n; i++) this.data[i + 1].push(values[i]);
    this.dirty = true;
  }

  flush() {
    if (!this.dirty) return false;
    this.dirty = false;
    this.plot.setData(this.data, true);
    return true;
  }
}

export class Plots {
  constructor(els, jointNames) {
    this.target = [0, 0, 0];
    this.tolerance = null;
    const self = this;
    // the target of each axis as a dashed line and its tolerance as a band
    const drawTargets = (u) => {
      const ctx = u.ctx;
      const { left, top, width, height } = u.bbox;
      ctx.save();
      ctx.beginPath();
      ctx.rect(left, top, width, height);
      ctx.clip();
      self.target.forEach((tg, k) => {
        const color = ATT_COLORS[k];
        if (self.tolerance != null) {
          const y0 = u.valToPos(tg + self.tolerance, 'y', true);
          const y1 = u.valToPos(tg - self.tolerance, 'y', true);
          ctx.fillStyle = color + '1c';
          ctx.fillRect(left, y0, width, y1 - y0);
        }
        const y = u.valToPos(tg, 'y', true);
        ctx.strokeStyle = color;
        ctx.globalAlpha = 0.8;
        ctx.setLineDash([7, 5]);
        ctx.lineWidth = 1.5 * devicePixelRatio;
        ctx.beginPath();
        ctx.moveTo(left, y + k * devicePixelRatio);
        ctx.lineTo(left + width, y + k * devicePixelRatio);
        ctx.stroke();
        ctx.globalAlpha = 1;
      });
      ctx.restore();
    };
    const deg = (u, v) => (v == null ? '–' : `${v.toFixed(1)}°`);
    // the compared episode's (B's) curves: the same colours, thin and dashed, shown only with a B
    const attSeries = ['roll', 'pitch', 'yaw'].map((label, k) => ({ label, stroke: ATT_COLORS[k], width: 2, value: deg }));
    const bSeries = ['roll', 'pitch', 'yaw'].map((label, k) => ({
      label: `B ${label}`,
      stroke: ATT_COLORS[k] + 'c0',
      width: 1.4,
      dash: [4, 3],
      value: deg,
      show: false,
    }));
    this.att = new Chart(
      els.att,
      [...attSeries, ...bSeries],
      {
        hooks: { drawAxes: [drawTargets] },
        yRange: (u, min, max) => {
          const lo = Math.min(min ?? 0, ...self.target.map((t) => t - (self.tolerance || 0))) - 5;
          const hi = Math.max(max ?? 0, ...self.target.map((t) => t + (self.tolerance || 0))) + 5;
          return [Math.max(-185, lo), Math.min(185, hi)];
        },
      },
    );
    const jointSeries = (unit) =>
      jointNames.map((n) => ({
        label: n.replace('_joint', ''),
        ...jointStyle(n),
        width: 1.4,
        value: (u, v) => (v == null ? '–' : `${v.toFixed(2)}${unit}`),
      }));
    // the joint charts' legend is the compact one below; uPlot's own is not kept up
    this.q = new Chart(els.q, jointSeries(' rad'), { legend: false });
    this.tau = new Chart(els.tau, jointSeries(' N m'), { legend: false });
    // one compact legend per joint chart: colour = leg, line style = joint
    for (const el of [els.q, els.tau]) {
      const plot = el.closest('.plot');
      plot.classList.add('joints');
      const legs = Object.entries(LEG_COLORS)
        .map(([leg, c]) => `<i style="border-color:${c}"></i>${leg}`)
        .join('');
      const kinds = '<i style="border-color:#aab"></i>abduction <i class="dash" style="border-color:#aab"></i>hip <i class="dot" style="border-color:#aab"></i>knee';
      plot.querySelector('.jlegend').innerHTML = `${legs} &nbsp;·&nbsp; ${kinds}`;
    }
    this.updates = 0;
    this.last = 0;
  }

  /** A new episode: clears the charts, sets the time axis, target and tolerance. */
  reset(duration, targetDeg, toleranceDeg) {
    this.target = targetDeg;
    this.tolerance = toleranceDeg;
    for (const c of [this.att, this.q, this.tau]) c.reset(duration);
  }

  /** Shows or hides B's attitude curves. */
  setCompare(on) {
    this.compare = on;
    for (let i = 4; i <= 6; i++) this.att.plot.setSeries(i, { show: on });
  }

  /** One frame, with the compared episode's frame at the same time (or null). */
  push(frame, frameB = null) {
    // the attitude chart (about 900 pixels wide over the episode) keeps every second
    // frame, the joint charts (24 curves, a few hundred pixels wide) every sixth; the
    // newest frame is always drawn, until the next replaces it
    const i = frame.index ?? frame.seq ?? 0;
    const b = frameB ? frameB.euler_deg : NO_B;
    this.att.push(frame.t, [frame.euler_deg[0], frame.euler_deg[1], frame.euler_deg[2], b[0], b[1], b[2]], i % 2 !== 0);
    this.q.push(frame.t, frame.q, i % 6 !== 0);
    this.tau.push(frame.t, frame.tau, i % 6 !== 0);
  }

  /** Redraws what changed, at most every 100 ms; returns whether it drew. */
  flush(now, force = false) {
    if (!force && now - this.last < 100) return false;
    this.last = now;
    // the attitude chart every time, the joint charts in turn (5 times a second each)
    this.turn = (this.turn || 0) + 1;
    const charts = force ? [this.att, this.q, this.tau] : [this.att, this.turn % 2 ? this.q : this.tau];
    let drew = false;
    for (const c of charts) drew = c.flush() || drew;
    if (drew) this.updates += 1;
    return drew;
  }

  /** Points drawn on the attitude chart. */
  points() {
    return this.att.data[0].length;
  }

  /** Points of B's pitch curve that hold a value. */
  pointsB() {
    return this.compare ? this.att.data[5].filter((v) => v != null).length : 0;
  }
}
