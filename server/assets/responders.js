// Every responder the page knows: the server's view of each (status, position, anchor),
// its colour and heading on the plan, and its trail over every session, loaded from the
// track API and extended by live positions in stride order. Owns the registry; touches no
// element of the page.

import { apiJson, enc } from './api.js';
import { Trail } from './trail.js';
import { redrawAll } from './redraw.js';

const COLORS = ['#4aa3ff', '#3ccf6e', '#ff7ad9', '#ffd23f', '#8f7bff', '#29e0d0', '#ff9950',
  '#b5e853', '#f25f5c', '#70c1ff', '#e0a3ff', '#c2b280'];

const responders = new Map();
let colorIndex = 0;

/** The responder called `name`, if known. */
export const find = (name) => responders.get(name);

/** Every known responder, in the order first seen. */
export const all = () => responders.values();

/** The responder called `name`, made (with the next colour and an empty trail) if new. */
export function responder(name) {
  let r = responders.get(name);
  if (!r) {
    r = { name, view: null, color: COLORS[colorIndex++ % COLORS.length], tr: new Trail(),
      paths: new Map(), loading: false, pending: [], gen: 0, synthetic: false, headingRad: 0,
      base: 0, pastLoaded: false };
    responders.set(name, r);
  }
  return r;
}

/** Forgets `r`'s whole trail (every session's). */
export function resetTrail(r) {
  r.tr.clear();
  r.paths.clear();
  r.pending = [];
  r.gen++;
  r.base = 0;
  r.pastLoaded = false;
}

/** The current session's points go again (its anchor changed); earlier sessions' stay. */
export function resetCurrent(r) {
  r.tr.truncate(r.base);
  r.paths.clear();
  r.pending = [];
  r.gen++;
}

/**
 * Takes the server's `view` of a responder (from a snapshot, a poll, or, `fromSession`, a
 * session message) and loads whatever of its trail that makes missing.
 */
export function upsert(view, fromSession) {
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
  redrawAll();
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

/**
 * Loads what the trail lacks: on first sight every earlier session of the responder (the
 * trail and the replay span them all), then the current session after its last point.
 */
export async function loadHistory(r) {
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
  r.tr.touch();
  const pending = r.pending.sort((a, b) => a.stride_seq - b.stride_seq);
  r.pending = [];
  for (const m of pending) applyPosition(r, m);
  redrawAll();
}

/** A live position message for `r`: appended in order, held while a load runs, a gap reloads. */
export function applyPosition(r, m) {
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

function rank(r) {
  const v = r.view;
  if (!v) return 5;
  if (v.motion === 'alarm' || v.lost_contact) return 0;
  if (v.motion === 'pre-alert') return 1;
  if (v.status === 'stale') return 2;
  if (v.status === 'signed-off') return 4;
  return 3;
}

/** Responders the server told of, most urgent first, then by name. */
export function sorted() {
  return [...responders.values()].filter((r) => r.view)
    .sort((a, b) => rank(a) - rank(b) || (a.name < b.name ? -1 : a.name > b.name ? 1 : 0));
}
