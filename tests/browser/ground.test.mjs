// A landing in the page: the scenario's ground drawn tilted by its normal in place of
// the generic grid, the trunk's path, the links on the ground highlighted, and the HUD's
// phase, contacts and force, and the touchdown verdict of the episode's summary; a rough
// ground's rocks drawn on it, live and in a trajectory file.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { openBrowser, runTrajectory, shotDir, startServer, stateOf, waitFor } from './lib.mjs';

let server;
let url;
let browser;

before(async () => {
  ({ server, url } = await startServer());
  browser = await openBrowser();
});

after(async () => {
  if (browser) await browser.close();
  if (server) server.kill();
});

test('a landing on a slope shows the ground, the contacts, the phase and the touchdown verdict', async () => {
  const { page, pageErrors } = browser;
  await page.goto(`${url}?scenario=landing_slope&policy=landing&speed=10`);
  let s = await waitFor(page, (s) => s.connected && s.mode === 'live' && s.phase !== null, 'the landing to start');
  // the 18.16 deg slope rises along +x: its normal leans towards -x
  const slope = (18.16 * Math.PI) / 180;
  assert.ok(s.ground, 'the ground is drawn');
  const n = s.ground.normal;
  assert.ok(Math.abs(n[0] + Math.sin(slope)) < 1e-6 && Math.abs(n[1]) < 1e-6 && Math.abs(n[2] - Math.cos(slope)) < 1e-6, `normal ${n}`);
  // a point of the plane drawn lies on the scenario's plane (height -0.2817 m at the origin)
  const p = s.ground.point;
  assert.ok(Math.abs(p[0] * n[0] + p[1] * n[1] + (p[2] + 0.2817) * n[2]) < 1e-6, `point ${p}`);
  assert.equal(s.gridShown, false, 'the ground replaces the generic grid');
  assert.equal(s.ground.rocks, 0, 'a bare slope has no rocks');

  s = await waitFor(page, (s) => s.ended && s.mode === 'done', 'the landing to end', 60000);
  const td = s.summary.touchdown;
  assert.ok(td && typeof td.landed === 'boolean', `a touchdown summary: ${JSON.stringify(s.summary)}`);
  assert.equal(s.framesInEpisode + s.droppedInEpisode, 12 * 240 + 1);
  // at the end the HUD shows the summary's verdict and its numbers
  s = await waitFor(page, (s) => s.hudGround && s.hudGround.detail.startsWith('impact'), 'the touchdown detail');
  if (td.landed) assert.equal(s.hudGround.touchdown, 'landed');
  else assert.match(s.hudGround.touchdown, /^no \(.+\)$/);
  assert.ok(s.hudGround.detail.includes(`impact ${td.impact_speed_mps.toFixed(2)} m/s`), s.hudGround.detail);
  const rebound = `rebound ${((100 * td.max_rebound_speed_mps) / td.impact_speed_mps).toFixed(0)} %`;
  assert.ok(s.hudGround.detail.includes(rebound), `${s.hudGround.detail} has ${rebound}`);
  const rest = td.rest_after_s == null ? 'never at rest' : `at rest after ${td.rest_after_s.toFixed(1)} s`;
  assert.ok(s.hudGround.detail.includes(rest), s.hudGround.detail);
  assert.equal(s.hudGround.phase, s.phase, 'the last frame\'s phase');
  assert.equal(s.trailPoints, s.framesInEpisode, "the trunk's path has every frame shown");

  // a frame of the flight: in flight, nothing on the ground, the path so far
  const contacts = await page.evaluate(() => window.astrodog.groundContactFrames());
  assert.ok(contacts.length > 0, 'frames with links on the ground');
  const first = contacts[0];
  const flight = Math.floor(first / 2);
  await page.evaluate((i) => window.astrodog.seek(i), flight);
  s = await waitFor(page, (s) => s.hudGround && s.trailPoints === flight + 1 && s.hudGround.phase === 'flight', 'the flight shown');
  assert.ok(s.t < td.contact_s);
  assert.deepEqual(s.touching, []);
  assert.equal(s.hudGround.contacts, 'none');
  assert.equal(s.hudGround.touchdown, 'in flight');

  // the first frame on the ground (the contact itself unless the page lost it): the
  // links touching are highlighted and listed with the force
  await page.evaluate((i) => window.astrodog.seek(i), first);
  s = await waitFor(page, (s) => s.hudGround && s.trailPoints === first + 1 && s.hudGround.phase !== 'flight', 'the contact shown');
  assert.ok(s.t >= td.contact_s - 1e-9, `${s.t} vs ${td.contact_s}`);
  assert.ok(s.groundContacts.length > 0, 'links on the ground');
  assert.deepEqual([...s.touching].sort(), [...s.groundContacts].sort());
  if (Math.abs(s.t - td.contact_s) < 1e-9) assert.deepEqual([...s.groundContacts].sort(), [...td.first_links].sort());
  assert.ok(s.hudGround.contacts.includes(`${s.groundForce.toFixed(2)} N`), s.hudGround.contacts);
  assert.notEqual(s.hudGround.touchdown, 'in flight');
  mkdirSync(shotDir, { recursive: true });
  await page.screenshot({ path: path.join(shotDir, 'serve-landing.png') });

  // free flight: no ground, the generic grid, no ground rows in the HUD
  await page.goto(`${url}?scenario=zero_g&policy=zero&speed=10`);
  s = await waitFor(page, (s) => s.connected && s.mode === 'live' && s.t > 0, 'a free flight');
  assert.equal(s.ground, null);
  assert.equal(s.gridShown, true);
  assert.equal(s.phase, null);
  assert.equal((await stateOf(page)).hudGround, null);
  assert.deepEqual(pageErrors, [], 'no errors on the page');
  assert.deepEqual(s.errors, [], 'no error messages from the server');
});

