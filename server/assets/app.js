// Strider dashboard: the commanders' live, offline, building-frame view of every responder.
// Plain ES module, no dependencies, nothing loaded from another origin. The plan is a canvas
// in metres (x = east, y = north); trails are typed arrays drawn as cached, decimated Path2D
// chunks per zoom level; the live WebSocket feed resumes with `since` after a drop.
// Tests read and drive the page through `window.__strider`.

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = 'strider.token';
const CHUNK = 128; // trail points per cached Path2D
const COLORS = ['#4aa3ff', '#3ccf6e', '#ff7ad9', '#ffd23f', '#8f7bff', '#29e0d0', '#ff9950',
  '#b5e853', '#f25f5c', '#70c1ff', '#e0a3ff', '#c2b280'];

const S = {
  token: null,
  responders: new Map(),
  seq: null,
  ws: null,
  conn: 'off',
  backoff: 500,
  reconnects: 0,
  view: { e: 0, n: 0, scale: 8 }, // scale: CSS px per metre
  follow: null,
  selected: null,
  floor: 'all',
  hideOther: false,
  trailS: 900,
  replay: null, // { t: ms (server clock), playing, speed }
  clockOffset: null, // server ms - browser ms, estimated from live messages
  dirty: true,
  listDirty: true,
  soundOn: true,
  audio: null,
  soundState: null,
  lastBeep: 0,
  beeps: 0,
  lastFrame: 0,
  frames: 0,
  colorIndex: 0,
  lastExport: null,
  building: { storey_height_m: 3, geo: null, plans: [], entrances: [] },
  trailVersion: 0, // changes whenever a trail or a responder's colour does
  alarmSeen: {}, // 'name:kind' -> when its banner first showed (ms, this browser's clock)
  plans: new Map(), // floor -> { info, levels: [canvas, ...] (each half the last), version }
  pick: null, // what a click on the plan does next: (east, north) => void
  twoPoints: [],
};

// ---------------------------------------------------------------- utilities

const serverNow = () => Date.now() + (S.clockOffset ?? 0);
const displayTime = () => (S.replay ? S.replay.t : serverNow());
const enc = encodeURIComponent;

function fmtClock(ms) {
  const d = new Date(ms);
  return d.toLocaleTimeString([], { hour12: false });
}

function fmtDuration(s) {
  s = Math.max(0, Math.floor(s));
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), r = s % 60;
  const two = (x) => String(x).padStart(2, '0');
  return h ? `${h}:${two(m)}:${two(r)}` : `${two(m)}:${two(r)}`;
}

function ago(ms) {
  return `${Math.max(0, Math.round((serverNow() - ms) / 1000))} s ago`;
}

async function api(path, opts = {}) {
  const headers = Object.assign({ Authorization: `Bearer ${S.token}` }, opts.headers || {});
  const r = await fetch(path, Object.assign({}, opts, { headers }));
  if (!r.ok) {
    let msg = `${r.status}`;
    try { const b = await r.json(); msg = `${r.status} ${b.error}: ${b.message}`; } catch (_) { /* not JSON */ }
    const err = new Error(msg);
    err.status = r.status;
    throw err;
  }
  return r;
}

const apiJson = async (path, opts) => (await api(path, opts)).json();

// ---------------------------------------------------------------- trails

/** Gait of a trail point, as a small code: crawling gets its own mark on the plan. */
const GAIT_CODES = { walk: 1, run: 2, crawl: 3, shuffle: 4, stairs: 5 };

class Trail {
  constructor() { this.clear(); }
  clear() {
    this.cap = 256;
    this.n = new Float32Array(this.cap);
    this.e = new Float32Array(this.cap);
    this.f = new Int16Array(this.cap);
    this.t = new Float64Array(this.cap);
    this.g = new Int8Array(this.cap);
    this.len = 0;
    this.lastSeq = 0;
    this.version = (this.version || 0) + 1;
    S.trailVersion++;
  }
  push(pos, tMs, gait) {
    if (this.len === this.cap) {
      this.cap *= 2;
      for (const k of ['n', 'e', 'f', 't', 'g']) {
        const a = new this[k].constructor(this.cap);
        a.set(this[k]);
        this[k] = a;
      }
    }
    const i = this.len++;
    S.trailVersion++;
    this.n[i] = pos.north_m; this.e[i] = pos.east_m; this.f[i] = pos.floor; this.t[i] = tMs;
    this.g[i] = GAIT_CODES[gait] || 0;
  }
  // Drops every point from index `len` on (a session re-anchored: its points are reloaded).
  truncate(len) {
    this.len = Math.min(this.len, len);
    this.lastSeq = 0;
    this.version++;
    S.trailVersion++;
  }
  // First index with t > tMs.
  upper(tMs) {
    let lo = 0, hi = this.len;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (this.t[mid] <= tMs) lo = mid + 1; else hi = mid; }
    return lo;
  }
}

// Douglas-Peucker over [a, b] of the trail, tolerance tol (m); returns kept indices.
function simplify(tr, a, b, tol) {
  const keep = new Uint8Array(b - a + 1);
  keep[0] = 1; keep[b - a] = 1;
  const stack = [a, b];
  const t2 = tol * tol;
  while (stack.length) {
    const j = stack.pop(), i = stack.pop();
    const x0 = tr.e[i], y0 = tr.n[i], dx = tr.e[j] - x0, dy = tr.n[j] - y0;
    const l2 = dx * dx + dy * dy;
    let best = -1, worst = t2;
    for (let k = i + 1; k < j; k++) {
      const px = tr.e[k] - x0, py = tr.n[k] - y0;
      let d2;
      if (l2 === 0) d2 = px * px + py * py;
      else { const c = px * dy - py * dx; d2 = (c * c) / l2; }
      if (d2 > worst) { worst = d2; best = k; }
    }
    if (best >= 0) { keep[best - a] = 1; stack.push(i, best, best, j); }
  }
  return keep;
}

// A cached chunk of the trail [a, b] at zoom bucket z: Path2D in metres plus its bbox.
function chunkPath(r, z, a, b) {
  const key = `${z}|${a}|${b}`;
  let c = r.paths.get(key);
  if (c && c.version === r.tr.version) return c;
  if (r.paths.size > 1024) r.paths.clear();
  const tr = r.tr, tol = 1.0 / Math.pow(2, z);
  const keep = simplify(tr, a, b, tol);
  const p = new Path2D();
  let minE = Infinity, minN = Infinity, maxE = -Infinity, maxN = -Infinity, first = true;
  for (let i = a; i <= b; i++) {
    const e = tr.e[i], n = tr.n[i];
    if (e < minE) minE = e; if (e > maxE) maxE = e; if (n < minN) minN = n; if (n > maxN) maxN = n;
    if (!keep[i - a]) continue;
    if (first) { p.moveTo(e, n); first = false; } else p.lineTo(e, n);
  }
  c = { path: p, minE, minN, maxE, maxN, version: tr.version, vertices: keep.reduce((s, k) => s + k, 0) };
  r.paths.set(key, c);
  return c;
}

// ---------------------------------------------------------------- responders

function responder(name) {
  let r = S.responders.get(name);
  if (!r) {
    r = { name, view: null, color: COLORS[S.colorIndex++ % COLORS.length], tr: new Trail(),
      paths: new Map(), loading: false, pending: [], gen: 0, synthetic: false, headingRad: 0,
      base: 0, pastLoaded: false };
    S.responders.set(name, r);
  }
  return r;
}

function resetTrail(r) {
  r.tr.clear();
  r.paths.clear();
  r.pending = [];
  r.gen++;
  r.base = 0;
  r.pastLoaded = false;
}

// The current session's points go again (its anchor changed); earlier sessions' stay.
function resetCurrent(r) {
  r.tr.truncate(r.base);
  r.paths.clear();
  r.pending = [];
  r.gen++;
}

function upsert(view, fromSession) {
  const r = responder(view.name);
  const known = r.view && r.pastLoaded && !r.loading;
  const newSession = !r.view || r.view.session_id !== view.session_id;
  const later = newSession && r.view && view.session_id > r.view.session_id;
  r.view = Object.assign({}, view);
  if (later && known) {
    // a new session of a responder on screen: the trail goes on from the last one
    r.base = r.tr.len; r.tr.lastSeq = 0; r.pending = []; r.gen++;
    loadHistory(r);
  } else if (newSession) { resetTrail(r); loadHistory(r); }
  else if (fromSession) { resetCurrent(r); loadHistory(r); }
  else if (view.last_seq > r.tr.lastSeq && !r.loading) loadHistory(r);
  updateFloors();
  S.dirty = S.listDirty = true;
}

function appendPoint(r, seq, pos, tMs, gait) {
  const tr = r.tr;
  if (tr.len > 0) {
    const de = pos.east_m - tr.e[tr.len - 1], dn = pos.north_m - tr.n[tr.len - 1];
    if (de * de + dn * dn > 0.0025) r.headingRad = Math.atan2(de, dn);
  }
  tr.push(pos, tMs, gait);
  tr.lastSeq = seq;
}

