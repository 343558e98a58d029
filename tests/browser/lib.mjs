// Shared by the browser tests and the web benchmark: start `mapwright
// serve` on a free port with a fresh data directory, launch Debian's
// headless Chromium (WebGL2 on SwiftShader, no GPU), read the app's state
// through its test hook, and count pixels of a screenshot.
import { spawn } from 'node:child_process';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { chromium } from 'playwright-core';

export const root = new URL('../..', import.meta.url).pathname;

export async function startServer({ bin = process.env.MAPWRIGHT_BIN || join(root, 'target/debug/mapwright'), args = [] } = {}) {
  const data = mkdtempSync(join(tmpdir(), 'mapwright-browser-'));
  const child = spawn(bin, ['serve', '--addr', '127.0.0.1:0', '--data', data, '--web', join(root, 'web/dist'), ...args], {
    stdio: ['ignore', 'pipe', 'inherit'],
  });
  // Never leave the server or its data behind, whatever happens to the test.
  process.on('exit', () => {
    child.kill('SIGKILL');
    rmSync(data, { recursive: true, force: true });
  });
  const url = await new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`server did not start: ${out}`)), 30000);
    child.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/serving on (http:\/\/[^\s]+)/);
      if (m) { clearTimeout(timer); resolve(m[1].replace(/\/$/, '')); }
    });
    child.on('exit', (code) => reject(new Error(`server exited with ${code}: ${out}`)));
  });
  return { url, data, stop: () => child.kill('SIGINT') };
}

export async function launch() {
  // Playwright gives the browser a fresh, empty profile directory itself.
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    args: [
      '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
      '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
    ],
  });
  return browser;
}

/// The app's state from `window.mapwright_state()`, or null before it runs.
export async function state(page) {
  const text = await page.evaluate(() => (window.mapwright_state ? window.mapwright_state() : ''));
  return text ? JSON.parse(text) : null;
}

/// Polls the state until `predicate` holds; throws with the last state after `timeoutMs`.
export async function waitForState(page, predicate, what, timeoutMs = 60000) {
  const start = Date.now();
  let last = null;
  while (Date.now() - start < timeoutMs) {
    last = await state(page);
    if (last && predicate(last)) return last;
    await page.waitForTimeout(200);
  }
  throw new Error(`timed out waiting for ${what}; last state: ${JSON.stringify(last)}`);
}

/// Decodes screenshots (PNG buffers) in the page itself and counts, inside
/// `rect` [x, y, w, h] (the whole image if null), the pixels of the first
/// that are darker than `dark` in every channel, and those in which it and
/// the second differ.
async function countPixels(page, pngs, rect, dark) {
  return page.evaluate(async ({ pngs, rect, dark }) => {
    const decode = async (b64) => {
      const img = new Image();
      img.src = `data:image/png;base64,${b64}`;
      await img.decode();
      const c = document.createElement('canvas');
      c.width = img.width; c.height = img.height;
      const g = c.getContext('2d');
      g.drawImage(img, 0, 0);
      const [x, y, w, h] = (rect || [0, 0, img.width, img.height]).map(Math.round);
      return g.getImageData(x, y, w, h).data;
    };
    const [a, b] = await Promise.all(pngs.map(decode));
    let darker = 0;
    let differ = b && b.length !== a.length ? Infinity : 0;
    for (let i = 0; i < a.length; i += 4) {
      if (a[i] < dark && a[i + 1] < dark && a[i + 2] < dark) darker++;
      if (b && differ !== Infinity && (a[i] !== b[i] || a[i + 1] !== b[i + 1] || a[i + 2] !== b[i + 2])) differ++;
    }
    return { darker, differ };
  }, { pngs: pngs.map((p) => p.toString('base64')), rect, dark });
}

/// Counts the pixels of `png` (a screenshot) inside `rect` [x, y, w, h]
/// whose grey level is below `dark`.
export async function countDarkPixels(page, png, rect, dark = 80) {
  return (await countPixels(page, [png], rect, dark)).darker;
}

/// Counts the pixels in which two screenshots of one size differ.
export async function countDifferentPixels(page, a, b) {
  return (await countPixels(page, [a, b], null, 0)).differ;
}

export function center(rect) {
  return { x: rect[0] + rect[2] / 2, y: rect[1] + rect[3] / 2 };
}
