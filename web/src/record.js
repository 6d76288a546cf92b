// Videos of the 3D view with the HUD drawn over it. Two ways:
// - the Record button: MediaRecorder on a canvas that composes each rendered frame,
//   at the playback speed chosen, saved as WebM when the episode or replay ends;
// - renderVideo(): frame by frame at a fixed rate, encoded by WebCodecs' VP8 encoder and
//   muxed here (webm.js), independent of how fast this machine renders; scripts/video.mjs
//   drives it in headless Chromium.
import { app, $, toast } from './app.js';
import { frameAt } from './trajectory.js';
import { compareFrameFor } from './timeline.js';
import { updateHud } from './hud.js';
import { muxWebm, readWebm } from './webm.js';

let composite = null;

/** Draws the view's canvas and the HUD into one canvas; call right after a render. */
export function composeFrame() {
  const src = app.view.renderer.domElement;
  if (!composite) composite = document.createElement('canvas');
  const w = src.width - (src.width % 2);
  const h = src.height - (src.height % 2);
  if (composite.width !== w || composite.height !== h) {
    composite.width = w;
    composite.height = h;
  }
  const ctx = composite.getContext('2d');
  ctx.drawImage(src, 0, 0);
  drawHud(ctx, src.width / src.clientWidth || 1);
  return composite;
}

/** The HUD's text as the page shows it, drawn as a panel in the corner. */
function drawHud(ctx, scale) {
  const hud = $('hud');
  const lines = [];
  lines.push([$('hud-mode').textContent, $('hud-t').textContent]);
  for (const tr of hud.querySelectorAll('table tr')) {
    if (tr.closest('[hidden]')) continue;
    lines.push([...tr.children].map((c) => c.textContent));
  }
  for (const row of hud.querySelectorAll('.row')) {
    if (row.classList.contains('big') || row.closest('[hidden]')) continue;
    lines.push([...row.children].map((c) => c.textContent));
  }
  const fs = 12 * scale;
  const lh = fs * 1.35;
  const x0 = 12 * scale;
  const y0 = 12 * scale;
  const width = 330 * scale;
  ctx.save();
  ctx.fillStyle = 'rgba(12, 17, 27, 0.82)';
  ctx.fillRect(x0, y0, width, lines.length * lh + fs);
  ctx.font = `${fs}px "DejaVu Sans Mono", monospace`;
  ctx.textBaseline = 'top';
  lines.forEach((cells, i) => {
    const y = y0 + fs / 2 + i * lh;
    ctx.fillStyle = i === 0 ? '#ffd9a0' : '#d8e0ee';
    if (cells.length >= 4) {
      ctx.fillText(cells[0], x0 + 8 * scale, y);
      for (let k = 1; k < 4; k++) {
        const tw = ctx.measureText(cells[k]).width;
        ctx.fillText(cells[k], x0 + (130 + 66 * k) * scale - tw, y);
      }
    } else {
      ctx.fillText(cells[0] || '', x0 + 8 * scale, y);
      const right = cells.slice(1).join(' ');
      const tw = ctx.measureText(right).width;
      ctx.fillText(right, x0 + width - 8 * scale - tw, y);
    }
  });
  ctx.restore();
}

// ---------- the Record button ----------
let recorder = null;

/** Whether the Record button is recording. */
export const isRecording = () => !!recorder;

/** Called by the frame loop after each render while recording. */
export function recordTick() {
  if (!recorder || recorder.stopping || recorder.starting) return;
  composeFrame();
  recorder.track.requestFrame();
  recorder.frames += 1;
  const ep = app.episode;
  const over = app.mode === 'done' || (app.mode === 'replay' && app.replay && !app.replay.playing && ep.ended && app.replay.idx >= ep.frames.length);
  if (over) stopRecording();
}

/**
 * Starts recording: a finished episode (or a file) plays again from the start at the
 * chosen speed; a live one is recorded from now. Stops at the end, or when asked.
 */
export function startRecording({ replay }) {
  if (recorder) return stopRecording();
  if (typeof MediaRecorder === 'undefined') {
    toast('this browser has no MediaRecorder: use scripts/video.mjs');
    return;
  }
  const canvas = composeFrame();
  const stream = canvas.captureStream(0);
  const mime = ['video/webm;codecs=vp8', 'video/webm;codecs=vp9', 'video/webm'].find((m) => MediaRecorder.isTypeSupported(m));
  const mr = new MediaRecorder(stream, { mimeType: mime, videoBitsPerSecond: 4e6 });
  const parts = [];
  mr.ondataavailable = (e) => e.data.size && parts.push(e.data);
  recorder = { mr, track: stream.getVideoTracks()[0], frames: 0, parts, mime };
  const done = new Promise((resolve) => {
    mr.onstop = async () => {
      const blob = new Blob(parts, { type: 'video/webm' });
      const bytes = new Uint8Array(await blob.arrayBuffer());
      const ep = app.episode;
      const name = `astrodog-${ep ? (ep.info.scenario_id || ep.info.scenario.name || 'episode') : 'view'}-${app.speed}x.webm`.replace(/[^\w.-]+/g, '_');
      const wallMs = recorder && recorder.startedAt ? performance.now() - recorder.startedAt : null;
      app.lastRecording = { bytes, framesDrawn: recorder ? recorder.frames : 0, mime, name, size: bytes.length, wallMs };
      recorder = null;
      const a = document.createElement('a');
      a.href = URL.createObjectURL(blob);
      a.download = name;
      document.body.appendChild(a);
      a.click();
      a.remove();
      $('record').classList.remove('on');
      $('record').textContent = '● Record';
      resolve();
    };
  });
  recorder.done = done;
  // the replay starts once the recorder takes frames, so that its first frames are kept
  recorder.starting = true;
  mr.onstart = () => {
    if (!recorder) return;
    recorder.starting = false;
    recorder.startedAt = performance.now();
    if (replay) replay();
  };
  mr.start(1000);
  $('record').classList.add('on');
  $('record').textContent = '■ Stop';
  return done;
}