// Appends session `id`'s points after seq `after` (its standing start first when the
// session has no point yet); false when a newer load took over.
async function loadSession(r, id, gen) {
  const fromSeq = r.tr.lastSeq + 1;
  let cursor = null;
  do {
    const q = new URLSearchParams({ format: 'json', limit: '10000', session: String(id) });
    if (fromSeq > 1) q.set('from_seq', String(fromSeq));
    if (cursor) q.set('cursor', cursor);
    const page = await apiJson(`/api/v1/responders/${enc(r.name)}/track?${q}`);
    if (gen !== r.gen) return false;
    if (page.standing_start && r.tr.len === r.base) {
      const t0 = page.points.length ? page.points[0].received_ms - 1000 : r.view.last_contact_ms;
      r.tr.push(page.standing_start.position, t0);
    }
    for (const p of page.points) if (p.seq > r.tr.lastSeq) appendPoint(r, p.seq, p.position, p.received_ms, p.gait);
    cursor = page.next_cursor;
  } while (cursor);
  return true;
}

// Loads what the trail lacks: on first sight every earlier session of the responder (the
// trail and the replay span them all), then the current session after its last point.
async function loadHistory(r) {
  const gen = r.gen;
  r.loading = true;
  try {
    if (!r.pastLoaded) {
      const list = await apiJson(`/api/v1/responders/${enc(r.name)}/sessions`);
      if (gen !== r.gen) return;
      for (const s of list) {
        if (s.session_id >= r.view.session_id) continue;
        r.base = r.tr.len; r.tr.lastSeq = 0;
        if (!(await loadSession(r, s.session_id, gen))) return;
      }
      r.base = r.tr.len; r.tr.lastSeq = 0;
      r.pastLoaded = true;
    }
    if (!(await loadSession(r, r.view.session_id, gen))) return;
  } catch (e) {
    console.warn('history of', r.name, e.message);
  } finally {
    if (gen === r.gen) r.loading = false;
  }
  if (gen !== r.gen) return;
  r.tr.version++;
  S.trailVersion++;
  const pending = r.pending.sort((a, b) => a.stride_seq - b.stride_seq);
  r.pending = [];
  for (const m of pending) applyPosition(r, m);
  S.dirty = S.listDirty = true;
}

function applyPosition(r, m) {
  if (r.loading) { r.pending.push(m); return; }
  if (m.stride_seq <= r.tr.lastSeq) return;
  if (m.stride_seq !== r.tr.lastSeq + 1) { r.pending.push(m); loadHistory(r); return; }
  if (r.tr.len === r.base && r.view) r.tr.push(r.view.anchor ? anchorPosition(r.view) : m.position, m.received_ms - 1000);
  appendPoint(r, m.stride_seq, m.position, m.received_ms, m.gait);
}

function anchorPosition(view) {
  const a = view.anchor;
  return { north_m: a.north_m, east_m: a.east_m, up_m: a.up_m, floor: a.floor };
}

// ---------------------------------------------------------------- live feed

function onMessage(m) {
  if (m.type === 'snapshot') {
    S.seq = m.seq;
    for (const v of m.responders) upsert(v, false);
    return;
  }
  if (S.seq !== null && m.seq <= S.seq) return;
  S.seq = m.seq;
  switch (m.type) {
    case 'session': upsert(m.responder, true); break;
    case 'position': {
      const r = S.responders.get(m.responder);
      if (!r || !r.view || r.view.session_id !== m.session_id) break;
      const sample = m.received_ms - Date.now();
      S.clockOffset = S.clockOffset === null ? sample : Math.max(S.clockOffset, sample);
      const v = r.view, prev = v.position;
      v.distance_m += Math.hypot(m.position.north_m - prev.north_m, m.position.east_m - prev.east_m);
      v.position = m.position;
      v.last_stride_ms = v.last_contact_ms = m.received_ms;
      v.strides = Math.max(v.strides, m.stride_seq);
      if (m.gait && m.stride_seq >= v.last_seq) v.gait = m.gait;
      v.last_seq = Math.max(v.last_seq, m.stride_seq);
      applyPosition(r, m);
      updateFloors();
      break;
    }
    case 'status': {
      const r = S.responders.get(m.responder);
      if (!r || !r.view) break;
      if (r.view.status !== m.status) S.trailVersion++;
      Object.assign(r.view, { status: m.status, motion: m.motion, alarm_acknowledged: m.alarm_acknowledged,
        lost_contact: !!m.lost_contact, lost_contact_acknowledged: !!m.lost_contact_acknowledged });
      break;
    }
    case 'alarm': break; // the status message carries the state
    case 'anchor': {
      const r = S.responders.get(m.responder);
      if (!r || !r.view || r.view.session_id !== m.session_id) break;
      r.view.anchor = m.anchor; r.view.position = m.position;
      if (S.selected === r.name) fillAnchorForm(r.view.anchor);
      resetCurrent(r);
      loadHistory(r);
      break;
    }
    case 'building': loadBuilding(); break;
    default: break;
  }
  S.dirty = S.listDirty = true;
}

function setConn(state) {
  S.conn = state;
  const el = $('conn');
  el.className = `conn conn-${state}`;
  $('conn-text').textContent = state === 'on' ? 'live' : state === 'wait' ? 'connecting…' : 'offline';
}

function connect() {
  if (!S.token) return;
  const u = new URL('/api/v1/live', location.href);
  u.protocol = u.protocol === 'https:' ? 'wss:' : 'ws:';
  u.searchParams.set('token', S.token);
  if (S.seq !== null) u.searchParams.set('since', String(S.seq));
  setConn('wait');
  const ws = new WebSocket(u);
  S.ws = ws;
  ws.onopen = () => { setConn('on'); S.backoff = 500; };
  ws.onmessage = (e) => { try { onMessage(JSON.parse(e.data)); } catch (err) { console.warn(err); } };
  ws.onclose = () => {
    if (S.ws !== ws) return;
    S.ws = null;
    setConn('off');
    if (!S.token) return;
    S.reconnects++;
    setTimeout(connect, S.backoff);
    S.backoff = Math.min(S.backoff * 2, 5000);
  };
}

async function refresh() {
  if (!S.token) return;
  try {
    const views = await apiJson('/api/v1/responders');
    for (const v of views) {
      const r = S.responders.get(v.name);
      if (!r || !r.view || r.view.session_id !== v.session_id || v.last_seq > r.tr.lastSeq) upsert(v, false);
      else {
        if (r.view.status !== v.status) S.trailVersion++;
        Object.assign(r.view, { last_contact_ms: v.last_contact_ms, status: v.status, motion: v.motion,
        alarm_acknowledged: v.alarm_acknowledged, lost_contact: v.lost_contact,
        lost_contact_acknowledged: v.lost_contact_acknowledged, distance_m: v.distance_m, strides: v.strides, gait: v.gait });
      }
    }
    S.dirty = S.listDirty = true;
  } catch (e) {
    if (e.status === 401) logout();
  }
}

// ---------------------------------------------------------------- what is shown

function visible(r) {
  if (!r.view && !r.synthetic) return null;
  const tr = r.tr;
  let pos, i1;
  if (S.replay) {
    i1 = tr.upper(S.replay.t);
    if (i1 === 0) return null;
    pos = { e: tr.e[i1 - 1], n: tr.n[i1 - 1], floor: tr.f[i1 - 1] };
  } else {
    i1 = tr.len;
    const p = r.view.position;
    pos = { e: p.east_m, n: p.north_m, floor: p.floor };
  }
  let i0 = 0;
  if (S.trailS > 0) i0 = tr.upper(displayTime() - S.trailS * 1000 - 1e-3);
  i0 = Math.max(0, Math.min(i0, i1 - 1));
  if (S.trailS < 0) i0 = i1;
  const other = S.floor !== 'all' && pos.floor !== Number(S.floor);
  if (other && S.hideOther) return null;
  return { pos, i0, i1, other };
}

function rank(r) {
  const v = r.view;
  if (!v) return 5;
  if (v.motion === 'alarm' || v.lost_contact) return 0;
  if (v.motion === 'pre-alert') return 1;
  if (v.status === 'stale') return 2;
  if (v.status === 'signed-off') return 4;
  return 3;
}

function sorted() {
  return [...S.responders.values()].filter((r) => r.view)
    .sort((a, b) => rank(a) - rank(b) || (a.name < b.name ? -1 : a.name > b.name ? 1 : 0));
}

// Unacknowledged alarms, most urgent first: { r, kind } with kind 'alarm', 'lost-contact'
// or 'pre-alert'. A PASS alarm needs contact; lost contact is an alarm of its own.
function alarms() {
  const out = [];
  for (const r of sorted()) {
    const v = r.view;
    if (v.lost_contact && !v.lost_contact_acknowledged) out.push({ r, kind: 'lost-contact' });
    else if (v.motion !== 'moving' && !v.alarm_acknowledged && v.status === 'live') out.push({ r, kind: v.motion });
  }
  const order = { alarm: 0, 'lost-contact': 0, 'pre-alert': 1 };
  return out.sort((a, b) => order[a.kind] - order[b.kind]);
}

/** A status as the list and the plan word it. */
const STATUS_WORDS = { live: 'live', stale: 'stale', lost: 'lost contact', 'signed-off': 'signed off' };

function updateFloors() {
  const sel = $('floor');
  const have = new Set([...sel.options].map((o) => o.value));
  const floors = new Set();
  for (const r of S.responders.values()) if (r.view) floors.add(String(r.view.position.floor));
  for (const f of S.plans.keys()) floors.add(String(f));
  for (const o of [...sel.options].slice(1)) o.textContent = storeyName(Number(o.value));
  let added = false;
  for (const f of floors) if (!have.has(f)) { const o = document.createElement('option'); o.value = f; o.textContent = storeyName(Number(f)); sel.append(o); added = true; }
  if (added) {
    const opts = [...sel.options].slice(1).sort((a, b) => Number(a.value) - Number(b.value));
    for (const o of opts) sel.append(o);
  }
}

