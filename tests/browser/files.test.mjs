// Trajectory files in the page: listed by `astrodog serve --trajectories DIR`, picked
// with the file chooser, dropped onto the page; replayed with the same view, plots, HUD
// and timeline; files from other writers (no link_poses) posed by kinematics; bad files
// refused with a message; two episodes at once; the page's state in its link.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdtempSync, readFileSync, rmSync, writeFileSync, mkdirSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { startServer, runTrajectory, openBrowser, stateOf, waitFor, dropFiles, setRange, shotDir } from './lib.mjs';

let srv;
let browser;
let page;
let dir;
let pitchText;
let catText;

before(async () => {
  dir = mkdtempSync(path.join(tmpdir(), 'astrodog-trajectories-'));
  runTrajectory(path.join(dir, 'pitch.json'), 'pitch', { policy: 'policies/pitch.safetensors' });
  runTrajectory(path.join(dir, 'cat.json'), 'cat_righting', { script: 'tests/scenarios/scripts/cat_righting.toml' });
  pitchText = readFileSync(path.join(dir, 'pitch.json'), 'utf8');
  catText = readFileSync(path.join(dir, 'cat.json'), 'utf8');
  srv = await startServer(['--trajectories', dir]);
  browser = await openBrowser();
  page = browser.page;
});

after(async () => {
  if (browser) await browser.close();
  if (srv) srv.server.kill();
  if (dir) rmSync(dir, { recursive: true, force: true });
});

const state = () => stateOf(page);

async function openPage(query = 'autoplay=0') {
  await page.goto(`${srv.url}?${query}`);
  await waitFor(page, (s) => s.connected && s.renderCount > 2, 'the page to connect and render');
}

test('a trajectory of the server folder replays with the 3D view, plots, HUD and timeline', async () => {
  await openPage();
  const names = await page.$$eval('#traj-list option', (os) => os.map((o) => o.value).filter(Boolean));
  assert.deepEqual(names.sort(), ['cat.json', 'pitch.json']);
  await setRange(page, 'speed', '1');
  await page.selectOption('#traj-list', 'pitch.json');
  let s = await waitFor(page, (s) => s.source === 'file' && s.mode === 'replay' && s.t > 2, 'the file to replay past 2 s');
  const doc = JSON.parse(pitchText);
  assert.equal(s.framesInEpisode, doc.frames.length);
  assert.ok(s.plotPoints > 100, `the attitude plot fills: ${s.plotPoints}`);
  assert.equal(s.posedByKinematics, false, 'astrodog run writes link_poses');
  await waitFor(page, (s) => s.ended && !s.playing && s.t === doc.frames[doc.frames.length - 1].t, 'the replay to reach the end', 30000);
  s = await state();
  assert.ok(Math.abs(s.pitch) < 10, `the pitch policy levels the robot: ${s.pitch}`);
  const last = doc.frames[doc.frames.length - 1];
  const [x, y, z, w] = s.trunkQuaternion;
  const dot = Math.abs(w * last.quat_wxyz[0] + x * last.quat_wxyz[1] + y * last.quat_wxyz[2] + z * last.quat_wxyz[3]);
  assert.ok(dot > 0.99999, `the 3D trunk is the file's last attitude: ${dot}`);
  await page.waitForFunction(
    () => document.getElementById('hud-mode').textContent.startsWith('FILE') && /^t = 8\.00/.test(document.getElementById('hud-t').textContent),
    null,
    { timeout: 5000 },
  );
  assert.match(await page.locator('#hud-stream').textContent(), /file pitch\.json/);
  // the timeline shows a frame, paused
  await setRange(page, 'timeline', '480');
  s = await waitFor(page, (s) => Math.abs(s.t - 2) < 1e-6 && !s.playing, 'the timeline to show 2 s');
  // the label follows with the HUD (every 80 ms of rendering), not at once
  await page.waitForFunction(() => document.getElementById('timeline-out').textContent === '2.00 s', null, { timeout: 5000 });
  mkdirSync(shotDir, { recursive: true });
  await page.screenshot({ path: path.join(shotDir, 'file-replay.png') });
  assert.deepEqual(browser.pageErrors, []);
});

