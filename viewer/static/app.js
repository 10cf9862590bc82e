// wallsim viewer page: the EventSource on /events, the view (pan, zoom, fit), selection,
// spawn and delete, the HUD and the info panel. The contract with the viewer process is
// common/viewer/INTERFACE.md.

import { View } from './view.js';
import { Trails, modeClass, niceStep, render, wallPath } from './render.js';

const RECONNECT_MS = 1000;  // recreate a closed EventSource after this
const STALE_MS = 5000;      // no event for this long (heartbeats come every 1 s): reconnect

const $ = (id) => document.getElementById(id);
const canvas = $('world');
const ctx = canvas.getContext('2d', { alpha: false });
const ui = {
  fit: $('fit'),
  spawn: $('spawn'),
  del: $('delete'),
  status: $('status'),
  time: $('hud-time'),
  rtf: $('hud-rtf'),
  robots: $('hud-robots'),
  collisions: $('hud-collisions'),
  message: $('info-message'),
  robot: $('info-robot'),
  scaleLine: $('scale-bar-line'),
  scaleText: $('scale-bar-text'),
};

const view = new View();
const state = { map: null, walls: null, scene: null, trails: new Trails(), selected: null };
let dpr = window.devicePixelRatio || 1;
let connected = false;
let armed = false;

// Test hooks (INTERFACE.md "Page"), kept up to date in place.
const hooks = {
  scene: null,
  map: null,
  connected: false,
  frames: 0,
  selected: null,
  // Beyond the contract, for tests: the frame last drawn, the number of draws so far.
  drawn: null,
  renders: 0,
  renderMs: 0,  // how long the last draw took
  worldToScreen: (x, y) => view.worldToScreen(x, y),
  screenToWorld: (px, py) => view.screenToWorld(px, py),
};
window.wallsim = hooks;

// ---- drawing: one requestAnimationFrame per change --------------------------------------

let drawPending = false;

function invalidate() {
  if (drawPending) return;
  drawPending = true;
  requestAnimationFrame(draw);
}

function draw() {
  drawPending = false;
  const start = performance.now();
  render(ctx, view, dpr, state);
  hooks.renderMs = performance.now() - start;
  hooks.drawn = state.scene;
  hooks.renders += 1;
  updateScaleBar();
}

function updateScaleBar() {
  const metres = niceStep(80 / view.scale);
  ui.scaleLine.style.width = `${Math.round(metres * view.scale)}px`;
  const text = metres >= 1 ? `${metres} m` : `${Math.round(metres * 100)} cm`;
  if (ui.scaleText.textContent !== text) ui.scaleText.textContent = text;
}

function fitMargins() {
  const wide = view.width > 900;
  return { top: 64, bottom: 52, left: 24, right: wide ? 300 : 24 };
}

function fitMap() {
  if (!state.map) return;
  view.fit(state.map.bounds, fitMargins());
  view.auto = true;
  invalidate();
}

function resize() {
  dpr = window.devicePixelRatio || 1;
  const rect = canvas.getBoundingClientRect();
  view.width = rect.width || window.innerWidth;
  view.height = rect.height || window.innerHeight;
  canvas.width = Math.max(1, Math.round(view.width * dpr));
  canvas.height = Math.max(1, Math.round(view.height * dpr));
  if (view.auto && state.map) view.fit(state.map.bounds, fitMargins());
  invalidate();
}

function watchPixelRatio() {
  // devicePixelRatio changes (browser zoom, another monitor) do not always fire resize.
  const query = matchMedia(`(resolution: ${window.devicePixelRatio || 1}dppx)`);
  query.addEventListener('change', () => {
    resize();
    watchPixelRatio();
  }, { once: true });
}

// ---- the event stream ------------------------------------------------------------------

let source = null;
let reconnectTimer = null;
let lastEventAt = 0;