// ---------------------------------------------------------------- the plan

const canvas = () => $('plan');
let ctx = null;
let size = { w: 800, h: 600, dpr: 1 };

function resize() {
  const c = canvas();
  const rect = c.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  size = { w: Math.max(1, rect.width), h: Math.max(1, rect.height), dpr };
  c.width = Math.round(size.w * dpr);
  c.height = Math.round(size.h * dpr);
  S.dirty = true;
}

const toScreen = (e, n) => [size.w / 2 + (e - S.view.e) * S.view.scale, size.h / 2 - (n - S.view.n) * S.view.scale];
const toWorld = (x, y) => [S.view.e + (x - size.w / 2) / S.view.scale, S.view.n - (y - size.h / 2) / S.view.scale];

function niceStep(target) {
  const p = Math.pow(10, Math.floor(Math.log10(target)));
  for (const m of [1, 2, 5, 10]) if (m * p >= target) return m * p;
  return 10 * p;
}

function drawGrid() {
  const { w, h } = size, s = S.view.scale;
  const step = niceStep(40 / s);
  const [e0, n1] = toWorld(0, 0), [e1, n0] = toWorld(w, h);
  ctx.lineWidth = 1;
  ctx.font = '10px system-ui, sans-serif';
  ctx.fillStyle = '#56626e';
  ctx.beginPath();
  for (let e = Math.ceil(e0 / step) * step; e <= e1; e += step) { const x = Math.round(toScreen(e, 0)[0]) + 0.5; ctx.moveTo(x, 0); ctx.lineTo(x, h); }
  for (let n = Math.ceil(n0 / step) * step; n <= n1; n += step) { const y = Math.round(toScreen(0, n)[1]) + 0.5; ctx.moveTo(0, y); ctx.lineTo(w, y); }
  ctx.strokeStyle = '#1f2730';
  ctx.stroke();
  const major = step * 5;
  ctx.beginPath();
  for (let e = Math.ceil(e0 / major) * major; e <= e1; e += major) { const x = Math.round(toScreen(e, 0)[0]) + 0.5; ctx.moveTo(x, 0); ctx.lineTo(x, h); ctx.fillText(`${+e.toFixed(1)} E`, x + 3, h - 30); }
  for (let n = Math.ceil(n0 / major) * major; n <= n1; n += major) { const y = Math.round(toScreen(0, n)[1]) + 0.5; ctx.moveTo(0, y); ctx.lineTo(w, y); ctx.fillText(`${+n.toFixed(1)} N`, 52, y - 3); }
  ctx.strokeStyle = '#2b3642';
  ctx.stroke();
  const [ox, oy] = toScreen(0, 0);
  ctx.strokeStyle = '#44515e';
  ctx.beginPath(); ctx.moveTo(ox - 8, oy); ctx.lineTo(ox + 8, oy); ctx.moveTo(ox, oy - 8); ctx.lineTo(ox, oy + 8); ctx.stroke();
}

function drawScaleAndNorth() {
  const { w, h } = size, s = S.view.scale;
  const m = niceStep(100 / s), px = m * s;
  const x = 60, y = h - 14;
  ctx.fillStyle = 'rgba(16,20,24,0.75)';
  ctx.fillRect(x - 6, y - 18, px + 60, 26);
  ctx.strokeStyle = '#e8edf2'; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(x, y - 6); ctx.lineTo(x, y); ctx.lineTo(x + px, y); ctx.lineTo(x + px, y - 6); ctx.stroke();
  ctx.fillStyle = '#e8edf2'; ctx.font = '12px system-ui, sans-serif';
  ctx.fillText(m >= 1000 ? `${m / 1000} km` : `${m} m`, x + px + 6, y);
  const cx = w - 34, cy = 44;
  ctx.beginPath(); ctx.arc(cx, cy, 22, 0, Math.PI * 2); ctx.fillStyle = 'rgba(16,20,24,0.75)'; ctx.fill();
  ctx.strokeStyle = '#56626e'; ctx.lineWidth = 1; ctx.stroke();
  ctx.beginPath(); ctx.moveTo(cx, cy - 16); ctx.lineTo(cx + 7, cy + 8); ctx.lineTo(cx, cy + 3); ctx.lineTo(cx - 7, cy + 8); ctx.closePath();
  ctx.fillStyle = '#e8edf2'; ctx.fill();
  ctx.font = 'bold 12px system-ui, sans-serif'; ctx.textAlign = 'center';
  ctx.fillText('N', cx, cy + 36);
  ctx.textAlign = 'left';
  // what the marks along the trails mean (walking is the plain line)
  if (S.view.scale >= 3) {
    const lx = w - 190, ly = h - 14;
    ctx.fillStyle = 'rgba(16,20,24,0.75)'; ctx.fillRect(lx - 6, ly - 14, 186, 20);
    ctx.font = '11px system-ui, sans-serif';
    ctx.fillStyle = '#ff9950'; ctx.fillRect(lx, ly - 8, 7, 7);
    ctx.fillStyle = '#e8edf2'; ctx.fillText('crawl', lx + 11, ly);
    ctx.beginPath(); ctx.arc(lx + 52, ly - 4, 2.5, 0, Math.PI * 2); ctx.fill(); ctx.fillText('run', lx + 58, ly);
    ctx.beginPath(); ctx.moveTo(lx + 90, ly - 8); ctx.lineTo(lx + 94, ly - 1); ctx.lineTo(lx + 86, ly - 1); ctx.closePath(); ctx.fill();
    ctx.fillText('stairs', lx + 98, ly);
  }
}

let stats = { vertices: 0, chunks: 0 };

// Strokes the trails of `shown` into `g` for a view (centre e, n; scale px per metre) over
// a w x h CSS-pixel area at `dpr` device pixels per CSS pixel.
function strokeTrails(g, shown, view, w, h, dpr) {
  const s = view.scale;
  const z = Math.floor(Math.log2(s));
  const e0 = view.e - w / 2 / s, e1 = view.e + w / 2 / s, n0 = view.n - h / 2 / s, n1 = view.n + h / 2 / s;
  g.setTransform(dpr * s, 0, 0, -dpr * s, dpr * (w / 2 - view.e * s), dpr * (h / 2 + view.n * s));
  g.lineJoin = 'bevel';
  stats = { vertices: 0, chunks: 0 };
  for (const [r, v] of shown) {
    if (v.i1 - v.i0 < 2) continue;
    const st = r.view ? r.view.status : 'live';
    g.strokeStyle = st === 'live' || S.replay ? r.color : '#7a838c';
    g.globalAlpha = v.other ? 0.18 : 1;
    // one device pixel: Skia's hairline path, several times cheaper than wide strokes
    g.lineWidth = (r.name === S.selected ? 2.5 : 1) / (s * dpr);
    for (let a = v.i0; a < v.i1 - 1; a = (Math.floor(a / CHUNK) + 1) * CHUNK) {
      const b = Math.min(v.i1 - 1, (Math.floor(a / CHUNK) + 1) * CHUNK);
      const c = chunkPath(r, z, a, b);
      if (c.maxE < e0 || c.minE > e1 || c.maxN < n0 || c.minN > n1) continue;
      g.stroke(c.path);
      stats.chunks++;
      stats.vertices += c.vertices;
    }
  }
  g.globalAlpha = 1;
  g.setTransform(1, 0, 0, 1, 0, 0);
}

// The trails are drawn into a layer a fifth larger than the plan on every side, and the
// layer is reused, shifted and scaled, while the view moves: stroking hundreds of
// thousands of points is what costs, copying a bitmap does not. It is drawn again when
// what it shows changed (floor, trail length, selection, status), when the view left what
// it covers or zoomed by more than a third, when new points arrived and it is older than
// 250 ms (the markers are always current), and once the view stops moving (to be sharp).
const LAYER_MARGIN = 0.2;
const layer = { canvas: null, view: null, key: '', data: -1, at: 0, w: 0, h: 0, renders: 0, why: {}, movedAt: 0 };
let lastView = null;

function trailsKey() {
  return `${S.floor}|${S.hideOther}|${S.trailS}|${S.selected}|${S.replay ? 'replay' : 'live'}|${size.w}x${size.h}@${size.dpr}`;
}

