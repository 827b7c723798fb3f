// The side panel's building: upload a storey's floor plan, place it (scale, rotation and
// top-left corner, or two points clicked on it), add and remove entrances (typed or picked
// on the plan), and save the storey height and the place on the earth. Owns the two
// points picked so far; the building itself is the building module's.

import { $, say } from './dom.js';
import { api, apiJson, enc } from './api.js';
import { buildingToPlan, current, fetchBuilding, plan } from './building.js';
import { showFloor, shownStorey, updateFloors } from './shown.js';
import { startPick } from './view.js';
import { redrawPlan } from './redraw.js';

let twoPoints = [];

/** Fetches the building again; the floor choice, the panel and the plan follow. */
export async function refreshBuilding() {
  if (!(await fetchBuilding())) return;
  updateFloors();
  renderBuilding();
  redrawPlan();
}

function renderBuilding() {
  const b = current();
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
    del.onclick = () => api(`/api/v1/building/entrances/${e.id}`, { method: 'DELETE' }).catch((x) => say('b-msg', x.message));
    li.append(' ', del);
    el.append(li);
    sel.append(new Option(e.name, e.name));
  }
  sel.value = keep;
  $('b-geo').textContent = b.geo
    ? `on the earth: ${b.geo.lat.toFixed(6)}, ${b.geo.lon.toFixed(6)}, north at ${b.geo.rotation_deg}°: exports in WGS84`
    : 'not placed on the earth: exports in local metres';
  const p = plan(Number($('b-floor').value));
  if (p) {
    const pl = p.info.placement;
    $('b-scale').value = pl.scale_m_per_px; $('b-rot').value = pl.rotation_deg;
    $('b-oe').value = pl.origin_east_m; $('b-on').value = pl.origin_north_m;
  }
}

async function uploadPlan(ev) {
  ev.preventDefault();
  const file = $('b-file').files[0];
  const floor = Math.round(Number($('b-floor').value) || 0);
  if (!file) { say('b-msg', 'choose a PNG, JPEG or SVG file'); return; }
  const name = $('b-name').value.trim() || `floor ${floor}`;
  try {
    const info = await apiJson(`/api/v1/building/plans/${floor}?name=${enc(name)}`, {
      method: 'PUT', headers: { 'Content-Type': file.type || 'application/octet-stream' }, body: file,
    });
    say('b-msg', `plan of ${info.name} stored (${info.width_px}×${info.height_px} px)`);
    await refreshBuilding();
    showFloor(floor);
  } catch (e) { say('b-msg', e.message); }
}

async function putPlacement(floor, body) {
  try {
    const info = await apiJson(`/api/v1/building/plans/${floor}/placement`, {
      method: 'PUT', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body),
    });
    say('b-msg', `${info.name} placed: ${(info.placement.scale_m_per_px * 100).toFixed(2)} cm/px, ${info.placement.rotation_deg.toFixed(1)}°`);
    await refreshBuilding();
  } catch (e) { say('b-msg', e.message); }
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
  const entry = plan(floor);
  if (!entry) { say('b-msg', `floor ${floor} has no plan to place`); return; }
  twoPoints = [];
  const pickOne = (k) => {
    startPick(`Click point ${k + 1} of 2 on the plan`, (east, north) => {
      const [x, y] = buildingToPlan(entry.info.placement, east, north);
      twoPoints[k] = { x_px: x, y_px: y };
      $(`p${k + 1}-e`).value = east.toFixed(2); $(`p${k + 1}-n`).value = north.toFixed(2);
      $('two-points').hidden = false;
      if (k === 0) pickOne(1);
      else say('b-msg', 'type the building coordinates of both points, then Apply');
    });
  };
  pickOne(0);
}

function applyTwoPoints(ev) {
  ev.preventDefault();
  const floor = Math.round(Number($('b-floor').value) || 0);
  if (twoPoints.length !== 2) { say('b-msg', 'pick two points first'); return; }
  const num = (id) => Number($(id).value) || 0;
  const points = twoPoints.map((p, k) => Object.assign({}, p, { east_m: num(`p${k + 1}-e`), north_m: num(`p${k + 1}-n`) }));
  putPlacement(floor, { points });
}

async function saveBuilding(ev) {
  ev.preventDefault();
  const body = { storey_height_m: Number($('b-storey').value), geo: current().geo };
  const lat = $('b-lat').value, lon = $('b-lon').value;
  if (lat !== '' && lon !== '') body.geo = { lat: Number(lat), lon: Number(lon), rotation_deg: Number($('b-brot').value) || 0 };
  try {
    await apiJson('/api/v1/building', { method: 'PUT', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
    say('b-msg', 'building saved');
    await refreshBuilding();
  } catch (e) { say('b-msg', e.message); }
}

async function addEntrance(ev) {
  ev.preventDefault();
  const num = (id) => Number($(id).value) || 0;
  const body = { name: $('e-name').value.trim(), floor: Math.round(num('e-floor')), north_m: num('e-north'),
    east_m: num('e-east'), heading_deg: num('e-heading') };
  try {
    const e = await apiJson('/api/v1/building/entrances', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
    say('b-msg', `entrance ${e.name} added`);
    await refreshBuilding();
  } catch (x) { say('b-msg', x.message); }
}

/** The building panel's toggle and forms. */
export function wireBuildingPanel() {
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
}
