// End-to-end test of the viewer page in a real headless Chromium (Debian's), driven by playwright-core.
// Usage: node e2e.mjs URL OUT_DIR   (run by crates/viewer/tests/browser.rs, which starts the server)
import { chromium } from 'playwright-core';
import { mkdirSync } from 'node:fs';

const [url, outDir] = process.argv.slice(2);
if (!url || !outDir) { console.error('usage: node e2e.mjs URL OUT_DIR'); process.exit(2); }
mkdirSync(outDir, { recursive: true });

const browser = await chromium.launch({
  executablePath: process.env.BRICKCAST_CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
    '--disable-component-update', '--disable-sync'],
});
let failed = false;
const fail = (msg) => { console.error('FAIL: ' + msg); failed = true; };
try {
  const page = await browser.newPage({ viewport: { width: 1200, height: 800 } });
  const consoleErrors = [];
  page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
  page.on('pageerror', (e) => consoleErrors.push(String(e)));
  await page.goto(url);

  // A still frame newer than `after`, with nothing more requested.
  const waitStill = async (after, what) => {
    await page.waitForFunction((n) => {
      const s = window.brickcast;
      return s.frames > n && s.last && !s.last.interactive && s.idle() && performance.now() - s.lastAt > 200;
    }, after, { timeout: 60000, polling: 50 }).catch(() => fail(`no still frame after ${what}`));
    return page.evaluate(() => window.brickcast.frames);
  };
  // A digest of the canvas pixels.
  const digest = () => page.evaluate(() => {
    const c = document.getElementById('view');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let h = 2166136261, lit = 0;
    for (let i = 0; i < d.length; i += 4) {
      h = Math.imul(h ^ d[i], 16777619) ^ Math.imul(d[i + 1], 31) ^ d[i + 2];
      if (d[i] + d[i + 1] + d[i + 2] > 30) lit++;
    }
    return { h: h >>> 0, lit };
  });

  let n = await waitStill(0, 'loading the page');
  const first = await digest();
  console.log('first frame', JSON.stringify(first), 'frames', n);
  if (first.lit < 1000) fail(`first frame nearly black (${first.lit} lit pixels)`);

  // Drag to rotate.
  const box = await page.locator('#view').boundingBox();
  const cx = box.x + box.width / 2, cy = box.y + box.height / 2;
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  for (let i = 1; i <= 10; i++) { await page.mouse.move(cx + 15 * i, cy + 3 * i); await page.waitForTimeout(30); }
  const sawInteractive = await page.evaluate(() => window.brickcast.last.interactive);
  await page.mouse.up();
  n = await waitStill(n, 'rotating');
  const rotated = await digest();
  const az = await page.evaluate(() => window.brickcast.last);
  console.log('rotated', JSON.stringify(rotated), 'interactive frame seen while dragging:', sawInteractive);
  if (rotated.h === first.h) fail('image unchanged after rotating');

  // Switch the preset.
  await page.selectOption('#preset', 'ct-soft-tissue');
  n = await waitStill(n, 'switching the preset');
  const soft = await digest();
  console.log('ct-soft-tissue', JSON.stringify(soft));
  if (soft.h === rotated.h) fail('image unchanged after switching the preset');

  // Another instruction set: the frame says which one ran, and the picture is the same (every path gives
  // the reference image).
  const isas = await page.evaluate(() => [...document.getElementById('isa').options].filter((o) => !o.disabled).map((o) => o.value));
  const other = isas.includes('scalar') ? 'scalar' : isas[0];
  await page.selectOption('#isa', other);
  n = await waitStill(n, 'switching the instruction set');
  const viaOther = await digest();
  const ranOn = await page.evaluate(() => window.brickcast.last.isa);
  console.log('instruction sets offered', isas.join(' '), '; now', other, 'ran on', ranOn, JSON.stringify(viaOther));
  if (ranOn !== other && other !== 'auto') fail(`asked for ${other}, the frame ran on ${ranOn}`);
  if (viaOther.h !== soft.h) fail('the image changed with the instruction set');
  await page.selectOption('#isa', 'auto');
  n = await waitStill(n, 'switching the instruction set back');

  // Drag the most opaque opacity point inside the editor down, towards opacity 0.
  const tfBox = await page.locator('#tf').boundingBox();
  const pts = (await page.evaluate(() => window.brickcast.tfPoints()))
    .filter((p) => p[0] > tfBox.x + 2 && p[0] < tfBox.x + tfBox.width - 2);
  if (!pts.length) fail('no opacity point inside the editor');
  const top = pts.reduce((a, b) => (b[2] > a[2] ? b : a));
  await page.mouse.move(top[0], top[1]);
  await page.mouse.down();
  const targetY = top[1] + (tfBox.y + tfBox.height - top[1]) * 0.6;
  for (let i = 1; i <= 5; i++) { await page.mouse.move(top[0], top[1] + (targetY - top[1]) * i / 5); await page.waitForTimeout(30); }
  await page.mouse.up();
  n = await waitStill(n, 'editing an opacity point');
  const edited = await digest();
  const ptsAfter = await page.evaluate(() => window.brickcast.tfPoints());
  console.log('edited', JSON.stringify(edited), 'opacity', top[2], '->', Math.max(...ptsAfter.map((p) => p[2])));
  if (edited.h === soft.h) fail('image unchanged after editing an opacity point');

  // Blend modes (issue #14): a MIP in the grey window, then its window narrowed, then through the TF's
  // colours, a MinIP and an average; each changes the picture; back to compositing restores it.
  const projHidden = () => page.evaluate(() => document.querySelector('.projection').hidden);
  if (!(await projHidden())) fail('the projection controls show while compositing');
  await page.selectOption('#mode', 'maximum');
  n = await waitStill(n, 'switching to maximum');
  const mip = await digest();
  const mipReq = await page.evaluate(() => window.brickcast.settings());
  console.log('maximum', JSON.stringify(mip), JSON.stringify(mipReq.window));
  if (mip.h === edited.h) fail('image unchanged after switching to maximum');
  if (await projHidden()) fail('the projection controls stay hidden for maximum');
  if (!mipReq.window) fail('a MIP chosen after compositing has no grey window');
  if (mip.lit < 1000) fail(`the MIP is nearly black (${mip.lit} lit pixels)`);
  await page.fill('#proj-width', String(Math.max(1, Math.round(mipReq.window.width / 4))));
  await page.dispatchEvent('#proj-width', 'change');
  n = await waitStill(n, 'narrowing the window');
  const narrow = await digest();
  console.log('narrow window', JSON.stringify(narrow));
  if (narrow.h === mip.h) fail('image unchanged after narrowing the window');
  await page.uncheck('#proj-grey');
  n = await waitStill(n, 'maximum through the TF');
  const mipTf = await digest();
  console.log('maximum through the TF', JSON.stringify(mipTf));
  if (mipTf.h === narrow.h) fail('image unchanged after turning the grey window off');
  const seen = [edited.h, mip.h, narrow.h, mipTf.h];
  for (const mode of ['minimum', 'average']) {
    await page.selectOption('#mode', mode);
    n = await waitStill(n, `switching to ${mode}`);
    const d = await digest();
    console.log(mode, JSON.stringify(d));
    if (seen.includes(d.h)) fail(`image unchanged after switching to ${mode}`);
    seen.push(d.h);
  }
  // The isosurface, then its value moved: each a new picture.
  await page.selectOption('#mode', 'isosurface');
  n = await waitStill(n, 'switching to isosurface');
  const iso = await digest();
  const isoValue = await page.evaluate(() => window.brickcast.settings().iso);
  console.log('isosurface at', isoValue, JSON.stringify(iso));
  if (seen.includes(iso.h) || iso.lit < 1000) fail('no isosurface after switching to it');
  if (await page.evaluate(() => document.querySelector('.iso').hidden)) fail('the iso value is hidden');
  await page.fill('#iso', String(isoValue + 400));
  await page.dispatchEvent('#iso', 'change');
  n = await waitStill(n, 'moving the iso value');
  const iso2 = await digest();
  console.log('isosurface at', isoValue + 400, JSON.stringify(iso2));
  if (iso2.h === iso.h) fail('image unchanged after moving the iso value');
  await page.selectOption('#mode', 'composite');
  n = await waitStill(n, 'switching back to composite');
  const back = await digest();
  if (back.h !== edited.h) fail('compositing again does not give the composited image back');
  if (!(await projHidden())) fail('the projection controls show after switching back to composite');

  // Jitter off and on again (issue #14): still frames change with it, and come back.
  await page.uncheck('#jitter');
  n = await waitStill(n, 'turning jitter off');
  const unjittered = await digest();
  const jitterOff = await page.evaluate(() => window.brickcast.settings().jitter);
  console.log('jitter off', JSON.stringify(unjittered), jitterOff);
  if (unjittered.h === back.h || jitterOff !== null) fail('turning jitter off changed nothing');
  await page.check('#jitter');
  n = await waitStill(n, 'turning jitter on');
  if ((await digest()).h !== back.h) fail('jitter on again does not give the jittered image back');

  // Crop box and clip plane (issue #14): each changes the picture; the request holds them; off restores.
  const change = async (what, act) => {
    await act();
    n = await waitStill(n, what);
    const d = await digest();
    console.log(what, JSON.stringify(d));
    return d;
  };
  const cropOn = await change('crop on (whole box)', () => page.check('#crop-on'));
  // (Not the same bits: rays then start where the box's faces put them, a rounding away from the volume's.)
  if (Math.abs(cropOn.lit - back.lit) > 0.01 * back.lit) fail('a crop box around the whole volume changed the image');
  const setRange = (id, v) => page.evaluate(([id, v]) => {
    const e = document.getElementById(id); e.value = String(v); e.dispatchEvent(new Event('change'));
  }, [id, v]);
  const cropped = await change('crop y to 0..0.6', () => setRange('crop-y1', 0.6));
  const cropReq = await page.evaluate(() => window.brickcast.settings().crop);
  console.log('crop request', JSON.stringify(cropReq));
  if (cropped.h === back.h) fail('image unchanged after cropping');
  if (!cropReq || cropReq.space !== 'voxel' || cropReq.max[1] >= cropReq.max[0]) fail('no crop of y in the request');
  if (cropped.lit >= back.lit) fail(`cropping did not remove pixels (${cropped.lit} vs ${back.lit})`);
  await change('crop off', () => page.uncheck('#crop-on'));
  const clipped = await change('clip plane on', () => page.check('#clip-on'));
  const clipReq = await page.evaluate(() => window.brickcast.settings().clip);
  console.log('clip request', JSON.stringify(clipReq));
  if (clipped.h === back.h || clipReq.length !== 1) fail('image unchanged after the clip plane');
  const moved = await change('clip plane moved', () => setRange('clip-pos', 0.8));
  if (moved.h === clipped.h) fail('image unchanged after moving the clip plane');
  const sideways = await change('clip plane towards L', () => page.selectOption('#clip-normal', '1,0,0'));
  if (sideways.h === moved.h) fail('image unchanged after turning the clip plane');
  const unclipped = await change('clip plane off', () => page.uncheck('#clip-on'));
  if (unclipped.h !== back.h) fail('the image does not come back with the clip plane off');

  // Gradient opacity and the shading fade (issue #14): each changes the picture and goes into the TF sent.
  const gop = await change('gradient opacity on', () => page.check('#gop-on'));
  const gopTf = await page.evaluate(() => window.brickcast.tf());
  console.log('gradient opacity', JSON.stringify(gopTf.gradient_opacity));
  if (gop.h === unclipped.h || gopTf.gradient_opacity.length !== 2) fail('the gradient opacity changed nothing');
  const steeper = await change('gradient opacity ramp to 300', async () => {
    await page.fill('#gop-g1', '300'); await page.dispatchEvent('#gop-g1', 'change');
  });
  if (steeper.h === gop.h) fail('moving the gradient opacity ramp changed nothing');
  const gopOff = await change('gradient opacity off', () => page.uncheck('#gop-on'));
  if (gopOff.h !== unclipped.h) fail('the image does not come back with the gradient opacity off');
  const faded = await change('unshaded below 200/mm', async () => {
    await page.fill('#min-gradient', '200'); await page.dispatchEvent('#min-gradient', 'change');
  });
  if (faded.h === gopOff.h || (await page.evaluate(() => window.brickcast.tf().shading.min_gradient)) !== 200) fail('the shading fade changed nothing');
  const unfaded = await change('unshaded below 0', async () => {
    await page.fill('#min-gradient', '0'); await page.dispatchEvent('#min-gradient', 'change');
  });
  if (unfaded.h !== gopOff.h) fail('the image does not come back with the fade off');

  // Perspective and fly-through (issue #14): the projection switch, fly keys, looking around, the field of view.
  const ortho = unclipped;
  const persp = await change('perspective', () => page.selectOption('#projection', 'perspective'));
  if (persp.h === ortho.h || persp.lit < 1000) fail('no perspective picture after switching to it');
  if (await page.evaluate(() => document.querySelector('.perspective').hidden)) fail('the field of view is hidden');
  const orbitEye = await page.evaluate(() => window.brickcast.last.eye);
  if (!orbitEye) fail('the perspective frame reports no eye');
  await page.locator('#view').focus().catch(() => {});
  const flown = await change('flying forward (W ×6)', async () => {
    for (let i = 0; i < 6; i++) { await page.keyboard.press('w'); await page.waitForTimeout(20); }
  });
  const flyCam = await page.evaluate(() => window.brickcast.camera());
  console.log('eye after flying', JSON.stringify(flyCam.eye), 'from', JSON.stringify(orbitEye));
  if (!flyCam.eye || flown.h === persp.h) fail('the fly keys did not move the eye');
  const strafed = await change('strafing (D ×3)', async () => {
    for (let i = 0; i < 3; i++) { await page.keyboard.press('d'); await page.waitForTimeout(20); }
  });
  if (strafed.h === flown.h) fail('strafing changed nothing');
  const strafeEye = JSON.stringify((await page.evaluate(() => window.brickcast.camera())).eye);
  const looked = await change('looking left', async () => {
    await page.mouse.move(cx, cy); await page.mouse.down();
    for (let i = 1; i <= 5; i++) { await page.mouse.move(cx - 20 * i, cy); await page.waitForTimeout(30); }
    await page.mouse.up();
  });
  const lookCam = await page.evaluate(() => window.brickcast.camera());
  if (looked.h === strafed.h) fail('looking around changed nothing');
  if (JSON.stringify(lookCam.eye) !== strafeEye) fail('looking around moved the eye');
  const wide = await change('field of view 80°', async () => { await page.fill('#fov', '80'); await page.dispatchEvent('#fov', 'change'); });
  if (wide.h === looked.h) fail('the field of view changed nothing');
  const orthoAgain = await change('orthographic again', () => page.selectOption('#projection', 'orthographic'));
  if (orthoAgain.h === wide.h || (await page.evaluate(() => window.brickcast.camera().eye)) !== null) fail('orthographic again kept the eye');

  // Label volumes (issue #14): open a segmentation as labels of the phantom, colour, mask, surfaces, toggles.
  const unlabelled = orthoAgain;
  await page.click('#open-btn');
  await page.waitForSelector('#open-list li', { timeout: 10000 });
  await page.check('#open-as-labels');
  const coloured = await change('labels opened (colour the scan)', async () => {
    await page.click('#open-list li:has-text("phantom-labels.nrrd")');
    await page.waitForFunction(() => window.brickcast.labels().length === 3, null, { timeout: 30000 })
      .catch(() => fail('no label list after opening the labels'));
  });
  const items = await page.evaluate(() => window.brickcast.labels());
  console.log('labels', JSON.stringify(items.map((l) => [l.value, l.voxels])));
  if (coloured.h === unlabelled.h) fail('the labels changed nothing');
  if (await page.evaluate(() => document.getElementById('labels-section').hidden)) fail('the labels section is hidden');
  const hidden1 = await change('label 1 hidden', () => page.uncheck('#label-1'));
  if (hidden1.h === coloured.h) fail('hiding a label changed nothing');
  const recoloured = await change('label 2 recoloured', async () => {
    await page.evaluate(() => {
      const e = document.getElementById('label-color-2'); e.value = '#00ff00'; e.dispatchEvent(new Event('change'));
    });
  });
  if (recoloured.h === hidden1.h) fail('recolouring a label changed nothing');
  const masked = await change('mask the scan', () => page.selectOption('#label-display', 'mask'));
  if (masked.h === recoloured.h || masked.lit >= unlabelled.lit) fail('the mask did not remove the unlabelled scan');
  const surfaces = await change('label surfaces', () => page.selectOption('#label-display', 'surfaces'));
  if (surfaces.h === masked.h || surfaces.lit < 1000) fail('no label surfaces');
  const noneShown = await change('hide all labels', () => page.click('#labels-none'));
  if (noneShown.lit > 0) fail(`surfaces of hidden labels still drawn (${noneShown.lit} lit pixels)`);
  const labelsOff = await change('labels off', () => page.uncheck('#labels-on'));
  if (labelsOff.h !== unlabelled.h) fail('the image does not come back with the labels off');

  // Double-click resets to the anterior view.
  await page.mouse.dblclick(cx, cy);
  n = await waitStill(n, 'double-click reset');
  const last = await page.evaluate(() => window.brickcast.last);
  console.log('after reset: frame', last.id, last.width + 'x' + last.height, last.format);
  if (last.format !== 'png') fail('still frame is not PNG');

  const errors = await page.evaluate(() => window.brickcast.errors);
  if (errors.length) fail('page errors: ' + errors.join('; '));
  if (consoleErrors.length) fail('console errors: ' + consoleErrors.join('; '));
  await page.screenshot({ path: `${outDir}/viewer.png` });
  console.log('screenshot', `${outDir}/viewer.png`);
} catch (e) {
  fail(String(e && e.stack || e));
} finally {
  await browser.close();
}
process.exit(failed ? 1 : 0);
