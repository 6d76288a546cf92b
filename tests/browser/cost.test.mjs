// The page's own cost: main-thread JavaScript time per rendered frame (Chrome's
// ScriptDuration from the DevTools protocol in thread CPU time, over the frames the view
// rendered) during a live episode at 1x and at 10x, and with two robots, at 1600x900.
// A measurement, printed: the page's budget (4 ms, README) is asserted only when
// ASTRODOG_PAGE_COST_LIMIT_MS is set, on an idle machine, since a test run shares its
// cores with whatever else runs; every run asserts that the view rendered without errors.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { startServer, openBrowser, waitFor, stateOf } from './lib.mjs';

const LIMIT_MS = process.env.ASTRODOG_PAGE_COST_LIMIT_MS ? Number(process.env.ASTRODOG_PAGE_COST_LIMIT_MS) : null;
let srv;
let browser;
let page;
let cdp;

before(async () => {
  srv = await startServer();
  browser = await openBrowser();
  page = browser.page;
  cdp = await page.context().newCDPSession(page);
  // thread time: the main thread's CPU time, not stretched by other work on a busy machine
  await cdp.send('Performance.enable', { timeDomain: 'threadTicks' });
});

after(async () => {
  if (browser) await browser.close();
  if (srv) srv.server.kill();
});

async function metrics() {
  const { metrics } = await cdp.send('Performance.getMetrics');
  const m = Object.fromEntries(metrics.map((x) => [x.name, x.value]));
  const s = await stateOf(page);
  return { script: m.ScriptDuration, task: m.TaskDuration, frames: s.renderCount, t: s.t };
}

/** JS and whole main-thread time per rendered frame while `until` holds, at most `ms`. */
async function measure(label, until, ms) {
  const a = await metrics();
  const start = Date.now();
  while (Date.now() - start < ms) {
    const s = await stateOf(page);
    if (!until(s)) break;
    await page.waitForTimeout(100);
  }
  const b = await metrics();
  const frames = b.frames - a.frames;
  const r = {
    label,
    frames,
    fps: (frames / ((Date.now() - start) / 1000)).toFixed(1),
    scriptMs: ((b.script - a.script) * 1000) / frames,
    taskMs: ((b.task - a.task) * 1000) / frames,
    sim: `${a.t?.toFixed(2)}..${b.t?.toFixed(2)} s`,
  };
  console.log(`# ${label}: ${r.scriptMs.toFixed(2)} ms JS per rendered frame (main thread busy ${r.taskMs.toFixed(2)} ms), ${frames} frames at ${r.fps} fps, sim ${r.sim}`);
  return r;
}

test('the page\'s JavaScript time per rendered frame, live at 1x and 10x and with two robots', async () => {
  await page.goto(`${srv.url}?scenario=pitch&policy=policy/pitch&speed=1`);
  await waitFor(page, (s) => s.mode === 'live' && s.t > 0.5, 'a live episode at 1x', 30000);
  const one = await measure('live 1x', (s) => s.mode === 'live', 4000);

  await page.goto(`${srv.url}?scenario=pitch&policy=policy/pitch&speed=10&autoplay=0`);
  await waitFor(page, (s) => s.connected && s.renderCount > 5, 'the page');
  await page.click('#run');
  await waitFor(page, (s) => s.mode === 'live' && s.t > 0.2, 'a live episode at 10x', 30000);
  const ten = await measure('live 10x', (s) => s.mode === 'live', 8000);
  await waitFor(page, (s) => s.ended, 'the 10x episode to end', 60000);

  // B: the finished episode; A: the same again, live at 1x
  await page.click('#compare-pin');
  await waitFor(page, (s) => s.secondRobot, 'the second robot');
  await page.$eval('#speed', (el) => {
    el.value = '0';
    el.dispatchEvent(new Event('input'));
  });
  await page.click('#run');
  await waitFor(page, (s) => s.mode === 'live' && s.t > 0.5 && s.plotPointsB > 0, 'a live episode beside B', 30000);
  const two = await measure('two robots, live 1x', (s) => s.mode === 'live', 4000);

  for (const r of [one, ten, two]) {
    assert.ok(r.frames > 5, `${r.label}: the view rendered (${r.frames} frames)`);
    assert.ok(Number.isFinite(r.scriptMs) && r.scriptMs > 0, `${r.label}: measured ${r.scriptMs}`);
    if (LIMIT_MS !== null) {
      assert.ok(r.scriptMs <= LIMIT_MS, `${r.label}: ${r.scriptMs.toFixed(2)} ms of JS per frame, over ${LIMIT_MS} ms`);
    }
  }
  assert.deepEqual(browser.pageErrors, []);
});
