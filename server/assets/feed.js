// The live feed: a WebSocket to this server that resumes with `since` after a drop (backing
// off from 0.5 s to 5 s), its messages applied to the responders and the building, and the
// ten-second poll of the responder list that repairs whatever a message missed. Owns the
// socket, the last sequence number, the connection state and the count of reconnects.

import { $ } from './dom.js';
import { apiJson, hasToken, liveUrl } from './api.js';
import { heardAt } from './clock.js';
import { trailsChanged } from './trail.js';
import { applyPosition, find, loadHistory, resetCurrent, upsert } from './responders.js';
import { selectedName, updateFloors } from './shown.js';
import { fillAnchorForm } from './sidebar.js';
import { refreshBuilding } from './building-panel.js';
import { redrawAll } from './redraw.js';

let seq = null;
let ws = null;
let conn = 'off';
let backoff = 500;
let reconnects = 0;

/** The feed's state: 'on', 'wait' (connecting) or 'off'. */
export const connection = () => conn;

/** The last message's sequence number, or null before the first. */
export const lastSeq = () => seq;

/** How often the feed reconnected after a drop. */
export const reconnectCount = () => reconnects;

function onMessage(m) {
  if (m.type === 'snapshot') {
    seq = m.seq;
    for (const v of m.responders) upsert(v, false);
    updateFloors();
    return;
  }
  if (seq !== null && m.seq <= seq) return;
  seq = m.seq;
  switch (m.type) {
    case 'session': upsert(m.responder, true); updateFloors(); break;
    case 'position': {
      const r = find(m.responder);
      if (!r || !r.view || r.view.session_id !== m.session_id) break;
      heardAt(m.received_ms);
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
      const r = find(m.responder);
      if (!r || !r.view) break;
      if (r.view.status !== m.status) trailsChanged();
      Object.assign(r.view, { status: m.status, motion: m.motion, alarm_acknowledged: m.alarm_acknowledged,
        lost_contact: !!m.lost_contact, lost_contact_acknowledged: !!m.lost_contact_acknowledged });
      break;
    }
    case 'alarm': break; // the status message carries the state
    case 'anchor': {
      const r = find(m.responder);
      if (!r || !r.view || r.view.session_id !== m.session_id) break;
      r.view.anchor = m.anchor; r.view.position = m.position;
      if (selectedName() === r.name) fillAnchorForm(r.view.anchor);
      resetCurrent(r);
      loadHistory(r);
      break;
    }
    case 'building': refreshBuilding(); break;
    default: break;
  }
  redrawAll();
}

function setConn(state) {
  conn = state;
  const el = $('conn');
  el.className = `conn conn-${state}`;
  $('conn-text').textContent = state === 'on' ? 'live' : state === 'wait' ? 'connecting…' : 'offline';
}

/** Opens the feed (resuming after the last message seen), if there is a token. */
export function connect() {
  if (!hasToken()) return;
  setConn('wait');
  const socket = new WebSocket(liveUrl(seq));
  ws = socket;
  socket.onopen = () => { setConn('on'); backoff = 500; };
  socket.onmessage = (e) => { try { onMessage(JSON.parse(e.data)); } catch (err) { console.warn(err); } };
  socket.onclose = () => {
    if (ws !== socket) return;
    ws = null;
    setConn('off');
    if (!hasToken()) return;
    reconnects++;
    setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 5000);
  };
}

/** Closes the socket; it reconnects unless the token is gone. */
export function closeFeed() {
  if (ws) ws.close();
}

/** Polls the responder list and repairs what the feed missed; a 401 calls `onUnauthorized`. */
export async function refresh(onUnauthorized) {
  if (!hasToken()) return;
  try {
    const views = await apiJson('/api/v1/responders');
    for (const v of views) {
      const r = find(v.name);
      if (!r || !r.view || r.view.session_id !== v.session_id || v.last_seq > r.tr.lastSeq) upsert(v, false);
      else {
        if (r.view.status !== v.status) trailsChanged();
        Object.assign(r.view, { last_contact_ms: v.last_contact_ms, status: v.status, motion: v.motion,
        alarm_acknowledged: v.alarm_acknowledged, lost_contact: v.lost_contact,
        lost_contact_acknowledged: v.lost_contact_acknowledged, distance_m: v.distance_m, strides: v.strides, gait: v.gait });
      }
    }
    updateFloors();
    redrawAll();
  } catch (e) {
    if (e.status === 401) onUnauthorized();
  }
}