function drawTrails(shown, now) {
  if (S.bench && S.bench.noTrails) return;
  const { w, h, dpr } = size;
  const v = S.view;
  if (!lastView || lastView.e !== v.e || lastView.n !== v.n || lastView.scale !== v.scale) layer.movedAt = now;
  lastView = Object.assign({}, v);
  // the view is moving while it changed within the last 120 ms
  const moving = now - layer.movedAt < 120;
  const key = trailsKey();
  const dataKey = `${S.trailVersion}|${S.replay ? S.replay.t : ''}|${S.trailS > 0 ? Math.floor(displayTime() / 1000) : ''}`;
  let fresh = layer.view && layer.key === key;
  let placed = null;
  if (layer.view && !fresh) layer.why.key = (layer.why.key || 0) + 1;
  if (fresh) {
    const L = layer.view, r = v.scale / L.scale;
    const dx = dpr * (w / 2 + (L.e - v.e) * v.scale) - (layer.w / 2) * r;
    const dy = dpr * (h / 2 - (L.n - v.n) * v.scale) - (layer.h / 2) * r;
    const covers = dx <= 0 && dy <= 0 && dx + layer.w * r >= w * dpr && dy + layer.h * r >= h * dpr;
    const sameView = L.e === v.e && L.n === v.n && L.scale === v.scale;
    const newData = layer.data !== dataKey;
    // replayed trails grow with the replay's clock: they wait less
    const stale = newData && now - layer.at > (S.replay ? 100 : 250);
    // at rest, a shifted or scaled layer is drawn again, sharp
    fresh = covers && r > 0.75 && r < 1.33 && !stale && (moving || sameView);
    if (!fresh) {
      const why = !covers ? 'cover' : !(r > 0.75 && r < 1.33) ? 'zoom' : stale ? 'data' : 'rest';
      layer.why[why] = (layer.why[why] || 0) + 1;
    }
    if (fresh) placed = { dx, dy, r };
    // new points wait at most 250 ms: come back for them
    if (fresh && newData) S.dirty = true;
  }
  if (!fresh) {
    const mw = w * (1 + 2 * LAYER_MARGIN), mh = h * (1 + 2 * LAYER_MARGIN);
    if (!layer.canvas) layer.canvas = document.createElement('canvas');
    const lw = Math.round(mw * dpr), lh = Math.round(mh * dpr);
    if (layer.canvas.width !== lw || layer.canvas.height !== lh) { layer.canvas.width = lw; layer.canvas.height = lh; }
    const g = layer.canvas.getContext('2d');
    g.setTransform(1, 0, 0, 1, 0, 0);
    g.clearRect(0, 0, lw, lh);
    strokeTrails(g, shown, v, mw, mh, dpr);
    Object.assign(layer, { view: Object.assign({}, v), key, data: dataKey, at: now, w: lw, h: lh });
    layer.renders++;
    placed = { dx: dpr * (w / 2) - lw / 2, dy: dpr * (h / 2) - lh / 2, r: 1 };
  }
  // come back until the layer is drawn sharp at rest
  if (placed.r !== 1 || placed.dx !== dpr * (w / 2) - layer.w / 2 || placed.dy !== dpr * (h / 2) - layer.h / 2) S.dirty = true;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.imageSmoothingEnabled = placed.r !== 1;
  ctx.drawImage(layer.canvas, placed.dx, placed.dy, layer.w * placed.r, layer.h * placed.r);
  ctx.imageSmoothingEnabled = true;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
}

function drawMarker(r, v, now) {
  const [x, y] = toScreen(v.pos.e, v.pos.n);
  if (x < -60 || y < -60 || x > size.w + 60 || y > size.h + 60) return;
  const view = r.view || { status: 'live', motion: 'moving', alarm_acknowledged: false };
  const status = S.replay ? 'live' : view.status;
  const motion = S.replay ? 'moving' : view.motion;
  ctx.globalAlpha = v.other ? 0.3 : 1;
  const lostAlarm = !S.replay && view.lost_contact;
  if ((motion !== 'moving' && status === 'live') || lostAlarm) {
    const col = motion === 'alarm' || lostAlarm ? '255,59,59' : '255,176,32';
    if (lostAlarm ? view.lost_contact_acknowledged : view.alarm_acknowledged) {
      ctx.beginPath(); ctx.arc(x, y, 13, 0, Math.PI * 2);
      ctx.strokeStyle = `rgba(${col},0.8)`; ctx.lineWidth = 2; ctx.stroke();
    } else {
      const ph = (now % 1000) / 1000;
      ctx.beginPath(); ctx.arc(x, y, 10 + 18 * ph, 0, Math.PI * 2);
      ctx.strokeStyle = `rgba(${col},${1 - ph})`; ctx.lineWidth = 4; ctx.stroke();
      ctx.beginPath(); ctx.arc(x, y, 11, 0, Math.PI * 2);
      ctx.fillStyle = `rgba(${col},0.45)`; ctx.fill();
    }
  }
  const h = r.headingRad;
  const sin = Math.sin(h), cos = Math.cos(h);
  ctx.beginPath(); // heading wedge: clockwise from north, screen y down
  ctx.moveTo(x + 15 * sin, y - 15 * cos);
  ctx.lineTo(x + 6 * cos + 3 * sin, y + 6 * sin - 3 * cos);
  ctx.lineTo(x - 6 * cos + 3 * sin, y - 6 * sin - 3 * cos);
  ctx.closePath();
  const fill = status === 'live' ? r.color : '#7a838c';
  ctx.fillStyle = fill;
  if (status !== 'lost') ctx.fill();
  ctx.beginPath(); ctx.arc(x, y, 7, 0, Math.PI * 2);
  if (status === 'lost') {
    ctx.setLineDash([3, 2]); ctx.strokeStyle = '#c9d1d9'; ctx.lineWidth = 2; ctx.stroke(); ctx.setLineDash([]);
  } else {
    ctx.fillStyle = fill; ctx.fill();
    ctx.strokeStyle = S.selected === r.name ? '#fff' : '#101418'; ctx.lineWidth = 2; ctx.stroke();
  }
  ctx.fillStyle = status === 'live' ? '#e8edf2' : '#9aa4ad';
  let label = r.name;
  if (S.plans.size || S.floor === 'all') label += ` · ${storeyName(v.pos.floor)}`;
  if (status === 'stale') label += ` · ${ago(view.last_contact_ms)}`;
  if (status === 'lost') label += ` · LOST CONTACT ${ago(view.last_contact_ms)}`;
  if (status === 'signed-off') label += ' · signed off';
  if (!(S.bench && S.bench.noText)) ctx.fillText(label, x + 11, y - 9);
  ctx.globalAlpha = 1;
}

function draw(now) {
  if (!ctx) ctx = canvas().getContext('2d');
  const { w, h, dpr } = size;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.fillStyle = '#101418';
  ctx.fillRect(0, 0, w, h);
  drawGrid();
  drawPlan();
  drawEntrances();
  const shown = [];
  for (const r of S.responders.values()) { const v = visible(r); if (v) shown.push([r, v]); }
  drawTrails(shown, now);
  if (!(S.bench && S.bench.noTrails)) drawGaitMarks(shown);
  ctx.font = '600 12px system-ui, sans-serif';
  for (const [r, v] of shown) if (v.other) drawMarker(r, v, now);
  for (const [r, v] of shown) if (!v.other) drawMarker(r, v, now);
  drawScaleAndNorth();
  S.frames++;
}

function animating() {
  if (S.replay && S.replay.playing) return true;
  if (S.follow) return true;
  for (const r of S.responders.values()) if (r.view && ((r.view.motion !== 'moving' && r.view.status === 'live') || r.view.lost_contact)) return true;
  return false;
}

function frame(now) {
  if (S.bench) { requestAnimationFrame(frame); return; } // the benchmark draws its own frames
  const dt = S.lastFrame ? Math.min(now - S.lastFrame, 250) : 0;
  S.lastFrame = now;
  if (S.replay && S.replay.playing) {
    S.replay.t += dt * S.replay.speed;
    if (S.replay.t >= serverNow()) goLive();
    updateReplayBar();
  }
  if (S.follow) {
    const r = S.responders.get(S.follow);
    const v = r && visible(r);
    if (v) { S.view.e = v.pos.e; S.view.n = v.pos.n; }
  }
  if (S.dirty || animating()) { S.dirty = false; draw(now); }
  requestAnimationFrame(frame);
}

function zoomAt(factor, x = size.w / 2, y = size.h / 2) {
  const [e, n] = toWorld(x, y);
  S.view.scale = Math.min(400, Math.max(0.02, S.view.scale * factor));
  const [e2, n2] = toWorld(x, y);
  S.view.e += e - e2; S.view.n += n - n2;
  S.dirty = true;
}

function fitAll() {
  let minE = Infinity, minN = Infinity, maxE = -Infinity, maxN = -Infinity;
  for (const r of S.responders.values()) {
    const v = visible(r);
    if (!v) continue;
    const tr = r.tr;
    const pts = [[v.pos.e, v.pos.n]];
    for (let i = v.i0; i < v.i1; i++) pts.push([tr.e[i], tr.n[i]]);
    for (const [e, n] of pts) { minE = Math.min(minE, e); maxE = Math.max(maxE, e); minN = Math.min(minN, n); maxN = Math.max(maxN, n); }
  }
  S.follow = null;
  if (minE === Infinity) { S.view = { e: 0, n: 0, scale: 8 }; S.dirty = true; return; }
  const pad = 60;
  const sw = (size.w - 2 * pad) / Math.max(maxE - minE, 1), sh = (size.h - 2 * pad) / Math.max(maxN - minN, 1);
  S.view = { e: (minE + maxE) / 2, n: (minN + maxN) / 2, scale: Math.min(400, Math.max(0.02, Math.min(sw, sh, 60))) };
  S.dirty = true;
}

// ---------------------------------------------------------------- the building

async function loadBuilding() {
  if (!S.token) return;
  try {
    S.building = await apiJson('/api/v1/building');
  } catch (e) {
    console.warn('building', e.message);
    return;
  }
  const floors = new Set(S.building.plans.map((p) => p.floor));
  for (const f of [...S.plans.keys()]) if (!floors.has(f) && !S.plans.get(f).synthetic) S.plans.delete(f);
  for (const info of S.building.plans) {
    const have = S.plans.get(info.floor);
    if (have && have.info.updated_ms === info.updated_ms && have.info.media_type === info.media_type) {
      have.info = info;
      continue;
    }
    const entry = { info, levels: null, version: info.updated_ms };
    S.plans.set(info.floor, entry);
    loadPlanImage(entry);
  }
  updateFloors();
  renderBuilding();
  S.dirty = true;
}

