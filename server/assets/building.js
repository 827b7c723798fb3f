// The building as the server has it: storey height, place on the earth, entrances, and a
// floor plan per storey, each plan's image rasterised into levels (halved until small) for
// drawing at any zoom; plan pixels to building metres and back; and drawing a storey's
// plan and the entrances on the canvas, for the view and storey the caller gives. Owns the
// building and the plans; touches no element of the page.

import { api, apiJson, hasToken } from './api.js';
import { redrawPlan } from './redraw.js';

let building = { storey_height_m: 3, geo: null, plans: [], entrances: [] };
const plans = new Map(); // floor -> { info, levels: [canvas, ...] (each half the last), version }

/** The building as last fetched: `storey_height_m`, `geo`, `plans`, `entrances`. */
export const current = () => building;

/** The plan of storey `floor` ({ info, levels, version, error? }), if any. */
export const plan = (floor) => plans.get(floor);

/** Every storey with a plan. */
export const planFloors = () => [...plans.keys()];

/** Every plan. */
export const allPlans = () => plans.values();

/** Whether any storey has a plan. */
export const hasPlans = () => plans.size > 0;

/** Puts a plan made in the page (the benchmark's) on storey `floor`. */
export function addPlan(floor, entry) { plans.set(floor, entry); }

/** A storey's name: its plan's, else "floor N". */
export function storeyName(floor) {
  const p = plans.get(floor);
  return p && p.info.name ? p.info.name : `floor ${floor}`;
}

/**
 * Fetches the building and starts loading every plan image that changed; false (and
 * nothing changed) when there is no token or the fetch failed.
 */
export async function fetchBuilding() {
  if (!hasToken()) return false;
  try {
    building = await apiJson('/api/v1/building');
  } catch (e) {
    console.warn('building', e.message);
    return false;
  }
  const floors = new Set(building.plans.map((p) => p.floor));
  for (const f of [...plans.keys()]) if (!floors.has(f) && !plans.get(f).synthetic) plans.delete(f);
  for (const info of building.plans) {
    const have = plans.get(info.floor);
    if (have && have.info.updated_ms === info.updated_ms && have.info.media_type === info.media_type) {
      have.info = info;
      continue;
    }
    const entry = { info, levels: null, version: info.updated_ms };
    plans.set(info.floor, entry);
    loadPlanImage(entry);
  }
  return true;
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
    redrawPlan();
  } catch (e) {
    console.warn('plan', floor, e.message);
    entry.error = e.message;
  }
}

/** `source` (w x h px) inverted onto a canvas, then halved until no side exceeds 256 px. */
export function planLevels(source, w, h) {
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

/** Pixel (x, y) of a plan placed by `pl` to building [east, north] (m). */
export function planToBuilding(pl, x, y) {
  const r = (pl.rotation_deg * Math.PI) / 180, c = Math.cos(r), sn = Math.sin(r), k = pl.scale_m_per_px;
  return [pl.origin_east_m + k * (x * c - y * sn), pl.origin_north_m - k * (x * sn + y * c)];
}

/** Building (east, north) (m) to [x, y], the pixel of a plan placed by `pl`. */
export function buildingToPlan(pl, east, north) {
  const r = (pl.rotation_deg * Math.PI) / 180, c = Math.cos(r), sn = Math.sin(r), k = pl.scale_m_per_px;
  const de = east - pl.origin_east_m, dn = north - pl.origin_north_m;
  return [(c * de - sn * dn) / k, (-sn * de - c * dn) / k];
}

/**
 * Draws storey `storey`'s plan, if loaded, into `ctx` for `view` ({ e, n, scale: CSS px
 * per metre }) over `size` ({ w, h, dpr }); leaves the transform at CSS pixels.
 */
export function drawPlan(ctx, storey, view, size) {
  const entry = plans.get(storey);
  if (!entry || !entry.levels) return;
  const { dpr } = size, s = view.scale, pl = entry.info.placement;
  // the level whose pixels are about one device pixel: no more detail than the screen shows
  const density = s * pl.scale_m_per_px * dpr;
  const k = Math.max(0, Math.min(entry.levels.length - 1, Math.floor(Math.log2(1 / density))));
  const level = entry.levels[k];
  const f = entry.info.width_px / level.width;
  const r = (pl.rotation_deg * Math.PI) / 180, c = Math.cos(r), sn = Math.sin(r), m = pl.scale_m_per_px * f;
  ctx.setTransform(dpr * s, 0, 0, -dpr * s, dpr * (size.w / 2 - view.e * s), dpr * (size.h / 2 + view.n * s));
  ctx.transform(m * c, -m * sn, -m * sn, -m * c, pl.origin_east_m, pl.origin_north_m);
  ctx.globalAlpha = 0.55;
  ctx.imageSmoothingEnabled = true;
  ctx.drawImage(level, 0, 0);
  ctx.globalAlpha = 1;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
}

/** Draws every entrance (those not on `storey` faint) at `toScreen(east, north)` within `size`. */
export function drawEntrances(ctx, storey, toScreen, size) {
  ctx.font = '600 11px system-ui, sans-serif';
  for (const e of building.entrances) {
    const [x, y] = toScreen(e.east_m, e.north_m);
    if (x < -40 || y < -40 || x > size.w + 40 || y > size.h + 40) continue;
    ctx.globalAlpha = e.floor === storey ? 1 : 0.35;
    ctx.fillStyle = '#3ccf6e';
    ctx.fillRect(x - 6, y - 6, 12, 12);
    ctx.strokeStyle = '#101418'; ctx.lineWidth = 2; ctx.strokeRect(x - 6, y - 6, 12, 12);
    ctx.fillStyle = '#c8f7d6';
    ctx.fillText(`⇥ ${e.name}`, x + 9, y + 4);
  }
  ctx.globalAlpha = 1;
}
