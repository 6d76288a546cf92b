// What the browser tests share: `astrodog serve` on a loopback port, Debian's chromium
// through playwright-core, trajectory files written by `astrodog run`, and waiting on the
// page's window.astrodog.state.
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { CHROMIUM_ARGS, startServe } from './serve_process.mjs';

export const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
export const bin = process.env.ASTRODOG_BIN || path.join(root, 'target/debug/astrodog');
export const shotDir = process.env.SCREENSHOT_DIR || path.join(root, 'out/screenshots');
export const chromiumPath = process.env.CHROMIUM || '/usr/bin/chromium';

export { CHROMIUM_ARGS };

/** `astrodog serve` with extra arguments; resolves to `{ server, url }`. */
export function startServer(args = []) {
  return startServe(bin, { cwd: root, args });
}

/** A trajectory written by `astrodog run` (scenario file stem, policy or script path). */
export function runTrajectory(out, scenario, { policy, script } = {}) {
  const args = ['run', '--scenario', path.join(root, `tests/scenarios/${scenario}.toml`), '--out', out];
  if (policy) args.push('--policy', path.join(root, policy));
  if (script) args.push('--script', path.join(root, script));
  execFileSync(bin, args, { cwd: root, stdio: ['ignore', 'ignore', 'inherit'] });
  return out;
}

/** A headless chromium page at 1600x900; `pageErrors` collects what the page threw. */
export async function openBrowser() {
  const userDir = mkdtempSync(path.join(tmpdir(), 'astrodog-chromium-'));
  const context = await chromium.launchPersistentContext(userDir, {
    executablePath: chromiumPath,
    headless: true,
    viewport: { width: 1600, height: 900 },
    args: CHROMIUM_ARGS,
  });
  const page = context.pages()[0] || (await context.newPage());
  const pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(String(e)));
  page.on('console', (m) => {
    if (m.type() === 'error') pageErrors.push(m.text());
  });
  const close = async () => {
    await context.close();
    rmSync(userDir, { recursive: true, force: true });
  };
  return { context, page, pageErrors, close };
}

export const stateOf = (page) => page.evaluate(() => window.astrodog.state);

/** Waits until the page's state satisfies `pred`; fails with the last state. */
export async function waitFor(page, pred, what, timeout = 20000) {
  const end = Date.now() + timeout;
  let s;
  while (Date.now() < end) {
    s = await stateOf(page).catch(() => null);
    if (s && pred(s)) return s;
    await page.waitForTimeout(50);
  }
  assert.fail(`timed out waiting for ${what}: ${JSON.stringify(s)}`);
}

/** Sets a range input as a person drags it. */
export async function setRange(page, id, value, event = 'input') {
  await page.$eval(`#${id}`, (el, [v, ev]) => {
    el.value = String(v);
    el.dispatchEvent(new Event(ev));
  }, [value, event]);
}

/** Drops files (name, text) onto the page as the browser does. */
export async function dropFiles(page, files, selector = 'body') {
  const dt = await page.evaluateHandle((fs) => {
    const dt = new DataTransfer();
    for (const [name, text] of fs) dt.items.add(new File([text], name, { type: 'application/json' }));
    return dt;
  }, files);
  await page.dispatchEvent(selector, 'dragenter', { dataTransfer: dt });
  await page.dispatchEvent(selector, 'drop', { dataTransfer: dt });
}
