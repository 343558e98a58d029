// End to end in headless Chromium: open the page, upload the sample log
// through the app's upload button (the page's file input), wait for the run
// to finish, check the map shows occupied cells and the test hook's state,
// open the diagnostics, run the same log in the other mode and see its
// diagnostics overlaid, scrub the timeline and pick a node on the map,
// download the PGM and parse it, open the session again by its shared URL,
// and drop a log on the page with a config typed into the app.
// Screenshots go to $MAPWRIGHT_ARTIFACTS (default out/browser).
import assert from 'node:assert/strict';
import { mkdirSync, readFileSync } from 'node:fs';
import { join } from 'node:path';
import { center, countDarkPixels, countDifferentPixels, launch, root, startServer, state, waitForState } from './lib.mjs';

const artifacts = process.env.MAPWRIGHT_ARTIFACTS || join(root, 'out/browser');
mkdirSync(artifacts, { recursive: true });
const sample = join(root, 'assets/sample/aces-first-300s.clf.gz');

/// Clicks an egui button that opens a file chooser. egui acts on a click in
/// its next frame, so the pointer hovers first and a missed click (a frame
/// that had not laid the button out yet) is retried.
async function clickForFileChooser(page, at) {
  for (let attempt = 0; attempt < 5; attempt++) {
    const chooser = page.waitForEvent('filechooser', { timeout: 3000 }).catch(() => null);
    await page.mouse.move(at.x, at.y);
    await page.waitForTimeout(200);
    await page.mouse.down();
    await page.waitForTimeout(50);
    await page.mouse.up();
    const c = await chooser;
    if (c) return c;
  }
  throw new Error('the upload button never opened a file chooser');
}

/// A binary PGM (P5, 8 bit): header tokens with `#` comments, then cells.
function parsePgm(bytes) {
  const tokens = [];
  let i = 0;
  while (tokens.length < 4) {
    while (/\s/.test(String.fromCharCode(bytes[i]))) i++;
    if (bytes[i] === 0x23) { while (bytes[i] !== 0x0a) i++; continue; }
    let t = '';
    while (!/\s/.test(String.fromCharCode(bytes[i]))) t += String.fromCharCode(bytes[i++]);
    tokens.push(t);
  }
  assert.equal(tokens[0], 'P5', 'a binary PGM');
  assert.equal(tokens[3], '255');
  const [width, height] = [Number(tokens[1]), Number(tokens[2])];
  const cells = bytes.subarray(i + 1);
  assert.equal(cells.length, width * height, 'PGM size');
  return { width, height, cells };
}