// Fetches a plan's image (with the token) and builds its levels: the image rasterised at
// its own size, then halved until it is small. Colours are inverted for the dark plan.
async function loadPlanImage(entry) {
  const { floor, updated_ms: version } = entry.info;
  try {
    const blob = await (await api(`/api/v1/building/plans/${floor}/image`)).blob();
    const url = URL.createObjectURL(blob);
    const img = new Image();
    img.decoding = 'async';
    img.src = url;
    await img.decode();
    URL.revokeObjectURL(url);
    if (entry.version !== version) return;
    entry.levels = planLevels(img, entry.info.width_px, entry.info.height_px);
    S.dirty = true;
  } catch (e) {
    console.warn('plan', floor, e.message);
    entry.error = e.message;
  }
}

function planLevels(source, w, h) {
  const levels = [];
  let c = document.createElement('canvas');
  c.width = w; c.height = h;
  let g = c.getContext('2d');
  g.fillStyle = '#fff'; g.fillRect(0, 0, w, h);
  g.drawImage(source, 0, 0, w, h);
  g.globalCompositeOperation = 'difference';
  g.fillStyle = '#fff'; g.fillRect(0, 0, w, h);
  levels.push(c);
  while (w > 256 || h > 256) {
    w = Math.max(1, Math.round(w / 2)); h = Math.max(1, Math.round(h / 2));
    const d = document.createElement('canvas');
    d.width = w; d.height = h;
    g = d.getContext('2d');
    g.imageSmoothingQuality = 'high';
    g.drawImage(c, 0, 0, w, h);
    levels.push(d);
    c = d;
  }
  return levels;
}

// Pixel (x, y) of a plan to building (east, north), and back.
function planToBuilding(pl, x, y) {
  const r = (pl.rotation_deg * Math.PI) / 180, c = Math.cos(r), sn = Math.sin(r), k = pl.scale_m_per_px;
  return [pl.origin_east_m + k * (x * c - y * sn), pl.origin_north_m - k * (x * sn + y * c)];
}
function buildingToPlan(pl, east, north) {
  const r = (pl.rotation_deg * Math.PI) / 180, c = Math.cos(r), sn = Math.sin(r), k = pl.scale_m_per_px;
  const de = east - pl.origin_east_m, dn = north - pl.origin_north_m;
  return [(c * de - sn * dn) / k, (-sn * de - c * dn) / k];
}

// The storey whose plan is drawn: the one the floor filter shows, else the selected
// responder's, else the lowest with a plan.
function shownStorey() {
  if (S.floor !== 'all') return Number(S.floor);
  const r = S.selected && S.responders.get(S.selected);
  if (r && r.view) return r.view.position.floor;
  const floors = [...S.plans.keys()].sort((a, b) => a - b);
  return floors.length ? (floors.includes(0) ? 0 : floors[0]) : 0;
}

function storeyName(floor) {
  const p = S.plans.get(floor);
  return p && p.info.name ? p.info.name : `floor ${floor}`;
}

function drawPlan() {
  const entry = S.plans.get(shownStorey());
  if (!entry || !entry.levels) return;
  const { dpr } = size, s = S.view.scale, pl = entry.info.placement;
  // the level whose pixels are about one device pixel: no more detail than the screen shows
  const density = s * pl.scale_m_per_px * dpr;
  const k = Math.max(0, Math.min(entry.levels.length - 1, Math.floor(Math.log2(1 / density))));
  const level = entry.levels[k];
  const f = entry.info.width_px / level.width;
  const r = (pl.rotation_deg * Math.PI) / 180, c = Math.cos(r), sn = Math.sin(r), m = pl.scale_m_per_px * f;
  ctx.setTransform(dpr * s, 0, 0, -dpr * s, dpr * (size.w / 2 - S.view.e * s), dpr * (size.h / 2 + S.view.n * s));
  ctx.transform(m * c, -m * sn, -m * sn, -m * c, pl.origin_east_m, pl.origin_north_m);
  ctx.globalAlpha = 0.55;
  ctx.imageSmoothingEnabled = true;
  ctx.drawImage(level, 0, 0);
  ctx.globalAlpha = 1;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
}

function drawEntrances() {
  const floor = shownStorey();
  ctx.font = '600 11px system-ui, sans-serif';
  for (const e of S.building.entrances) {
    const [x, y] = toScreen(e.east_m, e.north_m);
    if (x < -40 || y < -40 || x > size.w + 40 || y > size.h + 40) continue;
    ctx.globalAlpha = e.floor === floor ? 1 : 0.35;
    ctx.fillStyle = '#3ccf6e';
    ctx.fillRect(x - 6, y - 6, 12, 12);
    ctx.strokeStyle = '#101418'; ctx.lineWidth = 2; ctx.strokeRect(x - 6, y - 6, 12, 12);
    ctx.fillStyle = '#c8f7d6';
    ctx.fillText(`⇥ ${e.name}`, x + 9, y + 4);
  }
  ctx.globalAlpha = 1;
}

// Crawling and running marked along the trails (crawl: orange squares; run: small bars
// across the trail), when zoomed in far enough to tell points apart.
function drawGaitMarks(shown) {
  const s = S.view.scale;
  if (s < 3) return;
  const [e0, n1] = toWorld(0, 0), [e1, n0] = toWorld(size.w, size.h);
  let budget = 6000;
  stats.gaitMarks = 0;
  for (const [r, v] of shown) {
    const tr = r.tr;
    ctx.globalAlpha = v.other ? 0.25 : 1;
    for (let i = v.i0; i < v.i1 && budget > 0; i++) {
      const g = tr.g[i];
      if (g !== 3 && g !== 2 && g !== 5) continue;
      const e = tr.e[i], n = tr.n[i];
      if (e < e0 || e > e1 || n < n0 || n > n1) continue;
      const [x, y] = toScreen(e, n);
      budget--;
      if (g === 3) stats.gaitMarks++;
      if (g === 3) {
        ctx.fillStyle = '#ff9950'; ctx.fillRect(x - 3.5, y - 3.5, 7, 7);
        ctx.strokeStyle = '#101418'; ctx.lineWidth = 1; ctx.strokeRect(x - 3.5, y - 3.5, 7, 7);
      } else if (g === 5) {
        ctx.fillStyle = '#e8edf2'; ctx.beginPath();
        ctx.moveTo(x, y - 4); ctx.lineTo(x + 4, y + 3); ctx.lineTo(x - 4, y + 3); ctx.closePath(); ctx.fill();
      } else {
        ctx.fillStyle = r.color; ctx.beginPath(); ctx.arc(x, y, 2.5, 0, Math.PI * 2); ctx.fill();
      }
    }
  }
  ctx.globalAlpha = 1;
}

function renderBuilding() {
  const b = S.building;
  $('b-storey').value = b.storey_height_m;
  const list = $('b-plans');
  list.replaceChildren();
  for (const p of b.plans) {
    const li = document.createElement('li');
    li.dataset.floor = p.floor;
    const pl = p.placement;
    li.textContent = `${p.floor}: ${p.name} · ${p.width_px}×${p.height_px} px · ${(pl.scale_m_per_px * 100).toFixed(2)} cm/px · ${pl.rotation_deg.toFixed(1)}°`;
    list.append(li);
  }
  const el = $('b-entrances');
  el.replaceChildren();
  const sel = $('a-entrance');
  const keep = sel.value;
  sel.replaceChildren(new Option('— entrance —', ''));
  for (const e of b.entrances) {
    const li = document.createElement('li');
    li.textContent = `${e.name} · floor ${e.floor} · N ${e.north_m.toFixed(1)} E ${e.east_m.toFixed(1)} · facing ${e.heading_deg.toFixed(0)}°`;
    const del = document.createElement('button');
    del.type = 'button'; del.textContent = '×'; del.title = `remove ${e.name}`;
    del.onclick = () => api(`/api/v1/building/entrances/${e.id}`, { method: 'DELETE' }).catch((x) => msg('b-msg', x.message));
    li.append(' ', del);
    el.append(li);
    sel.append(new Option(e.name, e.name));
  }
  sel.value = keep;
  $('b-geo').textContent = b.geo
    ? `on the earth: ${b.geo.lat.toFixed(6)}, ${b.geo.lon.toFixed(6)}, north at ${b.geo.rotation_deg}°: exports in WGS84`
    : 'not placed on the earth: exports in local metres';
  const p = S.plans.get(Number($('b-floor').value));
  if (p) {
    const pl = p.info.placement;
    $('b-scale').value = pl.scale_m_per_px; $('b-rot').value = pl.rotation_deg;
    $('b-oe').value = pl.origin_east_m; $('b-on').value = pl.origin_north_m;
  }
}

function msg(id, text) { $(id).textContent = text; }

async function uploadPlan(ev) {
  ev.preventDefault();
  const file = $('b-file').files[0];
  const floor = Math.round(Number($('b-floor').value) || 0);
  if (!file) { msg('b-msg', 'choose a PNG, JPEG or SVG file'); return; }
  const name = $('b-name').value.trim() || `floor ${floor}`;
  try {
    const info = await apiJson(`/api/v1/building/plans/${floor}?name=${enc(name)}`, {
      method: 'PUT', headers: { 'Content-Type': file.type || 'application/octet-stream' }, body: file,
    });
    msg('b-msg', `plan of ${info.name} stored (${info.width_px}×${info.height_px} px)`);
    await loadBuilding();
    S.floor = String(floor); updateFloors(); $('floor').value = S.floor;
    S.dirty = true;
  } catch (e) { msg('b-msg', e.message); }
}

