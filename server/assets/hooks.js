// What the tests and the frame-rate benchmark read and drive, as `window.__strider`: the
// page's state, the view, synthetic responders and a synthetic floor plan, and a timed
// run of pan and zoom. Owns nothing: each answer is asked of the module that knows it.

import { $ } from './dom.js';
import { serverNow } from './clock.js';
import { all, resetTrail, responder } from './responders.js';
import { addPlan, allPlans, current, planLevels, planToBuilding } from './building.js';
import { displayTime, playing, replaying } from './replay.js';
import { setFloor, setTrail, shownStorey, updateFloors, visible } from './shown.js';
import { fitAll, following, setView, toScreen, unfollow, viewNow, viewSize } from './view.js';
import { layerStats, resetWhy, strokeStats } from './trail-layer.js';
import { crawlMarks, draw, frameCount, setBench } from './draw.js';
import { beepCount } from './sound.js';
import { seen, sounding } from './alarms.js';
import { lastDownload } from './export.js';
import { closeFeed, connection, lastSeq, reconnectCount } from './feed.js';
import { redrawAll } from './redraw.js';

const trailPoints = () => [...all()].reduce((s, r) => s + r.tr.len, 0);

// `count` responders walking `strides` strides each (0.7 m, turning at right angles) over
// the last `strides` seconds, on floors 0 to 2: for the frame-rate benchmark.
function injectSynthetic(count = 100, strides = 3600) {
  const now = serverNow();
  let seed = 42;
  const rnd = () => ((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648);
  for (let k = 0; k < count; k++) {
    const name = `sim-${String(k).padStart(3, '0')}`;
    const r = responder(name);
    resetTrail(r);
    r.synthetic = true;
    let e = (rnd() - 0.5) * 160, n = (rnd() - 0.5) * 100, h = Math.floor(rnd() * 4) * Math.PI / 2, run = 0;
    const floor = k % 3;
    for (let i = 0; i < strides; i++) {
      if (run <= 0) { h += (rnd() < 0.5 ? 1 : -1) * Math.PI / 2; run = 5 + Math.floor(rnd() * 40); }
      run--;
      const hh = h + (rnd() - 0.5) * 0.1;
      let ne = e + 0.7 * Math.sin(hh), nn = n + 0.7 * Math.cos(hh);
      if (Math.abs(ne) > 100 || Math.abs(nn) > 70) { h += Math.PI; run = 10; continue; }
      e = ne; n = nn;
      r.tr.push({ north_m: n, east_m: e, up_m: 0, floor }, now - (strides - i) * 1000);
      r.tr.lastSeq = i + 1;
      r.headingRad = hh;
    }
    r.view = { name, status: 'live', motion: 'moving', alarm_acknowledged: false,
      position: { north_m: n, east_m: e, up_m: 0, floor }, session_id: -1 - k,
      last_contact_ms: now, last_stride_ms: now, distance_m: strides * 0.7, strides, last_seq: strides,
      anchor: { north_m: 0, east_m: 0, up_m: 0, rotation_deg: 0, floor: 0 } };
  }
  updateFloors();
  redrawAll();
  return trailPoints();
}

// A synthetic floor plan of px x px pixels (rooms and corridors) on floor 0, 200 m wide,
// built in the page as an upload's image would be: for the frame-rate benchmark.
async function injectPlan(px = 4000) {
  const c = document.createElement('canvas');
  c.width = px; c.height = px;
  const g = c.getContext('2d');
  g.fillStyle = '#fff'; g.fillRect(0, 0, px, px);
  g.strokeStyle = '#000'; g.lineWidth = Math.max(2, px / 800);
  const room = px / 40;
  for (let i = 0; i <= 40; i++) {
    for (let j = 0; j <= 40; j++) {
      if ((i * 7 + j * 3) % 5 === 0) continue; // doors
      g.strokeRect(i * room, j * room, room, room * 0.9);
    }
  }
  g.font = `${Math.round(room / 4)}px sans-serif`; g.fillStyle = '#333';
  for (let i = 0; i < 40; i += 3) for (let j = 0; j < 40; j += 3) g.fillText(`R${i}.${j}`, i * room + 6, j * room + room / 2);
  const info = { floor: 0, name: 'benchmark plan', media_type: 'image/png', width_px: px, height_px: px, bytes: 0,
    placement: { scale_m_per_px: 200 / px, rotation_deg: 0, origin_east_m: -100, origin_north_m: 100 }, updated_ms: 0 };
  const levels = planLevels(c, px, px);
  addPlan(0, { info, levels, version: 0, synthetic: true });
  setFloor('all');
  return { px, levels: levels.length };
}

// Renders `frames` frames of pan and zoom (three octaves each way) and returns the frame
// rate; `opts.noText` / `opts.noTrails` leave labels or trails out, to see what costs.
function benchmark(frames = 180, opts = {}) {
  setBench(opts);
  return new Promise((resolve) => {
    fitAll();
    const base = viewNow();
    let k = 0, t0 = 0, worst = 0, last = 0, drawMs = 0;
    const renders0 = layerStats().renders;
    resetWhy();
    const step = (now) => {
      if (k === 0) t0 = now; else worst = Math.max(worst, now - last);
      last = now;
      const ph = k / frames;
      setView(base.e + 40 * Math.cos(ph * Math.PI * 4), base.n + 30 * Math.sin(ph * Math.PI * 4),
        base.scale * Math.pow(2, 3 * Math.sin(ph * Math.PI * 2)));
      const d0 = performance.now();
      draw(now);
      drawMs += performance.now() - d0;
      if (++k <= frames) { requestAnimationFrame(step); return; }
      const ms = now - t0;
      setView(base.e, base.n, base.scale);
      setBench(null);
      const layer = layerStats();
      resolve({ fps: (frames * 1000) / ms, frames, ms, worstFrameMs: worst, drawMs: drawMs / (frames + 1),
        points: trailPoints(), lastFrame: Object.assign({}, strokeStats(), { gaitMarks: crawlMarks() }),
        trailLayerRenders: layer.renders - renders0, why: layer.why });
    };
    requestAnimationFrame(step);
  });
}

function state() {
  const size = viewSize();
  return {
    connection: connection(),
    seq: lastSeq(),
    reconnects: reconnectCount(),
    mode: replaying() ? 'replay' : 'live',
    playing: playing(),
    displayTimeMs: displayTime(),
    view: Object.assign(viewNow(), { width: size.w, height: size.h }),
    banner: !$('banner').hidden,
    bannerText: $('banner').textContent,
    sound: sounding(),
    beeps: beepCount(),
    follow: following(),
    frames: frameCount(),
    lastExport: lastDownload(),
    crawlMarks: crawlMarks(),
    alarmSeen: seen(),
    trailLayerRenders: layerStats().renders,
    list: [...$('list').children].map((li) => li.dataset.name),
    responders: [...all()].filter((r) => r.view).map((r) => {
      const v = visible(r);
      const [x, y] = v ? toScreen(v.pos.e, v.pos.n) : [NaN, NaN];
      return { name: r.name, status: r.view.status, motion: r.view.motion, acknowledged: r.view.alarm_acknowledged,
        lostContact: !!r.view.lost_contact, lostContactAcknowledged: !!r.view.lost_contact_acknowledged,
        seenText: document.querySelector(`#list li[data-name='${r.name}'] .meta`)?.textContent ?? '',
        north: r.view.position.north_m, east: r.view.position.east_m, floor: r.view.position.floor,
        trail: r.tr.len, lastSeq: r.tr.lastSeq, shown: !!v, session: r.view.session_id,
        x, y, inView: !!v && x >= 0 && y >= 0 && x <= size.w && y <= size.h };
    }),
  };
}

function building() {
  const b = current();
  return {
    storeyHeight: b.storey_height_m, geo: b.geo,
    entrances: b.entrances.map((e) => e.name),
    shownStorey: shownStorey(),
    plans: [...allPlans()].map((p) => ({ floor: p.info.floor, name: p.info.name, loaded: !!p.levels,
      placement: p.info.placement, error: p.error || null,
      // building coordinates of the image's corners
      corners: [[0, 0], [p.info.width_px, 0], [p.info.width_px, p.info.height_px], [0, p.info.height_px]]
        .map(([x, y]) => planToBuilding(p.info.placement, x, y)) })),
    overflowX: document.documentElement.scrollWidth - window.innerWidth,
  };
}

/** Puts the hooks on `window.__strider`. */
export function installTestHooks() {
  window.__strider = {
    state,
    setView(e, n, scale) { unfollow(); setView(e, n, scale); },
    fitAll,
    injectSynthetic,
    benchmark,
    dropSocket: closeFeed,
    setTrail,
    injectPlan,
    building,
    toScreen(e, n) { return toScreen(e, n); },
  };
}
