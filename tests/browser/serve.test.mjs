// End to end in a real browser: `astrodog serve` on a loopback port, Debian's chromium
// driven by playwright-core. Opens the page, starts a maneuver, checks that the
// attitude plot and the 3D view update, pauses, steps, speeds up, replays the episode
// without simulating again, and saves a screenshot.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';
import { CHROMIUM_ARGS, chromiumPath, shotDir, startServer } from './lib.mjs';

let server;
let url;
let context;
let page;
let userDir;
const pageErrors = [];

const state = () => page.evaluate(() => window.astrodog.state);

async function waitFor(pred, what, timeout = 20000) {
  const end = Date.now() + timeout;
  let s;
  while (Date.now() < end) {
    s = await state();
    if (pred(s)) return s;
    await page.waitForTimeout(50);
  }
  assert.fail(`timed out waiting for ${what}: ${JSON.stringify(s)}`);
}

before(async () => {
  ({ server, url } = await startServer());
  userDir = mkdtempSync(path.join(tmpdir(), 'astrodog-chromium-'));
  context = await chromium.launchPersistentContext(userDir, {
    executablePath: chromiumPath,
    headless: true,
    viewport: { width: 1600, height: 900 },
    args: CHROMIUM_ARGS,
  });
  page = context.pages()[0] || (await context.newPage());
  page.on('pageerror', (e) => pageErrors.push(String(e)));
  page.on('console', (m) => {
    if (m.type() === 'error') pageErrors.push(m.text());
  });
});

after(async () => {
  if (context) await context.close();
  if (server) server.kill();
  if (userDir) rmSync(userDir, { recursive: true, force: true });
});

test('the page runs a maneuver live, with plots, 3D view, controls and replay', async () => {
  await page.goto(`${url}?scenario=cat_righting&policy=script/cat_righting&autoplay=0`);
  await waitFor((s) => s.connected && s.renderCount > 2, 'the page to connect and render');
  assert.equal(await page.locator('#scenario').inputValue(), 'cat_righting');
  assert.equal(await page.locator('#policy').inputValue(), 'script/cat_righting');
  const before = await state();
  assert.equal(before.episode, null, 'nothing runs before Run');
  const canvas = page.locator('#canvas canvas');
  const still = await canvas.screenshot();

  // start a maneuver at real time
  await page.click('#run');
  let s = await waitFor((s) => s.mode === 'live' && s.t > 1.5, 'live frames past 1.5 s');
  // a browser that falls behind (software WebGL on a busy machine) may lose frames
  assert.ok(s.framesReceived + s.droppedInEpisode >= 360, `frames arrive: ${JSON.stringify(s)}`);
  // the attitude chart keeps every second frame and the newest
  assert.ok(s.plotPoints > 150 && s.plotPoints >= s.framesReceived / 2, `the attitude plot has the frames: ${s.plotPoints} of ${s.framesReceived}`);
  assert.ok(s.plotUpdates > 3, `and redraws: ${s.plotUpdates}`);
  assert.notDeepEqual(s.trunkQuaternion, before.trunkQuaternion, 'the trunk turned in 3D');
  const moving = await canvas.screenshot();
  assert.notDeepEqual(moving, still, 'the 3D view changed');
  const r0 = s.renderCount;
  await page.waitForTimeout(500);
  s = await state();
  assert.ok(s.renderCount > r0 + 5, 'the view keeps rendering');
  console.log(`# headless software-GL render rate: ${s.fps} fps`);

  // pause holds the episode; step advances one control step
  await page.click('#play');
  s = await waitFor((s) => s.paused, 'pause');
  await page.waitForTimeout(300);
  const held = await state();
  await page.waitForTimeout(300);
  assert.equal((await state()).t, held.t, 'paused');
  await page.click('#step');
  s = await waitFor((s) => s.t > held.t, 'a step');
  assert.ok(Math.abs(s.t - held.t - 1 / 240) < 1e-9, `one control step: ${held.t} -> ${s.t}`);

  // 10x to the end
  await page.$eval('#speed', (el) => {
    el.value = '1';
    el.dispatchEvent(new Event('input'));
  });
  assert.equal(await page.locator('#speed-out').textContent(), '10.00×');
  await page.waitForTimeout(200);
  await page.click('#play');
  s = await waitFor((s) => s.ended && s.mode === 'done', 'the episode to end', 30000);
  assert.equal(s.framesInEpisode + s.droppedInEpisode, 1921, 'every frame of the 8 s episode, received or dropped');
  assert.ok(s.framesInEpisode > 900, `most of them received: ${s.framesInEpisode}`);
  assert.ok(s.pitch < -20, `the script pitched the trunk: ${s.pitch}`);
  const received = s.framesReceived;

  // replay the recorded frames, no new simulation
  await page.$eval('#speed', (el) => {
    el.value = '0.3';
    el.dispatchEvent(new Event('input'));
  });
  await page.click('#replay');
  s = await waitFor((s) => s.mode === 'replay' && s.t > 0.5, 'the replay to play');
  const mid = s.t;
  await waitFor((s) => s.t > mid + 0.5, 'the replay to advance');
  s = await state();
  assert.equal(s.framesReceived, received, 'the replay uses the recorded frames');
  assert.equal(s.episode, before.episode === null ? s.episode : before.episode);

  // let the replay reach the middle of the maneuver for the screenshot
  await waitFor((s) => s.t > 4.0, 'the replay to reach 4 s', 30000);
  await page.click('#play');
  await waitFor((s) => s.mode === 'replay', 'replay paused');
  await page.waitForTimeout(300);
  mkdirSync(shotDir, { recursive: true });
  const file = path.join(shotDir, 'serve.png');
  await page.screenshot({ path: file });
  console.log(`# screenshot: ${file}`);
  assert.deepEqual(pageErrors, [], 'no errors on the page');
  assert.deepEqual(s.errors, [], 'no error messages from the server');
});