async function putPlacement(floor, body) {
  try {
    const info = await apiJson(`/api/v1/building/plans/${floor}/placement`, {
      method: 'PUT', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body),
    });
    msg('b-msg', `${info.name} placed: ${(info.placement.scale_m_per_px * 100).toFixed(2)} cm/px, ${info.placement.rotation_deg.toFixed(1)}°`);
    await loadBuilding();
  } catch (e) { msg('b-msg', e.message); }
}

function placeByScale(ev) {
  ev.preventDefault();
  const num = (id) => Number($(id).value) || 0;
  putPlacement(Math.round(num('b-floor')), { scale_m_per_px: num('b-scale'), rotation_deg: num('b-rot'),
    origin_east_m: num('b-oe'), origin_north_m: num('b-on') });
}

// Two points: click each on the plan (as it lies now), then give the building coordinates
// each really has.
function startTwoPoints() {
  const floor = Math.round(Number($('b-floor').value) || 0);
  const entry = S.plans.get(floor);
  if (!entry) { msg('b-msg', `floor ${floor} has no plan to place`); return; }
  S.twoPoints = [];
  const pickOne = (k) => {
    startPick(`Click point ${k + 1} of 2 on the plan`, (east, north) => {
      const [x, y] = buildingToPlan(entry.info.placement, east, north);
      S.twoPoints[k] = { x_px: x, y_px: y };
      $(`p${k + 1}-e`).value = east.toFixed(2); $(`p${k + 1}-n`).value = north.toFixed(2);
      $('two-points').hidden = false;
      if (k === 0) pickOne(1);
      else msg('b-msg', 'type the building coordinates of both points, then Apply');
    });
  };
  pickOne(0);
}

function applyTwoPoints(ev) {
  ev.preventDefault();
  const floor = Math.round(Number($('b-floor').value) || 0);
  if (S.twoPoints.length !== 2) { msg('b-msg', 'pick two points first'); return; }
  const num = (id) => Number($(id).value) || 0;
  const points = S.twoPoints.map((p, k) => Object.assign({}, p, { east_m: num(`p${k + 1}-e`), north_m: num(`p${k + 1}-n`) }));
  putPlacement(floor, { points });
}

async function saveBuilding(ev) {
  ev.preventDefault();
  const body = { storey_height_m: Number($('b-storey').value), geo: S.building.geo };
  const lat = $('b-lat').value, lon = $('b-lon').value;
  if (lat !== '' && lon !== '') body.geo = { lat: Number(lat), lon: Number(lon), rotation_deg: Number($('b-brot').value) || 0 };
  try {
    await apiJson('/api/v1/building', { method: 'PUT', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
    msg('b-msg', 'building saved');
    await loadBuilding();
  } catch (e) { msg('b-msg', e.message); }
}

async function addEntrance(ev) {
  ev.preventDefault();
  const num = (id) => Number($(id).value) || 0;
  const body = { name: $('e-name').value.trim(), floor: Math.round(num('e-floor')), north_m: num('e-north'),
    east_m: num('e-east'), heading_deg: num('e-heading') };
  try {
    const e = await apiJson('/api/v1/building/entrances', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
    msg('b-msg', `entrance ${e.name} added`);
    await loadBuilding();
  } catch (x) { msg('b-msg', x.message); }
}

function startPick(hint, then) {
  S.pick = then;
  canvas().classList.add('picking');
  $('pick-hint').textContent = hint;
  $('pick-hint').hidden = false;
}

async function anchorAtEntrance() {
  const r = S.selected && S.responders.get(S.selected);
  const name = $('a-entrance').value;
  if (!r || !r.view || !name) { msg('a-msg', 'choose an entrance'); return; }
  try {
    await api(`/api/v1/sessions/${r.view.session_id}/anchor`, {
      method: 'PUT', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ entrance: name }),
    });
    msg('a-msg', `anchored at ${name}`);
  } catch (e) { msg('a-msg', e.message); }
}

// ---------------------------------------------------------------- list, banner, detail

function renderList() {
  const ol = $('list');
  const items = sorted();
  const byName = new Map([...ol.children].map((li) => [li.dataset.name, li]));
  items.forEach((r, k) => {
    let li = byName.get(r.name);
    if (!li) {
      li = document.createElement('li');
      li.dataset.name = r.name;
      li.innerHTML = '<span class="dot"></span><span class="name"></span><span class="tag"></span><span class="meta"></span>';
      li.addEventListener('click', () => select(r.name, true));
    }
    const v = r.view;
    li.className = `st-${v.status} m-${v.motion}${v.lost_contact ? ' lost-contact' : ''}${S.selected === r.name ? ' sel' : ''}`;
    li.querySelector('.dot').style.background = v.status === 'live' ? r.color : '#7a838c';
    li.querySelector('.name').textContent = r.name;
    let tag = STATUS_WORDS[v.status] || v.status;
    if (v.lost_contact) tag = `lost contact${v.lost_contact_acknowledged ? ' (ack)' : ''}`;
    else if (v.motion !== 'moving') tag = `${v.motion}${v.alarm_acknowledged ? ' (ack)' : ''}`;
    else if (v.status !== 'live') tag = STATUS_WORDS[v.status] || v.status;
    else if (v.gait && GAIT_WORDS[v.gait]) tag = GAIT_WORDS[v.gait];
    li.querySelector('.tag').textContent = tag;
    li.dataset.gait = v.gait || '';
    const start = r.tr.len ? r.tr.t[0] : v.last_contact_ms;
    li.querySelector('.meta').textContent =
      `seen ${ago(v.last_contact_ms)} · ${v.distance_m.toFixed(1)} m · ${v.strides} strides · ${fmtDuration((serverNow() - start) / 1000)} since start · ${storeyName(v.position.floor)}`;
    if (ol.children[k] !== li) ol.insertBefore(li, ol.children[k] || null);
  });
  for (const li of [...ol.children]) if (!S.responders.get(li.dataset.name)?.view) li.remove();
  renderDetail();
}

// What a banner line says: a lost contact counts its seconds.
function bannerText(r, kind) {
  return kind === 'alarm' ? `ALARM — ${r.name} motionless`
    : kind === 'lost-contact' ? `LOST CONTACT — ${r.name}, last heard ${ago(r.view.last_contact_ms)}`
      : `Pre-alert — ${r.name} not moving`;
}

// The lines are built again only when which alarms show changes; the seconds of a lost
// contact tick in place, so a click on a line's button is never lost to a rebuild.
let bannerKey = '';
function renderBanner() {
  const list = alarms();
  for (const { r, kind } of list) {
    const k = `${r.name}:${kind}`;
    if (!S.alarmSeen[k]) S.alarmSeen[k] = Date.now();
  }
  for (const k of Object.keys(S.alarmSeen)) if (!list.some(({ r, kind }) => `${r.name}:${kind}` === k)) delete S.alarmSeen[k];
  const key = list.map(({ r, kind }) => `${r.name}:${kind}`).join(',');
  const b = $('banner');
  if (key !== bannerKey) {
    bannerKey = key;
    b.replaceChildren();
    for (const { r, kind } of list) {
      const d = document.createElement('div');
      d.className = `b b-${kind}`;
      d.dataset.name = r.name;
      const t = document.createElement('span');
      const btn = document.createElement('button');
      btn.type = 'button';
      btn.className = 'ack';
      btn.id = kind === 'lost-contact' ? `ack-contact-${r.name}` : `ack-${r.name}`;
      btn.textContent = 'Acknowledge';
      btn.addEventListener('click', () => acknowledge(r.name, kind));
      const go = document.createElement('button');
      go.type = 'button';
      go.textContent = 'Show';
      go.addEventListener('click', () => select(r.name, true));
      d.append(t, btn, go);
      b.append(d);
    }
    b.hidden = list.length === 0;
  }
  list.forEach(({ r, kind }, k) => {
    const t = b.children[k].firstChild;
    const text = bannerText(r, kind);
    if (t.textContent !== text) t.textContent = text;
  });
}

async function acknowledge(name, kind) {
  const contact = kind === 'lost-contact';
  try {
    await api(`/api/v1/responders/${enc(name)}/${contact ? 'contact' : 'alarm'}/ack`, { method: 'POST' });
    const r = S.responders.get(name);
    if (r && r.view) r.view[contact ? 'lost_contact_acknowledged' : 'alarm_acknowledged'] = true;
  } catch (e) {
    console.warn('ack', e.message);
  }
  S.dirty = S.listDirty = true;
  renderBanner();
}

function select(name, follow) {
  S.selected = name;
  if (follow) S.follow = name;
  const r = S.responders.get(name);
  if (r && r.view) {
    fillAnchorForm(r.view.anchor);
    $('a-msg').textContent = '';
  }
  S.dirty = S.listDirty = true;
}

function fillAnchorForm(a) {
  $('a-north').value = +a.north_m.toFixed(3); $('a-east').value = +a.east_m.toFixed(3); $('a-up').value = +a.up_m.toFixed(3);
  $('a-rot').value = +a.rotation_deg.toFixed(3); $('a-floor').value = a.floor;
}

/** How a responder moves, as the latest stride's motion class says it. */
const GAIT_WORDS = { walk: 'walking', run: 'running', crawl: 'crawling', shuffle: 'shuffling', stairs: 'on stairs' };

function renderDetail() {
  const r = S.selected && S.responders.get(S.selected);
  $('detail').hidden = !r || !r.view;
  if (!r || !r.view) return;
  const v = r.view;
  $('detail-name').textContent = r.name;
  const gait = v.gait ? ` · ${GAIT_WORDS[v.gait] || v.gait}` : '';
  $('detail-info').textContent = `session ${v.session_id} · ${STATUS_WORDS[v.status] || v.status}, ${v.motion}${gait} · N ${v.position.north_m.toFixed(1)} m E ${v.position.east_m.toFixed(1)} m · ${storeyName(v.position.floor)}`;
}

async function setAnchor(ev) {
  ev.preventDefault();
  const r = S.selected && S.responders.get(S.selected);
  if (!r || !r.view) return;
  const num = (id) => Number($(id).value) || 0;
  const body = Object.assign({}, r.view.anchor, {
    north_m: num('a-north'), east_m: num('a-east'), up_m: num('a-up'),
    rotation_deg: num('a-rot'), floor: Math.round(num('a-floor')),
  });
  try {
    await api(`/api/v1/sessions/${r.view.session_id}/anchor`, {
      method: 'PUT', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body),
    });
    $('a-msg').textContent = 'anchor set';
  } catch (e) {
    $('a-msg').textContent = e.message;
  }
}