test('a file chosen with the picker or dropped onto the page replays', async () => {
  await openPage();
  await page.setInputFiles('#file-input', path.join(dir, 'cat.json'));
  let s = await waitFor(page, (s) => s.source === 'file' && s.t > 0.5, 'the picked file to replay');
  assert.equal(s.episode, 'file:cat.json');
  await dropFiles(page, [['dropped-pitch.json', pitchText]]);
  s = await waitFor(page, (s) => s.episode === 'file:dropped-pitch.json' && s.mode === 'replay' && s.t > 0.3, 'the dropped file to replay');
  assert.ok(s.plotPoints > 10);
  assert.deepEqual(browser.pageErrors, []);
});

test('a file without link poses (another writer) is posed by kinematics from q', async () => {
  await openPage();
  const doc = JSON.parse(catText);
  // the forward kinematics agree with the simulator's link poses
  const worst = await page.evaluate((frames) => Math.max(...frames.map((f) => window.astrodog.kinematicsCheck(f))), [doc.frames[0], doc.frames[600], doc.frames[1500]]);
  assert.ok(worst < 1e-5, `kinematics within 10 micrometres of the simulator: ${worst} m`);
  const bare = { ...doc, link_names: undefined, frames: doc.frames.map(({ link_poses, ...f }) => f) };
  await page.evaluate((t) => window.astrodog.openText(t, 'bare.json'), JSON.stringify(bare));
  const s = await waitFor(page, (s) => s.episode === 'file:bare.json' && s.t > 0.2, 'the bare file to replay');
  assert.equal(s.posedByKinematics, true);
  await page.evaluate(() => window.astrodog.seek(900));
  const a = await state();
  await page.evaluate((t) => window.astrodog.openText(t, 'full.json'), catText);
  await waitFor(page, (s) => s.episode === 'file:full.json', 'the full file');
  await page.evaluate(() => window.astrodog.seek(900));
  const b = await state();
  a.linkPositions.forEach((p, i) => p.forEach((v, k) => assert.ok(Math.abs(v - b.linkPositions[i][k]) < 1e-5, `link ${i}`)));
});