function connect() {
  clearTimeout(reconnectTimer);
  reconnectTimer = null;
  if (source) source.close();
  const es = new EventSource('events');
  source = es;
  lastEventAt = performance.now();
  es.addEventListener('open', () => {
    if (es !== source) return;
    lastEventAt = performance.now();
    setConnected(true);
  });
  es.addEventListener('error', () => {
    if (es !== source) return;
    setConnected(false);
    // EventSource retries by itself while CONNECTING; once CLOSED it has given up.
    if (es.readyState === EventSource.CLOSED) scheduleReconnect();
  });
  es.addEventListener('map', (ev) => {
    if (es !== source) return;
    lastEventAt = performance.now();
    const map = parse(ev.data);
    if (map && Array.isArray(map.bounds) && Array.isArray(map.segments)) onMap(map);
  });
  es.addEventListener('frame', (ev) => {
    if (es !== source) return;
    lastEventAt = performance.now();
    if (!connected && es.readyState === EventSource.OPEN) setConnected(true);
    const frame = parse(ev.data);
    if (frame && Array.isArray(frame.robots)) onFrame(frame);
  });
}

function scheduleReconnect() {
  if (reconnectTimer !== null) return;
  reconnectTimer = setTimeout(connect, RECONNECT_MS);
}

// A stream that stays open but carries nothing (a half-open connection) is replaced.
setInterval(() => {
  if (source && source.readyState === EventSource.OPEN
      && performance.now() - lastEventAt > STALE_MS) {
    setConnected(false);
    connect();
  }
}, 1000);

function parse(text) {
  try {
    return JSON.parse(text);
  } catch {
    return null;
  }
}

function setConnected(value) {
  connected = value;
  hooks.connected = value;
  updateBanner();
}

function updateBanner() {
  let problem = null;
  if (!connected) problem = 'viewer disconnected, reconnecting…';
  else if (state.scene && state.scene.server === false) problem = 'simulator not answering';
  if (problem) {
    if (ui.status.textContent !== problem) ui.status.textContent = problem;
    ui.status.classList.add('disconnected');
    ui.status.hidden = false;
  } else {
    ui.status.classList.remove('disconnected');
    ui.status.hidden = true;
  }
}

function sameBounds(a, b) {
  return a && b && a.length === b.length && a.every((v, i) => Math.abs(v - b[i]) < 1e-9);
}

function onMap(map) {
  const first = state.map === null;
  const moved = !first && !sameBounds(state.map.bounds, map.bounds);
  state.map = map;
  state.walls = wallPath(map);
  hooks.map = map;
  if (first || moved || view.auto) {
    view.fit(map.bounds, fitMargins());
    view.auto = true;
  }
  invalidate();
}

function onFrame(frame) {
  const previous = state.scene;
  if (previous && frame.sim_time < previous.sim_time - 1e-9) state.trails.clear();  // a reset
  state.scene = frame;
  state.trails.update(frame);
  hooks.scene = frame;
  hooks.frames += 1;
  updateBanner();
  updateHud(frame);
  updateInfo();
  invalidate();
}

// ---- HUD and info panel ----------------------------------------------------------------

function setText(el, text) {
  if (el.textContent !== text) el.textContent = text;
}

function fmtTime(t) {
  if (typeof t !== 'number') return '–';
  if (t < 600) return `${t.toFixed(1)} s`;
  const m = Math.floor(t / 60);
  return `${m}:${(t - 60 * m).toFixed(1).padStart(4, '0')}`;
}

function updateHud(frame) {
  setText(ui.time, fmtTime(frame.sim_time));
  const rtf = frame.realtime_factor;
  setText(ui.rtf, typeof rtf !== 'number' ? '–' : rtf === 0 ? 'max' : `×${+rtf.toFixed(2)}`);
  setText(ui.robots, String(frame.robot_count ?? frame.robots.length));
  setText(ui.collisions, String(frame.collisions ?? 0));
}

function fmt(v, digits = 2, unit = '') {
  return typeof v === 'number' && Number.isFinite(v) ? `${v.toFixed(digits)}${unit}` : '–';
}

function reading(son) {
  if (son.hit && typeof son.range === 'number') return `${son.range.toFixed(2)} m`;
  if (son.too_close) return 'too close';
  if (son.range === null && son.hit === false) return 'no return';
  return '–';
}

function row(table, label, value) {
  const tr = table.insertRow();
  tr.insertCell().textContent = label;
  tr.insertCell().textContent = value;
  return tr;
}

