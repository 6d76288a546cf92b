#!/usr/bin/env node
// Renders an episode to a video without a display: the page of `astrodog serve` in
// headless Chromium (Debian's chromium driven by playwright-core, as the browser tests
// drive it) draws the 3D view with its HUD frame by frame and encodes it as WebM (VP8,
// WebCodecs); MP4 through ffmpeg when it is installed.
//
//   node scripts/video.mjs --trajectory run.json --out run.webm
//   node scripts/video.mjs --scenario pitch --policy policy/pitch --out pitch.mp4
//   options: --fps 30 --speed 1 --size 1280x720 --from S --to S --strip FILE.png
//            --strip-frames 6 --bin target/release/astrodog --url http://127.0.0.1:8080/
//
// Needs: `npm ci --prefix web` and `npm ci --prefix tests/browser` (three, uPlot,
// playwright-core), /usr/bin/chromium (or CHROMIUM), and an astrodog binary.
import { spawnSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { CHROMIUM_ARGS, startServe } from '../tests/browser/serve_process.mjs';

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');

function fail(msg) {
  console.error(`error: ${msg}`);
  process.exit(1);
}

function parseArgs(argv) {
  const opts = { fps: 30, speed: 1, size: '1280x720', stripFrames: 6 };
  const names = {
    '--trajectory': 'trajectory',
    '--scenario': 'scenario',
    '--policy': 'policy',
    '--out': 'out',
    '--fps': 'fps',
    '--speed': 'speed',
    '--size': 'size',
    '--from': 'from',
    '--to': 'to',
    '--strip': 'strip',
    '--strip-frames': 'stripFrames',
    '--bin': 'bin',
    '--url': 'url',
  };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    if (a === '--help' || a === '-h') {
      console.log(readFileSync(fileURLToPath(import.meta.url), 'utf8').split('\n').slice(1, 13).map((l) => l.replace(/^\/\/ ?/, '')).join('\n'));
      process.exit(0);
    }
    const key = names[a];
    if (!key) fail(`unknown option ${JSON.stringify(a)} (see --help)`);
    if (i + 1 >= argv.length) fail(`${a} needs a value`);
    opts[key] = argv[++i];
  }
  for (const k of ['fps', 'speed', 'from', 'to', 'stripFrames']) {
    if (opts[k] === undefined) continue;
    const v = Number(opts[k]);
    if (!Number.isFinite(v) || v < 0 || (k !== 'from' && k !== 'to' && v === 0)) fail(`--${k} must be a positive number, got ${JSON.stringify(opts[k])}`);
    opts[k] = v;
  }
  if (opts.speed < 0.1 || opts.speed > 10) fail('--speed must be between 0.1 and 10');
  const m = /^(\d+)x(\d+)$/.exec(opts.size);
  if (!m) fail(`--size must be WIDTHxHEIGHT, got ${JSON.stringify(opts.size)}`);
  opts.width = Number(m[1]);
  opts.height = Number(m[2]);
  if (!opts.out) fail('--out FILE.webm (or .mp4) is required');
  if (!/\.(webm|mp4)$/i.test(opts.out)) fail('--out must end in .webm or .mp4');
  if (!opts.trajectory && !opts.scenario) fail('give --trajectory FILE.json, or --scenario NAME [--policy ID]');
  if (opts.trajectory && !existsSync(opts.trajectory)) fail(`no such trajectory file: ${opts.trajectory}`);
  return opts;
}

function findBin(opts) {
  const candidates = [opts.bin, process.env.ASTRODOG_BIN, path.join(root, 'target/release/astrodog'), path.join(root, 'target/debug/astrodog')];
  const bin = candidates.find((b) => b && existsSync(b));
  if (!bin) fail('no astrodog binary: build one (cargo build --release) or pass --bin');
  return bin;
}

