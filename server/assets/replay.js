// Replay: the incident again from its first point, paused, scrubbed or played at 1x to
// 32x until it catches up with live; and the bar at the foot of the page. Owns the replay
// ({ t: ms on the server's clock, playing, speed }, or null when live) and the time of
// the last frame it advanced on.

import { $ } from './dom.js';
import { fmtClock, serverNow } from './clock.js';
import { all } from './responders.js';
import { redrawPlan } from './redraw.js';

let replay = null;
let lastFrame = 0;

/** Whether the page shows a replay rather than live. */
export const replaying = () => replay !== null;

/** Whether a replay is playing. */
export const playing = () => !!(replay && replay.playing);

/** The replay's time (server ms); only while replaying. */
export const replayTime = () => replay.t;

/** The time the page shows (server ms): the replay's, else now. */
export const displayTime = () => (replay ? replay.t : serverNow());

function timeRange() {
  let t0 = Infinity;
  for (const r of all()) if (r.tr.len) t0 = Math.min(t0, r.tr.t[0]);
  const t1 = serverNow();
  return [Number.isFinite(t0) ? Math.min(t0, t1 - 1000) : t1 - 60000, t1];
}

/** The time bar, the clock and the buttons say where the replay is. */
export function updateReplayBar() {
  const [t0, t1] = timeRange();
  const t = displayTime();
  $('timebar').value = String(Math.round(((t - t0) / (t1 - t0)) * 1000));
  $('clock').textContent = replay ? `${fmtClock(t)} replay ${replay.speed}×` : `${fmtClock(t)} live`;
  $('play').textContent = replay && replay.playing ? 'Pause' : 'Play';
  $('live').className = replay ? '' : 'live-on';
  document.body.classList.toggle('replaying', !!replay);
}

function goLive() {
  replay = null;
  redrawPlan();
  updateReplayBar();
}

function play() {
  if (!replay) replay = { t: timeRange()[0], playing: true, speed: Number($('speed').value) };
  else replay.playing = !replay.playing;
  lastFrame = 0;
  redrawPlan();
  updateReplayBar();
}

function scrub() {
  const [t0, t1] = timeRange();
  const t = t0 + (Number($('timebar').value) / 1000) * (t1 - t0);
  if (t >= t1 - 500) { goLive(); return; }
  if (!replay) replay = { t, playing: false, speed: Number($('speed').value) };
  replay.t = t;
  redrawPlan();
  updateReplayBar();
}

/** An animation frame at `now` (ms): a playing replay moves on, and joins live when it catches up. */
export function advance(now) {
  const dt = lastFrame ? Math.min(now - lastFrame, 250) : 0;
  lastFrame = now;
  if (replay && replay.playing) {
    replay.t += dt * replay.speed;
    if (replay.t >= serverNow()) goLive();
    updateReplayBar();
  }
}

/** The replay bar's controls. */
export function wireReplay() {
  $('play').onclick = play;
  $('live').onclick = goLive;
  $('timebar').oninput = scrub;
  $('speed').onchange = (e) => { if (replay) replay.speed = Number(e.target.value); updateReplayBar(); };
}
