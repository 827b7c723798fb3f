// The trails on the plan: stroked from cached, decimated chunks into a layer canvas that
// is reused, shifted and scaled, while the view moves. Owns the layer, what it was drawn
// for, and the counts of the last stroke (the benchmark and the tests read them).
//
// The layer is a fifth larger than the plan on every side: stroking hundreds of
// thousands of points is what costs, copying a bitmap does not. It is drawn again when
// what it shows changed (floor, trail length, selection, status), when the view left what
// it covers or zoomed by more than a third, when new points arrived and it is older than
// 250 ms (the markers are always current), and once the view stops moving (to be sharp).

import { CHUNK, chunkPath, trailsVersion } from './trail.js';
import { viewNow, viewSize } from './view.js';
import { displayTime, replayTime, replaying } from './replay.js';
import { selectedName, shownKey, trailSeconds } from './shown.js';
import { redrawPlan } from './redraw.js';

const LAYER_MARGIN = 0.2;
const layer = { canvas: null, view: null, key: '', data: -1, at: 0, w: 0, h: 0, renders: 0, why: {}, movedAt: 0 };
let lastView = null;
let stats = { vertices: 0, chunks: 0 };

/** Vertices and chunks the layer's last drawing stroked. */
export const strokeStats = () => stats;

/** How often the layer was drawn, and why (by reason) since `resetWhy`. */
export const layerStats = () => ({ renders: layer.renders, why: Object.assign({}, layer.why) });

/** Starts counting the reasons afresh. */
export function resetWhy() { layer.why = {}; }

// Strokes the trails of `shown` into `g` for a view (centre e, n; scale px per metre) over
// a w x h CSS-pixel area at `dpr` device pixels per CSS pixel.
function strokeTrails(g, shown, view, w, h, dpr) {
  const s = view.scale;
  const z = Math.floor(Math.log2(s));
  const e0 = view.e - w / 2 / s, e1 = view.e + w / 2 / s, n0 = view.n - h / 2 / s, n1 = view.n + h / 2 / s;
  g.setTransform(dpr * s, 0, 0, -dpr * s, dpr * (w / 2 - view.e * s), dpr * (h / 2 + view.n * s));
  g.lineJoin = 'bevel';
  stats = { vertices: 0, chunks: 0 };
  const selected = selectedName(), replay = replaying();
  for (const [r, v] of shown) {
    if (v.i1 - v.i0 < 2) continue;
    const st = r.view ? r.view.status : 'live';
    g.strokeStyle = st === 'live' || replay ? r.color : '#7a838c';
    g.globalAlpha = v.other ? 0.18 : 1;
    // one device pixel: Skia's hairline path, several times cheaper than wide strokes
    g.lineWidth = (r.name === selected ? 2.5 : 1) / (s * dpr);
    for (let a = v.i0; a < v.i1 - 1; a = (Math.floor(a / CHUNK) + 1) * CHUNK) {
      const b = Math.min(v.i1 - 1, (Math.floor(a / CHUNK) + 1) * CHUNK);
      const c = chunkPath(r.tr, r.paths, z, a, b);
      if (c.maxE < e0 || c.minE > e1 || c.maxN < n0 || c.minN > n1) continue;
      g.stroke(c.path);
      stats.chunks++;
      stats.vertices += c.vertices;
    }
  }
  g.globalAlpha = 1;
  g.setTransform(1, 0, 0, 1, 0, 0);
}

function trailsKey(size) {
  return `${shownKey()}|${replaying() ? 'replay' : 'live'}|${size.w}x${size.h}@${size.dpr}`;
}

/**
 * Draws the trails of `shown` ([responder, visible] pairs) onto `ctx` at frame time `now`
 * (ms): the layer as it is, shifted and scaled, or drawn again first.
 */
export function drawTrails(ctx, shown, now) {
  const size = viewSize();
  const { w, h, dpr } = size;
  const v = viewNow();
  if (!lastView || lastView.e !== v.e || lastView.n !== v.n || lastView.scale !== v.scale) layer.movedAt = now;
  lastView = v;
  // the view is moving while it changed within the last 120 ms
  const moving = now - layer.movedAt < 120;
  const key = trailsKey(size);
  const trailS = trailSeconds();
  const dataKey = `${trailsVersion()}|${replaying() ? replayTime() : ''}|${trailS > 0 ? Math.floor(displayTime() / 1000) : ''}`;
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
    const stale = newData && now - layer.at > (replaying() ? 100 : 250);
    // at rest, a shifted or scaled layer is drawn again, sharp
    fresh = covers && r > 0.75 && r < 1.33 && !stale && (moving || sameView);
    if (!fresh) {
      const why = !covers ? 'cover' : !(r > 0.75 && r < 1.33) ? 'zoom' : stale ? 'data' : 'rest';
      layer.why[why] = (layer.why[why] || 0) + 1;
    }
    if (fresh) placed = { dx, dy, r };
    // new points wait at most 250 ms: come back for them
    if (fresh && newData) redrawPlan();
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
  if (placed.r !== 1 || placed.dx !== dpr * (w / 2) - layer.w / 2 || placed.dy !== dpr * (h / 2) - layer.h / 2) redrawPlan();
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.imageSmoothingEnabled = placed.r !== 1;
  ctx.drawImage(layer.canvas, placed.dx, placed.dy, layer.w * placed.r, layer.h * placed.r);
  ctx.imageSmoothingEnabled = true;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
}
