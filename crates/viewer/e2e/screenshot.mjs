// Screenshot of the viewer page for the docs: node screenshot.mjs URL OUT.png
// (start the server first, e.g. `brickcast view ../shared/data/lidc-chest-ct-dicom/dicom --root ../shared/data`).
import { chromium } from 'playwright-core';

const [url, out] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: process.env.BRICKCAST_CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
    '--disable-component-update', '--disable-sync'],
});
const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
await page.goto(url);
const still = (n) => page.waitForFunction((k) => {
  const s = window.brickcast;
  return s.frames > k && s.last && !s.last.interactive && s.idle() && performance.now() - s.lastAt > 300;
}, n, { timeout: 120000, polling: 100 }).then(() => page.evaluate(() => window.brickcast.frames));
let n = await still(0);
// Turn the chest a little and look slightly down.
const box = await page.locator('#view').boundingBox();
const cx = box.x + box.width / 2, cy = box.y + box.height / 2;
await page.mouse.move(cx, cy);
await page.mouse.down();
for (let i = 1; i <= 8; i++) { await page.mouse.move(cx - 8 * i, cy - 3 * i); await page.waitForTimeout(40); }
await page.mouse.up();
n = await still(n);
await page.click('#open-btn');
await page.waitForSelector('#open-list li');
await page.screenshot({ path: out });
await browser.close();