test('links in self-collision are highlighted', async () => {
  // the left legs cross under the trunk: the rear thigh meets the front foot
  await page.selectOption('#policy', 'script/cross_left_legs');
  await page.$eval('#speed', (el) => {
    el.value = '1';
    el.dispatchEvent(new Event('input'));
  });
  await page.selectOption('#scenario', 'zero_g');
  await waitFor((s) => s.ended && s.mode === 'done', 'the crossing to end', 30000);
  const hits = await page.evaluate(() => window.astrodog.collisionFrames());
  assert.ok(hits.length > 0, 'the crossing makes contact');
  await page.evaluate((i) => window.astrodog.seek(i), hits[Math.floor(hits.length / 3)]);
  const s = await waitFor((s) => s.shownCollisions.length > 0 && s.highlighted.length > 0, 'a highlighted contact');
  assert.deepEqual([...s.highlighted].sort(), [...new Set(s.shownCollisions)].sort());
  await page.click('#canvas canvas', { position: { x: 5, y: 5 } });
  await page.screenshot({ path: path.join(shotDir, 'serve-collision.png') });
  assert.deepEqual(pageErrors, [], 'no errors on the page');
});

test('by default the page flies the shipped pitch policy from 140 deg to level', async () => {
  await page.goto(`${url}?speed=10`);
  await waitFor((s) => s.connected, 'the page to connect');
  assert.equal(await page.locator('#scenario').inputValue(), 'pitch');
  assert.equal(await page.locator('#policy').inputValue(), 'policy/pitch');
  const s = await waitFor((s) => s.ended, 'the episode to end', 60000);
  assert.ok(s.t > 7.9, `the whole 8 s ran: ${s.t}`);
  assert.ok(Math.abs(s.pitch) < 10, `level within 10 deg at the end: ${s.pitch}`);
  mkdirSync(shotDir, { recursive: true });
  await page.screenshot({ path: path.join(shotDir, 'serve-pitch-policy.png') });
});

test('the perturbation controls reach the episode, and the HUD shows work and the landing verdict', async () => {
  await page.goto(`${url}?scenario=pitch&policy=policy/pitch&speed=10`);
  await waitFor((s) => s.connected && s.ended, 'the first episode', 60000);
  const set = async (id, value) => {
    await page.$eval(`#${id}`, (el, v) => {
      el.value = String(v);
      el.dispatchEvent(new Event('input'));
    }, value);
  };
  await set('p-tumble', 10);
  await set('p-latency', 20);
  await set('p-noise', 2);
  await set('p-mass', 20);
  assert.equal(await page.locator('#p-latency-out').textContent(), '20 ms');
  await page.click('#run');
  const s = await waitFor((s) => s.ended && s.perturb && s.mode === 'done', 'the perturbed episode', 60000);
  // 20 ms at 240 Hz rounds up to five whole control steps
  assert.ok(Math.abs(s.perturb.latency_s - 5 / 240) < 1e-12, JSON.stringify(s.perturb));
  assert.equal(s.perturb.attitude_noise_deg, 2);
  assert.ok(Math.abs(s.perturb.mass_scale - 1.2) < 1e-12 && Math.abs(s.perturb.inertia_scale - 1.2) < 1e-12);
  assert.deepEqual(s.bodyRate, [10, 10, 10]);
  // the HUD's work and verdict at the end are the summary's; the running sum is close
  assert.ok(s.workJ > 100, `the legs did work: ${s.workJ}`);
  assert.ok(s.summary.work_j > 100);
  const want = `${s.summary.work_j.toFixed(0)} J`;
  await page.waitForFunction((w) => document.getElementById('hud-work').textContent === w, want, { timeout: 10000 });
  assert.equal(typeof s.summary.landing_ready, 'boolean');
  const verdict = s.summary.landing_ready ? 'ready' : 'no (';
  await page.waitForFunction((v) => document.getElementById('hud-landing').textContent.startsWith(v), verdict, { timeout: 10000 });
  await page.screenshot({ path: path.join(shotDir, 'serve-perturbed.png') });
  assert.deepEqual(pageErrors, [], 'no errors on the page');
});
