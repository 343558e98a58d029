// Shared by the browser tests and the web benchmark: start `mapwright
// serve` on a free port with a fresh data directory, launch Debian's
// headless Chromium (WebGL2 on SwiftShader, no GPU), read the app's state
// through its test hook, and count pixels of a screenshot.
import { spawn } from 'node:child_process';
import { mkdtempSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { chromium } from 'playwright-core';

export const root = new URL('../..', import.meta.url).pathname;

export async function startServer({ bin = process.env.MAPWRIGHT_BIN || join(root, 'target/debug/mapwright'), args = [] } = {}) {
  const data = mkdtempSync(join(tmpdir(), 'mapwright-browser-'));
  const child = spawn(bin, ['serve', '--addr', '127.0.0.1:0', '--data', data, '--web', join(root, 'web/dist'), ...args], {
    stdio: ['ignore', 'pipe', 'inherit'],
  });
  // Never leave the server behind, whatever happens to the test.
  process.on('exit', () => child.kill('SIGKILL'));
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

/// Counts the pixels of `png` (a screenshot) inside `rect` [x, y, w, h]
/// whose grey level is below `dark`, decoding the PNG in the page itself.
export async function countDarkPixels(page, png, rect, dark = 80) {
  return page.evaluate(async ({ b64, rect, dark }) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = document.createElement('canvas');
    c.width = img.width; c.height = img.height;
    const g = c.getContext('2d');
    g.drawImage(img, 0, 0);
    const [x, y, w, h] = rect.map(Math.round);
    const px = g.getImageData(x, y, w, h).data;
    let n = 0;
    for (let i = 0; i < px.length; i += 4) {
      if (px[i] < dark && px[i + 1] < dark && px[i + 2] < dark) n++;
    }
    return n;
  }, { b64: png.toString('base64'), rect, dark });
}

/// Counts the pixels in which two screenshots of one size differ, decoding
/// them in the page itself.
export async function countDifferentPixels(page, a, b) {
  return page.evaluate(async ([a64, b64]) => {
    const pixels = async (b64) => {
      const img = new Image();
      img.src = `data:image/png;base64,${b64}`;
      await img.decode();
      const c = document.createElement('canvas');
      c.width = img.width; c.height = img.height;
      const g = c.getContext('2d');
      g.drawImage(img, 0, 0);
      return g.getImageData(0, 0, img.width, img.height).data;
    };
    const [pa, pb] = [await pixels(a64), await pixels(b64)];
    if (pa.length !== pb.length) return Infinity;
    let n = 0;
    for (let i = 0; i < pa.length; i += 4) {
      if (pa[i] !== pb[i] || pa[i + 1] !== pb[i + 1] || pa[i + 2] !== pb[i + 2]) n++;
    }
    return n;
  }, [a.toString('base64'), b.toString('base64')]);
}

export function center(rect) {
  return { x: rect[0] + rect[2] / 2, y: rect[1] + rect[3] / 2 };
}