export function stopRecording() {
  if (!recorder || recorder.stopping) return;
  recorder.stopping = true;
  // the encoder is given a moment for the last frames before the file is closed
  const r = recorder;
  setTimeout(() => r.mr.stop(), 250);
}

// ---------- frame-by-frame video ----------
/**
 * Renders the shown episode to a WebM (VP8) at `fps` frames a second of video, `speed`
 * times real time, from `from` to `to` (s of simulated time). Returns `{ bytes, frames,
 * width, height }`. The regular frame loop is held while it runs.
 */
export async function renderVideo({ fps = 30, speed = 1, from = 0, to = null, bitrate = 3e6, strip = 0 } = {}) {
  const ep = app.episode;
  if (!ep || !ep.frames.length) throw new Error('no episode to render');
  if (typeof VideoEncoder === 'undefined') throw new Error('this browser has no WebCodecs VideoEncoder');
  const end = to == null ? ep.frames[ep.frames.length - 1].t : to;
  const n = Math.floor(((end - from) * fps) / speed + 1e-9) + 1;
  app.offline = true;
  try {
    app.view.render();
    const first = composeFrame();
    const width = first.width;
    const height = first.height;
    const chunks = [];
    let failure = null;
    const encoder = new VideoEncoder({
      output: (chunk) => {
        const data = new Uint8Array(chunk.byteLength);
        chunk.copyTo(data);
        chunks.push({ key: chunk.type === 'key', timestampUs: chunk.timestamp, data });
      },
      error: (e) => (failure = e),
    });
    const config = { codec: 'vp8', width, height, bitrate, framerate: fps };
    const support = await VideoEncoder.isConfigSupported(config);
    if (!support.supported) throw new Error(`VP8 at ${width}x${height} is not supported here`);
    encoder.configure(config);
    const stripFrames = [];
    const stripEvery = strip > 0 ? Math.max(1, Math.floor((n - 1) / (strip - 1))) : 0;
    for (let k = 0; k < n; k++) {
      if (failure) throw failure;
      const t = from + (k * speed) / fps;
      const f = frameAt(ep.frames, t);
      app.latest = f;
      app.latestB = compareFrameFor(f);
      app.view.pose(f);
      app.view.poseSecond(app.latestB);
      updateHud();
      app.view.render();
      const canvas = composeFrame();
      if (stripEvery && (k % stripEvery === 0 || k === n - 1) && stripFrames.length < strip) stripFrames.push(await createImageBitmap(canvas));
      const vf = new VideoFrame(canvas, { timestamp: Math.round((k * 1e6) / fps), duration: Math.round(1e6 / fps) });
      encoder.encode(vf, { keyFrame: k % (fps * 2) === 0 });
      vf.close();
      while (encoder.encodeQueueSize > 4) await new Promise((r) => setTimeout(r, 1));
    }
    await encoder.flush();
    encoder.close();
    if (failure) throw failure;
    const bytes = muxWebm({ width, height, chunks, durationUs: (n * 1e6) / fps });
    let stripPng = null;
    if (stripFrames.length) stripPng = await frameStrip(stripFrames);
    return { bytes, frames: n, chunks: chunks.length, width, height, stripPng };
  } finally {
    app.offline = false;
    app.shownSeq = -1;
  }
}

/** The frames side by side, scaled to 360 px wide each, as a PNG data URL. */
async function frameStrip(bitmaps) {
  const w = 360;
  const h = Math.round((w * bitmaps[0].height) / bitmaps[0].width);
  const c = document.createElement('canvas');
  c.width = w * bitmaps.length;
  c.height = h;
  const ctx = c.getContext('2d');
  bitmaps.forEach((b, i) => ctx.drawImage(b, i * w, 0, w, h));
  return c.toDataURL('image/png');
}

/** Decodes a WebM's video frames with WebCodecs and counts them (the check of a recording). */
export async function decodeWebm(bytes) {
  const info = readWebm(bytes);
  const codec = info.codec === 'V_VP8' ? 'vp8' : info.codec === 'V_VP9' ? 'vp09.00.10.08' : null;
  if (!codec) throw new Error(`unexpected codec ${info.codec}`);
  let decoded = 0;
  let failure = null;
  const dec = new VideoDecoder({
    output: (frame) => {
      decoded += 1;
      frame.close();
    },
    error: (e) => (failure = e),
  });
  dec.configure({ codec, codedWidth: info.width, codedHeight: info.height });
  info.frames.forEach((f, i) => {
    const data = bytes.subarray(f.offset, f.offset + f.length);
    const key = f.key ?? i === 0;
    dec.decode(new EncodedVideoChunk({ type: key ? 'key' : 'delta', timestamp: f.timestampMs * 1000, data }));
  });
  await dec.flush();
  dec.close();
  if (failure) throw failure;
  return { codec: info.codec, width: info.width, height: info.height, blocks: info.frames.length, decoded, lastMs: info.frames.length ? info.frames[info.frames.length - 1].timestampMs : null };
}