/** Asserts that the rocks drawn are `want` (as the server sent them) on the plane of normal `n`. */
function assertRocksDrawn(drawn, want, n) {
  assert.equal(drawn.length, want.length, 'one instance a rock');
  const close = (a, b, tol) => Math.abs(a - b) <= tol * Math.max(1, Math.abs(b));
  drawn.forEach((d, i) => {
    const w = want[i];
    const ok = [0, 1, 2].every((k) => close(d.centre[k], w.centre[k], 1e-5) && close(d.axis[k], n[k], 1e-5))
      && close(d.radius_m, w.radius_m, 1e-5) && close(d.height_m, w.height_m, 1e-5);
    assert.ok(ok, `rock ${i}: drawn ${JSON.stringify(d)}, sent ${JSON.stringify(w)}`);
  });
}

test('a rough ground shows its rocks on the plane, live and in a trajectory file', async () => {
  const { page, pageErrors } = browser;
  // the rocks of an episode from the scenario's own start, as the server lists them
  const scenarios = await (await fetch(new URL('/api/scenarios', url))).json();
  const plane = scenarios.find((sc) => sc.id === 'hop_rough').ground_plane;
  assert.ok(Array.isArray(plane.rocks) && plane.rocks.length > 100, `rocks listed: ${plane.rocks && plane.rocks.length}`);

  await page.goto(`${url}?scenario=hop_rough&policy=zero&speed=10`);
  let s = await waitFor(page, (s) => s.connected && s.mode === 'live' && s.t > 0 && s.ground, 'the rough ground to show');
  assert.equal(s.ground.rocks, plane.rocks.length, 'every rock drawn');
  assert.equal(s.gridShown, false);
  assertRocksDrawn(await page.evaluate(() => window.astrodog.rocksDrawn()), plane.rocks, plane.normal);
  mkdirSync(shotDir, { recursive: true });
  await page.screenshot({ path: path.join(shotDir, 'serve-rocks.png') });

  // a trajectory file of the scenario: the listing's ground, rocks and all
  const dir = mkdtempSync(path.join(tmpdir(), 'astrodog-rocks-'));
  try {
    const text = readFileSync(runTrajectory(path.join(dir, 'hop_rough.json'), 'hop_rough'), 'utf8');
    await page.evaluate((t) => window.astrodog.openText(t, 'hop_rough.json'), text);
    s = await waitFor(page, (s) => s.source === 'file' && s.ground, 'the file on its rough ground');
    assert.equal(s.ground.rocks, plane.rocks.length);
    assertRocksDrawn(await page.evaluate(() => window.astrodog.rocksDrawn()), plane.rocks, plane.normal);
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }

  // another scenario picked in the same page, on a bare plane 1 m down: no rocks left
  await page.selectOption('#scenario', 'flight_landing');
  s = await waitFor(page, (s) => s.source === 'live' && s.t > 0 && s.ground && Math.abs(s.ground.point[2] + 1) < 1e-9, 'a bare plane');
  assert.equal(s.ground.rocks, 0);
  assert.deepEqual(await page.evaluate(() => window.astrodog.rocksDrawn()), []);
  assert.deepEqual(pageErrors, [], 'no errors on the page');
  assert.deepEqual(s.errors, [], 'no error messages from the server');
});