async function main() {
  const opts = parseArgs(process.argv.slice(2));
  let chromium;
  try {
    ({ chromium } = createRequire(path.join(root, 'tests/browser/package.json'))('playwright-core'));
  } catch {
    fail('playwright-core is not installed: npm ci --prefix tests/browser');
  }
  const chromiumPath = process.env.CHROMIUM || '/usr/bin/chromium';
  if (!existsSync(chromiumPath)) fail(`no chromium at ${chromiumPath} (apt-get install chromium, or set CHROMIUM)`);

  let server = null;
  let url = opts.url;
  if (!url) ({ server, url } = await startServe(findBin(opts), { cwd: root, timeoutMs: 60000 }));
  const userDir = mkdtempSync(path.join(tmpdir(), 'astrodog-video-'));
  let context;
  try {
    context = await chromium.launchPersistentContext(userDir, {
      executablePath: chromiumPath,
      headless: true,
      viewport: { width: opts.width, height: opts.height },
      args: CHROMIUM_ARGS,
    });
    const page = context.pages()[0] || (await context.newPage());
    const errors = [];
    page.on('pageerror', (e) => errors.push(String(e)));
    const state = () => page.evaluate(() => window.astrodog && window.astrodog.state);
    const waitFor = async (pred, what, ms) => {
      const end = Date.now() + ms;
      while (Date.now() < end) {
        const s = await state();
        if (s && pred(s)) return s;
        await page.waitForTimeout(100);
      }
      throw new Error(`timed out waiting for ${what}${errors.length ? `: ${errors.join('; ')}` : ''}`);
    };
    // the video is the 3D view with its HUD: hide the plots so the view fills the page
    const hidePlots = () => page.addStyleTag({ content: '#plots,#bar,#start-panel,#legend3d,#toast{display:none !important} main{grid-template-columns:1fr !important}' });
    if (opts.trajectory) {
      await page.goto(`${url}?autoplay=0`);
      await hidePlots();
      await waitFor((s) => s.connected || s.renderCount > 0, 'the page', 30000);
      const text = readFileSync(opts.trajectory, 'utf8');
      const ok = await page.evaluate(([t, n]) => window.astrodog.openText(t, n), [text, path.basename(opts.trajectory)]);
      if (!ok) {
        const s = await state();
        throw new Error(s.messages[s.messages.length - 1] || 'the page refused the file');
      }
    } else {
      const q = new URLSearchParams({ scenario: opts.scenario, speed: '10' });
      if (opts.policy) q.set('policy', opts.policy);
      await page.goto(`${url}?${q}`);
      await hidePlots();
      const s = await waitFor((s) => s.ended || s.errors.length, 'the episode', 300000);
      if (s.errors.length) throw new Error(`the server refused the episode: ${s.errors.map((e) => e.message).join('; ')}`);
      if (s.scenario && s.scenario !== opts.scenario) throw new Error(`no scenario ${opts.scenario}`);
    }
    await page.waitForTimeout(300);
    const res = await page.evaluate(async (o) => {
      const r = await window.astrodog.renderVideo(o);
      // bytes out as base64, in pieces (a long argument list overflows the stack)
      let bin = '';
      for (let i = 0; i < r.bytes.length; i += 0x8000) bin += String.fromCharCode(...r.bytes.subarray(i, i + 0x8000));
      return { b64: btoa(bin), frames: r.frames, width: r.width, height: r.height, stripPng: r.stripPng };
    }, { fps: opts.fps, speed: opts.speed, from: opts.from ?? 0, to: opts.to ?? null, strip: opts.strip ? opts.stripFrames : 0 });
    const webm = Buffer.from(res.b64, 'base64');
    const wantMp4 = /\.mp4$/i.test(opts.out);
    const webmPath = wantMp4 ? opts.out.replace(/\.mp4$/i, '.webm') : opts.out;
    writeFileSync(webmPath, webm);
    console.log(`${webmPath}: ${res.frames} frames, ${res.width}x${res.height}, ${opts.fps} fps, ${opts.speed}x, ${(webm.length / 1e6).toFixed(2)} MB`);
    if (res.stripPng && opts.strip) {
      writeFileSync(opts.strip, Buffer.from(res.stripPng.split(',')[1], 'base64'));
      console.log(`${opts.strip}: a strip of ${opts.stripFrames} frames`);
    }
    if (wantMp4) {
      const ff = spawnSync('ffmpeg', ['-y', '-loglevel', 'error', '-i', webmPath, '-c:v', 'libx264', '-pix_fmt', 'yuv420p', '-movflags', '+faststart', opts.out], { stdio: 'inherit' });
      if (ff.error) fail(`MP4 needs ffmpeg (apt-get install ffmpeg); the WebM is at ${webmPath}`);
      if (ff.status !== 0) fail(`ffmpeg failed; the WebM is at ${webmPath}`);
      console.log(`${opts.out}: MP4 (H.264) through ffmpeg`);
    }
  } finally {
    if (context) await context.close();
    if (server) server.kill();
    rmSync(userDir, { recursive: true, force: true });
  }
}

main().catch((e) => fail(e.message));
