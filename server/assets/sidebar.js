// The side panel's responders: the list (most urgent first, each with status, gait, when
// last heard, distance and time since start), selecting one (and following it), and the
// selected one's detail with its anchor form (typed, picked on the plan, or an entrance).
// Owns no state of its own: the selection is what is shown, the list is the page's.

import { $, say } from './dom.js';
import { api } from './api.js';
import { ago, fmtDuration, serverNow } from './clock.js';
import { find, sorted } from './responders.js';
import { storeyName } from './building.js';
import { selectedName, setSelected, shownStorey } from './shown.js';
import { followResponder, startPick, unfollow } from './view.js';
import { redrawAll } from './redraw.js';

/** A status as the list and the plan word it. */
const STATUS_WORDS = { live: 'live', stale: 'stale', lost: 'lost contact', 'signed-off': 'signed off' };

/** How a responder moves, as the latest stride's motion class says it. */
const GAIT_WORDS = { walk: 'walking', run: 'running', crawl: 'crawling', shuffle: 'shuffling', stairs: 'on stairs' };

/** The selected responder, if the server told of it. */
function selectedResponder() {
  const name = selectedName();
  const r = name && find(name);
  return r && r.view ? r : null;
}

/** The list shows every responder in order, and the detail the selected one. */
export function renderList() {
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
    li.className = `st-${v.status} m-${v.motion}${v.lost_contact ? ' lost-contact' : ''}${selectedName() === r.name ? ' sel' : ''}`;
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
  for (const li of [...ol.children]) if (!find(li.dataset.name)?.view) li.remove();
  renderDetail();
}

/** Selects the responder called `name` (and, with `follow`, the view follows it). */
export function select(name, follow) {
  setSelected(name);
  if (follow) followResponder(name);
  const r = find(name);
  if (r && r.view) {
    fillAnchorForm(r.view.anchor);
    $('a-msg').textContent = '';
  }
  redrawAll();
}

/** The anchor form shows anchor `a`. */
export function fillAnchorForm(a) {
  $('a-north').value = +a.north_m.toFixed(3); $('a-east').value = +a.east_m.toFixed(3); $('a-up').value = +a.up_m.toFixed(3);
  $('a-rot').value = +a.rotation_deg.toFixed(3); $('a-floor').value = a.floor;
}

function renderDetail() {
  const r = selectedResponder();
  $('detail').hidden = !r;
  if (!r) return;
  const v = r.view;
  $('detail-name').textContent = r.name;
  const gait = v.gait ? ` · ${GAIT_WORDS[v.gait] || v.gait}` : '';
  $('detail-info').textContent = `session ${v.session_id} · ${STATUS_WORDS[v.status] || v.status}, ${v.motion}${gait} · N ${v.position.north_m.toFixed(1)} m E ${v.position.east_m.toFixed(1)} m · ${storeyName(v.position.floor)}`;
}

async function setAnchor(ev) {
  ev.preventDefault();
  const r = selectedResponder();
  if (!r) return;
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

async function anchorAtEntrance() {
  const r = selectedResponder();
  const name = $('a-entrance').value;
  if (!r || !name) { say('a-msg', 'choose an entrance'); return; }
  try {
    await api(`/api/v1/sessions/${r.view.session_id}/anchor`, {
      method: 'PUT', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ entrance: name }),
    });
    say('a-msg', `anchored at ${name}`);
  } catch (e) { say('a-msg', e.message); }
}

/** The detail's controls: stop following, the anchor form, its pick and its entrance. */
export function wireSidebar() {
  $('unfollow').onclick = () => { unfollow(); };
  $('anchor-form').onsubmit = setAnchor;
  $('a-pick').onclick = () => startPick('Click the plan to set the start point', (east, north) => {
    $('a-north').value = north.toFixed(1); $('a-east').value = east.toFixed(1); $('a-floor').value = shownStorey();
  });
  $('a-at-entrance').onclick = anchorAtEntrance;
}
