// The plan canvas, frame by frame: the grid, the storey's plan and the entrances, the
// trails (their layer), gait marks along them, a marker per responder (heading, status,
// alarm rings, label), the scale bar, north and the legend. Drawn on an animation frame
// when something changed or something moves (a playing replay, a followed responder, an
// alarm's ring). Owns the 2D context, the frame count, the last frame's gait-mark count
// and the benchmark's options.

import { $ } from './dom.js';
import { ago } from './clock.js';
import { all } from './responders.js';
import { drawEntrances, drawPlan, hasPlans, storeyName } from './building.js';
import { advance, playing, replaying } from './replay.js';
import { floorFilter, selectedName, shownStorey, visible } from './shown.js';
import { following, toScreen, toWorld, trackFollowed, viewNow, viewSize } from './view.js';
import { drawTrails } from './trail-layer.js';
import { takePlan } from './redraw.js';

let ctx = null;
let frames = 0;
let gaitMarks = 0;
let bench = null; // { noText, noTrails } while the benchmark draws its own frames

/** Frames drawn so far. */
export const frameCount = () => frames;

/** Crawl marks the last frame drew. */
export const crawlMarks = () => gaitMarks;

/** The benchmark draws the frames (with `opts`), or, with null, the frame loop again. */
export function setBench(opts) { bench = opts; }

function niceStep(target) {
  const p = Math.pow(10, Math.floor(Math.log10(target)));
  for (const m of [1, 2, 5, 10]) if (m * p >= target) return m * p;
  return 10 * p;
}

function drawGrid(size, s) {
  const { w, h } = size;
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

function drawScaleAndNorth(size, s) {
  const { w, h } = size;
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
  if (s >= 3) {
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

function drawMarker(r, v, now, size) {
  const [x, y] = toScreen(v.pos.e, v.pos.n);
  if (x < -60 || y < -60 || x > size.w + 60 || y > size.h + 60) return;
  const view = r.view || { status: 'live', motion: 'moving', alarm_acknowledged: false };
  const replay = replaying();
  const status = replay ? 'live' : view.status;
  const motion = replay ? 'moving' : view.motion;
  ctx.globalAlpha = v.other ? 0.3 : 1;
  const lostAlarm = !replay && view.lost_contact;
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
    ctx.strokeStyle = selectedName() === r.name ? '#fff' : '#101418'; ctx.lineWidth = 2; ctx.stroke();
  }
  ctx.fillStyle = status === 'live' ? '#e8edf2' : '#9aa4ad';
  let label = r.name;
  if (hasPlans() || floorFilter() === 'all') label += ` · ${storeyName(v.pos.floor)}`;
  if (status === 'stale') label += ` · ${ago(view.last_contact_ms)}`;
  if (status === 'lost') label += ` · LOST CONTACT ${ago(view.last_contact_ms)}`;
  if (status === 'signed-off') label += ' · signed off';
  if (!(bench && bench.noText)) ctx.fillText(label, x + 11, y - 9);
  ctx.globalAlpha = 1;
}

// Crawling and running marked along the trails (crawl: orange squares; run: small bars
// across the trail), when zoomed in far enough to tell points apart.
function drawGaitMarks(shown, size, s) {
  gaitMarks = 0;
  if (s < 3) return;
  const [e0, n1] = toWorld(0, 0), [e1, n0] = toWorld(size.w, size.h);
  let budget = 6000;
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
      if (g === 3) gaitMarks++;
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

/** Draws the whole plan for frame time `now` (ms). */
export function draw(now) {
  if (!ctx) ctx = $('plan').getContext('2d');
  const size = viewSize(), view = viewNow();
  const { w, h, dpr } = size;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.fillStyle = '#101418';
  ctx.fillRect(0, 0, w, h);
  drawGrid(size, view.scale);
  const storey = shownStorey();
  drawPlan(ctx, storey, view, size);
  drawEntrances(ctx, storey, toScreen, size);
  const shown = [];
  for (const r of all()) { const v = visible(r); if (v) shown.push([r, v]); }
  if (!(bench && bench.noTrails)) {
    drawTrails(ctx, shown, now);
    drawGaitMarks(shown, size, view.scale);
  }
  ctx.font = '600 12px system-ui, sans-serif';
  for (const [r, v] of shown) if (v.other) drawMarker(r, v, now, size);
  for (const [r, v] of shown) if (!v.other) drawMarker(r, v, now, size);
  drawScaleAndNorth(size, view.scale);
  frames++;
}

function animating() {
  if (playing()) return true;
  if (following()) return true;
  for (const r of all()) if (r.view && ((r.view.motion !== 'moving' && r.view.status === 'live') || r.view.lost_contact)) return true;
  return false;
}

function frame(now) {
  if (bench) { requestAnimationFrame(frame); return; } // the benchmark draws its own frames
  advance(now);
  trackFollowed();
  if (takePlan() || animating()) draw(now);
  requestAnimationFrame(frame);
}

/** Starts the frame loop. */
export function startFrames() { requestAnimationFrame(frame); }
