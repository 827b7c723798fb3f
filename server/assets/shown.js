// What the plan shows: the floor filter (and whether other floors are hidden), how much
// trail, which responder is selected; so which part of each trail and which marker is
// visible at the time shown, and whose storey's plan is drawn. Owns those choices and the
// header's floor, hide-other and trail controls.

import { $ } from './dom.js';
import { all, find } from './responders.js';
import { planFloors, storeyName } from './building.js';
import { displayTime, replayTime, replaying } from './replay.js';
import { redrawPlan } from './redraw.js';

let floor = 'all'; // 'all', or a storey number as a string
let hideOther = false;
let trailS = 900; // seconds of trail; 0: all of it, -1: none
let selected = null;

/** The floor filter: 'all', or a storey number as a string. */
export const floorFilter = () => floor;

/** The selected responder's name, or null. */
export const selectedName = () => selected;

/** Seconds of trail shown: 0 all of it, -1 none. */
export const trailSeconds = () => trailS;

/** Selects the responder called `name`. */
export function setSelected(name) { selected = name; }

/** Filters to `value` ('all' or a storey) without touching the header. */
export function setFloor(value) {
  floor = value;
  redrawPlan();
}

/** Filters to storey `f`, and the header's floor choice says so. */
export function showFloor(f) {
  floor = String(f);
  updateFloors();
  $('floor').value = floor;
  redrawPlan();
}

/** Shows `seconds` of trail (0: all, -1: none), and the header's choice says so. */
export function setTrail(seconds) {
  trailS = seconds;
  $('trail').value = String(seconds);
  redrawPlan();
}

/** The choices the trail layer depends on, as a string that changes when one does. */
export const shownKey = () => `${floor}|${hideOther}|${trailS}|${selected}`;

/**
 * What of `r` is shown at the time shown: null, or its position ({ e, n, floor }), the
 * trail's index range [i0, i1) and whether it is on another floor than the filter's.
 */
export function visible(r) {
  if (!r.view && !r.synthetic) return null;
  const tr = r.tr;
  let pos, i1;
  if (replaying()) {
    i1 = tr.upper(replayTime());
    if (i1 === 0) return null;
    pos = { e: tr.e[i1 - 1], n: tr.n[i1 - 1], floor: tr.f[i1 - 1] };
  } else {
    i1 = tr.len;
    const p = r.view.position;
    pos = { e: p.east_m, n: p.north_m, floor: p.floor };
  }
  let i0 = 0;
  if (trailS > 0) i0 = tr.upper(displayTime() - trailS * 1000 - 1e-3);
  i0 = Math.max(0, Math.min(i0, i1 - 1));
  if (trailS < 0) i0 = i1;
  const other = floor !== 'all' && pos.floor !== Number(floor);
  if (other && hideOther) return null;
  return { pos, i0, i1, other };
}

/**
 * The storey whose plan is drawn: the one the floor filter shows, else the selected
 * responder's, else the lowest with a plan.
 */
export function shownStorey() {
  if (floor !== 'all') return Number(floor);
  const r = selected && find(selected);
  if (r && r.view) return r.view.position.floor;
  const floors = planFloors().sort((a, b) => a - b);
  return floors.length ? (floors.includes(0) ? 0 : floors[0]) : 0;
}

/** The floor choice offers every storey a responder is on or a plan is of, in order, by name. */
export function updateFloors() {
  const sel = $('floor');
  const have = new Set([...sel.options].map((o) => o.value));
  const floors = new Set();
  for (const r of all()) if (r.view) floors.add(String(r.view.position.floor));
  for (const f of planFloors()) floors.add(String(f));
  for (const o of [...sel.options].slice(1)) o.textContent = storeyName(Number(o.value));
  let added = false;
  for (const f of floors) if (!have.has(f)) { const o = document.createElement('option'); o.value = f; o.textContent = storeyName(Number(f)); sel.append(o); added = true; }
  if (added) {
    const opts = [...sel.options].slice(1).sort((a, b) => Number(a.value) - Number(b.value));
    for (const o of opts) sel.append(o);
  }
}

/** The header's floor, hide-other and trail controls. */
export function wireFilters() {
  $('floor').onchange = (e) => { floor = e.target.value; redrawPlan(); };
  $('hide-other').onchange = (e) => { hideOther = e.target.checked; redrawPlan(); };
  $('trail').onchange = (e) => { trailS = Number(e.target.value); redrawPlan(); };
}
