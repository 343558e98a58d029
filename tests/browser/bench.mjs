// The web app's benchmark (prints figures; asserts nothing): maps a log on
// a fresh release server, then in headless Chromium (WebGL2 on SwiftShader)
// measures the time from navigation to the first map on screen and the
// frame time of the finished session while the app repaints continuously:
// still, while the map is dragged and while it is zoomed, at three window
// sizes, with and without the page's SwiftShader workarounds
// (web/webgl2.js). A frame takes at least 16.7 ms: the headless display
// runs at 60 Hz. For scale it also measures the page with no session open
// and the floor of the browser itself: a bare WebGL2 canvas cleared every
// frame, and blitted from a framebuffer as wgpu presents. Also prints the
// bundle size. Usage: node tests/browser/bench.mjs [LOG], or
// node tests/browser/bench.mjs --session URL ID to measure a session a
// running server has already mapped.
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

const given = process.argv[2] === '--session' ? { url: process.argv[3], id: process.argv[4] } : null;
const server = given ? { url: given.url.replace(/\/$/, ''), stop() {} } : await startServer({ bin });
const browser = await launch();
try {
  const created = given || await (await fetch(`${server.url}/api/sessions`, {
    method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify({ name: 'bench' }),
  })).json();
  if (!given) {
    const t0 = Date.now();
    await fetch(`${server.url}/api/sessions/${created.id}/log`, { method: 'PUT', body: readFileSync(log), duplex: 'half' });
    for (;;) {
      const s = await (await fetch(`${server.url}/api/sessions/${created.id}`)).json();
      if (s.state === 'finished') { console.log(`mapped ${log}: ${s.progress.nodes} nodes in ${((Date.now() - t0) / 1000).toFixed(1)} s`); break; }
      if (s.state === 'failed') throw new Error(s.error);
      await new Promise((r) => setTimeout(r, 500));
    }
  }
  for (const viewport of [{ width: 1920, height: 1080 }, { width: 1280, height: 800 }, { width: 800, height: 600 }]) {
    const bare = await browser.newPage({ viewport });
    await bare.setContent(`<canvas id=c width=${viewport.width} height=${viewport.height}></canvas>`);
    // The browser's floor: a WebGL2 canvas cleared every frame, and the
    // same with the frame drawn in a framebuffer and blitted to the canvas,
    // which is how wgpu's WebGL2 backend presents.
    const floor = await bare.evaluate(async ([w, h]) => {
      const g = document.getElementById('c').getContext('webgl2', { antialias: false });
      const frames = (draw) => new Promise((done) => {
        let n = 0;
        const t0 = performance.now();
        const frame = () => {
          draw(n);
          if (++n < 60) requestAnimationFrame(frame); else done((performance.now() - t0) / 60);
        };
        requestAnimationFrame(frame);
      });
      const clear = (n) => { g.clearColor(n % 2, 0.5, 0.5, 1); g.clear(g.COLOR_BUFFER_BIT); };
      const rb = g.createRenderbuffer();
      g.bindRenderbuffer(g.RENDERBUFFER, rb);
      g.renderbufferStorage(g.RENDERBUFFER, g.RGBA8, w, h);
      const fb = g.createFramebuffer();
      g.bindFramebuffer(g.FRAMEBUFFER, fb);
      g.framebufferRenderbuffer(g.FRAMEBUFFER, g.COLOR_ATTACHMENT0, g.RENDERBUFFER, rb);
      g.bindFramebuffer(g.FRAMEBUFFER, null);
      const cleared = await frames(clear);
      const blitted = await frames((n) => {
        g.bindFramebuffer(g.FRAMEBUFFER, fb);
        clear(n);
        g.bindFramebuffer(g.READ_FRAMEBUFFER, fb);
        g.bindFramebuffer(g.DRAW_FRAMEBUFFER, null);
        g.blitFramebuffer(0, 0, w, h, 0, h, w, 0, g.COLOR_BUFFER_BIT, g.NEAREST);
        g.bindFramebuffer(g.FRAMEBUFFER, null);
      });
      // wgpu's other present path, for an sRGB surface: a full-screen
      // triangle sampling the frame. Four presents a frame, so that each
      // shows above the display's 16.7 ms.
      const tex = g.createTexture();
      g.bindTexture(g.TEXTURE_2D, tex);
      g.texParameteri(g.TEXTURE_2D, g.TEXTURE_MIN_FILTER, g.NEAREST);
      g.texParameteri(g.TEXTURE_2D, g.TEXTURE_MAG_FILTER, g.NEAREST);
      g.texStorage2D(g.TEXTURE_2D, 1, g.RGBA8, w, h);
      const tfb = g.createFramebuffer();
      g.bindFramebuffer(g.FRAMEBUFFER, tfb);
      g.framebufferTexture2D(g.FRAMEBUFFER, g.COLOR_ATTACHMENT0, g.TEXTURE_2D, tex, 0);
      g.bindFramebuffer(g.FRAMEBUFFER, null);
      const shader = (type, src) => { const x = g.createShader(type); g.shaderSource(x, src); g.compileShader(x); return x; };
      const copy = g.createProgram();
      g.attachShader(copy, shader(g.VERTEX_SHADER, `#version 300 es
        out vec2 uv;
        void main() { uv = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2)); gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0); }`));
      g.attachShader(copy, shader(g.FRAGMENT_SHADER, `#version 300 es
        precision mediump float; in vec2 uv; uniform sampler2D t; out vec4 o;
        void main() { o = texture(t, vec2(uv.x, 1.0 - uv.y)); }`));
      g.linkProgram(copy);
      const times4 = (present) => frames((n) => {
        g.bindFramebuffer(g.FRAMEBUFFER, tfb);
        clear(n);
        for (let k = 0; k < 4; k++) present();
        g.bindFramebuffer(g.FRAMEBUFFER, null);
      });
      const blitted4 = await times4(() => {
        g.bindFramebuffer(g.READ_FRAMEBUFFER, tfb);
        g.bindFramebuffer(g.DRAW_FRAMEBUFFER, null);
        g.blitFramebuffer(0, 0, w, h, 0, h, w, 0, g.COLOR_BUFFER_BIT, g.NEAREST);
      });
      const drawn4 = await times4(() => {
        g.bindFramebuffer(g.FRAMEBUFFER, null);
        g.viewport(0, 0, w, h);
        g.useProgram(copy);
        g.bindTexture(g.TEXTURE_2D, tex);
        g.drawArrays(g.TRIANGLES, 0, 3);
      });
      return { cleared, blitted, blitted4, drawn4 };
    }, [viewport.width, viewport.height]);
    console.log(`${viewport.width}×${viewport.height} bare WebGL2: cleared every frame ${floor.cleared.toFixed(1)} ms, drawn off screen and blitted (wgpu's present) ${floor.blitted.toFixed(1)} ms; four presents a frame: blitted flipped ${floor.blitted4.toFixed(1)} ms, drawn by a textured triangle (wgpu's sRGB present) ${floor.drawn4.toFixed(1)} ms`);
    await bare.goto(`${server.url}/`);
    await waitForState(bare, (s) => s.sessions.length > 0, 'the session list');
    await bare.evaluate(() => { window.mapwright_continuous = true; });
    await bare.waitForTimeout(6000);
    const empty = await state(bare);
    console.log(`${viewport.width}×${viewport.height} no session open: frame ${empty.frame_ms.toFixed(1)} ms, UI ${empty.ui_ms.toFixed(1)} ms`);
    await bare.close();

    // The page as it is, then without its SwiftShader workarounds
    // (web/webgl2.js).
    for (const [label, query] of [['all layers', ''], ['all layers, ?webgl2=plain', '&webgl2=plain']]) {
      const page = await browser.newPage({ viewport });
      const start = Date.now();
      await page.goto(`${server.url}/?session=${created.id}${query}`);
      let s = await waitForState(page, (s) => s.snapshot_done && s.submaps_drawn > 0 && s.nodes_drawn > 0, 'the map', 60000);
      if (!query) console.log(`${viewport.width}×${viewport.height}: first map ${Date.now() - start} ms after navigation`);
      await page.evaluate(() => { window.mapwright_continuous = true; });
      await page.waitForTimeout(6000);
      s = await state(page);
      console.log(`${viewport.width}×${viewport.height} ${label}: frame ${s.frame_ms.toFixed(1)} ms (${(1000 / s.frame_ms).toFixed(1)} fps), UI ${s.ui_ms.toFixed(1)} ms; ${s.nodes_drawn} nodes, ${s.submaps_drawn} submaps`);
      if (!query) {
        // Dragging the map, then zooming it by the wheel, 3 s each; the
        // frame time is counted in the page (the app's own figure is a
        // running average).
        const [mx, my, mw, mh] = s.rects.map;
        const [x0, y0] = [mx + mw / 2, my + mh / 2];
        const during = async (act) => {
          await page.evaluate(() => {
            window.bench_frames = 0;
            window.bench_t0 = performance.now();
            const count = () => { window.bench_frames += 1; requestAnimationFrame(count); };
            if (!window.bench_counting) { window.bench_counting = true; requestAnimationFrame(count); }
          });
          const t0 = Date.now();
          for (let i = 1; Date.now() - t0 < 3000; i++) await act(i);
          return page.evaluate(() => (performance.now() - window.bench_t0) / window.bench_frames);
        };
        await page.mouse.move(x0, y0);
        await page.mouse.down();
        const panned = await during(async (i) => {
          await page.mouse.move(x0 + 40 * Math.sin(i / 10), y0 + 40 * Math.cos(i / 10));
          await page.waitForTimeout(5);
        });
        await page.mouse.up();
        const zoomed = await during(async (i) => {
          await page.mouse.wheel(0, (Math.floor(i / 15) % 2 ? 1 : -1) * 30);
          await page.waitForTimeout(10);
        });
        const fps = (ms) => `${ms.toFixed(1)} ms (${(1000 / ms).toFixed(1)} fps)`;
        console.log(`${viewport.width}×${viewport.height} dragging: frame ${fps(panned)}; zooming: frame ${fps(zoomed)}`);
      }
      await page.close();
    }
  }
} finally {
  await browser.close();
  server.stop();
}
