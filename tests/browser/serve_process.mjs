// `astrodog serve` as a child process and the flags headless Chromium runs with: shared
// by the browser tests (lib.mjs) and scripts/video.mjs, and free of npm packages so that
// the script can load it before it has found playwright-core.
import { spawn } from 'node:child_process';

/** Chromium flags: software WebGL (SwiftShader, there is no GPU), nothing in the background. */
export const CHROMIUM_ARGS = [
  '--headless',
  '--no-sandbox',
  '--disable-gpu',
  '--disable-quic',
  '--no-first-run',
  '--disable-background-networking',
  '--disable-component-update',
  '--disable-sync',
  '--enable-unsafe-swiftshader',
  '--use-angle=swiftshader',
];

/**
 * Starts `BIN serve` on a free loopback port with extra arguments; resolves to
 * `{ server, url }` once it prints its address, rejects if it exits or stays silent for
 * `timeoutMs`.
 */
export function startServe(bin, { cwd, args = [], timeoutMs = 30000 } = {}) {
  return new Promise((resolve, reject) => {
    const server = spawn(bin, ['serve', '--addr', '127.0.0.1:0', ...args], { cwd, stdio: ['ignore', 'pipe', 'pipe'] });
    let out = '';
    const timer = setTimeout(() => reject(new Error(`no address printed by ${bin}: ${out}`)), timeoutMs);
    server.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/open (http:\/\/\S+)/);
      if (m) {
        clearTimeout(timer);
        resolve({ server, url: m[1] });
      }
    });
    server.stderr.on('data', (d) => (out += d));
    server.on('exit', (code) => {
      clearTimeout(timer);
      reject(new Error(`astrodog serve exited ${code}: ${out.trim()}`));
    });
  });
}