test('files that do not fit the contract or the robot are refused with a message, and the view stays', async () => {
  await openPage();
  await page.evaluate((t) => window.astrodog.openText(t, 'good.json'), pitchText);
  await waitFor(page, (s) => s.episode === 'file:good.json', 'a good file first');
  const doc = JSON.parse(pitchText);
  const f0 = doc.frames[0];
  const cases = [
    ['not JSON {', /not JSON/],
    [JSON.stringify([1, 2]), /not a JSON object/],
    [JSON.stringify({ frames: [] }), /no "format"/],
    [JSON.stringify({ ...doc, format: 'other/2' }), /unsupported format "other\/2"/],
    [JSON.stringify({ ...doc, joint_names: doc.joint_names.slice(0, 11) }), /has 11 joints, this robot \(.+\) has 12/],
    [JSON.stringify({ ...doc, joint_names: ['x_joint', ...doc.joint_names.slice(1)] }), /joint 1 of the file is "x_joint", this robot's is "FR_hip_joint"|joint 1 of the file is "x_joint"/],
    [JSON.stringify({ ...doc, frames: [] }), /no frames/],
    [JSON.stringify({ ...doc, control_hz: 0 }), /control_hz/],
    [JSON.stringify({ ...doc, frames: [f0, { ...f0, q: f0.q.slice(0, 6) }] }), /frame 1: "q" should be 12 numbers, got 6 values/],
    [JSON.stringify({ ...doc, frames: [{ ...f0, quat_wxyz: undefined }] }), /frame 0 has no "quat_wxyz"/],
  ];
  for (const [text, want] of cases) {
    const before = (await state()).messages.length;
    const ok = await page.evaluate((t) => window.astrodog.openText(t, 'bad.json'), text);
    assert.equal(ok, false, `refused: ${want}`);
    const s = await state();
    const msg = s.messages[s.messages.length - 1];
    assert.equal(s.messages.length, before + 1, 'one message');
    assert.match(msg, want);
    assert.ok(msg.startsWith('bad.json: '), msg);
    assert.equal(await page.locator('#toast').textContent(), msg, 'the page shows it');
    assert.equal(s.episode, 'file:good.json', 'the shown episode stays');
  }
  // a dropped bad file says so too
  await dropFiles(page, [['eleven.json', JSON.stringify({ ...doc, joint_names: doc.joint_names.slice(0, 11) })]]);
  await page.waitForFunction(() => document.getElementById('toast').textContent.startsWith('eleven.json: '));
  assert.ok(await page.locator('#toast').isVisible());
  assert.deepEqual(browser.pageErrors, []);
});

test('two episodes at once: a translucent second robot, both attitude curves, the difference in the HUD', async () => {
  await openPage('scenario=pitch&policy=policy/pitch&speed=10&autoplay=0');
  // B: the pitch file; A: a live episode of the zero policy from the same start
  await page.selectOption('#compare-list', 'pitch.json');
  let s = await waitFor(page, (s) => s.compare && s.secondRobot, 'B to load');
  assert.equal(s.compare.source, 'file');
  await page.selectOption('#policy', 'zero');
  s = await waitFor(page, (s) => s.source === 'live' && s.ended && s.mode === 'done', 'the live episode A', 60000);
  s = await state();
  // the attitude chart keeps every second of the 1921 frames
  assert.ok(s.plotPointsB > 900, `B's curve is plotted beside A's: ${s.plotPointsB}`);
  assert.ok(s.plotPoints > 900);
  assert.ok(Math.abs(s.bT - s.t) < 1e-9, `B is shown at A's time: ${s.bT} vs ${s.t}`);
  assert.ok(s.diff && Math.abs(s.diff[1]) > 20, `the zero policy stays pitched, the trained one levels: ${s.diff}`);
  await page.waitForFunction(() => !document.getElementById('hud-b').hidden && document.getElementById('hud-b-diff-1').textContent !== '–');
  assert.notDeepEqual(s.secondTrunkQuaternion, s.trunkQuaternion, 'the two robots differ');
  await page.evaluate(() => window.astrodog.seek(600));
  s = await state();
  assert.ok(Math.abs(s.bT - s.t) < 1e-9);
  mkdirSync(shotDir, { recursive: true });
  await page.screenshot({ path: path.join(shotDir, 'compare.png') });

  // pinning: the shown episode becomes B, and a file becomes A
  await page.click('#compare-pin');
  s = await waitFor(page, (s) => s.compare && s.compare.source === 'live', 'the live episode pinned as B');
  await page.evaluate((t) => window.astrodog.openText(t, 'cat.json'), catText);
  s = await waitFor(page, (s) => s.episode === 'file:cat.json' && s.t > 0.3 && s.bT != null, 'A from a file, B live');
  await page.click('#compare-clear');
  s = await waitFor(page, (s) => !s.compare && !s.secondRobot, 'B cleared');
  assert.equal(s.plotPointsB, 0);
  assert.deepEqual(browser.pageErrors, []);
});

test('a link restores scenario, policy, start, target, perturbation, speed and time', async () => {
  await openPage('scenario=pitch&policy=zero&start=0,120,0&target=0,10,0&tumble=5&latency=10&seed=3&speed=2&t=1.5');
  const s = await waitFor(page, (s) => s.source === 'live' && s.t != null && Math.abs(s.t - 1.5) < 1e-6 && !s.playing, 'the linked moment', 60000);
  assert.equal(await page.locator('#scenario').inputValue(), 'pitch');
  assert.equal(await page.locator('#policy').inputValue(), 'zero');
  assert.equal(await page.locator('#speed-out').textContent(), '2.00×');
  assert.equal(s.speed, 2);
  assert.deepEqual(s.initialAttitude, [0, 120, 0]);
  assert.deepEqual(s.targetAttitude, [0, 10, 0]);
  assert.deepEqual(s.bodyRate, [5, 5, 5]);
  assert.ok(Math.abs(s.perturb.latency_s - 3 / 240) < 1e-12, JSON.stringify(s.perturb));
  assert.equal(await page.locator('#p-seed').inputValue(), '3');
  assert.equal(await page.locator('#init-1').inputValue(), '120');
  // the page's own link says the same, and follows the controls
  await page.waitForFunction(() => location.search.includes('t=1.5'));
  const link = new URLSearchParams(await page.evaluate(() => location.search));
  assert.equal(link.get('start'), '0,120,0');
  assert.equal(link.get('target'), '0,10,0');
  assert.equal(link.get('tumble'), '5');
  assert.equal(link.get('speed'), '2');
  await setRange(page, 'speed', '0');
  await page.waitForFunction(() => new URLSearchParams(location.search).get('speed') === '1');

  // a server trajectory at a time
  await page.goto(`${srv.url}?traj=cat.json&t=3.25&speed=0.5`);
  const f = await waitFor(page, (s) => s.episode === 'file:cat.json' && Math.abs(s.t - 3.25) < 1e-6 && !s.playing, 'the linked file at 3.25 s');
  assert.equal(f.speed, 0.5);
  await page.waitForFunction(() => new URLSearchParams(location.search).get('traj') === 'cat.json');
  assert.deepEqual(browser.pageErrors, []);
});
