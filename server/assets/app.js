// Strider dashboard: the commanders' live, offline, building-frame view of every responder.
// ES modules, no dependencies, nothing loaded from another origin; each module owns its
// own state and says so at its top. This one wires them: login and logout, the controls,
// the timers and the frame loop. Tests read and drive the page through `window.__strider`
// (hooks.js).

import { $ } from './dom.js';
import { apiJson, dropToken, keepToken, savedToken, useToken } from './api.js';
import { upsert } from './responders.js';
import { updateReplayBar, wireReplay } from './replay.js';
import { updateFloors, wireFilters } from './shown.js';
import { fitAll, resize, wireView } from './view.js';
import { startFrames } from './draw.js';
import { ensureAudio, wireSound } from './sound.js';
import { renderBanner, soundTick } from './alarms.js';
import { renderList, wireSidebar } from './sidebar.js';
import { refreshBuilding, wireBuildingPanel } from './building-panel.js';
import { wireExports } from './export.js';
import { closeFeed, connect, refresh } from './feed.js';
import { installTestHooks } from './hooks.js';
import { redrawAll, takeList } from './redraw.js';

// Logs in with `token`: the page opens when the server takes it, the login says why not.
async function start(token) {
  useToken(token);
  let views;
  try {
    views = await apiJson('/api/v1/responders');
  } catch (e) {
    dropToken();
    const err = $('login-error');
    err.textContent = e.status === 401 || e.status === 403 ? 'That is not a commander token.' : `Cannot reach the server: ${e.message}`;
    err.hidden = false;
    $('login').hidden = false;
    return;
  }
  keepToken();
  $('login').hidden = true;
  $('app').hidden = false;
  resize();
  for (const v of views) upsert(v, false);
  updateFloors();
  refreshBuilding();
  connect();
  setTimeout(fitAll, 300);
}

function logout() {
  dropToken();
  closeFeed();
  location.reload();
}

function boot() {
  $('plan').addEventListener('pointerdown', ensureAudio);
  wireView();
  wireFilters();
  wireSound();
  wireExports();
  wireSidebar();
  wireBuildingPanel();
  wireReplay();
  $('logout').onclick = logout;
  $('login-form').addEventListener('submit', (e) => {
    e.preventDefault();
    ensureAudio();
    start($('token').value.trim());
  });
  document.addEventListener('pointerdown', ensureAudio, { once: true });
  const saved = savedToken();
  if (saved) start(saved);
  setInterval(() => {
    if (takeList()) renderList();
    renderBanner();
    soundTick();
  }, 250);
  setInterval(() => { redrawAll(); updateReplayBar(); }, 1000);
  setInterval(() => refresh(logout), 10000);
  startFrames();
}

installTestHooks();
boot();