function updateInfo() {
  const id = state.selected;
  ui.del.disabled = id === null;
  if (id === null) {
    if (!ui.robot.querySelector('.hint')) {
      const p = document.createElement('p');
      p.className = 'hint';
      p.textContent = 'Click a robot to inspect it.';
      ui.robot.replaceChildren(p);
    }
    return;
  }
  const robot = state.scene && state.scene.robots.find((r) => r.id === id);
  const title = document.createElement('h2');
  const swatch = document.createElement('i');
  swatch.className = `swatch ${modeClass(robot ? robot.mode : null)}`;
  title.append(swatch, document.createTextNode(id));
  if (!robot) {
    const gone = document.createElement('p');
    gone.className = 'gone';
    gone.textContent = 'not in the scene';
    ui.robot.replaceChildren(title, gone);
    return;
  }
  const table = document.createElement('table');
  const deg = typeof robot.theta === 'number' ? (robot.theta * 180) / Math.PI : NaN;
  row(table, 'position', `${fmt(robot.x)}, ${fmt(robot.y)} m`);
  row(table, 'heading', fmt(deg, 0, '°'));
  row(table, 'velocity', `${fmt(robot.linear)} m/s, ${fmt(robot.angular)} rad/s`);
  const faultOf = new Map((robot.faults || []).map((f) => [f.sensor, f]));
  for (const son of robot.sonars || []) {
    const mark = son.name === robot.tracked_sonar ? ' (tracked)' : '';
    const fault = faultOf.get(son.name);
    const faulty = fault ? ` [${fault.kind}${fault.arg != null ? ' ' + fmt(fault.arg, 2) : ''}]` : '';
    row(table, `sonar ${son.name}`, `${reading(son)}${mark}${faulty}`);
  }
  row(table, 'faults', robot.faults && robot.faults.length
    ? robot.faults.map((f) => `${f.sensor} ${f.kind}${f.arg != null ? ' ' + fmt(f.arg, 2) : ''} from ${fmt(f.at, 1, ' s')}`).join('; ')
    : 'none');
  row(table, 'mode', robot.mode ?? '–');
  row(table, 'behaviour', robot.behaviour ?? '–');
  row(table, 'tracked sonar', robot.tracked_sonar ?? '–');
  row(table, 'zone', robot.zone ?? '–');
  row(table, 'collisions', String(robot.collisions ?? 0));
  const bump = robot.bump;
  row(table, 'last collision', bump
    ? `${bump.hit === 'wall' ? 'a wall' : (bump.hit ?? 'something')} at ${fmt(bump.stamp, 1, ' s')}`
    : '–');
  row(table, 'odom stamp', fmt(robot.stamp, 2, ' s'));
  ui.robot.replaceChildren(title, table);
}

function showMessage(text, kind) {
  ui.message.textContent = text;
  ui.message.className = kind || '';
  ui.message.hidden = false;
}

function select(id) {
  state.selected = id;
  hooks.selected = id;
  updateInfo();
  invalidate();
}

// ---- spawn and delete ------------------------------------------------------------------

async function postJson(url, body) {
  let response;
  try {
    response = await fetch(url, {
      method: 'POST',
      headers: { 'Content-Type': 'application/json' },
      body: JSON.stringify(body),
    });
  } catch (err) {
    return { ok: false, error: `the viewer is unreachable (${err.message})` };
  }
  let data = null;
  try {
    data = await response.json();
  } catch {
    data = null;
  }
  if (data && typeof data === 'object' && typeof data.ok === 'boolean') {
    if (!data.ok && !data.error) data.error = `HTTP ${response.status}`;
    return data;
  }
  return { ok: false, error: `HTTP ${response.status} ${response.statusText}`.trim() };
}

function setArmed(value) {
  armed = value;
  ui.spawn.classList.toggle('active', value);
  ui.spawn.setAttribute('aria-pressed', String(value));
  canvas.classList.toggle('armed', value);
  if (value) showMessage('Click a free point of the map to spawn a robot there (Esc cancels).', '');
}

const round3 = (v) => Math.round(v * 1000) / 1000;