// ---------------------------------------------------------------- export

function download(name, text, type) {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = document.createElement('a');
  a.href = url; a.download = name;
  document.body.append(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  S.lastExport = { name, bytes: text.length };
}

const trackText = async (name, fmt) => (await api(`/api/v1/responders/${enc(name)}/track?format=${fmt}`)).text();

async function exportOne(fmt) {
  if (!S.selected) return;
  const text = await trackText(S.selected, fmt);
  download(`${S.selected}.${fmt}`, text, fmt === 'csv' ? 'text/csv' : 'application/geo+json');
}

async function exportAll(fmt) {
  const names = sorted().map((r) => r.name).sort();
  if (fmt === 'geojson') {
    const features = [];
    for (const n of names) {
      try {
        const g = JSON.parse(await trackText(n, 'geojson'));
        for (const f of g.features || []) { f.properties = Object.assign({ responder: n }, f.properties); features.push(f); }
      } catch (e) { console.warn(n, e.message); }
    }
    download('strider-tracks.geojson', JSON.stringify({ type: 'FeatureCollection', features }), 'application/geo+json');
  } else {
    let out = '';
    for (const n of names) {
      try {
        const lines = (await trackText(n, 'csv')).split('\n').filter((l) => l);
        if (!out && lines.length) out = `responder,${lines[0]}\n`;
        for (const l of lines.slice(1)) out += `${n},${l}\n`;
      } catch (e) { console.warn(n, e.message); }
    }
    download('strider-tracks.csv', out, 'text/csv');
  }
}

// ---------------------------------------------------------------- replay

function timeRange() {
  let t0 = Infinity;
  for (const r of S.responders.values()) if (r.tr.len) t0 = Math.min(t0, r.tr.t[0]);
  const t1 = serverNow();
  return [Number.isFinite(t0) ? Math.min(t0, t1 - 1000) : t1 - 60000, t1];
}

function updateReplayBar() {
  const [t0, t1] = timeRange();
  const t = displayTime();
  $('timebar').value = String(Math.round(((t - t0) / (t1 - t0)) * 1000));
  $('clock').textContent = S.replay ? `${fmtClock(t)} replay ${S.replay.speed}×` : `${fmtClock(t)} live`;
  $('play').textContent = S.replay && S.replay.playing ? 'Pause' : 'Play';
  $('live').className = S.replay ? '' : 'live-on';
  document.body.classList.toggle('replaying', !!S.replay);
}

function goLive() {
  S.replay = null;
  S.dirty = true;
  updateReplayBar();
}

function play() {
  if (!S.replay) S.replay = { t: timeRange()[0], playing: true, speed: Number($('speed').value) };
  else S.replay.playing = !S.replay.playing;
  S.lastFrame = 0;
  S.dirty = true;
  updateReplayBar();
}

function scrub() {
  const [t0, t1] = timeRange();
  const t = t0 + (Number($('timebar').value) / 1000) * (t1 - t0);
  if (t >= t1 - 500) { goLive(); return; }
  if (!S.replay) S.replay = { t, playing: false, speed: Number($('speed').value) };
  S.replay.t = t;
  S.dirty = true;
  updateReplayBar();
}

// ---------------------------------------------------------------- sound

function ensureAudio() {
  if (!S.audio) {
    const AC = window.AudioContext || window.webkitAudioContext;
    if (AC) S.audio = new AC();
  }
  if (S.audio && S.audio.state === 'suspended') S.audio.resume();
}

function beep(freq, dur) {
  S.beeps++;
  if (!S.soundOn || !S.audio) return;
  const a = S.audio, o = a.createOscillator(), g = a.createGain();
  o.type = 'square'; o.frequency.value = freq;
  g.gain.setValueAtTime(0.0001, a.currentTime);
  g.gain.exponentialRampToValueAtTime(0.25, a.currentTime + 0.01);
  g.gain.exponentialRampToValueAtTime(0.0001, a.currentTime + dur);
  o.connect(g).connect(a.destination);
  o.start(); o.stop(a.currentTime + dur + 0.02);
}

function soundTick() {
  const list = alarms();
  S.soundState = list.some((a) => a.kind === 'alarm') ? 'alarm'
    : list.some((a) => a.kind === 'lost-contact') ? 'lost-contact' : list.length ? 'pre-alert' : null;
  const now = performance.now();
  if (S.soundState === 'alarm' && now - S.lastBeep > 600) { S.lastBeep = now; beep(1040, 0.25); }
  // lost contact: a falling two-tone, as urgent as the alarm and told apart by ear
  if (S.soundState === 'lost-contact' && now - S.lastBeep > 900) {
    S.lastBeep = now; beep(880, 0.2); setTimeout(() => beep(587, 0.3), 250);
  }
  if (S.soundState === 'pre-alert' && now - S.lastBeep > 2000) { S.lastBeep = now; beep(660, 0.15); }
}

// ---------------------------------------------------------------- input

function wireInput() {
  const c = canvas();
  let drag = null;
  c.addEventListener('pointerdown', (e) => {
    ensureAudio();
    if (S.pick) {
      const rect = c.getBoundingClientRect();
      const [east, north] = toWorld(e.clientX - rect.left, e.clientY - rect.top);
      const then = S.pick;
      S.pick = null; c.classList.remove('picking'); $('pick-hint').hidden = true;
      then(east, north);
      S.dirty = true;
      return;
    }
    drag = { x: e.clientX, y: e.clientY, e: S.view.e, n: S.view.n };
    c.setPointerCapture(e.pointerId);
    c.classList.add('dragging');
  });
  c.addEventListener('pointermove', (e) => {
    if (!drag) return;
    if (Math.abs(e.clientX - drag.x) + Math.abs(e.clientY - drag.y) > 3) S.follow = null;
    S.view.e = drag.e - (e.clientX - drag.x) / S.view.scale;
    S.view.n = drag.n + (e.clientY - drag.y) / S.view.scale;
    S.dirty = true;
  });
  const end = () => { drag = null; c.classList.remove('dragging'); };
  c.addEventListener('pointerup', end);
  c.addEventListener('pointercancel', end);
  c.addEventListener('wheel', (e) => {
    e.preventDefault();
    const rect = c.getBoundingClientRect();
    zoomAt(Math.exp(-e.deltaY * 0.0015), e.clientX - rect.left, e.clientY - rect.top);
  }, { passive: false });
  $('zoom-in').onclick = () => zoomAt(1.5);
  $('zoom-out').onclick = () => zoomAt(1 / 1.5);
  $('fit').onclick = fitAll;
  $('floor').onchange = (e) => { S.floor = e.target.value; S.dirty = true; };
  $('hide-other').onchange = (e) => { S.hideOther = e.target.checked; S.dirty = true; };
  $('trail').onchange = (e) => { S.trailS = Number(e.target.value); S.dirty = true; };
  $('sound').onclick = () => { S.soundOn = !S.soundOn; $('sound').textContent = S.soundOn ? 'Sound on' : 'Sound off'; ensureAudio(); };
  $('export-geojson').onclick = () => exportAll('geojson');
  $('export-csv').onclick = () => exportAll('csv');
  $('x-geojson').onclick = () => exportOne('geojson');
  $('x-csv').onclick = () => exportOne('csv');
  $('unfollow').onclick = () => { S.follow = null; };
  $('anchor-form').onsubmit = setAnchor;
  $('a-pick').onclick = () => startPick('Click the plan to set the start point', (east, north) => {
    $('a-north').value = north.toFixed(1); $('a-east').value = east.toFixed(1); $('a-floor').value = shownStorey();
  });
  $('a-at-entrance').onclick = anchorAtEntrance;
  $('building-toggle').onclick = () => { $('building').hidden = !$('building').hidden; };
  $('b-upload').onsubmit = uploadPlan;
  $('b-place').onsubmit = placeByScale;
  $('b-two').onclick = startTwoPoints;
  $('two-points').onsubmit = applyTwoPoints;
  $('b-settings').onsubmit = saveBuilding;
  $('b-floor').onchange = renderBuilding;
  $('e-form').onsubmit = addEntrance;
  $('e-pick').onclick = () => startPick('Click the plan where the entrance is', (east, north) => {
    $('e-north').value = north.toFixed(2); $('e-east').value = east.toFixed(2); $('e-floor').value = shownStorey();
  });
  $('logout').onclick = logout;
  $('play').onclick = play;
  $('live').onclick = goLive;
  $('timebar').oninput = scrub;
  $('speed').onchange = (e) => { if (S.replay) S.replay.speed = Number(e.target.value); updateReplayBar(); };
  new ResizeObserver(resize).observe(c);
}

// ---------------------------------------------------------------- login

async function start(token) {
  S.token = token;
  let views;
  try {
    views = await apiJson('/api/v1/responders');
  } catch (e) {
    S.token = null;
    sessionStorage.removeItem(TOKEN_KEY);
    const err = $('login-error');
    err.textContent = e.status === 401 || e.status === 403 ? 'That is not a commander token.' : `Cannot reach the server: ${e.message}`;
    err.hidden = false;
    $('login').hidden = false;
    return;
  }
  sessionStorage.setItem(TOKEN_KEY, token);
  $('login').hidden = true;
  $('app').hidden = false;
  resize();
  for (const v of views) upsert(v, false);
  loadBuilding();
  connect();
  setTimeout(fitAll, 300);
}

function logout() {
  S.token = null;
  sessionStorage.removeItem(TOKEN_KEY);
  if (S.ws) S.ws.close();
  location.reload();
}

function boot() {
  wireInput();
  $('login-form').addEventListener('submit', (e) => {
    e.preventDefault();
    ensureAudio();
    start($('token').value.trim());
  });
  document.addEventListener('pointerdown', ensureAudio, { once: true });
  const saved = sessionStorage.getItem(TOKEN_KEY);
  if (saved) start(saved);
  setInterval(() => {
    if (S.listDirty) { S.listDirty = false; renderList(); }
    renderBanner();
    soundTick();
  }, 250);
  setInterval(() => { S.dirty = S.listDirty = true; updateReplayBar(); }, 1000);
  setInterval(refresh, 10000);
  requestAnimationFrame(frame);
}

// ---------------------------------------------------------------- test hooks

function injectSynthetic(count = 100, strides = 3600) {
  const now = serverNow();
  let seed = 42;
  const rnd = () => ((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648);
  for (let k = 0; k < count; k++) {
    const name = `sim-${String(k).padStart(3, '0')}`;
    const r = responder(name);
    resetTrail(r);
    r.synthetic = true;
    let e = (rnd() - 0.5) * 160, n = (rnd() - 0.5) * 100, h = Math.floor(rnd() * 4) * Math.PI / 2, run = 0;
    const floor = k % 3;
    for (let i = 0; i < strides; i++) {
      if (run <= 0) { h += (rnd() < 0.5 ? 1 : -1) * Math.PI / 2; run = 5 + Math.floor(rnd() * 40); }
      run--;
      const hh = h + (rnd() - 0.5) * 0.1;
      let ne = e + 0.7 * Math.sin(hh), nn = n + 0.7 * Math.cos(hh);
      if (Math.abs(ne) > 100 || Math.abs(nn) > 70) { h += Math.PI; run = 10; continue; }
      e = ne; n = nn;
      r.tr.push({ north_m: n, east_m: e, up_m: 0, floor }, now - (strides - i) * 1000);
      r.tr.lastSeq = i + 1;
      r.headingRad = hh;
    }
    r.view = { name, status: 'live', motion: 'moving', alarm_acknowledged: false,
      position: { north_m: n, east_m: e, up_m: 0, floor }, session_id: -1 - k,
      last_contact_ms: now, last_stride_ms: now, distance_m: strides * 0.7, strides, last_seq: strides,
      anchor: { north_m: 0, east_m: 0, up_m: 0, rotation_deg: 0, floor: 0 } };
  }
  updateFloors();
  S.dirty = S.listDirty = true;
  return [...S.responders.values()].reduce((s, r) => s + r.tr.len, 0);
}

// A synthetic floor plan of px x px pixels (rooms and corridors) on floor 0, 200 m wide,
// built in the page as an upload's image would be: for the frame-rate benchmark.
async function injectPlan(px = 4000) {
  const c = document.createElement('canvas');
  c.width = px; c.height = px;
  const g = c.getContext('2d');
  g.fillStyle = '#fff'; g.fillRect(0, 0, px, px);
  g.strokeStyle = '#000'; g.lineWidth = Math.max(2, px / 800);
  const room = px / 40;
  for (let i = 0; i <= 40; i++) {
    for (let j = 0; j <= 40; j++) {
      if ((i * 7 + j * 3) % 5 === 0) continue; // doors
      g.strokeRect(i * room, j * room, room, room * 0.9);
    }
  }
  g.font = `${Math.round(room / 4)}px sans-serif`; g.fillStyle = '#333';
  for (let i = 0; i < 40; i += 3) for (let j = 0; j < 40; j += 3) g.fillText(`R${i}.${j}`, i * room + 6, j * room + room / 2);
  const info = { floor: 0, name: 'benchmark plan', media_type: 'image/png', width_px: px, height_px: px, bytes: 0,
    placement: { scale_m_per_px: 200 / px, rotation_deg: 0, origin_east_m: -100, origin_north_m: 100 }, updated_ms: 0 };
  S.plans.set(0, { info, levels: planLevels(c, px, px), version: 0, synthetic: true });
  S.floor = 'all';
  S.dirty = true;
  return { px, levels: S.plans.get(0).levels.length };
}

// Renders `frames` frames of pan and zoom (three octaves each way) and returns the frame
// rate; `opts.noText` / `opts.noTrails` leave labels or trails out, to see what costs.
function benchmark(frames = 180, opts = {}) {
  S.bench = opts;
  return new Promise((resolve) => {
    fitAll();
    const base = Object.assign({}, S.view);
    let k = 0, t0 = 0, worst = 0, last = 0, drawMs = 0;
    const renders0 = layer.renders;
    layer.why = {};
    const step = (now) => {
      if (k === 0) t0 = now; else worst = Math.max(worst, now - last);
      last = now;
      const ph = k / frames;
      S.view.scale = base.scale * Math.pow(2, 3 * Math.sin(ph * Math.PI * 2));
      S.view.e = base.e + 40 * Math.cos(ph * Math.PI * 4);
      S.view.n = base.n + 30 * Math.sin(ph * Math.PI * 4);
      const d0 = performance.now();
      draw(now);
      drawMs += performance.now() - d0;
      if (++k <= frames) { requestAnimationFrame(step); return; }
      const ms = now - t0;
      S.view = base;
      S.bench = null;
      S.dirty = true;
      resolve({ fps: (frames * 1000) / ms, frames, ms, worstFrameMs: worst, drawMs: drawMs / (frames + 1),
        points: [...S.responders.values()].reduce((s, r) => s + r.tr.len, 0), lastFrame: stats,
        trailLayerRenders: layer.renders - renders0, why: Object.assign({}, layer.why) });
    };
    requestAnimationFrame(step);
  });
}

window.__strider = {
  state() {
    return {
      connection: S.conn,
      seq: S.seq,
      reconnects: S.reconnects,
      mode: S.replay ? 'replay' : 'live',
      playing: !!(S.replay && S.replay.playing),
      displayTimeMs: displayTime(),
      view: Object.assign({}, S.view, { width: size.w, height: size.h }),
      banner: !$('banner').hidden,
      bannerText: $('banner').textContent,
      sound: S.soundState,
      beeps: S.beeps,
      follow: S.follow,
      frames: S.frames,
      lastExport: S.lastExport,
      crawlMarks: stats.gaitMarks || 0,
      alarmSeen: Object.assign({}, S.alarmSeen),
      trailLayerRenders: layer.renders,
      list: [...$('list').children].map((li) => li.dataset.name),
      responders: [...S.responders.values()].filter((r) => r.view).map((r) => {
        const v = visible(r);
        const [x, y] = v ? toScreen(v.pos.e, v.pos.n) : [NaN, NaN];
        return { name: r.name, status: r.view.status, motion: r.view.motion, acknowledged: r.view.alarm_acknowledged,
          lostContact: !!r.view.lost_contact, lostContactAcknowledged: !!r.view.lost_contact_acknowledged,
          seenText: document.querySelector(`#list li[data-name='${r.name}'] .meta`)?.textContent ?? '',
          north: r.view.position.north_m, east: r.view.position.east_m, floor: r.view.position.floor,
          trail: r.tr.len, lastSeq: r.tr.lastSeq, shown: !!v, session: r.view.session_id,
          x, y, inView: !!v && x >= 0 && y >= 0 && x <= size.w && y <= size.h };
      }),
    };
  },
  setView(e, n, scale) { S.follow = null; S.view = { e, n, scale }; S.dirty = true; },
  fitAll,
  injectSynthetic,
  benchmark,
  dropSocket() { if (S.ws) S.ws.close(); },
  setTrail(seconds) { S.trailS = seconds; $('trail').value = String(seconds); S.dirty = true; },
  injectPlan,
  building() {
    return {
      storeyHeight: S.building.storey_height_m, geo: S.building.geo,
      entrances: S.building.entrances.map((e) => e.name),
      shownStorey: shownStorey(),
      plans: [...S.plans.values()].map((p) => ({ floor: p.info.floor, name: p.info.name, loaded: !!p.levels,
        placement: p.info.placement, error: p.error || null,
        // building coordinates of the image's corners
        corners: [[0, 0], [p.info.width_px, 0], [p.info.width_px, p.info.height_px], [0, p.info.height_px]]
          .map(([x, y]) => planToBuilding(p.info.placement, x, y)) })),
      overflowX: document.documentElement.scrollWidth - window.innerWidth,
    };
  },
  toScreen(e, n) { return toScreen(e, n); },
};

boot();
