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
