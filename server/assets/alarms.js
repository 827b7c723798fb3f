// Alarms: the unacknowledged PASS alarms, pre-alerts and lost contacts, most urgent first;
// the banner that shows them with Acknowledge and Show; and the sound each kind makes.
// Owns when each alarm's banner first showed, which alarms the banner shows, and the
// sound state and the time of its last beep.

import { $ } from './dom.js';
import { api, enc } from './api.js';
import { ago } from './clock.js';
import { find, sorted } from './responders.js';
import { beep } from './sound.js';
import { select } from './sidebar.js';
import { redrawAll } from './redraw.js';

const alarmSeen = {}; // 'name:kind' -> when its banner first showed (ms, this browser's clock)
let bannerKey = '';
let soundState = null;
let lastBeep = 0;

/** When each alarm's banner first showed, by 'name:kind' (ms, this browser's clock): a copy. */
export const seen = () => Object.assign({}, alarmSeen);

/** What the alarm sound is sounding: 'alarm', 'lost-contact', 'pre-alert' or null. */
export const sounding = () => soundState;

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

// What a banner line says: a lost contact counts its seconds.
function bannerText(r, kind) {
  return kind === 'alarm' ? `ALARM — ${r.name} motionless`
    : kind === 'lost-contact' ? `LOST CONTACT — ${r.name}, last heard ${ago(r.view.last_contact_ms)}`
      : `Pre-alert — ${r.name} not moving`;
}

/**
 * The banner shows every unacknowledged alarm. Its lines are built again only when which
 * alarms show changes; the seconds of a lost contact tick in place, so a click on a
 * line's button is never lost to a rebuild.
 */
export function renderBanner() {
  const list = alarms();
  for (const { r, kind } of list) {
    const k = `${r.name}:${kind}`;
    if (!alarmSeen[k]) alarmSeen[k] = Date.now();
  }
  for (const k of Object.keys(alarmSeen)) if (!list.some(({ r, kind }) => `${r.name}:${kind}` === k)) delete alarmSeen[k];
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
    const r = find(name);
    if (r && r.view) r.view[contact ? 'lost_contact_acknowledged' : 'alarm_acknowledged'] = true;
  } catch (e) {
    console.warn('ack', e.message);
  }
  redrawAll();
  renderBanner();
}

/** A quarter-second tick: the most urgent alarm's sound, at its pace. */
export function soundTick() {
  const list = alarms();
  soundState = list.some((a) => a.kind === 'alarm') ? 'alarm'
    : list.some((a) => a.kind === 'lost-contact') ? 'lost-contact' : list.length ? 'pre-alert' : null;
  const now = performance.now();
  if (soundState === 'alarm' && now - lastBeep > 600) { lastBeep = now; beep(1040, 0.25); }
  // lost contact: a falling two-tone, as urgent as the alarm and told apart by ear
  if (soundState === 'lost-contact' && now - lastBeep > 900) {
    lastBeep = now; beep(880, 0.2); setTimeout(() => beep(587, 0.3), 250);
  }
  if (soundState === 'pre-alert' && now - lastBeep > 2000) { lastBeep = now; beep(660, 0.15); }
}
