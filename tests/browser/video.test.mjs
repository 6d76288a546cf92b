// Videos: the Record button saves the 3D view with its HUD as WebM at the chosen speed;
// renderVideo (what scripts/video.mjs drives) renders frame by frame; scripts/video.mjs
// writes the file. Each video is read back (webm.js) and decoded with WebCodecs, and the
// frames decoded are counted.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync, spawnSync } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync, writeFileSync, statSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { root, bin, startServer, runTrajectory, openBrowser, waitFor, setRange } from './lib.mjs';
import { readWebm } from '../../web/src/webm.js';

let srv;
let browser;
let page;
let dir;
let shortText;

before(async () => {
  dir = mkdtempSync(path.join(tmpdir(), 'astrodog-video-'));
  const file = runTrajectory(path.join(dir, 'pitch.json'), 'pitch', { policy: 'policies/pitch.safetensors' });
  // the first 1.5 s, to keep recordings short
  const doc = JSON.parse(readFileSync(file, 'utf8'));
  doc.frames = doc.frames.filter((f) => f.t <= 1.5 + 1e-9);
  shortText = JSON.stringify(doc);
  writeFileSync(path.join(dir, 'short.json'), shortText);
  srv = await startServer();
  browser = await openBrowser();
  page = browser.page;
  await page.goto(`${srv.url}?autoplay=0`);
  await waitFor(page, (s) => s.connected && s.renderCount > 2, 'the page');
});

after(async () => {
  if (browser) await browser.close();
  if (srv) srv.server.kill();
  if (dir) rmSync(dir, { recursive: true, force: true });
});

const ffprobe = spawnSync('ffprobe', ['-version']).status === 0;

/** Frames ffprobe decodes, when it is installed. */
function ffprobeFrames(file) {
  const out = execFileSync('ffprobe', ['-v', 'error', '-count_frames', '-select_streams', 'v:0', '-show_entries', 'stream=nb_read_frames', '-of', 'csv=p=0', file]);
  return Number(String(out).trim());
}

test('the Record button saves the replay at the chosen speed as WebM that decodes', async () => {
  await page.evaluate((t) => window.astrodog.openText(t, 'short.json'), shortText);
  await waitFor(page, (s) => s.episode === 'file:short.json' && s.ended && !s.playing, 'the short file to play through', 30000);
  await setRange(page, 'speed', String(Math.log10(0.5)));
  const downloaded = page.waitForEvent('download');
  await page.click('#record');
  await waitFor(page, (s) => s.recording, 'recording');
  const s = await waitFor(page, (s) => !s.recording && s.lastRecording, 'the recording to end with the replay', 30000);
  const download = await downloaded;
  assert.match(download.suggestedFilename(), /^astrodog-pitch-0\.5x\.webm$/);
  const file = path.join(dir, 'recorded.webm');
  await download.saveAs(file);
  const bytes = readFileSync(file);
  assert.equal(bytes.length, s.lastRecording.size);
  assert.ok(bytes.length > 1000, `non-empty: ${bytes.length} bytes`);
  const info = readWebm(bytes);
  assert.equal(info.docType, 'webm');
  assert.ok(info.width > 100 && info.height > 100, `${info.width}x${info.height}`);
  // MediaRecorder is handed one frame per rendered frame and drops frames when the
  // machine is busy (a third to two thirds kept on these 2 loaded cores), and may add the
  // canvas as it stands when recording starts and stops, so how many it keeps is not
  // asserted beyond a few and about the frames drawn; the frame-exact path is
  // renderVideo, below
  const drawn = s.lastRecording.framesDrawn;
  assert.ok(info.frames.length >= 5 && info.frames.length <= drawn + 2, `${info.frames.length} frames in the file of ${drawn} drawn`);
  // 1.5 s at 0.5x: the recording lasts the replay, at least 3 s; the video is in real
  // time (no longer than the recording lasted) and spans a good part of it (on a loaded
  // machine MediaRecorder may drop the last second or two of frames)
  const lastMs = info.frames[info.frames.length - 1].timestampMs;
  const wallMs = s.lastRecording.wallMs;
  assert.ok(wallMs > 2700, `the recording lasts the replay at 0.5x: ${wallMs} ms`);
  assert.ok(lastMs > 1000 && lastMs <= wallMs + 300, `the video spans the recording: ${lastMs} ms of ${wallMs} ms recorded`);
  const decoded = await page.evaluate(async () => window.astrodog.decodeWebm(window.astrodog.lastRecordingBytes()));
  assert.equal(decoded.decoded, info.frames.length, `every frame decodes: ${JSON.stringify(decoded)}`);
  if (ffprobe) assert.equal(ffprobeFrames(file), info.frames.length, 'ffprobe agrees');
  console.log(`# Record at 0.5x: ${info.frames.length} frames (${drawn} drawn), ${lastMs} ms, ${bytes.length} bytes, ${decoded.decoded} decoded${ffprobe ? ', ffprobe agrees' : ''}`);
  assert.deepEqual(browser.pageErrors, []);
});

test('renderVideo renders every frame at the asked rate, and they all decode', async () => {
  const r = await page.evaluate(async () => {
    const v = await window.astrodog.renderVideo({ fps: 20, speed: 0.5, from: 0, to: 1 });
    const d = await window.astrodog.decodeWebm(v.bytes);
    return { frames: v.frames, chunks: v.chunks, size: v.bytes.length, d, head: Array.from(v.bytes.subarray(0, 4)) };
  });
  // 1 s of simulated time at 0.5x and 20 fps: 40 intervals, 41 frames
  assert.equal(r.frames, 41);
  assert.equal(r.chunks, 41);
  assert.equal(r.d.blocks, 41);
  assert.equal(r.d.decoded, 41);
  assert.equal(r.d.lastMs, 2000);
  assert.deepEqual(r.head, [0x1a, 0x45, 0xdf, 0xa3]);
  assert.deepEqual(browser.pageErrors, []);
});

test('scripts/video.mjs renders a trajectory file to WebM without a display', async () => {
  const out = path.join(dir, 'script.webm');
  const strip = path.join(dir, 'strip.png');
  const res = spawnSync(process.execPath, [path.join(root, 'scripts/video.mjs'), '--trajectory', path.join(dir, 'short.json'), '--out', out, '--fps', '10', '--size', '960x540', '--strip', strip, '--strip-frames', '4', '--bin', bin], { encoding: 'utf8', timeout: 120000 });
  assert.equal(res.status, 0, `${res.stdout}\n${res.stderr}`);
  const info = readWebm(readFileSync(out));
  // 1.5 s at 1x and 10 fps: 16 frames
  assert.equal(info.frames.length, 16, res.stdout);
  assert.equal(info.codec, 'V_VP8');
  if (ffprobe) assert.equal(ffprobeFrames(out), 16, 'ffprobe decodes them all');
  assert.ok(statSync(strip).size > 1000, 'a frame strip');
  assert.match(res.stdout, /16 frames/);
  // refusals are one line
  const bad = spawnSync(process.execPath, [path.join(root, 'scripts/video.mjs'), '--out', out], { encoding: 'utf8' });
  assert.notEqual(bad.status, 0);
  assert.match(bad.stderr, /^error: give --trajectory/);
  assert.equal(bad.stderr.trim().split('\n').length, 1);
});
