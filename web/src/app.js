// The page's shared state, and the small DOM helpers every module uses.

export const $ = (id) => document.getElementById(id);

/** Everything the page knows; modules read and change it, main.js exposes a view of it. */
export const app = {
  ws: null,
  connected: false,
  robot: null,
  scenarios: new Map(),
  policies: [],
  trajectories: [], // the server's listing (/api/trajectories)
  // the shown episode (A): { source: 'live'|'file', info, frames, ended, summary, dropped, lastSeq, rewardSum }
  episode: null,
  compare: null, // the compared episode (B), the same shape, or null
  mode: 'idle', // idle | live | done | replay
  paused: false,
  speed: 1,
  replay: null, // { idx, simTime, playing }
  latest: null,
  latestB: null,
  shownSeq: -1,
  framesReceived: 0,
  errors: [],
  messages: [], // what the page said to the viewer (toasts), for the tests
  rate: { frames: [], renders: [] },
  view: null,
  plots: null,
  pendingTime: null, // a link's time, shown once the episode reaches it
};

export const fmtDeg = (v) => (v == null ? '–' : `${v.toFixed(1)}°`);

let toastTimer = null;
/** Tells the viewer something in the corner of the view (errors, refused files). */
export function toast(msg, ms = 8000) {
  const el = $('toast');
  el.textContent = msg;
  el.hidden = false;
  app.messages.push(msg);
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => (el.hidden = true), ms);
}

export function setStatus(text, cls) {
  const el = $('status');
  el.textContent = text;
  el.className = `pill ${cls || ''}`;
}
