#!/usr/bin/env node
// web_map_browser_test: the live web map in a real browser. Starts the real `locd --demo
// --http-listen 127.0.0.1:0`, opens the URL its banner prints in headless Debian chromium
// (puppeteer-core) and asserts from the rendered page (window.__locdMap: what the renderer drew)
// that every demo device is drawn on the canvas and moves, that the key left the address bar
// and never appeared in a request URL, that a click shows a device's details with its stats,
// that the history slider shows every device at a past time and "live" returns, and that a
// wrong key shows the login box (and the right key typed into it opens the map). Writes a
// screenshot (--screenshot; docs/web_map.png is one).
//
//   node tests/web/map_test.js --locd build/server/locd --screenshot build/web_map.png
'use strict';
const { spawn } = require('child_process');
const fs = require('fs');
const path = require('path');
const { launch, waitFor } = require('./browser');

function args() {
  const a = { locd: '', screenshot: '', log: '' };
  for (let i = 2; i < process.argv.length; i++) {
    const k = process.argv[i].replace(/^--/, '');
    if (!(k in a) || i + 1 >= process.argv.length) throw new Error(`usage: map_test.js --locd PATH [--screenshot FILE] [--log FILE] (bad '${process.argv[i]}')`);
    a[k] = process.argv[++i];
  }
  if (!a.locd) throw new Error('--locd PATH is required');
  return a;
}

const failures = [];
function check(cond, what) {
  console.log(`${cond ? 'ok  ' : 'FAIL'} ${what}`);
  if (!cond) failures.push(what);
}

// Starts locd --demo and resolves with {proc, url, devices} once the banner is printed. With the
// tightest share of the HTTP workers (--http-tenant-requests 1): the page loads the map, the
// devices and the poses at once and must still work (the server lets one request wait 20 ms
// for a slot; app.js api() retries a refusal that names the flag).
function startLocd(bin, logFile) {
  const adminKey = 'locd_admin_' + Math.random().toString(16).slice(2).padEnd(16, '0');
  const proc = spawn(bin, ['--demo', '--listen', '127.0.0.1:0', '--http-listen', '127.0.0.1:0', '--http-tenant-requests', '1',
    '--admin-key', adminKey, '--log-level', 'warn'], {
    stdio: ['ignore', 'pipe', 'pipe'],
  });
  const log = logFile ? fs.createWriteStream(logFile) : null;
  let out = '';
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`locd printed no map URL within 60 s; output:\n${out}`)), 60000);
    const onData = (d) => {
      out += d.toString();
      if (log) log.write(d);
      const m = /map:\s+(http:\/\/\S+)/.exec(out);
      const n = /site:\s+\S+ \((\d+) devices\)/.exec(out);
      if (m && n) {
        clearTimeout(timer);
        resolve({ proc, url: m[1], deviceCount: Number(n[1]) });
      }
    };
    proc.stdout.on('data', onData);
    proc.stderr.on('data', onData);
    proc.on('exit', (code) => { clearTimeout(timer); reject(new Error(`locd exited (${code}) before its banner; output:\n${out}`)); });
  });
}

