// locd live web map (server/web/app.js): plain JavaScript, no framework, no build step; embedded
// in the locd binary and served at "/" on --http-listen. It reads the HTTP/JSON API of
// docs/api.md ("HTTP/JSON API"): /v1/principal (whose key is this), the site's map, devices and
// poses, the SSE stream /events (read with fetch() + ReadableStream: EventSource cannot send an
// Authorization header), poses?time= for the history slider and devices/{d}/stats.
//
// The API key comes from the URL fragment (#key=...&site=..., which the browser never sends to
// the server) or from the login box; it is removed from the address bar at once, kept in this
// tab's sessionStorage and sent only as "Authorization: Bearer". It is never logged.
//
// Drawing: a 2D canvas. The floor plan (tag grids, storage areas, zones, access points) is
// rendered into an off-screen layer only when the view changes; every frame blits it and draws
// the devices batched by colour (one path per colour for trails, ellipses and bodies), so 1000
// devices at 10 Hz stay fluid. window.__locdMap exposes what was drawn and the frame times
// (tests/web/map_test.js, deploy/bench-webmap.sh).
'use strict';
(function () {
  const CHI2_95_2DOF = 5.991; // chi-square quantile, 2 degrees of freedom, 95 %
  const STALE_MS = 5000; // no update for this long (server clock): drawn grey
  const TRAIL_POINTS = 24; // per device
  const TRAIL_MIN_DT_MS = 250; // device time between two trail points
  const LIVE_RATE_HZ = 10; // maxRateHz of the SSE stream: at most 10 poses per device per second
  const FEED_MAX = 200; // zone events kept in the feed
  const LIST_MAX = 300; // rows of the device list (refine the filter for more)
  const LIST_EVERY_MS = 500; // device list and details refresh
  const STATS_EVERY_MS = 2000; // the selected device's stats refresh
  const PAGE_SIZE = 1000;
  const KEY_STORE = 'locd.map.key';
  const SITE_STORE = 'locd.map.site';
  const COLOR = {
    TRACK_STATUS_TRACKING: '#1a9850',
    TRACK_STATUS_INITIALIZING: '#e08a00',
    TRACK_STATUS_DIVERGED: '#d7301f',
    stale: '#8c8c8c',
  };
  const STATUS_SHORT = {
    TRACK_STATUS_TRACKING: 'tracking',
    TRACK_STATUS_INITIALIZING: 'initializing',
    TRACK_STATUS_DIVERGED: 'diverged',
    TRACK_STATUS_UNSPECIFIED: 'unknown',
  };
  const ZONE_HUES = [210, 140, 30, 280, 350, 90, 180, 60, 320, 0];

  const $ = (id) => document.getElementById(id);
  const canvas = $('map');
  const ctx = canvas.getContext('2d', { alpha: false });
  const staticLayer = document.createElement('canvas');
  const sctx = staticLayer.getContext('2d', { alpha: false });

  // ---------------------------------------------------------------- state
  const S = {
    phase: 'init', // init | login | loading | live | history | error
    key: null,
    principal: null,
    tenant: '',
    site: '',
    sites: [], // [{tenant, site, label}]
    map: {},
    bounds: { xmin: 0, ymin: 0, xmax: 40, ymax: 30 },
    devices: new Map(), // id -> live device
    order: [], // device ids, natural order
    orderDirty: false,
    selected: null,
    mode: 'live', // live | history
    hist: null, // Map id -> item at histTime
    histTime: 0,
    histMissing: 0,
    histSeq: 0,
    histTrail: null, // the selected device's trajectory before histTime
    histRange: null, // {oldest, newest} ms of device time
    liveGen: 0,
    liveCtrl: null,
    conn: 'off',
    clock: { t: 0, at: 0 }, // newest device time seen and performance.now() then
    srvClock: { t: 0, at: 0 }, // newest server update time seen
    feed: [],
    filters: { text: '', status: '', zone: '' },
    dirty: true,
    staticDirty: true,
    listDirty: true,
    lastListAt: 0,
    lastStaleCheck: 0,
    frame: 0,
    lastTs: 0,
    rate: { n: 0, since: performance.now(), perS: 0 },
    watchStatus: null,
    deviceInfo: new Map(), // id -> Device JSON (fetched on selection)
    stats: null,
    statsFor: null,
    statsAt: 0,
    hover: null,
    follow: false,
  };
  const V = { cx: 20, cy: 15, scale: 20, w: 300, h: 150, dpr: 1 };
  // Layers of the device drawing (switchable from __locdMap.options, for the benchmark).
  // Trails are 1 px wide: a hairline is rasterized far faster than a wider stroke (with
  // software rendering 1.5 px trails of 1000 devices took 200+ ms a frame, 1 px under 10 ms).
  const OPT = { trails: true, ellipses: true, ellipseFill: true, labels: true, trailWidth: 1, trailJoin: 'round' };

  // ---------------------------------------------------------------- frame statistics
  class Ring {
    constructor(n) { this.a = new Float64Array(n); this.n = 0; this.i = 0; }
    push(v) { this.a[this.i] = v; this.i = (this.i + 1) % this.a.length; if (this.n < this.a.length) this.n++; }
    clear() { this.n = 0; this.i = 0; }
    summary() {
      const v = Array.from(this.a.subarray(0, this.n)).sort((x, y) => x - y);
      const q = (p) => (v.length ? v[Math.min(v.length - 1, Math.max(0, Math.ceil((p / 100) * v.length) - 1))] : 0);
      const mean = v.length ? v.reduce((s, x) => s + x, 0) / v.length : 0;
      return { n: v.length, mean, median: q(50), p95: q(95), p99: q(99), max: v.length ? v[v.length - 1] : 0 };
    }
  }
  const perf = { raf: new Ring(1 << 15), draw: new Ring(1 << 15), poses: 0, streamMs: 0, listMs: 0, since: performance.now() };

  // ---------------------------------------------------------------- small helpers
  const lastSeg = (name) => (name ? name.slice(name.lastIndexOf('/') + 1) : '');
  const num = (v) => { const x = typeof v === 'number' ? v : Number(v); return Number.isFinite(x) ? x : 0; };
  const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
  const pad = (n, w = 2) => String(n).padStart(w, '0');
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const natural = new Intl.Collator(undefined, { numeric: true }).compare;

  // RFC 3339 (protobuf JSON Timestamps have up to 9 fractional digits) -> ms since the epoch.
  function parseTime(s) {
    if (!s) return 0;
    const m = /^(.*T\d\d:\d\d:\d\d)(\.\d+)?(Z|[+-]\d\d:\d\d)$/.exec(s);
    const t = m ? Date.parse(m[1] + (m[2] ? m[2].slice(0, 4) : '') + m[3]) : Date.parse(s);
    return Number.isFinite(t) ? t : 0;
  }
  function fmtTime(ms, withDate) {
    if (!ms) return '—';
    const d = new Date(ms);
    const t = `${pad(d.getHours())}:${pad(d.getMinutes())}:${pad(d.getSeconds())}.${pad(d.getMilliseconds(), 3)}`;
    return withDate ? `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())} ${t}` : t;
  }
  function fmtAge(ms) {
    if (!(ms >= 0)) return '—';
    if (ms < 1000) return `${Math.round(ms)} ms`;
    if (ms < 120000) return `${(ms / 1000).toFixed(1)} s`;
    return `${Math.round(ms / 60000)} min`;
  }
  const f3 = (x) => (Number.isFinite(x) ? x.toFixed(3) : '—');

  let toastTimer = 0;
  function toast(msg) {
    const t = $('toast');
    t.textContent = msg;
    t.hidden = false;
    clearTimeout(toastTimer);
    toastTimer = setTimeout(() => { t.hidden = true; }, 8000);
  }

  // ---------------------------------------------------------------- key handling
  const store = {
    get(k) { try { return sessionStorage.getItem(k); } catch (e) { return store.mem[k] || null; } },
    set(k, v) { try { sessionStorage.setItem(k, v); } catch (e) { store.mem[k] = v; } },
    del(k) { try { sessionStorage.removeItem(k); } catch (e) { /* memory only */ } delete store.mem[k]; },
    mem: {},
  };
  // Takes key= and site= from the fragment, then removes the key from the address bar (and so
  // from the history, bookmarks and screenshots of it). The fragment never reaches the server.
  function readFragment() {
    const h = location.hash.replace(/^#/, '');
    if (!h) return;
    const p = new URLSearchParams(h);
    const key = p.get('key');
    const site = p.get('site');
    if (key) store.set(KEY_STORE, key);
    if (site) store.set(SITE_STORE, site);
    if (p.has('key')) {
      p.delete('key');
      const rest = p.toString();
      history.replaceState(null, '', location.pathname + location.search + (rest ? '#' + rest : ''));
    }
  }

  // ---------------------------------------------------------------- HTTP API
  class ApiError extends Error {
    constructor(httpStatus, body, text, path) {
      const what = body && body.message ? `${body.status || httpStatus}: ${body.message}` : `HTTP ${httpStatus}${text ? ': ' + text.slice(0, 200) : ''}`;
      super(what);
      this.httpStatus = httpStatus;
      this.body = body;
      this.path = path;
    }
  }
  const authHeaders = (accept) => ({ Authorization: 'Bearer ' + S.key, Accept: accept || 'application/json' });
  // The page keeps at most MAX_INFLIGHT API requests in progress (the server's default share per
  // tenant is half of --http-threads = 2): what it asks beyond waits here, in order, so the page
  // does not use up its own tenant's share and get refused by it. A 429 RESOURCE_EXHAUSTED naming
  // --http-tenant-requests still happens when other users of the tenant hold the share: retried
  // with a growing, jittered delay (50 ms doubling to 1.6 s, ~3 s in all) before it is shown.
  // Other 429s (a quota) are shown at once.
  const MAX_INFLIGHT = 2;
  let inflight = 0;
  const waiters = [];
  async function withSlot(fn) {
    if (inflight >= MAX_INFLIGHT) await new Promise((res) => waiters.push(res));
    else inflight++;
    try {
      return await fn();
    } finally {
      const next = waiters.shift();
      if (next) next(); // the slot passes on, inflight unchanged
      else inflight--;
    }
  }
  async function api(path, signal) {
    let r;
    for (let attempt = 0; ; attempt++) {
      r = await withSlot(async () => {
        const resp = await fetch(path, { headers: authHeaders(), cache: 'no-store', signal });
        // The body is read inside the slot: the server holds its slot until it has written it.
        return { status: resp.status, ok: resp.ok, text: await resp.text() };
      });
      if (r.status !== 429 || attempt >= 6) break;
      if (!r.text.includes('--http-tenant-requests')) break;
      await new Promise((res) => setTimeout(res, (50 << attempt) * (0.5 + Math.random())));
    }
    const text = r.text;
    let body = null;
    try { body = text ? JSON.parse(text) : null; } catch (e) { body = null; }
    if (!r.ok) throw new ApiError(r.status, body, text, path);
    return body;
  }
  // Every page of a List resource: {items, last, sum(field)}.
  async function listAll(path, field, params, sumField) {
    const items = [];
    let token = '';
    let sum = 0;
    for (let page = 0; page < 10000; page++) {
      const q = new URLSearchParams(params || {});
      q.set('pageSize', String(PAGE_SIZE));
      if (token) q.set('pageToken', token);
      const r = (await api(`${path}?${q}`)) || {};
      for (const x of r[field] || []) items.push(x);
      if (sumField && page === 0) sum = num(r[sumField]); // a count over the whole site, on every page
      token = r.nextPageToken || '';
      if (!token) break;
    }
    return { items, sum };
  }
  const enc = encodeURIComponent;
  const sitePath = (t = S.tenant, s = S.site) => `/v1/tenants/${enc(t)}/sites/${enc(s)}`;

  // ---------------------------------------------------------------- startup
  async function start() {
    stopLive();
    S.key = store.get(KEY_STORE);
    if (!S.key) return showLogin('');
    setPhase('loading');
    let principal;
    try {
      principal = await api('/v1/principal');
    } catch (e) {
      if (e instanceof ApiError && (e.httpStatus === 401 || e.httpStatus === 403)) {
        store.del(KEY_STORE);
        return showLogin(`The server refused the key (${e.message}).`);
      }
      setPhase('error');
      return showLogin(`Cannot ask locd who this key is: ${e.message}`);
    }
    S.principal = principal || {};
    $('who').title = S.principal.keyName || '';
    $('who').textContent = `key ${lastSeg(S.principal.keyName) || '?'} · ${String(S.principal.role || '').replace(/^ROLE_/, '').toLowerCase()}` +
      (S.principal.tenant ? ` · tenant ${S.principal.tenant}` : ' · global');
    try {
      await loadSites();
    } catch (e) {
      setPhase('error');
      return toast(`Cannot list the sites: ${e.message}`);
    }
    if (!S.sites.length) {
      setPhase('error');
      return toast('This key sees no site (create one with locctl apply).');
    }
    const want = parseSiteRef(store.get(SITE_STORE) || '');
    const pick = S.sites.find((x) => x.site === want.site && (!want.tenant || x.tenant === want.tenant)) || S.sites[0];
    if (want.site && (pick.site !== want.site)) toast(`No site '${want.site}' for this key: showing ${pick.tenant}/${pick.site}.`);
    await openSite(pick.tenant, pick.site);
  }

  // "warehouse", "demo/warehouse" or "tenants/demo/sites/warehouse".
  function parseSiteRef(s) {
    let m = /^tenants\/([^/]+)\/sites\/([^/]+)$/.exec(s);
    if (m) return { tenant: m[1], site: m[2] };
    m = /^([^/]+)\/([^/]+)$/.exec(s);
    if (m) return { tenant: m[1], site: m[2] };
    return { tenant: '', site: s };
  }

  async function loadSites() {
    let tenants = [];
    if (S.principal.tenant) {
      tenants = [S.principal.tenant];
    } else {
      const want = parseSiteRef(store.get(SITE_STORE) || '');
      const r = await listAll('/v1/tenants', 'tenants');
      tenants = r.items.map((t) => lastSeg(t.name));
      if (want.tenant) tenants.sort((a, b) => (a === want.tenant ? -1 : b === want.tenant ? 1 : 0));
      tenants = tenants.slice(0, 50); // a global admin: the first 50 tenants
    }
    const sites = [];
    for (const t of tenants) {
      const r = await listAll(`/v1/tenants/${enc(t)}/sites`, 'sites');
      for (const s of r.items) sites.push({ tenant: t, site: lastSeg(s.name), label: s.displayName || '' });
    }
    S.sites = sites;
    const sel = $('site-select');
    sel.textContent = '';
    for (const s of sites) {
      const o = document.createElement('option');
      o.value = `${s.tenant}/${s.site}`;
      o.textContent = (tenants.length > 1 ? `${s.tenant}/` : '') + s.site + (s.label ? ` — ${s.label}` : '');
      sel.appendChild(o);
    }
  }

  async function openSite(tenant, site) {
    stopLive();
    goLiveState();
    S.tenant = tenant;
    S.site = site;
    store.set(SITE_STORE, `tenants/${tenant}/sites/${site}`);
    $('site-select').value = `${tenant}/${site}`;
    S.devices.clear();
    S.order = [];
    S.selected = null;
    S.deviceInfo.clear();
    S.feed = [];
    $('feed').textContent = '';
    $('details').hidden = true;
    S.clock = { t: 0, at: 0 };
    S.srvClock = { t: 0, at: 0 };
    S.histRange = null;
    setPhase('loading');
    try {
      const [map, devs, poses] = await Promise.all([
        api(`${sitePath()}/map`).catch((e) => { if (e.httpStatus === 404) return null; throw e; }),
        listAll(`${sitePath()}/devices`, 'devices'),
        listAll(`${sitePath()}/poses`, 'poses'),
      ]);
      setMap(map);
      for (const d of devs.items) {
        const dev = ensureDevice(lastSeg(d.name));
        dev.displayName = d.displayName || '';
        dev.kind = d.kind || dev.kind;
        dev.filter = d.effectiveFilter || (d.filter && d.filter.kind) || '';
        S.deviceInfo.set(dev.id, d);
      }
      for (const p of poses.items) applyPose(p);
    } catch (e) {
      setPhase('error');
      if (e.httpStatus === 401 || e.httpStatus === 403) return showLogin(`The server refused the key (${e.message}).`);
      return toast(`Cannot load ${tenant}/${site}: ${e.message}`);
    }
    fitView();
    setPhase('live');
    connectLive();
  }

  function setPhase(p) {
    S.phase = p;
    document.body.dataset.phase = p;
  }

  function showLogin(msg) {
    stopLive();
    setPhase('login');
    $('login').hidden = false;
    $('login-error').textContent = msg || '';
    const site = store.get(SITE_STORE);
    $('login-site').value = site ? site : '';
    $('login-key').value = '';
    $('login-key').focus();
  }

  // ---------------------------------------------------------------- map
  function setMap(map) {
    S.map = map || {};
    const b = { xmin: Infinity, ymin: Infinity, xmax: -Infinity, ymax: -Infinity };
    const add = (x, y) => { x = num(x); y = num(y); b.xmin = Math.min(b.xmin, x); b.xmax = Math.max(b.xmax, x); b.ymin = Math.min(b.ymin, y); b.ymax = Math.max(b.ymax, y); };
    for (const g of S.map.tagGrids || []) {
      const ox = num(g.originX), oy = num(g.originY), p = num(g.pitch);
      add(ox, oy);
      add(ox + (num(g.cols) - 1) * p, oy + (num(g.rows) - 1) * p);
    }
    for (const t of S.map.tags || []) add(t.x, t.y);
    for (const a of S.map.storageAreas || []) { add(a.xmin, a.ymin); add(a.xmax, a.ymax); }
    for (const z of S.map.zones || []) for (const v of z.polygon || []) add(v.x, v.y);
    for (const a of S.map.accessPoints || []) add(a.x, a.y);
    S.bounds = Number.isFinite(b.xmin) && b.xmax > b.xmin && b.ymax > b.ymin ? b : { xmin: 0, ymin: 0, xmax: 40, ymax: 30 };
    // Zones: colour, centroid (for the label) and a bounding box.
    S.zones = (S.map.zones || []).map((z, i) => {
      const pts = (z.polygon || []).map((v) => [num(v.x), num(v.y)]);
      let a = 0, cx = 0, cy = 0;
      for (let k = 0; k < pts.length; k++) {
        const [x0, y0] = pts[k];
        const [x1, y1] = pts[(k + 1) % pts.length];
        const c = x0 * y1 - x1 * y0;
        a += c; cx += (x0 + x1) * c; cy += (y0 + y1) * c;
      }
      if (Math.abs(a) > 1e-12) { cx /= 3 * a; cy /= 3 * a; } else if (pts.length) { cx = pts[0][0]; cy = pts[0][1]; }
      const hue = ZONE_HUES[i % ZONE_HUES.length];
      return { id: z.id, label: z.displayName || z.id, pts, cx, cy, fill: `hsla(${hue},70%,50%,0.10)`, stroke: `hsla(${hue},65%,38%,0.85)` };
    });
    // Removed grid tags: "<prefix><row>-<col>".
    S.removed = [];
    for (const id of S.map.removedTags || []) {
      for (const g of S.map.tagGrids || []) {
        const prefix = g.idPrefix || 'T';
        if (!id.startsWith(prefix)) continue;
        const m = /^(\d+)-(\d+)$/.exec(id.slice(prefix.length));
        if (!m) continue;
        S.removed.push([num(g.originX) + Number(m[2]) * num(g.pitch), num(g.originY) + Number(m[1]) * num(g.pitch)]);
        break;
      }
    }
    const zsel = $('f-zone');
    zsel.textContent = '';
    const any = document.createElement('option');
    any.value = '';
    any.textContent = 'any zone';
    zsel.appendChild(any);
    for (const z of S.zones) {
      const o = document.createElement('option');
      o.value = z.id;
      o.textContent = z.label;
      zsel.appendChild(o);
    }
    S.filters.zone = '';
    S.staticDirty = true;
  }

  // ---------------------------------------------------------------- devices and poses
  function ensureDevice(id) {
    let d = S.devices.get(id);
    if (d) return d;
    d = {
      id, displayName: '', kind: '', filter: '', pose: null,
      x: 0, y: 0, theta: 0, status: 'TRACK_STATUS_UNSPECIFIED', ell: null, zones: [],
      t: 0, ut: 0, recv: 0, updates: 0,
      trail: new Float64Array(TRAIL_POINTS * 2), trailN: 0, trailI: 0, trailT: 0,
      sx: NaN, sy: NaN, drawnFrame: 0, drawnX: NaN, drawnY: NaN,
    };
    S.devices.set(id, d);
    S.order.push(id);
    S.orderDirty = true;
    S.listDirty = true;
    return d;
  }

  // 95 % ellipse of the 2x2 position block of the 3x3 (x, y, theta) covariance: semi-axes
  // sqrt(5.991 * eigenvalue) and the major axis' angle from +x.
  function ellipseOf(c) {
    if (!c || c.length < 5) return null;
    const a = num(c[0]), b = (num(c[1]) + num(c[3])) / 2, d = num(c[4]);
    const m = (a + d) / 2, r = Math.hypot((a - d) / 2, b);
    const l1 = m + r, l2 = Math.max(m - r, 0);
    if (!(l1 > 0)) return null;
    return { r1: Math.sqrt(CHI2_95_2DOF * l1), r2: Math.sqrt(CHI2_95_2DOF * l2), ang: 0.5 * Math.atan2(2 * b, a - d) };
  }

  function setFromPose(o, p) {
    o.pose = p;
    o.x = num(p.x);
    o.y = num(p.y);
    o.theta = num(p.theta);
    o.status = p.status || 'TRACK_STATUS_UNSPECIFIED';
    o.kind = p.kind || o.kind;
    o.zones = p.zones || [];
    o.ell = ellipseOf(p.covariance);
    o.t = parseTime(p.time);
    o.ut = parseTime(p.updateTime);
  }

  function applyPose(p) {
    const d = ensureDevice(lastSeg(p.device));
    setFromPose(d, p);
    if (p.filter) d.filter = p.filter;
    const now = performance.now();
    d.recv = now;
    d.updates++;
    if (d.t > S.clock.t) S.clock = { t: d.t, at: now };
    if (d.ut > S.srvClock.t) S.srvClock = { t: d.ut, at: now };
    if (d.status === 'TRACK_STATUS_TRACKING' && (d.trailN === 0 || d.t - d.trailT >= TRAIL_MIN_DT_MS || d.t < d.trailT)) {
      if (d.t < d.trailT) d.trailN = 0; // time went back (a replay): start a new trail
      d.trail[d.trailI * 2] = d.x;
      d.trail[d.trailI * 2 + 1] = d.y;
      d.trailI = (d.trailI + 1) % TRAIL_POINTS;
      if (d.trailN < TRAIL_POINTS) d.trailN++;
      d.trailT = d.t;
    }
    perf.poses++;
    S.rate.n++;
    if (S.mode === 'live') S.dirty = true;
    S.listDirty = true;
  }

  // Server time now, estimated from the newest update time seen (no trust in the browser clock).
  const serverNow = () => (S.srvClock.t ? S.srvClock.t + (performance.now() - S.srvClock.at) : Date.now());
  const deviceNow = () => (S.clock.t ? S.clock.t + (performance.now() - S.clock.at) : Date.now());
  const isStale = (d) => S.mode === 'live' && d.ut > 0 && serverNow() - d.ut > STALE_MS;
  const colorOf = (d) => (isStale(d) ? COLOR.stale : COLOR[d.status] || COLOR.stale);

  function matches(d) {
    const f = S.filters;
    if (f.text) {
      const t = f.text;
      const name = (S.devices.get(d.id) || d).displayName || '';
      if (!d.id.toLowerCase().includes(t) && !name.toLowerCase().includes(t)) return false;
    }
    if (f.status) {
      if (f.status === 'stale') { if (!isStale(d)) return false; } else if (d.status !== f.status || isStale(d)) return false;
    }
    if (f.zone && !(d.zones || []).includes(f.zone)) return false;
    return true;
  }
  const filtering = () => !!(S.filters.text || S.filters.status || S.filters.zone);

  // What the map shows: live devices, or every device at the history time.
  function shown() {
    if (S.mode === 'history' && S.hist) return S.hist;
    return S.devices;
  }

  // ---------------------------------------------------------------- live stream (SSE)
  function stopLive() {
    S.liveGen++;
    if (S.liveCtrl) S.liveCtrl.abort();
    S.liveCtrl = null;
    setConn('off');
  }

  function setConn(c, text) {
    S.conn = c;
    const el = $('conn');
    el.className = 'conn ' + c;
    el.textContent = text || { on: 'live', off: 'offline', err: 'error', hist: 'history', connecting: 'connecting' }[c] || c;
  }

  async function connectLive() {
    const gen = ++S.liveGen;
    const ctrl = new AbortController();
    S.liveCtrl = ctrl;
    let backoff = 500;
    while (gen === S.liveGen) {
      try {
        setConn('connecting');
        const q = new URLSearchParams({ maxRateHz: String(LIVE_RATE_HZ), sendInitial: 'true' });
        const r = await fetch(`${sitePath()}/events?${q}`, { headers: authHeaders('text/event-stream'), cache: 'no-store', signal: ctrl.signal });
        if (r.status === 401 || r.status === 403) {
          const text = await r.text();
          let body = null;
          try { body = JSON.parse(text); } catch (e) { body = null; }
          store.del(KEY_STORE);
          return showLogin(`The server refused the key (${new ApiError(r.status, body, text).message}).`);
        }
        if (!r.ok || !r.body) {
          const text = await r.text();
          let body = null;
          try { body = JSON.parse(text); } catch (e) { body = null; }
          throw new ApiError(r.status, body, text);
        }
        setConn(S.mode === 'history' ? 'hist' : 'on');
        backoff = 500;
        await readSse(r.body, gen);
      } catch (e) {
        if (ctrl.signal.aborted || gen !== S.liveGen) return;
        toast(`Live stream: ${e.message} (reconnecting)`);
      }
      if (gen !== S.liveGen) return;
      setConn('off', 'reconnecting');
      await sleep(backoff);
      backoff = Math.min(backoff * 2, 10000);
    }
  }

  async function readSse(body, gen) {
    const reader = body.getReader();
    const dec = new TextDecoder();
    let buf = '';
    for (;;) {
      const { value, done } = await reader.read();
      if (done || gen !== S.liveGen) {
        if (!done) reader.cancel().catch(() => {});
        return;
      }
      const t0 = performance.now();
      buf += dec.decode(value, { stream: true });
      let tail = '';
      if (buf.endsWith('\r')) { tail = '\r'; buf = buf.slice(0, -1); }
      if (buf.indexOf('\r') >= 0) buf = buf.replace(/\r\n?/g, '\n');
      let i;
      while ((i = buf.indexOf('\n\n')) >= 0) {
        const block = buf.slice(0, i);
        buf = buf.slice(i + 2);
        try { sseEvent(block); } catch (e) { toast(`Bad event from the stream: ${e.message}`); }
      }
      buf += tail;
      perf.streamMs += performance.now() - t0;
    }
  }

  function sseEvent(block) {
    let type = 'message';
    let data = '';
    let has = false;
    for (const line of block.split('\n')) {
      if (!line || line.charCodeAt(0) === 58 /* ':' comment, keepalive */) continue;
      const c = line.indexOf(':');
      const field = c < 0 ? line : line.slice(0, c);
      let v = c < 0 ? '' : line.slice(c + 1);
      if (v.charCodeAt(0) === 32) v = v.slice(1);
      if (field === 'event') type = v;
      else if (field === 'data') { data = has ? data + '\n' + v : v; has = true; }
    }
    if (!has) return;
    const o = JSON.parse(data);
    if (type === 'pose') applyPose(o.pose || o);
    else if (type === 'zone') zoneEvent(o.zoneEvent || o);
    else if (type === 'status') { S.watchStatus = o; }
  }

  function zoneEvent(z) {
    const e = { device: lastSeg(z.device), zone: z.zone || '', enter: z.transition === 'TRANSITION_ENTER', t: parseTime(z.time), x: num(z.x), y: num(z.y) };
    S.feed.unshift(e);
    if (S.feed.length > FEED_MAX) S.feed.length = FEED_MAX;
    const li = document.createElement('li');
    li.dataset.device = e.device;
    li.innerHTML = `${esc(fmtTime(e.t))} <b>${esc(e.device)}</b> <span class="${e.enter ? 'enter' : 'exit'}">${e.enter ? 'entered' : 'left'}</span> ${esc(zoneLabel(e.zone))}`;
    li.title = `at (${e.x.toFixed(2)}, ${e.y.toFixed(2)}) m`;
    const feed = $('feed');
    feed.insertBefore(li, feed.firstChild);
    while (feed.childElementCount > FEED_MAX) feed.removeChild(feed.lastChild);
    $('feed-count').textContent = S.feed.length ? `(${S.feed.length}${S.feed.length === FEED_MAX ? '+' : ''})` : '';
  }
  function zoneLabel(id) {
    const z = (S.zones || []).find((q) => q.id === id);
    return z ? z.label : id;
  }

  // ---------------------------------------------------------------- history
  function histRangeNow() {
    const newest = deviceNow();
    const r = S.histRange;
    const oldest = r && r.oldest && r.oldest < newest ? r.oldest : newest - 10 * 60 * 1000;
    return { oldest, newest };
  }
  // The retained history's start: the oldest entry of the selected (or first) device.
  async function refreshHistRange() {
    const id = S.selected || S.order[0];
    if (!id) return;
    try {
      const tr = await api(`${sitePath()}/devices/${enc(id)}/trajectory?maxPoints=1`);
      const oldest = parseTime(tr && tr.oldestTime);
      if (oldest) S.histRange = { oldest };
    } catch (e) { /* keep the default range */ }
  }
  const sliderToTime = (v) => { const r = histRangeNow(); return r.oldest + (v / 1000) * (r.newest - r.oldest); };

  let histTimer = 0;
  function onSlider() {
    const v = Number($('hist-slider').value);
    if (v >= 1000) return goLive();
    const t = sliderToTime(v);
    $('hist-label').textContent = fmtTime(t, true);
    clearTimeout(histTimer);
    histTimer = setTimeout(() => loadHistory(t), 120);
  }

  async function loadHistory(tMs) {
    const seq = ++S.histSeq;
    S.mode = 'history';
    S.histTime = tMs;
    setPhase('history');
    setConn('hist', 'history');
    $('live-btn').disabled = false;
    $('hist-label').textContent = fmtTime(tMs, true) + ' …';
    try {
      const r = await listAll(`${sitePath()}/poses`, 'poses', { time: new Date(tMs).toISOString() }, 'missing');
      if (seq !== S.histSeq) return;
      const m = new Map();
      for (const p of r.items) {
        const id = lastSeg(p.device);
        const live = S.devices.get(id);
        const o = { id, displayName: live ? live.displayName : '', kind: '', trailN: 0, sx: NaN, sy: NaN, drawnFrame: 0, drawnX: NaN, drawnY: NaN, updates: 1 };
        setFromPose(o, p);
        m.set(id, o);
      }
      S.hist = m;
      S.histMissing = r.sum;
      $('hist-label').textContent = `${fmtTime(tMs, true)} · ${m.size} devices` + (r.sum ? ` (${r.sum} without history then)` : '');
      S.dirty = true;
      S.listDirty = true;
      loadHistTrail(seq);
    } catch (e) {
      if (seq !== S.histSeq) return;
      $('hist-label').textContent = fmtTime(tMs, true) + ' · error';
      toast(`History at ${fmtTime(tMs, true)}: ${e.message}`);
    }
  }
  // The selected device's last minute before the history time, as its trail.
  async function loadHistTrail(seq) {
    S.histTrail = null;
    const id = S.selected;
    if (!id || S.mode !== 'history') return;
    const end = new Date(S.histTime).toISOString();
    const startT = new Date(S.histTime - 60000).toISOString();
    try {
      const tr = await api(`${sitePath()}/devices/${enc(id)}/trajectory?start=${enc(startT)}&end=${enc(end)}&maxPoints=600`);
      if (seq !== S.histSeq || id !== S.selected) return;
      S.histTrail = { id, pts: (tr.poses || []).map((p) => [num(p.x), num(p.y)]) };
      S.dirty = true;
    } catch (e) { /* no trail */ }
  }

  function goLiveState() {
    S.histSeq++;
    clearTimeout(histTimer);
    S.mode = 'live';
    S.hist = null;
    S.histTrail = null;
    $('hist-slider').value = '1000';
    $('hist-label').textContent = 'live';
    $('live-btn').disabled = true;
  }
  function goLive() {
    goLiveState();
    if (S.phase === 'history') setPhase('live');
    setConn(S.liveCtrl ? 'on' : 'off');
    S.dirty = true;
    S.listDirty = true;
  }

  // ---------------------------------------------------------------- view
  const sx = (x) => (x - V.cx) * V.scale + V.w / 2;
  const sy = (y) => V.h / 2 - (y - V.cy) * V.scale;
  const wx = (px) => (px - V.w / 2) / V.scale + V.cx;
  const wy = (py) => V.cy - (py - V.h / 2) / V.scale;

  function resize() {
    const r = canvas.getBoundingClientRect();
    V.dpr = window.devicePixelRatio || 1;
    V.w = Math.max(1, r.width);
    V.h = Math.max(1, r.height);
    for (const c of [canvas, staticLayer]) {
      c.width = Math.round(V.w * V.dpr);
      c.height = Math.round(V.h * V.dpr);
    }
    S.staticDirty = true;
  }
  function fitView() {
    const b = S.bounds;
    const m = 1.5; // metres of margin
    V.cx = (b.xmin + b.xmax) / 2;
    V.cy = (b.ymin + b.ymax) / 2;
    V.scale = Math.max(0.5, Math.min(V.w / (b.xmax - b.xmin + 2 * m), V.h / (b.ymax - b.ymin + 2 * m)));
    S.staticDirty = true;
  }
  function zoomAt(px, py, f) {
    const x = wx(px), y = wy(py);
    V.scale = Math.min(4000, Math.max(0.2, V.scale * f));
    V.cx = x - (px - V.w / 2) / V.scale;
    V.cy = y + (py - V.h / 2) / V.scale;
    S.staticDirty = true;
  }

  // ---------------------------------------------------------------- static layer (floor plan)
  let hatch = null;
  function hatchPattern(c) {
    if (hatch) return hatch;
    const p = document.createElement('canvas');
    p.width = p.height = 8;
    const g = p.getContext('2d');
    g.fillStyle = '#f3f1ea';
    g.fillRect(0, 0, 8, 8);
    g.strokeStyle = '#b8bfcc';
    g.lineWidth = 1;
    g.beginPath();
    g.moveTo(0, 8); g.lineTo(8, 0);
    g.moveTo(-2, 2); g.lineTo(2, -2);
    g.moveTo(6, 10); g.lineTo(10, 6);
    g.stroke();
    hatch = c.createPattern(p, 'repeat');
    return hatch;
  }

  function niceStep(minPx) {
    const raw = minPx / V.scale;
    const e = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const m of [1, 2, 5, 10]) if (m * e >= raw) return m * e;
    return 10 * e;
  }

  function renderStatic() {
    const c = sctx;
    c.setTransform(1, 0, 0, 1, 0, 0);
    c.fillStyle = '#eceae3';
    c.fillRect(0, 0, staticLayer.width, staticLayer.height);
    c.setTransform(V.dpr, 0, 0, V.dpr, 0, 0);
    const b = S.bounds;
    // The floor.
    c.fillStyle = '#fbfbf8';
    c.fillRect(sx(b.xmin), sy(b.ymax), (b.xmax - b.xmin) * V.scale, (b.ymax - b.ymin) * V.scale);
    // Metre grid.
    const step = niceStep(48);
    const x0 = wx(0), x1 = wx(V.w), y0 = wy(V.h), y1 = wy(0);
    c.strokeStyle = 'rgba(60,70,90,0.08)';
    c.lineWidth = 1;
    c.beginPath();
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) { const p = Math.round(sx(x)) + 0.5; c.moveTo(p, 0); c.lineTo(p, V.h); }
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) { const p = Math.round(sy(y)) + 0.5; c.moveTo(0, p); c.lineTo(V.w, p); }
    c.stroke();
    c.strokeStyle = '#9aa3b2';
    c.strokeRect(sx(b.xmin), sy(b.ymax), (b.xmax - b.xmin) * V.scale, (b.ymax - b.ymin) * V.scale);

    drawZones(c);
    drawStorage(c);
    drawTags(c);
    drawAccessPoints(c);
    drawZoneLabels(c);
    drawAxes(c, step);
    drawScaleBar(c);
    S.staticDirty = false;
  }

  function drawZones(c) {
    for (const z of S.zones || []) {
      if (z.pts.length < 3) continue;
      c.beginPath();
      c.moveTo(sx(z.pts[0][0]), sy(z.pts[0][1]));
      for (let k = 1; k < z.pts.length; k++) c.lineTo(sx(z.pts[k][0]), sy(z.pts[k][1]));
      c.closePath();
      c.fillStyle = z.fill;
      c.fill();
      c.lineWidth = S.filters.zone === z.id ? 3 : 1.5;
      c.setLineDash([6, 4]);
      c.strokeStyle = z.stroke;
      c.stroke();
      c.setLineDash([]);
    }
  }
  function drawZoneLabels(c) {
    c.font = '600 12px system-ui, "DejaVu Sans", sans-serif';
    c.textAlign = 'center';
    c.textBaseline = 'middle';
    c.lineWidth = 3;
    c.strokeStyle = 'rgba(255,255,255,0.85)';
    for (const z of S.zones || []) {
      const x = sx(z.cx), y = sy(z.cy);
      c.fillStyle = z.stroke;
      c.strokeText(z.label, x, y);
      c.fillText(z.label, x, y);
    }
  }
  function drawStorage(c) {
    c.font = '11px system-ui, "DejaVu Sans", sans-serif';
    c.textAlign = 'center';
    c.textBaseline = 'top';
    for (const a of S.map.storageAreas || []) {
      const x = sx(num(a.xmin)), y = sy(num(a.ymax));
      const w = (num(a.xmax) - num(a.xmin)) * V.scale, h = (num(a.ymax) - num(a.ymin)) * V.scale;
      c.fillStyle = 'rgba(186,170,130,0.28)';
      c.fillRect(x, y, w, h);
      c.strokeStyle = 'rgba(140,120,80,0.9)';
      c.lineWidth = 1.5;
      c.strokeRect(x, y, w, h);
      // The free axis of the aisle (v_x constrained: travel along y).
      c.setLineDash([3, 5]);
      c.strokeStyle = 'rgba(140,120,80,0.7)';
      c.lineWidth = 1;
      c.beginPath();
      if (a.constrained === 'CONSTRAINED_AXIS_VY') { c.moveTo(x + 4, y + h / 2); c.lineTo(x + w - 4, y + h / 2); } else { c.moveTo(x + w / 2, y + 4); c.lineTo(x + w / 2, y + h - 4); }
      c.stroke();
      c.setLineDash([]);
      if (w > 24 && h > 14) {
        c.fillStyle = 'rgba(110,90,50,1)';
        c.fillText(a.id, x + w / 2, y + 3);
      }
    }
  }
  // Tag grids: a dot per tag where they are at least 6 px apart, else a hatched extent with
  // the grid's pitch and size, so a 40 m hall with 5000 tags stays readable at any zoom.
  function drawTags(c) {
    const grids = S.map.tagGrids || [];
    c.font = '10px system-ui, "DejaVu Sans", sans-serif';
    for (const g of grids) {
      const ox = num(g.originX), oy = num(g.originY), p = num(g.pitch), rows = num(g.rows), cols = num(g.cols);
      if (!(p > 0) || rows <= 0 || cols <= 0) continue;
      const pitchPx = p * V.scale;
      const gx0 = sx(ox), gy0 = sy(oy + (rows - 1) * p);
      const gw = (cols - 1) * p * V.scale, gh = (rows - 1) * p * V.scale;
      if (pitchPx < 6) {
        c.fillStyle = hatchPattern(c);
        c.globalAlpha = 0.55;
        c.fillRect(gx0, gy0, gw, gh);
        c.globalAlpha = 1;
        c.strokeStyle = '#8a94a6';
        c.lineWidth = 1;
        c.strokeRect(gx0, gy0, gw, gh);
        const label = `tag grid ${g.idPrefix || 'T'} · ${p} m pitch · ${cols}×${rows}`;
        c.fillStyle = '#5b6475';
        c.textAlign = 'left';
        c.textBaseline = 'bottom';
        if (c.measureText(label).width < gw) c.fillText(label, gx0 + 2, gy0 - 2);
        continue;
      }
      const c0 = Math.max(0, Math.floor((wx(0) - ox) / p)), c1 = Math.min(cols - 1, Math.ceil((wx(V.w) - ox) / p));
      const r0 = Math.max(0, Math.floor((wy(V.h) - oy) / p)), r1 = Math.min(rows - 1, Math.ceil((wy(0) - oy) / p));
      const rad = Math.min(3, Math.max(1, pitchPx * 0.09));
      c.fillStyle = '#7d889b';
      c.beginPath();
      for (let r = r0; r <= r1; r++) {
        const y = sy(oy + r * p);
        for (let k = c0; k <= c1; k++) c.rect(sx(ox + k * p) - rad, y - rad, 2 * rad, 2 * rad);
      }
      c.fill();
      if (pitchPx >= 70) {
        c.fillStyle = '#5b6475';
        c.textAlign = 'center';
        c.textBaseline = 'top';
        const prefix = g.idPrefix || 'T';
        for (let r = r0; r <= r1; r++) for (let k = c0; k <= c1; k++) c.fillText(`${prefix}${r}-${k}`, sx(ox + k * p), sy(oy + r * p) + rad + 2);
      }
    }
    const tagsPx = V.scale;
    if (tagsPx >= 8) {
      c.fillStyle = '#4b5b7a';
      c.beginPath();
      for (const t of S.map.tags || []) {
        const x = sx(num(t.x)), y = sy(num(t.y));
        if (x < -5 || y < -5 || x > V.w + 5 || y > V.h + 5) continue;
        c.moveTo(x, y - 3); c.lineTo(x + 3, y); c.lineTo(x, y + 3); c.lineTo(x - 3, y); c.closePath();
      }
      c.fill();
      if (tagsPx >= 70) {
        c.textAlign = 'center';
        c.textBaseline = 'top';
        for (const t of S.map.tags || []) c.fillText(t.id, sx(num(t.x)), sy(num(t.y)) + 5);
      }
      // Removed (missing, broken) grid tags.
      c.strokeStyle = '#d7301f';
      c.lineWidth = 1.5;
      c.beginPath();
      for (const [x0, y0] of S.removed || []) {
        const x = sx(x0), y = sy(y0);
        c.moveTo(x - 3, y - 3); c.lineTo(x + 3, y + 3); c.moveTo(x + 3, y - 3); c.lineTo(x - 3, y + 3);
      }
      c.stroke();
    }
  }
  function drawAccessPoints(c) {
    c.font = '10px system-ui, "DejaVu Sans", sans-serif';
    c.textAlign = 'left';
    c.textBaseline = 'middle';
    for (const a of S.map.accessPoints || []) {
      const x = sx(num(a.x)), y = sy(num(a.y));
      c.fillStyle = '#6d28d9';
      c.strokeStyle = '#6d28d9';
      c.lineWidth = 1.5;
      c.beginPath();
      c.arc(x, y, 3.5, 0, 2 * Math.PI);
      c.fill();
      c.beginPath();
      c.arc(x, y, 8, -Math.PI * 0.8, -Math.PI * 0.2);
      c.moveTo(x + 12 * Math.cos(-Math.PI * 0.8), y + 12 * Math.sin(-Math.PI * 0.8));
      c.arc(x, y, 12, -Math.PI * 0.8, -Math.PI * 0.2);
      c.stroke();
      if (V.scale >= 12) c.fillText(a.id, x + 7, y + 8);
    }
  }
  function drawAxes(c, step) {
    c.font = '10px system-ui, "DejaVu Sans", sans-serif';
    c.fillStyle = '#6b7280';
    c.textAlign = 'center';
    c.textBaseline = 'top';
    const y = Math.min(V.h - 14, Math.max(2, sy(S.bounds.ymin) + 4));
    for (let x = Math.ceil(wx(0) / step) * step; x <= wx(V.w); x += step) c.fillText(`${+x.toFixed(3)}`, sx(x), y);
    c.textAlign = 'right';
    c.textBaseline = 'middle';
    const xl = Math.max(28, Math.min(V.w - 2, sx(S.bounds.xmin) - 4));
    for (let yy = Math.ceil(wy(V.h) / step) * step; yy <= wy(0); yy += step) c.fillText(`${+yy.toFixed(3)}`, xl, sy(yy));
  }
  function drawScaleBar(c) {
    const m = niceStep(80);
    const px = m * V.scale;
    const x = V.w - px - 16, y = 30; // top right: the axis labels run along the bottom
    c.strokeStyle = '#1d2430';
    c.lineWidth = 2;
    c.beginPath();
    c.moveTo(x, y - 4); c.lineTo(x, y); c.lineTo(x + px, y); c.lineTo(x + px, y - 4);
    c.stroke();
    c.fillStyle = '#1d2430';
    c.font = '11px system-ui, "DejaVu Sans", sans-serif';
    c.textAlign = 'center';
    c.textBaseline = 'bottom';
    c.fillText(m >= 1 ? `${+m.toFixed(3)} m` : `${Math.round(m * 100)} cm`, x + px / 2, y - 5);
  }

  // ---------------------------------------------------------------- dynamic layer (devices)
  const groups = new Map(); // colour + dim -> [items], reused between frames
  function draw() {
    if (S.staticDirty) renderStatic();
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.drawImage(staticLayer, 0, 0);
    ctx.setTransform(V.dpr, 0, 0, V.dpr, 0, 0);
    S.frame++;
    const frame = S.frame;
    const items = shown();
    const dimOthers = filtering();
    for (const g of groups.values()) g.length = 0;
    const bodyR = Math.min(9, Math.max(4.5, 0.3 * V.scale));
    const maxEllM = Math.max(50, Math.hypot(S.bounds.xmax - S.bounds.xmin, S.bounds.ymax - S.bounds.ymin));
    let visible = 0;
    for (const d of items.values()) {
      const x = sx(d.x), y = sy(d.y);
      const er = d.ell && d.ell.r1 <= maxEllM ? d.ell.r1 * V.scale : 0;
      const m = Math.max(er, bodyR) + 30;
      if (x < -m || y < -m || x > V.w + m || y > V.h + m) { d.sx = NaN; d.sy = NaN; continue; }
      d.sx = x; d.sy = y; d.drawnFrame = frame; d.drawnX = d.x; d.drawnY = d.y;
      const key = colorOf(d) + (dimOthers && !matches(d) ? '|d' : '');
      let g = groups.get(key);
      if (!g) { g = []; groups.set(key, g); }
      g.push(d);
      visible++;
    }
    S.visible = visible;
    // Trails (live), or the selected device's trajectory (history).
    ctx.lineWidth = OPT.trailWidth;
    ctx.lineJoin = OPT.trailJoin;
    if (S.mode === 'live' && OPT.trails) {
      for (const [key, g] of groups) {
        if (!g.length) continue;
        ctx.beginPath();
        for (const d of g) {
          if (d.trailN < 2) continue;
          const start = (d.trailI - d.trailN + TRAIL_POINTS) % TRAIL_POINTS;
          for (let k = 0; k < d.trailN; k++) {
            const j = ((start + k) % TRAIL_POINTS) * 2;
            const px = sx(d.trail[j]), py = sy(d.trail[j + 1]);
            if (k === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
          }
          ctx.lineTo(d.sx, d.sy);
        }
        ctx.strokeStyle = key.slice(0, 7);
        ctx.globalAlpha = key.endsWith('|d') ? 0.15 : 0.6;
        ctx.stroke();
      }
    } else if (S.histTrail && S.hist && S.hist.has(S.histTrail.id)) {
      const pts = S.histTrail.pts;
      ctx.beginPath();
      for (let k = 0; k < pts.length; k++) { const px = sx(pts[k][0]), py = sy(pts[k][1]); if (k) ctx.lineTo(px, py); else ctx.moveTo(px, py); }
      ctx.strokeStyle = '#2563eb';
      ctx.globalAlpha = 0.7;
      ctx.stroke();
    }
    // 95 % covariance ellipses.
    ctx.lineWidth = 1;
    for (const [key, g] of OPT.ellipses ? groups : []) {
      if (!g.length) continue;
      ctx.beginPath();
      let any = false;
      for (const d of g) {
        const e = d.ell;
        if (!e || e.r1 > maxEllM) continue;
        const a = Math.max(e.r1 * V.scale, 0.75), b = Math.max(e.r2 * V.scale, 0.75), rot = -e.ang;
        ctx.moveTo(d.sx + a * Math.cos(rot), d.sy + a * Math.sin(rot));
        ctx.ellipse(d.sx, d.sy, a, b, rot, 0, 2 * Math.PI);
        any = true;
      }
      if (!any) continue;
      const dim = key.endsWith('|d');
      ctx.fillStyle = key.slice(0, 7);
      ctx.globalAlpha = dim ? 0.04 : 0.12;
      if (OPT.ellipseFill) ctx.fill();
      ctx.strokeStyle = key.slice(0, 7);
      ctx.globalAlpha = dim ? 0.2 : 0.8;
      ctx.stroke();
    }
    // Bodies with their heading: vehicles a triangle, handhelds a disc with a heading tick.
    for (const [key, g] of groups) {
      if (!g.length) continue;
      ctx.beginPath();
      for (const d of g) {
        const c = Math.cos(d.theta), s = -Math.sin(d.theta); // screen y points down
        if (d.kind === 'DEVICE_KIND_HANDHELD') {
          ctx.moveTo(d.sx + bodyR * 0.8, d.sy);
          ctx.arc(d.sx, d.sy, bodyR * 0.8, 0, 2 * Math.PI);
        } else {
          const r = bodyR;
          ctx.moveTo(d.sx + c * 1.6 * r, d.sy + s * 1.6 * r);
          ctx.lineTo(d.sx - c * r - s * r * 0.9, d.sy - s * r + c * r * 0.9);
          ctx.lineTo(d.sx - c * 0.45 * r, d.sy - s * 0.45 * r);
          ctx.lineTo(d.sx - c * r + s * r * 0.9, d.sy - s * r - c * r * 0.9);
          ctx.closePath();
        }
      }
      const dim = key.endsWith('|d');
      ctx.globalAlpha = dim ? 0.25 : 1;
      ctx.fillStyle = key.slice(0, 7);
      ctx.fill();
      ctx.strokeStyle = '#ffffff';
      ctx.lineWidth = 1;
      ctx.stroke();
      // Handheld heading ticks.
      ctx.beginPath();
      for (const d of g) {
        if (d.kind !== 'DEVICE_KIND_HANDHELD') continue;
        const c = Math.cos(d.theta), s = -Math.sin(d.theta);
        ctx.moveTo(d.sx, d.sy);
        ctx.lineTo(d.sx + c * bodyR * 1.9, d.sy + s * bodyR * 1.9);
      }
      ctx.strokeStyle = key.slice(0, 7);
      ctx.lineWidth = 1;
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
    // Labels: all of them when they fit, else only the selected and hovered devices.
    ctx.font = '600 11px system-ui, "DejaVu Sans", sans-serif';
    ctx.textAlign = 'left';
    ctx.textBaseline = 'bottom';
    ctx.lineWidth = 3;
    ctx.strokeStyle = 'rgba(255,255,255,0.9)';
    ctx.fillStyle = '#1d2430';
    const allLabels = OPT.labels && (visible <= 150 || V.scale >= 45);
    const label = (d) => {
      if (!(d.sx === d.sx)) return;
      ctx.strokeText(d.id, d.sx + bodyR + 2, d.sy - bodyR + 1);
      ctx.fillText(d.id, d.sx + bodyR + 2, d.sy - bodyR + 1);
    };
    if (allLabels) {
      for (const [key, g] of groups) {
        if (key.endsWith('|d')) continue;
        for (const d of g) label(d);
      }
    }
    const sel = S.selected ? items.get(S.selected) : null;
    if (sel && sel.sx === sel.sx) {
      ctx.strokeStyle = '#2563eb';
      ctx.lineWidth = 2.5;
      ctx.beginPath();
      ctx.arc(sel.sx, sel.sy, bodyR * 2.1, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.strokeStyle = 'rgba(255,255,255,0.9)';
      ctx.lineWidth = 3;
      if (!allLabels) label(sel);
    }
    const hov = S.hover ? items.get(S.hover) : null;
    if (hov && !allLabels && hov !== sel) label(hov);
  }

  // ---------------------------------------------------------------- side panel
  const rowPool = [];
  function renderList() {
    const t0 = performance.now();
    S.lastListAt = t0;
    S.listDirty = false;
    if (S.orderDirty) { S.order.sort(natural); S.orderDirty = false; }
    const items = shown();
    const list = $('dev-list');
    let n = 0, total = 0;
    for (const id of S.order) {
      const d = items.get(id);
      if (!d || !matches(d)) continue;
      total++;
      if (n >= LIST_MAX) continue;
      let row = rowPool[n];
      if (!row) {
        row = document.createElement('div');
        row.className = 'row';
        row.setAttribute('role', 'listitem');
        row.innerHTML = '<i class="dot"></i><span class="id"></span><span class="st"></span><span class="zn"></span>';
        row.addEventListener('click', () => select(row.dataset.id, true));
        rowPool.push(row);
      }
      if (row.parentNode !== list || list.children[n] !== row) list.insertBefore(row, list.children[n] || null);
      const stale = isStale(d);
      const cls = stale ? 'stale' : (STATUS_SHORT[d.status] || 'stale');
      const st = stale ? 'stale' : STATUS_SHORT[d.status] || '?';
      const zn = (d.zones || []).join(', ');
      if (row.dataset.id !== d.id) { row.dataset.id = d.id; row.children[1].textContent = d.id; }
      const live = S.devices.get(d.id);
      row.title = (live && live.displayName) || d.id;
      if (row.children[0].className !== 'dot ' + cls) row.children[0].className = 'dot ' + cls;
      if (row.children[2].textContent !== st) row.children[2].textContent = st;
      if (row.children[3].textContent !== zn) row.children[3].textContent = zn;
      const selCls = d.id === S.selected ? 'row sel' : 'row';
      if (row.className !== selCls) row.className = selCls;
      n++;
    }
    while (list.children.length > n) list.removeChild(list.lastChild);
    if (total > n) {
      const more = document.createElement('div');
      more.className = 'more';
      more.textContent = `… ${total - n} more: refine the filter`;
      list.appendChild(more);
    }
    $('list-count').textContent = filtering() ? `(${total} of ${items.size})` : `(${items.size})`;
    const conflated = S.watchStatus ? num(S.watchStatus.conflatedTotal) : 0;
    $('counts').textContent = `${S.devices.size} devices · ${S.rate.perS.toFixed(0)} updates/s` + (conflated ? ` · ${conflated} conflated` : '');
    renderDetails();
    perf.listMs += performance.now() - t0;
  }

  function select(id, center) {
    S.selected = id || null;
    S.stats = null;
    S.statsFor = null;
    S.statsAt = 0;
    S.dirty = true;
    S.listDirty = true;
    $('details').hidden = !id;
    if (!id) return;
    const d = shown().get(id) || S.devices.get(id);
    if (center && d) { V.cx = d.x; V.cy = d.y; S.staticDirty = true; }
    if (!S.deviceInfo.has(id)) {
      api(`${sitePath()}/devices/${enc(id)}`).then((info) => { S.deviceInfo.set(id, info); S.listDirty = true; }).catch(() => {});
    }
    if (S.mode === 'history') loadHistTrail(S.histSeq);
    renderDetails();
  }

  function renderDetails() {
    const id = S.selected;
    if (!id) return;
    const d = shown().get(id);
    const live = S.devices.get(id);
    const info = S.deviceInfo.get(id);
    $('d-title').textContent = id + (live && live.displayName ? ` — ${live.displayName}` : '');
    const now = performance.now();
    if (now - S.statsAt > STATS_EVERY_MS) {
      S.statsAt = now;
      const want = id;
      api(`${sitePath()}/devices/${enc(id)}/stats`).then((st) => { if (S.selected === want) { S.stats = st; S.statsFor = want; } }).catch((e) => { if (S.selected === want) { S.stats = { error: e.message }; S.statsFor = want; } });
    }
    const rows = [];
    const row = (k, v) => rows.push(`<tr><td>${esc(k)}</td><td>${v}</td></tr>`);
    if (!d) {
      $('d-body').innerHTML = `<p class="muted">${S.mode === 'history' ? 'No history of this device at that time.' : 'No pose yet.'}</p>`;
      return;
    }
    const p = d.pose || {};
    const kind = (d.kind || (info && info.kind) || '').replace('DEVICE_KIND_', '').toLowerCase();
    row('kind · filter', esc(`${kind || '?'} · ${p.filter || (info && info.effectiveFilter) || (live && live.filter) || '?'}`));
    const stale = isStale(d);
    row('status', `<i class="dot ${stale ? 'stale' : STATUS_SHORT[d.status] || 'stale'}"></i>${esc(STATUS_SHORT[d.status] || d.status)}${stale ? ' (no update > 5 s)' : ''}${p.reason ? ' — ' + esc(p.reason) : ''}`);
    row('position', `x ${f3(d.x)} m, y ${f3(d.y)} m`);
    row('heading θ', `${(d.theta * 180 / Math.PI).toFixed(1)}° (${d.theta.toFixed(3)} rad)`);
    if (p.hasVelocity) row('velocity', `${f3(num(p.vx))}, ${f3(num(p.vy))} m/s`);
    row('zones', esc((d.zones || []).join(', ') || '—'));
    row('device time', esc(fmtTime(d.t, true)));
    row('estimated', esc(fmtTime(d.ut)) + (S.mode === 'live' && d.ut ? ` (${fmtAge(serverNow() - d.ut)} ago)` : ''));
    row('seq', esc(p.seq || '0'));
    const c = (p.covariance || []).map(num);
    let cov = '';
    if (c.length === 9) {
      const e = d.ell;
      row('σx, σy, σθ', `${f3(Math.sqrt(c[0]))} m, ${f3(Math.sqrt(c[4]))} m, ${(Math.sqrt(c[8]) * 180 / Math.PI).toFixed(2)}°`);
      if (e) row('95 % ellipse', `${f3(e.r1)} × ${f3(e.r2)} m at ${(e.ang * 180 / Math.PI).toFixed(0)}°`);
      const v = p.vda5050 || {};
      row('VDA 5050', `score ${num(v.localizationScore).toFixed(2)}, deviation ${f3(num(v.deviationRange))} m`);
      const cell = (x) => `<td>${Math.abs(x) >= 1e4 || (x !== 0 && Math.abs(x) < 1e-4) ? x.toExponential(2) : x.toFixed(5)}</td>`;
      cov = '<h3>covariance (x, y, θ)</h3><table class="cov">' + [0, 1, 2].map((r) => `<tr>${cell(c[3 * r])}${cell(c[3 * r + 1])}${cell(c[3 * r + 2])}</tr>`).join('') + '</table>';
    }
    let stats = '';
    const st = S.statsFor === id ? S.stats : null;
    if (st && st.error) {
      stats = `<h3>stats</h3><p class="muted">${esc(st.error)}</p>`;
    } else if (st) {
      const srow = (k, v) => `<tr><td>${esc(k)}</td><td>${esc(v)}</td></tr>`;
      stats = '<h3>stats (ingest)</h3><table>' +
        srow('events applied', st.eventsApplied || '0') +
        srow('accepted / applied seq', `${st.acceptedSeq || 0} / ${st.appliedSeq || 0}`) +
        srow('duplicates dropped', st.duplicatesDropped || '0') +
        srow('rejected late / invalid / filter', `${st.rejectedLate || 0} / ${st.rejectedInvalid || 0} / ${st.rejectedByFilter || 0}`) +
        srow('buffered · overflows', `${st.buffered || 0} · ${st.bufferOverflows || 0}`) +
        srow('latest event', fmtTime(parseTime(st.latestEventTime))) +
        srow('watermark', fmtTime(parseTime(st.watermark))) +
        srow('history entries', st.historySize || '0') +
        srow('estimator memory', `${Math.round(num(st.estimatorBytes) / 1024)} KiB`) +
        '</table>';
    }
    $('d-body').innerHTML = `<table>${rows.join('')}</table>${cov}${stats}`;
  }

  // ---------------------------------------------------------------- input
  function hitTest(px, py) {
    let best = null, bd = 14 * 14;
    for (const d of shown().values()) {
      if (!(d.sx === d.sx)) continue;
      const dx = d.sx - px, dy = d.sy - py, q = dx * dx + dy * dy;
      if (q < bd) { bd = q; best = d.id; }
    }
    return best;
  }
  const pointers = new Map();
  let drag = null;
  canvas.addEventListener('pointerdown', (e) => {
    canvas.setPointerCapture(e.pointerId);
    pointers.set(e.pointerId, { x: e.offsetX, y: e.offsetY });
    drag = { x: e.offsetX, y: e.offsetY, moved: 0, pinch: pointers.size === 2 ? pinchDist() : 0 };
  });
  function pinchDist() {
    const [a, b] = [...pointers.values()];
    return Math.hypot(a.x - b.x, a.y - b.y);
  }
  canvas.addEventListener('pointermove', (e) => {
    const x = e.offsetX, y = e.offsetY;
    $('cursor-pos').textContent = `x ${wx(x).toFixed(2)} m, y ${wy(y).toFixed(2)} m`;
    if (pointers.has(e.pointerId)) pointers.set(e.pointerId, { x, y });
    if (drag && pointers.size === 2 && drag.pinch > 0) {
      const dd = pinchDist();
      const [a, b] = [...pointers.values()];
      zoomAt((a.x + b.x) / 2, (a.y + b.y) / 2, dd / drag.pinch);
      drag.pinch = dd;
      drag.moved = 99;
      return;
    }
    if (drag && pointers.size === 1) {
      const dx = x - drag.x, dy = y - drag.y;
      drag.moved += Math.abs(dx) + Math.abs(dy);
      if (drag.moved > 3) {
        canvas.classList.add('dragging');
        V.cx -= dx / V.scale;
        V.cy += dy / V.scale;
        S.follow = false;
        $('d-follow').checked = false;
        S.staticDirty = true;
      }
      drag.x = x;
      drag.y = y;
      return;
    }
    const h = hitTest(x, y);
    if (h !== S.hover) { S.hover = h; S.dirty = true; canvas.style.cursor = h ? 'pointer' : ''; }
  });
  const endPointer = (e) => {
    pointers.delete(e.pointerId);
    if (drag && drag.moved <= 3 && e.type === 'pointerup') select(hitTest(e.offsetX, e.offsetY), false);
    if (pointers.size === 0) { drag = null; canvas.classList.remove('dragging'); }
  };
  canvas.addEventListener('pointerup', endPointer);
  canvas.addEventListener('pointercancel', endPointer);
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    const dy = e.deltaMode === 1 ? e.deltaY * 16 : e.deltaY;
    zoomAt(e.offsetX, e.offsetY, Math.exp(-dy * 0.0015));
  }, { passive: false });
  canvas.addEventListener('dblclick', (e) => zoomAt(e.offsetX, e.offsetY, 2));
  $('zoom-in').addEventListener('click', () => zoomAt(V.w / 2, V.h / 2, 1.5));
  $('zoom-out').addEventListener('click', () => zoomAt(V.w / 2, V.h / 2, 1 / 1.5));
  $('fit').addEventListener('click', () => fitView());
  $('f-id').addEventListener('input', (e) => { S.filters.text = e.target.value.trim().toLowerCase(); S.listDirty = true; S.dirty = true; });
  $('f-status').addEventListener('change', (e) => { S.filters.status = e.target.value; S.listDirty = true; S.dirty = true; });
  $('f-zone').addEventListener('change', (e) => { S.filters.zone = e.target.value; S.listDirty = true; S.dirty = true; S.staticDirty = true; });
  $('feed').addEventListener('click', (e) => { const li = e.target.closest('li'); if (li) select(li.dataset.device, true); });
  $('d-close').addEventListener('click', () => select(null));
  $('d-follow').addEventListener('change', (e) => { S.follow = e.target.checked; });
  $('site-select').addEventListener('change', (e) => { const r = parseSiteRef(e.target.value); openSite(r.tenant, r.site); });
  const slider = $('hist-slider');
  slider.addEventListener('pointerdown', refreshHistRange);
  slider.addEventListener('focus', refreshHistRange);
  slider.addEventListener('input', onSlider);
  $('live-btn').addEventListener('click', goLive);
  $('logout-btn').addEventListener('click', () => { store.del(KEY_STORE); S.key = null; showLogin(''); });
  $('login-form').addEventListener('submit', (e) => {
    e.preventDefault();
    const key = $('login-key').value.trim();
    const site = $('login-site').value.trim();
    if (!key) return;
    store.set(KEY_STORE, key);
    if (site) store.set(SITE_STORE, site); else store.del(SITE_STORE);
    $('login-key').value = '';
    $('login').hidden = true;
    start();
  });
  new ResizeObserver(() => { const first = V.w <= 1; resize(); if (first) fitView(); S.dirty = true; }).observe($('map-wrap'));

  // ---------------------------------------------------------------- frame loop
  function tick(ts) {
    requestAnimationFrame(tick);
    if (S.lastTs) perf.raf.push(ts - S.lastTs);
    S.lastTs = ts;
    const now = performance.now();
    if (now - S.rate.since >= 1000) {
      S.rate.perS = (S.rate.n * 1000) / (now - S.rate.since);
      S.rate.n = 0;
      S.rate.since = now;
    }
    if (now - S.lastStaleCheck > 1000) { S.lastStaleCheck = now; S.dirty = true; S.listDirty = true; }
    if (S.follow && S.selected) {
      const d = shown().get(S.selected);
      if (d && (d.x !== V.cx || d.y !== V.cy)) { V.cx = d.x; V.cy = d.y; S.staticDirty = true; }
    }
    if (S.dirty || S.staticDirty) {
      const t0 = performance.now();
      draw();
      perf.draw.push(performance.now() - t0);
      S.dirty = false;
    }
    if (S.listDirty && now - S.lastListAt >= LIST_EVERY_MS) renderList();
  }

  // ---------------------------------------------------------------- test and benchmark hook
  window.__locdMap = {
    get phase() { return S.phase; },
    get mode() { return S.mode; },
    get conn() { return S.conn; },
    get tenant() { return S.tenant; },
    get site() { return S.site; },
    get frame() { return S.frame; },
    get selected() { return S.selected; },
    get histMissing() { return S.histMissing; },
    // What the last frames drew: one entry per device of the current view (live or history).
    devices() {
      return [...shown().values()].map((d) => ({
        id: d.id, x: d.x, y: d.y, theta: d.theta, status: d.status, kind: d.kind, stale: isStale(d),
        sx: d.sx, sy: d.sy, drawnFrame: d.drawnFrame, drawnX: d.drawnX, drawnY: d.drawnY, updates: d.updates,
        ellipse: d.ell, trailPoints: d.trailN || 0,
        // The server's own 95 % radius of the same covariance (VDA 5050 deviationRange).
        deviationRange: d.pose && d.pose.vda5050 ? num(d.pose.vda5050.deviationRange) : null,
      }));
    },
    view() { return { cx: V.cx, cy: V.cy, scale: V.scale, w: V.w, h: V.h }; },
    options: OPT,
    feed() { return S.feed.slice(); },
    // Frame statistics since the last reset: requestAnimationFrame intervals and draw() times
    // (ms), poses received.
    perf() {
      const s = (performance.now() - perf.since) / 1000;
      return {
        seconds: s, raf: perf.raf.summary(), draw: perf.draw.summary(), poses: perf.poses, posesPerS: perf.poses / s,
        // Main-thread share (ms per second) spent reading the stream and refreshing the side panel.
        streamMsPerS: perf.streamMs / s, listMsPerS: perf.listMs / s, visible: S.visible || 0,
        // The stream's own totals: poses conflated away because this reader (or the tenant's
        // watch budget) was slower than the fleet.
        conflatedTotal: S.watchStatus ? num(S.watchStatus.conflatedTotal) : 0,
      };
    },
    resetPerf() { perf.raf.clear(); perf.draw.clear(); perf.poses = 0; perf.streamMs = 0; perf.listMs = 0; perf.since = performance.now(); S.lastTs = 0; },
    select(id, center) { select(id, !!center); },
    history(ms) { slider.value = '0'; return loadHistory(ms); },
    live() { goLive(); },
    deviceTimeNow() { return deviceNow(); },
  };

  readFragment();
  resize();
  requestAnimationFrame(tick);
  start();
})();