const server = await startServer();
const browser = await launch();
const errors = [];
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));

  const loadStart = Date.now();
  await page.goto(`${server.url}/`);
  let s = await waitForState(page, (s) => Array.isArray(s.sessions) && s.rects.upload[2] > 0, 'the app to start', 30000);
  console.log(`app running ${Date.now() - loadStart} ms after navigation; ${s.sessions.length} sessions`);
  assert.equal(s.selected, null);

  // Upload through the app's button, which opens the page's file input.
  await (await clickForFileChooser(page, center(s.rects.upload))).setFiles(sample);
  s = await waitForState(page, (s) => s.upload && (s.upload.id || s.upload.error), 'the upload', 60000);
  assert.equal(s.upload.error, null, `upload failed: ${s.upload.error}`);
  const id = s.upload.id;
  assert.match(id, /^[0-9a-f]{16}$/);
  console.log(`uploaded ${s.upload.total} bytes into session ${id}`);

  // The upload opens its session; the address bar follows.
  s = await waitForState(page, (s) => s.selected === id, 'the new session to be selected', 10000);
  assert.ok(page.url().includes(`session=${id}`), page.url());
  s = await waitForState(
    page,
    (s) => s.session_state === 'finished' && s.snapshot_done && s.final_graph && s.submaps_drawn > 0,
    'the run to finish and its final map to arrive',
    240000,
  );
  assert.ok(s.sessions.some((x) => x.id === id), 'the session is listed');
  assert.ok(s.nodes_drawn > 100, `nodes drawn: ${s.nodes_drawn}`);
  assert.ok(s.loop_closures > 0, `loop closures: ${s.loop_closures}`);
  // The last scan comes with the final snapshot.
  assert.ok(s.scan_points_drawn > 50, `scan points drawn: ${s.scan_points_drawn}`);
  console.log(`finished: ${s.nodes_drawn} nodes, ${s.submaps_drawn} submaps, ${s.loop_closures} loop closures, ${s.scan_points_drawn} scan points`);
  // Frame time while repainting continuously (the app otherwise sleeps).
  await page.evaluate(() => { window.mapwright_continuous = true; });
  await page.waitForTimeout(3000);
  s = await state(page);
  await page.evaluate(() => { window.mapwright_continuous = false; });
  assert.ok(s.frame_ms > 0, `frame time: ${s.frame_ms}`);
  console.log(`frame time ${s.frame_ms.toFixed(1)} ms (${(1000 / s.frame_ms).toFixed(0)} fps) on SwiftShader, UI ${s.ui_ms.toFixed(1)} ms of it`);
  // The page's SwiftShader workarounds (web/webgl2.js) took effect.
  const webgl2 = await page.evaluate(() => window.mapwright_webgl2);
  console.log(`WebGL2: ${JSON.stringify(webgl2)}`);
  if (/SwiftShader/i.test(webgl2.renderer || '')) {
    assert.ok(webgl2.opaque && webgl2.shader >= 1 && webgl2.flipped, 'the SwiftShader workarounds did not apply');
    // Frames after the first of each frame texture are drawn straight into
    // the canvas, with no present copy.
    assert.ok(webgl2.direct > webgl2.present, `frames drawn in the canvas: ${webgl2.direct}, copied: ${webgl2.present}`);
  }

  // Occupied cells are dark on the map; the empty map is mid grey.
  await page.waitForTimeout(500);
  const shot = await page.screenshot({ path: join(artifacts, 'map.png') });
  // Leave out the scale bar in the lower-left corner.
  const [mx, my, mw, mh] = s.rects.map;
  const dark = await countDarkPixels(page, shot, [mx, my, mw, mh - 48], 100);
  console.log(`dark (occupied) pixels in the map: ${dark}`);
  // An empty map has none: only walls (p ≥ 0.6) are this dark.
  assert.ok(dark > 500, `the map shows too few occupied cells: ${dark}`);

  // Diagnostics.
  const d = center(s.rects.diagnostics_button);
  await page.mouse.click(d.x, d.y);
  s = await waitForState(page, (s) => s.diagnostics_open && s.rects.diagnostics, 'the diagnostics window', 10000);
  const [, , w, h] = s.rects.diagnostics;
  assert.ok(w > 200 && h > 200, `diagnostics window ${w}×${h}`);
  await page.screenshot({ path: join(artifacts, 'diagnostics.png') });

  // The same log in the other mode (through the API): the open diagnostics
  // overlay its run on the selected one's.
  const name = s.sessions.find((x) => x.id === id).name;
  const created = await fetch(`${server.url}/api/sessions`, {
    method: 'POST',
    headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ name, mode: 'improved' }),
  });
  assert.equal(created.status, 201);
  const improved = (await created.json()).id;
  const put = await fetch(`${server.url}/api/sessions/${improved}/log`, { method: 'PUT', body: readFileSync(sample) });
  assert.ok(put.ok, `upload of the improved run: HTTP ${put.status}`);
  s = await waitForState(
    page,
    (s) => s.overlay && s.overlay.id === improved && s.overlay.filter_points > 0
      && s.sessions.some((x) => x.id === improved && x.state === 'finished'),
    'the improved run overlaid on the diagnostics',
    180000,
  );
  // Both feeds end with their final snapshot, which carries every scan's
  // diagnostics: the same log, the same scans matched in both modes.
  s = await waitForState(page, (s) => s.overlay.scans === s.scans, 'the overlay to fill', 30000);
  assert.ok(s.scans > 1000, `${s.scans} scans plotted`);
  // Every scan after the first has a wall-clock stamp: the real-time plot.
  assert.ok(s.realtime_points > 0.9 * s.scans, `${s.realtime_points} real-time factor points`);
  assert.equal(s.selected, id, 'the selection stays on the baseline run');
  // It comes over the diagnostics feed: none of its map.
  assert.equal(s.overlay.submaps, 0, 'the overlay run sends no submaps');
  console.log(`overlay: ${s.overlay.scans} scans, ${s.overlay.filter_points} filter updates of the improved run`);
  // Both finished runs' wall windows, which the polled list leaves out,
  // fetched for the walls plot: the sample's 300 s give over five.
  s = await waitForState(page, (s) => s.wall_windows[id] > 5 && s.wall_windows[improved] > 5, 'the wall windows', 10000);
  console.log(`wall windows: ${s.wall_windows[id]} baseline, ${s.wall_windows[improved]} improved`);
  await page.screenshot({ path: join(artifacts, 'diagnostics-overlay.png') });

  // Scrub the timeline back to about half way: the map shows the run as it
  // was, and every plot marks the time.
  const total = s.nodes_drawn;
  const [sx, sy, sw, sh] = s.rects.timeline_slider;
  // The rectangle holds the track and the value box after it.
  await page.mouse.click(sx + sw * 0.35, sy + sh / 2);
  s = await waitForState(page, (s) => s.timeline_cursor_s !== null, 'the timeline to scrub', 10000);
  assert.ok(s.nodes_drawn > 0.2 * total && s.nodes_drawn < 0.8 * total, `${s.nodes_drawn} of ${total} nodes drawn`);
  assert.ok(s.timeline_cursor_s > 0, `cursor at ${s.timeline_cursor_s} s`);
  console.log(`timeline: ${s.nodes_drawn} of ${total} nodes at t = ${s.timeline_cursor_s.toFixed(1)} s`);
  await page.screenshot({ path: join(artifacts, 'timeline.png') });

  // Point at a node of the downloaded trajectory: the map reads the world
  // point under the pointer and picks the node; a click scrubs to it.
  const traj = (await (await fetch(`${server.url}/api/sessions/${id}/trajectory.tum`)).text())
    .trim().split('\n').map((l) => l.split(' ').map(Number));
  assert.equal(traj.length, total, 'trajectory.tum has a line per node');
  const toScreen = (c, x, y) => {
    const [dx, dy] = [x - c.center[0], y - c.center[1]];
    const [sn, cs] = [Math.sin(c.rotation), Math.cos(c.rotation)];
    return [c.origin[0] + (cs * dx - sn * dy) * c.scale, c.origin[1] - (sn * dx + cs * dy) * c.scale];
  };
  const k = Math.floor(s.nodes_drawn / 2);
  const [px, py] = toScreen(s.camera, traj[k][1], traj[k][2]);
  await page.mouse.move(px, py);
  s = await waitForState(page, (s) => s.hover && s.hover.node !== null, 'the pointer over a node', 10000);
  // The pointer lands on whole pixels: within a pixel of the node.
  const pixel = 1 / s.camera.scale;
  const off = Math.hypot(s.hover.world[0] - traj[k][1], s.hover.world[1] - traj[k][2]);
  assert.ok(off <= 1.5 * pixel, `the readout is ${off} m from node ${k} (a pixel is ${pixel} m)`);
  // Of nodes at one spot any may be picked, but it lies under the pointer.
  const picked = s.hover.node;
  const [qx, qy] = toScreen(s.camera, traj[picked][1], traj[picked][2]);
  assert.ok(Math.hypot(qx - px, qy - py) <= 8, `node ${picked} is ${Math.hypot(qx - px, qy - py)} points from the pointer`);
  await page.mouse.click(px, py);
  s = await waitForState(page, (s) => s.nodes_drawn === picked + 1, `the click to scrub to node ${picked}`, 10000);
  console.log(`pointer at node ${k}: picked node ${picked}, ${(off * 100).toFixed(1)} cm off; the click shows ${s.nodes_drawn} nodes`);
  await page.screenshot({ path: join(artifacts, 'node-picked.png') });

  // The Download menu stays on screen (the bar wraps rather than cut it).
  const inView = (r, w, h) => r && r[0] >= 0 && r[1] >= 0 && r[0] + r[2] <= w && r[1] + r[3] <= h;
  assert.ok(inView(s.rects.download, 1280, 800), `Download menu at ${s.rects.download}`);

  // Download the PGM (what the menu's "map PGM" links to) and parse it.
  const pgm = Buffer.from(await (await fetch(`${server.url}/api/sessions/${id}/map.pgm`)).arrayBuffer());
  const { width, height, cells } = parsePgm(pgm);
  const occupied = cells.filter((v) => v < 50).length;
  console.log(`PGM ${width}×${height}, ${occupied} occupied cells`);
  assert.ok(occupied > 1000);

  // A shared link opens the session directly.
  const shared = await browser.newPage({ viewport: { width: 1024, height: 700 } });
  shared.on('pageerror', (e) => errors.push(String(e)));
  await shared.goto(`${server.url}/?session=${id}`);
  s = await waitForState(shared, (s) => s.selected === id && s.snapshot_done && s.final_graph && s.submaps_drawn > 0 && s.nodes_drawn > 100, 'the shared link', 30000);
  await shared.waitForTimeout(500);
  const sharedShot = await shared.screenshot({ path: join(artifacts, 'shared-link.png') });
  assert.ok(inView(s.rects.download, 1024, 700), `Download menu at ${s.rects.download} on a 1024×700 page`);
  // The same without the page's WebGL2 rewrites draws the same pixels.
  const plain = await browser.newPage({ viewport: { width: 1024, height: 700 } });
  plain.on('pageerror', (e) => errors.push(String(e)));
  await plain.goto(`${server.url}/?session=${id}&webgl2=plain`);
  await waitForState(plain, (s) => s.selected === id && s.snapshot_done && s.final_graph && s.submaps_drawn > 0 && s.nodes_drawn > 100, 'the plain page', 30000);
  await plain.waitForTimeout(500);
  const plainShot = await plain.screenshot({ path: join(artifacts, 'shared-link-plain.png') });
  const differ = await countDifferentPixels(shared, sharedShot, plainShot);
  console.log(`with and without the WebGL2 rewrites: ${differ} of ${1024 * 700} pixels differ`);
  assert.ok(differ <= 1024 * 700 / 1000, `the WebGL2 rewrites change the picture: ${differ} pixels`);
  await plain.close();

  // The session config: typed into the app's Config window, it reaches the
  // page, and a file dropped on the page (not picked) goes into a session
  // with it; a config the engine cannot use is refused with the server's
  // reason.
  s = await state(page);
  const configButton = center(s.rects.config_button);
  await page.mouse.click(configButton.x, configButton.y);
  s = await waitForState(page, (s) => s.rects.config_text, 'the config window', 10000);
  const configText = center(s.rects.config_text);
  await page.mouse.click(configText.x, configText.y);
  await page.waitForTimeout(200);
  const typed = '[input]\nscan_topic = "FLASER"';
  for (const [i, line] of typed.split('\n').entries()) {
    if (i > 0) await page.keyboard.press('Enter');
    await page.keyboard.type(line);
  }
  s = await waitForState(page, (s) => s.upload_options.config.trim() === typed, 'the typed config', 10000);
  // The app hands its options to the page as they change.
  assert.deepEqual(await page.evaluate(() => window.mapwright_upload_options), s.upload_options);
  const drop = async (name, config) => {
    await page.evaluate(async ({ bytes, name, config }) => {
      if (config !== null) window.mapwright_set_upload('baseline', config);
      const dt = new DataTransfer();
      dt.items.add(new File([new Uint8Array(bytes)], name));
      document.dispatchEvent(new DragEvent('drop', { dataTransfer: dt, cancelable: true }));
    }, { bytes: [...readFileSync(sample)], name, config });
    return waitForState(page, (s) => s.upload && s.upload.name === name && (s.upload.id || s.upload.error), `the dropped ${name}`, 60000);
  };
  s = await drop('dropped.clf.gz', null);
  assert.equal(s.upload.error, null, `dropped upload failed: ${s.upload.error}`);
  const dropped = s.upload.id;
  const wait = async (sid) => {
    for (let i = 0; i < 600; i++) {
      const r = await (await fetch(`${server.url}/api/sessions/${sid}`)).json();
      if (!['created', 'queued', 'running'].includes(r.state)) return r;
      await new Promise((done) => setTimeout(done, 200));
    }
    throw new Error(`session ${sid} never finished`);
  };
  const droppedRow = await wait(dropped);
  assert.equal(droppedRow.state, 'finished', JSON.stringify(droppedRow));
  assert.equal(droppedRow.mode, 'baseline');
  const stored = await (await fetch(`${server.url}/api/sessions/${dropped}/config.toml`)).text();
  assert.match(stored, /scan_topic = "FLASER"/, 'the typed config is the session\'s');
  s = await drop('refused.clf.gz', '[input]\nscan_topik = "FLASER"');
  assert.match(s.upload.error || '', /scan_topik/, `the refused config's error: ${s.upload.error}`);
  // The browser logs the refusal's 422 as a console error: that one is expected.
  const refusal = errors.findIndex((e) => /status of 422/.test(e));
  assert.ok(refusal >= 0, 'the 422 was logged');
  errors.splice(refusal, 1);
  console.log(`config: a dropped upload ran ${droppedRow.mode} with scan_topic = "FLASER"; a misspelt key was refused: ${s.upload.error}`);
  // "rerun ⚙" reruns the selected (dropped) session in the app's options,
  // here with a line more typed. The diagnostics window, over the session
  // list, is closed first.
  // The refusal's long message had pushed the Diagnostics button off the
  // page; messages now come last in the bar, cut to it.
  s = await state(page);
  assert.ok(inView(s.rects.diagnostics_button, 1280, 800), `Diagnostics button at ${s.rects.diagnostics_button}`);
  const diagnosticsButton = center(s.rects.diagnostics_button);
  await page.mouse.click(diagnosticsButton.x, diagnosticsButton.y);
  await waitForState(page, (s) => !s.diagnostics_open, 'the diagnostics to close', 10000);
  await page.mouse.click(configText.x, configText.y);
  await page.keyboard.press('Control+End');
  await page.keyboard.press('Enter');
  await page.keyboard.type('reorder_window_s = 0.25');
  s = await waitForState(page, (s) => s.upload_options.config.includes('0.25') && s.selected === dropped && s.rects.rerun_options, 'the added line', 10000);
  const rerunButton = center(s.rects.rerun_options);
  // Hovered first: egui takes a press on what the pointer was over.
  await page.mouse.move(rerunButton.x, rerunButton.y);
  await page.waitForTimeout(200);
  await page.mouse.click(rerunButton.x, rerunButton.y);
  let rerunConfig = '';
  for (let i = 0; i < 300 && !/reorder_window_s = 0.25/.test(rerunConfig); i++) {
    await new Promise((done) => setTimeout(done, 200));
    const row = await (await fetch(`${server.url}/api/sessions/${dropped}`)).json();
    if (row.state === 'finished') rerunConfig = await (await fetch(`${server.url}/api/sessions/${dropped}/config.toml`)).text();
  }
  assert.match(rerunConfig, /reorder_window_s = 0.25/, `rerun ⚙ reran in the typed config (app error: ${(await state(page)).error})`);
  assert.match(rerunConfig, /scan_topic = "FLASER"/);
  console.log('rerun ⚙: the session reran in the typed config');
  await page.screenshot({ path: join(artifacts, 'config.png') });

  // Delete through the API: the page drops the selection.
  await fetch(`${server.url}/api/sessions/${id}`, { method: 'DELETE' });
  s = await waitForState(shared, (s) => s.selected === null && !s.sessions.some((x) => x.id === id), 'the deletion', 10000);

  assert.deepEqual(errors, [], 'console errors');
  console.log(`browser e2e passed; screenshots in ${artifacts}`);
} finally {
  await browser.close();
  server.stop();
}