async function spawnAt(x, y) {
  const request = { x: round3(x), y: round3(y), theta: 0 };
  showMessage(`spawning at (${request.x.toFixed(2)}, ${request.y.toFixed(2)})…`, '');
  const result = await postJson('api/spawn', request);
  if (result.ok) {
    const p = result.pose || request;
    showMessage(`spawned ${result.id} at (${fmt(p.x)}, ${fmt(p.y)})`, 'ok');
    select(result.id);
  } else {
    showMessage(`spawn refused: ${result.error}`, 'error');
  }
}

async function deleteSelected() {
  const id = state.selected;
  if (id === null) return;
  ui.del.disabled = true;
  const result = await postJson('api/delete', { id });
  if (result.ok) {
    showMessage(`deleted ${result.id ?? id}`, 'ok');
    if (state.selected === id) select(null);
  } else {
    showMessage(`delete refused: ${result.error}`, 'error');
    ui.del.disabled = state.selected === null;
  }
}

// ---- pointer: drag pans, wheel zooms, click selects or spawns --------------------------

function pick(wx, wy) {
  if (!state.scene) return null;
  let best = null;
  let bestD = Infinity;
  const slack = 6 / view.scale;  // a few pixels around small robots
  for (const r of state.scene.robots) {
    const d = Math.hypot(r.x - wx, r.y - wy);
    if (d <= Math.max(r.radius || 0.2, 3 / view.scale) + slack && d < bestD) {
      best = r.id;
      bestD = d;
    }
  }
  return best;
}

function canvasPoint(ev) {
  const rect = canvas.getBoundingClientRect();
  return [ev.clientX - rect.left, ev.clientY - rect.top];
}

let drag = null;

canvas.addEventListener('pointerdown', (ev) => {
  if (ev.button !== 0) return;
  const [x, y] = canvasPoint(ev);
  drag = { id: ev.pointerId, x0: x, y0: y, x, y, moved: false };
  canvas.setPointerCapture(ev.pointerId);
});

canvas.addEventListener('pointermove', (ev) => {
  if (!drag || ev.pointerId !== drag.id) return;
  const [x, y] = canvasPoint(ev);
  if (!drag.moved && Math.hypot(x - drag.x0, y - drag.y0) > 4) {
    drag.moved = true;
    canvas.classList.add('panning');
  }
  if (drag.moved) {
    view.pan(x - drag.x, y - drag.y);
    view.auto = false;
    invalidate();
  }
  drag.x = x;
  drag.y = y;
});

function endDrag(ev, click) {
  if (!drag || ev.pointerId !== drag.id) return;
  const wasClick = click && !drag.moved;
  drag = null;
  canvas.classList.remove('panning');
  if (canvas.hasPointerCapture(ev.pointerId)) canvas.releasePointerCapture(ev.pointerId);
  if (!wasClick) return;
  const [wx, wy] = view.screenToWorld(...canvasPoint(ev));
  if (armed) {
    setArmed(false);
    spawnAt(wx, wy);
  } else {
    select(pick(wx, wy));
  }
}

canvas.addEventListener('pointerup', (ev) => endDrag(ev, true));
canvas.addEventListener('pointercancel', (ev) => endDrag(ev, false));

canvas.addEventListener('wheel', (ev) => {
  ev.preventDefault();
  const unit = ev.deltaMode === 1 ? 16 : ev.deltaMode === 2 ? view.height : 1;
  const factor = Math.exp(-ev.deltaY * unit * 0.0015);
  const [x, y] = canvasPoint(ev);
  view.zoomAt(x, y, factor);
  view.auto = false;
  invalidate();
}, { passive: false });

// ---- buttons and keys ------------------------------------------------------------------

ui.fit.addEventListener('click', fitMap);
ui.spawn.addEventListener('click', () => setArmed(!armed));
ui.del.addEventListener('click', deleteSelected);

window.addEventListener('keydown', (ev) => {
  if (ev.target instanceof HTMLInputElement || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  if (ev.key === 'Escape' && armed) setArmed(false);
  else if (ev.key === 'f' || ev.key === 'F') fitMap();
  else if (ev.key === 'Delete') deleteSelected();
});

window.addEventListener('resize', resize);

resize();
watchPixelRatio();
updateBanner();
connect();