function stopLocd(proc) {
  return new Promise((resolve) => {
    if (proc.exitCode !== null) return resolve(proc.exitCode);
    const kill = setTimeout(() => proc.kill('SIGKILL'), 20000);
    proc.removeAllListeners('exit');
    proc.on('exit', (code) => { clearTimeout(kill); resolve(code); });
    proc.kill('SIGTERM');
  });
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function main() {
  const a = args();
  const { proc, url, deviceCount } = await startLocd(a.locd, a.log);
  let browser;
  try {
    const u = new URL(url);
    const frag = new URLSearchParams(u.hash.slice(1));
    const key = frag.get('key');
    const site = frag.get('site');
    check(!!key && !!site, `the banner prints the map URL with key and site in the fragment: ${u.origin}/#key=…&site=${site}`);
    // The expected devices, from the API itself (the same key).
    const principal = await (await fetch(`${u.origin}/v1/principal`, { headers: { Authorization: `Bearer ${key}` } })).json();
    const devRes = await (await fetch(`${u.origin}/v1/tenants/${principal.tenant}/sites/${site}/devices`, { headers: { Authorization: `Bearer ${key}` } })).json();
    const expected = (devRes.devices || []).map((d) => d.name.split('/').pop()).sort();
    check(expected.length === deviceCount && deviceCount > 0, `the API lists the ${deviceCount} demo devices: ${expected.join(', ')}`);

    browser = await launch();
    const page = await browser.newPage();
    const pageErrors = [];
    const requests = [];
    page.on('pageerror', (e) => pageErrors.push(e.message));
    page.on('console', (m) => { if (m.type() === 'error') pageErrors.push(`console: ${m.text()}`); });
    page.on('request', (r) => requests.push({ url: r.url(), auth: r.headers().authorization || '' }));
    // The page's own JSON API requests in progress at once (not its SSE stream): at most the
    // tenant's default share (2), or the page would refuse itself with 429.
    let inFlight = 0;
    let maxInFlight = 0;
    const isApi = (r) => { const p = new URL(r.url()).pathname; return p.startsWith('/v1/') && !p.endsWith('/events'); };
    page.on('request', (r) => { if (isApi(r)) maxInFlight = Math.max(maxInFlight, ++inFlight); });
    page.on('requestfinished', (r) => { if (isApi(r)) inFlight--; });
    page.on('requestfailed', (r) => { if (isApi(r)) inFlight--; });
    await page.goto(url, { waitUntil: 'load' });
    await waitFor('the map to go live', () => page.evaluate(() => window.__locdMap && window.__locdMap.phase === 'live'), 30000);

    const loc = await page.evaluate(() => location.href);
    check(!loc.includes(key) && !loc.includes('key='), `the key is removed from the address bar (now ${loc})`);
    const apiReqs = requests.filter((r) => new URL(r.url).pathname.startsWith('/v1/'));
    // What goes on the wire is the URL without its #fragment (the page's own navigation request
    // is reported with it).
    const wire = (r) => { const x = new URL(r.url); return x.origin + x.pathname + x.search; };
    check(requests.every((r) => !wire(r).includes(key)), `no request URL carries the key (${requests.length} requests)`);
    check(apiReqs.length > 0 && apiReqs.every((r) => r.auth === `Bearer ${key}`), `every API request sends it as a bearer header (${apiReqs.length})`);

    // Every device drawn on the canvas, tracking.
    const drawnAll = await waitFor('every demo device drawn and tracking', async () => {
      const s = await page.evaluate(() => ({ d: window.__locdMap.devices(), v: window.__locdMap.view(), f: window.__locdMap.frame }));
      const byId = new Map(s.d.map((d) => [d.id, d]));
      const ok = expected.every((id) => {
        const d = byId.get(id);
        return d && d.status === 'TRACK_STATUS_TRACKING' && d.drawnFrame > 0 && d.sx >= 0 && d.sx <= s.v.w && d.sy >= 0 && d.sy <= s.v.h;
      });
      return ok ? s : null;
    }, 90000, 250);
    check(true, `every demo device is drawn inside the canvas while tracking (frame ${drawnAll.f})`);
    const start = new Map(drawnAll.d.map((d) => [d.id, d]));

    // ... and moves: its drawn position changes (bounded wait).
    const moved = await waitFor('every demo device to move on the canvas', async () => {
      const d = await page.evaluate(() => window.__locdMap.devices());
      const dist = new Map(d.map((x) => {
        const s = start.get(x.id);
        return [x.id, s ? Math.hypot(x.drawnX - s.drawnX, x.drawnY - s.drawnY) : 0];
      }));
      return expected.every((id) => dist.get(id) > 0.1) ? dist : null;
    }, 60000, 250);
    check(true, `every demo device moved on the canvas: ${expected.map((id) => `${id} ${moved.get(id).toFixed(2)} m`).join(', ')}`);
    // The drawn 95 % ellipse (chi-square 2 dof from the 2x2 position covariance) has the
    // server's 95 % radius (VDA 5050 deviationRange = 2.4477 sqrt(largest eigenvalue)) as its
    // major semi-axis; and every moving device trails its last positions.
    const now = await page.evaluate(() => window.__locdMap.devices());
    const ellOk = now.filter((d) => expected.includes(d.id)).every((d) =>
      d.ellipse && d.deviationRange > 0 && Math.abs(d.ellipse.r1 - d.deviationRange) <= 1e-3 * Math.max(1, d.deviationRange) && d.ellipse.r2 <= d.ellipse.r1);
    check(ellOk, `every device's ellipse matches the server's 95 % radius: ${now.map((d) => `${d.id} ${d.ellipse ? d.ellipse.r1.toFixed(3) : '-'}/${d.deviationRange}`).join(', ')}`);
    check(now.filter((d) => expected.includes(d.id)).every((d) => d.trailPoints >= 2), `every device draws a trail (${now.map((d) => d.trailPoints).join(', ')} points)`);
    const rows = await page.$$eval('#dev-list .row', (r) => r.map((x) => x.dataset.id));
    check(expected.every((id) => rows.includes(id)), `the device list shows every device (${rows.length} rows)`);

    // A click on a device opens its details with covariance and stats.
    const target = expected[0];
    const box = await page.$eval('#map', (c) => { const r = c.getBoundingClientRect(); return { x: r.left, y: r.top }; });
    const pos = await page.evaluate((id) => window.__locdMap.devices().find((d) => d.id === id), target);
    await page.mouse.click(box.x + pos.sx, box.y + pos.sy);
    await waitFor(`the details of ${target}`, async () => {
      const s = await page.evaluate(() => ({
        sel: window.__locdMap.selected,
        hidden: document.getElementById('details').hidden,
        body: document.getElementById('d-body').textContent,
        title: document.getElementById('d-title').textContent,
      }));
      return s.sel && !s.hidden && s.title.includes(s.sel) && s.body.includes('covariance') && s.body.includes('events applied') ? s : null;
    }, 15000);
    const sel = await page.evaluate(() => window.__locdMap.selected);
    check(!!sel, `a click on the canvas selects ${sel} and shows its details (covariance, stats)`);
    // The zone-event feed: the demo's devices drive through the dock, the aisles and charging.
    const feed = await waitFor('a zone event in the feed', async () => {
      const f = await page.evaluate(() => ({ events: window.__locdMap.feed(), items: document.querySelectorAll('#feed li').length }));
      return f.events.length > 0 && f.items === f.events.length ? f : null;
    }, 90000, 500);
    check(true, `the zone-event feed lists the stream's zone events (${feed.items}, e.g. ${feed.events[0].device} ${feed.events[0].enter ? 'entered' : 'left'} ${feed.events[0].zone})`);
    await sleep(1500); // a little trail behind every device for the picture
    if (a.screenshot) {
      fs.mkdirSync(path.dirname(path.resolve(a.screenshot)), { recursive: true });
      await page.screenshot({ path: a.screenshot });
      check(fs.statSync(a.screenshot).size > 10000, `screenshot written: ${a.screenshot}`);
    }

    // History: the slider shows every device at a past time (poses?time=), "live" returns.
    await sleep(3000); // some history to look back on
    await page.evaluate(() => {
      const s = document.getElementById('hist-slider');
      s.value = '995';
      s.dispatchEvent(new Event('input', { bubbles: true }));
    });
    const hist = await waitFor('the history view', async () => {
      const s = await page.evaluate(() => ({ mode: window.__locdMap.mode, d: window.__locdMap.devices(), label: document.getElementById('hist-label').textContent }));
      return s.mode === 'history' && s.d.length > 0 && !s.label.endsWith('…') && s.d.every((d) => d.drawnFrame > 0) ? s : null;
    }, 20000);
    const histIds = hist.d.map((d) => d.id).sort();
    check(expected.every((id) => histIds.includes(id)), `the history slider draws every device at a past time (${hist.label})`);
    await page.$eval('#live-btn', (b) => b.click());
    await waitFor('live again', () => page.evaluate(() => window.__locdMap.mode === 'live' && window.__locdMap.phase === 'live'), 5000)
      .catch(async (e) => {
        const st = await page.evaluate(() => ({ mode: window.__locdMap.mode, phase: window.__locdMap.phase, btn: document.getElementById('live-btn').disabled, label: document.getElementById('hist-label').textContent }));
        throw new Error(`${e.message}: ${JSON.stringify(st)}`);
      });
    check(true, 'the live button returns to the live view');
    check(maxInFlight <= 2, `the page keeps at most 2 API requests in progress (at most ${maxInFlight})`);
    check(pageErrors.length === 0, `no page errors${pageErrors.length ? ': ' + pageErrors.join(' | ') : ''}`);

    // A wrong key shows the login box; the right key typed into it opens the map.
    const page2 = await browser.newPage();
    const errors2 = [];
    page2.on('pageerror', (e) => errors2.push(e.message));
    await page2.goto(`${u.origin}/#key=locd_wrong_key_0123456789&site=${site}`, { waitUntil: 'load' });
    const login = await waitFor('the login box', () => page2.evaluate(() => {
      const l = document.getElementById('login');
      return window.__locdMap && window.__locdMap.phase === 'login' && !l.hidden && getComputedStyle(l).display !== 'none'
        ? { error: document.getElementById('login-error').textContent, href: location.href } : null;
    }), 15000);
    check(/refused/.test(login.error), `a wrong key shows the login box: "${login.error}"`);
    check(!login.href.includes('wrong'), `the wrong key is removed from the address bar too (${login.href})`);
    await page2.type('#login-key', key);
    await page2.click('#login-form button[type=submit]');
    await waitFor('the map after logging in', () => page2.evaluate(() => window.__locdMap.phase === 'live' && window.__locdMap.devices().length > 0), 30000);
    check(true, 'the right key typed into the login box opens the map');
    check(errors2.length === 0, `no page errors on the login page${errors2.length ? ': ' + errors2.join(' | ') : ''}`);
  } finally {
    if (browser) await browser.close().catch(() => {});
    const code = await stopLocd(proc);
    check(code === 0, `locd stopped cleanly on SIGTERM (exit ${code})`);
  }
  if (failures.length) {
    console.log(`\n${failures.length} check(s) failed`);
    process.exit(1);
  }
  console.log('\nweb map browser test passed');
}

main().catch((e) => {
  console.error(`FAIL ${e.stack || e.message}`);
  process.exit(1);
});
