// The web app's benchmark (prints figures; asserts nothing): maps a log on
// a fresh release server, then in headless Chromium (WebGL2 on SwiftShader)
// measures the time from navigation to the first map on screen and the
// frame time of the finished session while the app repaints continuously,
// at two window sizes. Also prints the
// bundle size. Usage: node tests/browser/bench.mjs [LOG]
import { statSync, readFileSync } from 'node:fs';
import { gzipSync } from 'node:zlib';
import { join } from 'node:path';
import { launch, root, startServer, state, waitForState } from './lib.mjs';

const log = process.argv[2] || join(root, '../shared/data/intel/intel.clf.gz');
const bin = process.env.MAPWRIGHT_BIN || join(root, 'target/release/mapwright');
const wasm = join(root, 'web/dist/pkg/web_bg.wasm');
const size = statSync(wasm).size;
const gz = gzipSync(readFileSync(wasm), { level: 9 }).length;
console.log(`bundle: ${(size / 2 ** 20).toFixed(2)} MiB wasm (${(gz / 2 ** 20).toFixed(2)} MiB gzip)`);

const server = await startServer({ bin });
const browser = await launch();
try {
  const created = await (await fetch(`${server.url}/api/sessions`, {
    method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify({ name: 'bench' }),
  })).json();
  const t0 = Date.now();
  await fetch(`${server.url}/api/sessions/${created.id}/log`, { method: 'PUT', body: readFileSync(log), duplex: 'half' });
  for (;;) {
    const s = await (await fetch(`${server.url}/api/sessions/${created.id}`)).json();
    if (s.state === 'finished') { console.log(`mapped ${log}: ${s.progress.nodes} nodes in ${((Date.now() - t0) / 1000).toFixed(1)} s`); break; }
    if (s.state === 'failed') throw new Error(s.error);
    await new Promise((r) => setTimeout(r, 500));
  }
  for (const viewport of [{ width: 1280, height: 800 }, { width: 800, height: 600 }]) {
    const page = await browser.newPage({ viewport });
    const start = Date.now();
    await page.goto(`${server.url}/?session=${created.id}`);
    let s = await waitForState(page, (s) => s.snapshot_done && s.submaps_drawn > 0 && s.nodes_drawn > 0, 'the map', 60000);
    const firstMap = Date.now() - start;
    const measure = async (label) => {
      await page.evaluate(() => { window.mapwright_continuous = true; });
      await page.waitForTimeout(6000);
      s = await state(page);
      console.log(`${viewport.width}×${viewport.height} ${label}: frame ${s.frame_ms.toFixed(1)} ms (${(1000 / s.frame_ms).toFixed(1)} fps), UI ${s.ui_ms.toFixed(1)} ms; ${s.nodes_drawn} nodes, ${s.submaps_drawn} submaps`);
    };
    console.log(`${viewport.width}×${viewport.height}: first map ${firstMap} ms after navigation`);
    await measure('all layers');
    await page.evaluate(() => { window.mapwright_continuous = false; });
    await page.close();
  }
} finally {
  await browser.close();
  server.stop();
}
