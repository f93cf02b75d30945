#!/usr/bin/env node
// Frame times of the web map in headless chromium (deploy/bench-webmap.sh starts locd and the
// fleet, then runs this). Opens --url, waits until --devices devices are shown, then measures
// for --seconds: requestAnimationFrame intervals (how fluid the page is) and the duration of the
// renderer's draw() (JS time to build one frame), and the poses received per second. Prints JSON.
'use strict';
const { launch, waitFor } = require('./browser');

function args() {
  // --options: JSON merged into the renderer's switches (window.__locdMap.options), e.g.
  // '{"trailWidth":1.5}' or '{"trails":false}', to measure what one layer costs.
  const a = { url: '', devices: '1000', seconds: '20', warmup: '5', width: '1400', height: '900', screenshot: '', options: '{}' };
  for (let i = 2; i < process.argv.length; i++) {
    const k = process.argv[i].replace(/^--/, '');
    if (!(k in a) || i + 1 >= process.argv.length) throw new Error(`usage: bench_webmap.js --url URL [--devices N] [--seconds S] [--warmup S] [--screenshot F] [--options JSON] (bad '${process.argv[i]}')`);
    a[k] = process.argv[++i];
  }
  if (!a.url) throw new Error('--url is required');
  return a;
}

(async () => {
  const a = args();
  const want = Number(a.devices);
  const browser = await launch({ width: Number(a.width), height: Number(a.height) });
  try {
    const page = await browser.newPage();
    const errors = [];
    page.on('pageerror', (e) => errors.push(e.message));
    await page.goto(a.url, { waitUntil: 'load' });
    await waitFor('the map to go live', () => page.evaluate(() => window.__locdMap && window.__locdMap.phase === 'live'), 60000);
    await waitFor(`${want} devices on the map`, () => page.evaluate((n) => window.__locdMap.devices().filter((d) => d.drawnFrame > 0).length >= n, want), 120000, 500);
    const options = await page.evaluate((o) => Object.assign(window.__locdMap.options, JSON.parse(o)), a.options);
    await new Promise((r) => setTimeout(r, Number(a.warmup) * 1000));
    await page.evaluate(() => window.__locdMap.resetPerf());
    await new Promise((r) => setTimeout(r, Number(a.seconds) * 1000));
    const perf = await page.evaluate(() => window.__locdMap.perf());
    const shown = await page.evaluate(() => window.__locdMap.devices().length);
    if (a.screenshot) await page.screenshot({ path: a.screenshot });
    const ua = await browser.version();
    console.log(JSON.stringify({ browser: ua, viewport: `${a.width}x${a.height}`, devices: shown, options, ...perf, pageErrors: errors }, null, 1));
  } finally {
    await browser.close();
  }
})().catch((e) => {
  console.error(e.stack || e.message);
  process.exit(1);
});
