// Shared by tests/web/map_test.js and deploy/bench-webmap.sh (tests/web/bench_webmap.js):
// starts Debian's headless chromium with puppeteer-core (which never downloads a browser).
'use strict';
const fs = require('fs');
const puppeteer = require('puppeteer-core');

const CANDIDATES = [process.env.LOCD_CHROMIUM, '/usr/bin/chromium', '/usr/bin/chromium-browser', '/usr/bin/google-chrome'];

function chromiumPath() {
  for (const p of CANDIDATES) if (p && fs.existsSync(p)) return p;
  throw new Error(`no chromium found (tried ${CANDIDATES.filter(Boolean).join(', ')}): deploy/install-deps.sh installs Debian's chromium`);
}

async function launch({ width = 1400, height = 900 } = {}) {
  return puppeteer.launch({
    executablePath: chromiumPath(),
    headless: true,
    args: [
      '--no-sandbox', // root in CI containers
      '--disable-dev-shm-usage',
      '--disable-gpu',
      '--no-first-run',
      '--no-default-browser-check',
      '--disable-background-timer-throttling',
      '--disable-renderer-backgrounding',
      `--window-size=${width},${height}`,
    ],
    defaultViewport: { width, height, deviceScaleFactor: 1 },
  });
}

// Polls fn() (in node) until it returns a truthy value or timeoutMs passes.
async function waitFor(what, fn, timeoutMs, everyMs = 200) {
  const end = Date.now() + timeoutMs;
  let last;
  for (;;) {
    try {
      last = await fn();
      if (last) return last;
    } catch (e) {
      last = e;
    }
    if (Date.now() > end) throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}${last instanceof Error ? ': ' + last.message : ''}`);
    await new Promise((r) => setTimeout(r, everyMs));
  }
}

module.exports = { launch, waitFor, chromiumPath };
