// The map view: the plan canvas's size, the projection between building metres (x = east,
// y = north) and CSS pixels, pan (drag), zoom (wheel, buttons), fit-all, following a
// responder, and what a click on the plan does next (a pick). Owns the view
// ({ e, n: centre, m; scale: CSS px per metre }), the size, the followed name and the pick.

import { $ } from './dom.js';
import { all, find } from './responders.js';
import { visible } from './shown.js';
import { redrawPlan } from './redraw.js';

const canvas = () => $('plan');
let view = { e: 0, n: 0, scale: 8 };
let size = Object.freeze({ w: 800, h: 600, dpr: 1 });
let follow = null;
let pick = null; // (east, north) => void

/** The view now: { e, n, scale }, a copy. */
export const viewNow = () => ({ e: view.e, n: view.n, scale: view.scale });

/** The canvas in CSS pixels and its device pixel ratio: { w, h, dpr }. */
export const viewSize = () => size;

/** Building (e, n) (m) to [x, y] CSS pixels on the canvas. */
export const toScreen = (e, n) => [size.w / 2 + (e - view.e) * view.scale, size.h / 2 - (n - view.n) * view.scale];

/** CSS pixels (x, y) on the canvas to building [e, n] (m). */
export const toWorld = (x, y) => [view.e + (x - size.w / 2) / view.scale, view.n - (y - size.h / 2) / view.scale];

/** Centres the view on (e, n) at `scale` CSS px per metre. */
export function setView(e, n, scale) {
  view = { e, n, scale };
  redrawPlan();
}

/** The canvas takes its laid-out size, in device pixels. */
export function resize() {
  const c = canvas();
  const rect = c.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  size = Object.freeze({ w: Math.max(1, rect.width), h: Math.max(1, rect.height), dpr });
  c.width = Math.round(size.w * dpr);
  c.height = Math.round(size.h * dpr);
  redrawPlan();
}

/** The followed responder's name, or null. */
export const following = () => follow;

/** The view follows the responder called `name`. */
export function followResponder(name) { follow = name; }

/** The view stays where it is. */
export function unfollow() { follow = null; }

/** An animation frame: the view centres on the followed responder where it is shown. */
export function trackFollowed() {
  if (!follow) return;
  const r = find(follow);
  const v = r && visible(r);
  if (v) { view.e = v.pos.e; view.n = v.pos.n; }
}

/** Zooms by `factor` about CSS pixel (x, y), the centre by default. */
export function zoomAt(factor, x = size.w / 2, y = size.h / 2) {
  const [e, n] = toWorld(x, y);
  view.scale = Math.min(400, Math.max(0.02, view.scale * factor));
  const [e2, n2] = toWorld(x, y);
  view.e += e - e2; view.n += n - n2;
  redrawPlan();
}

/** Every shown marker and trail in view, and no more following. */
export function fitAll() {
  let minE = Infinity, minN = Infinity, maxE = -Infinity, maxN = -Infinity;
  for (const r of all()) {
    const v = visible(r);
    if (!v) continue;
    const tr = r.tr;
    const pts = [[v.pos.e, v.pos.n]];
    for (let i = v.i0; i < v.i1; i++) pts.push([tr.e[i], tr.n[i]]);
    for (const [e, n] of pts) { minE = Math.min(minE, e); maxE = Math.max(maxE, e); minN = Math.min(minN, n); maxN = Math.max(maxN, n); }
  }
  follow = null;
  if (minE === Infinity) { view = { e: 0, n: 0, scale: 8 }; redrawPlan(); return; }
  const pad = 60;
  const sw = (size.w - 2 * pad) / Math.max(maxE - minE, 1), sh = (size.h - 2 * pad) / Math.max(maxN - minN, 1);
  view = { e: (minE + maxE) / 2, n: (minN + maxN) / 2, scale: Math.min(400, Math.max(0.02, Math.min(sw, sh, 60))) };
  redrawPlan();
}

/** The next click on the plan is a pick: `hint` shows, and `then(east, north)` gets the point. */
export function startPick(hint, then) {
  pick = then;
  canvas().classList.add('picking');
  $('pick-hint').textContent = hint;
  $('pick-hint').hidden = false;
}

/** Drag to pan, wheel and buttons to zoom, fit-all, picks, and the canvas following its box. */
export function wireView() {
  const c = canvas();
  let drag = null;
  c.addEventListener('pointerdown', (e) => {
    if (pick) {
      const rect = c.getBoundingClientRect();
      const [east, north] = toWorld(e.clientX - rect.left, e.clientY - rect.top);
      const then = pick;
      pick = null; c.classList.remove('picking'); $('pick-hint').hidden = true;
      then(east, north);
      redrawPlan();
      return;
    }
    drag = { x: e.clientX, y: e.clientY, e: view.e, n: view.n };
    c.setPointerCapture(e.pointerId);
    c.classList.add('dragging');
  });
  c.addEventListener('pointermove', (e) => {
    if (!drag) return;
    if (Math.abs(e.clientX - drag.x) + Math.abs(e.clientY - drag.y) > 3) follow = null;
    view.e = drag.e - (e.clientX - drag.x) / view.scale;
    view.n = drag.n + (e.clientY - drag.y) / view.scale;
    redrawPlan();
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
  new ResizeObserver(resize).observe(c);
}
