// Canvas drawing of one scene. Everything of one style goes into one path, so the cost
// per robot is a few path commands, not a few canvas state changes: 1,000 robots stay cheap.

import { clamp } from './view.js';

export const TRAIL_SECONDS = 20;     // simulated seconds of trail kept per robot
export const TRAIL_MAX_ROBOTS = 300; // above this, trails are neither kept nor drawn
const LABEL_MAX_ROBOTS = 200;        // above this, ids are drawn only when zoomed in
const FAINT_CONES_MAX_ROBOTS = 300;  // above this (on screen), cones with no return are not
                                     // filled: faint, they cost the most overdraw
const LASER_MAX_ROBOTS = 20;         // lasers' hit points are drawn for at most this many
                                     // robots on screen (the selected one first); its rays too

const COLOUR = {
  background: '#1e2530',
  arena: '#f7f8fa',
  grid: '#e3e7ee',
  gridMajor: '#cfd6e0',
  wall: '#1b2330',
  searching: '#3d7fe0',
  following: '#1f9d55',
  unknown: '#8c96a3',
  outline: 'rgba(10, 16, 26, 0.85)',
  heading: '#ffffff',
  selected: '#f28c28',
  label: '#1b2330',
  labelHalo: 'rgba(247, 248, 250, 0.9)',
};
// Collisions: a ring where the body stopped, for BUMP_SHOWN simulated seconds, fading;
// red for a wall, magenta for another robot (the engine's Collision.hit).
const BUMP_SHOWN = 3.0;
const BUMP_WALL_RGB = '229, 72, 77';
const BUMP_ROBOT_RGB = '200, 60, 200';
// A faulty sensor (the server's faults in force, P/server/status): its whole cone outlined,
// dashed, and a cross at its mount.
const FAULT_RGB = '160, 40, 200';
const CLASSES = ['searching', 'following', 'unknown'];

// Sonar cones: fill colour (r, g, b) of untracked and tracked sonars, and how dark a
// reading is drawn: CONE_LEVELS steps from far (light) to near (dark).
const CONE_RGB = '88, 104, 128';
const TRACKED_RGB = '242, 140, 40';
const TOO_CLOSE_RGB = '229, 72, 77';
const LASER_RGB = '214, 40, 120';
const CONE_LEVELS = 6;
const NO_RETURN_ALPHA = 0.07;
const coneAlpha = (level) => 0.16 + 0.42 * (level / (CONE_LEVELS - 1));

// Trail colours, one per robot (by a hash of its id), faded in TRAIL_LEVELS age steps.
const TRAIL_PALETTE = ['#4c78a8', '#e4572e', '#2a9d8f', '#9c6ade', '#d4a017',
                       '#c2185b', '#5d8c3a', '#6b7a8f'];
const TRAIL_LEVELS = 5;
const trailAlpha = (level) => 0.85 - 0.6 * (level / (TRAIL_LEVELS - 1));

// A robot's colour is its controller's own mode (RobotState.mode), never a guess from its
// behaviour's name: searching or following; no state yet (or an older client): unknown.
export function modeClass(mode) {
  return mode === 'searching' || mode === 'following' ? mode : 'unknown';
}

export function modeColour(mode) {
  return COLOUR[modeClass(mode)];
}

function hashHue(id) {
  let h = 0;
  for (let i = 0; i < id.length; i++) h = (h * 31 + id.charCodeAt(i)) | 0;
  return Math.abs(h) % TRAIL_PALETTE.length;
}

// Recent positions of every robot, in simulated time, thinned to a point per 5 cm (or per
// second when standing still).
export class Trails {
  constructor(seconds = TRAIL_SECONDS) {
    this.seconds = seconds;
    this.byId = new Map();
  }

  clear() {
    this.byId.clear();
  }

  update(scene) {
    const robots = scene.robots || [];
    if (robots.length > TRAIL_MAX_ROBOTS) {
      this.clear();
      return;
    }
    const now = scene.sim_time;
    const seen = new Set();
    for (const r of robots) {
      seen.add(r.id);
      if (typeof r.x !== 'number' || typeof r.y !== 'number') continue;
      const t = typeof r.stamp === 'number' ? r.stamp : now;
      let trail = this.byId.get(r.id);
      if (!trail) {
        trail = { hue: hashHue(r.id), pts: [] };
        this.byId.set(r.id, trail);
      }
      const pts = trail.pts;
      const last = pts[pts.length - 1];
      if (last) {
        const d2 = (r.x - last.x) ** 2 + (r.y - last.y) ** 2;
        if (t < last.t || d2 > 1.0) {
          pts.length = 0;  // time went backwards, or the robot was moved: start afresh
        } else if (d2 < 0.0025 && t - last.t < 1.0) {
          continue;
        }
      }
      pts.push({ x: r.x, y: r.y, t });
      let cut = 0;
      while (cut < pts.length - 1 && pts[cut].t < now - this.seconds) cut++;
      if (cut) pts.splice(0, cut);
    }
    for (const id of this.byId.keys()) if (!seen.has(id)) this.byId.delete(id);
  }
}

// A Path2D of the map's wall segments, in world coordinates.
export function wallPath(map) {
  const path = new Path2D();
  for (const seg of map.segments || []) {
    path.moveTo(seg[0], seg[1]);
    path.lineTo(seg[2], seg[3]);
  }
  return path;
}

function niceStep(minimum) {
  const p = 10 ** Math.floor(Math.log10(minimum));
  for (const m of [1, 2, 5, 10]) if (m * p >= minimum) return m * p;
  return 10 * p;
}

export { niceStep };

// Draw everything. state: {map, walls (Path2D), scene, trails, selected}.
export function render(ctx, view, dpr, state) {
  const { map, walls, scene, trails, selected } = state;
  const s = view.scale;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.fillStyle = COLOUR.background;
  ctx.fillRect(0, 0, view.width, view.height);
  if (!map) return;

  const toWorld = () => ctx.setTransform(dpr * s, 0, 0, -dpr * s, dpr * view.ox, dpr * view.oy);
  const px = 1 / s;  // one CSS pixel in metres
  toWorld();
  const [bx0, by0, bx1, by1] = map.bounds;
  ctx.fillStyle = COLOUR.arena;
  ctx.fillRect(bx0, by0, bx1 - bx0, by1 - by0);

  const [vx0, vy0, vx1, vy1] = view.visibleWorld();
  const shown = [Math.max(bx0, vx0), Math.max(by0, vy0), Math.min(bx1, vx1), Math.min(by1, vy1)];
  drawGrid(ctx, s, px, shown);

  ctx.lineJoin = 'round';
  ctx.lineCap = 'round';
  ctx.strokeStyle = COLOUR.wall;
  ctx.lineWidth = Math.max(2.5 * px, 0.04);
  ctx.stroke(walls);

  if (!scene || !scene.robots) return;
  const robots = scene.robots;

  // Culling: robots whose footprint and cones are off screen are skipped.
  const visible = [];
  for (const r of robots) {
    if (typeof r.x !== 'number' || typeof r.y !== 'number') continue;
    let reach = r.radius || 0.2;
    for (const sn of r.sonars || []) reach = Math.max(reach, (sn.max_range || 0) + 0.5);
    if (r.lasers) for (const l of r.lasers) reach = Math.max(reach, (l.range_max || 0) + 0.5);
    if (r.x + reach < vx0 || r.x - reach > vx1 || r.y + reach < vy0 || r.y - reach > vy1) continue;
    visible.push(r);
  }

  if (trails && robots.length <= TRAIL_MAX_ROBOTS) {
    drawTrails(ctx, px, trails, robots, scene.sim_time);
  }
  drawCones(ctx, px, visible, visible.length <= FAINT_CONES_MAX_ROBOTS);
  drawLasers(ctx, px, visible, selected);
  drawFaults(ctx, px, visible);
  drawBodies(ctx, px, visible, selected);
  drawBumps(ctx, px, visible, scene.sim_time);

  // Labels in screen space.
  const showLabels = robots.length <= LABEL_MAX_ROBOTS || 0.2 * s >= 8;
  if (showLabels) {
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.font = '600 11px system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif';
    ctx.textBaseline = 'bottom';
    ctx.lineWidth = 3;
    ctx.strokeStyle = COLOUR.labelHalo;
    ctx.fillStyle = COLOUR.label;
    for (const r of visible) {
      const rr = Math.max((r.radius || 0.2) * s, 3);
      const [sx, sy] = view.worldToScreen(r.x, r.y);
      const lx = sx + rr * 0.75 + 2;
      const ly = sy - rr * 0.75 - 1;
      ctx.strokeText(r.id, lx, ly);
      ctx.fillText(r.id, lx, ly);
    }
  }
}

function drawGrid(ctx, s, px, [x0, y0, x1, y1]) {
  if (x1 <= x0 || y1 <= y0) return;
  const step = niceStep(28 / s);          // at least 28 px between lines
  const major = step * 5;
  const minor = new Path2D();
  const majorPath = new Path2D();
  for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
    const p = Math.abs(Math.round(x / major) * major - x) < step * 1e-3 ? majorPath : minor;
    p.moveTo(x, y0);
    p.lineTo(x, y1);
  }
  for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
    const p = Math.abs(Math.round(y / major) * major - y) < step * 1e-3 ? majorPath : minor;
    p.moveTo(x0, y);
    p.lineTo(x1, y);
  }
  ctx.lineWidth = px;
  ctx.strokeStyle = COLOUR.grid;
  ctx.stroke(minor);
  ctx.strokeStyle = COLOUR.gridMajor;
  ctx.stroke(majorPath);
}

function drawTrails(ctx, px, trails, robots, now) {
  const levelSpan = trails.seconds / TRAIL_LEVELS;
  const paths = TRAIL_PALETTE.map(() => Array.from({ length: TRAIL_LEVELS }, () => null));
  const pathFor = (hue, level) => (paths[hue][level] ||= new Path2D());
  const byId = new Map(robots.map((r) => [r.id, r]));
  for (const [id, trail] of trails.byId) {
    const pts = trail.pts;
    const robot = byId.get(id);
    if (!robot) continue;
    let lastLevel = -1;
    let path = null;
    const n = pts.length;
    for (let i = 1; i <= n; i++) {
      const a = pts[i - 1];
      const b = i < n ? pts[i] : { x: robot.x, y: robot.y, t: now };
      const level = clamp(Math.floor((now - b.t) / levelSpan), 0, TRAIL_LEVELS - 1);
      if (level !== lastLevel) {
        path = pathFor(trail.hue, level);
        path.moveTo(a.x, a.y);
        lastLevel = level;
      }
      path.lineTo(b.x, b.y);
    }
  }
  ctx.lineWidth = 2.5 * px;
  ctx.lineCap = 'butt';  // round caps would darken the joins between age steps
  for (let h = 0; h < TRAIL_PALETTE.length; h++) {
    ctx.strokeStyle = TRAIL_PALETTE[h];
    for (let level = 0; level < TRAIL_LEVELS; level++) {
      const path = paths[h][level];
      if (!path) continue;
      ctx.globalAlpha = trailAlpha(level);
      ctx.stroke(path);
    }
  }
  ctx.globalAlpha = 1;
  ctx.lineCap = 'round';
}

function drawCones(ctx, px, robots, faint = true) {
  const untracked = Array.from({ length: CONE_LEVELS }, () => null);
  const tracked = Array.from({ length: CONE_LEVELS }, () => null);
  let noReturn = null;
  let noReturnTracked = null;
  let tooClose = null;
  let trackedOutline = null;
  for (const r of robots) {
    const sonars = r.sonars;
    if (!sonars || sonars.length === 0) continue;
    const c = Math.cos(r.theta || 0);
    const sn = Math.sin(r.theta || 0);
    for (const son of sonars) {
      const m = son.mount || [0, 0, 0];
      const mx = r.x + c * m[0] - sn * m[1];
      const my = r.y + sn * m[0] + c * m[1];
      const dir = (r.theta || 0) + m[2];
      const half = (son.fov || 0.5236) / 2;
      const minR = son.min_range || 0;
      const maxR = son.max_range || 3;
      const isTracked = r.tracked_sonar != null && son.name === r.tracked_sonar;
      let radius;
      let path;
      if (son.hit && typeof son.range === 'number') {
        radius = son.range;
        const closeness = 1 - clamp((radius - minR) / Math.max(maxR - minR, 1e-6), 0, 1);
        const level = Math.min(CONE_LEVELS - 1, Math.floor(closeness * CONE_LEVELS));
        const set = isTracked ? tracked : untracked;
        path = set[level] ||= new Path2D();
      } else if (son.too_close) {
        radius = Math.max(minR, 0.05);
        path = tooClose ||= new Path2D();
      } else if (faint || isTracked) {
        radius = maxR;
        path = isTracked ? (noReturnTracked ||= new Path2D()) : (noReturn ||= new Path2D());
      } else {
        continue;
      }
      path.moveTo(mx, my);
      path.arc(mx, my, radius, dir - half, dir + half);
      path.closePath();
      if (isTracked) {
        trackedOutline ||= new Path2D();
        trackedOutline.moveTo(mx, my);
        trackedOutline.arc(mx, my, radius, dir - half, dir + half);
        trackedOutline.closePath();
      }
    }
  }
  if (noReturn) {
    ctx.fillStyle = `rgba(${CONE_RGB}, ${NO_RETURN_ALPHA})`;
    ctx.fill(noReturn);
  }
  if (noReturnTracked) {
    ctx.fillStyle = `rgba(${TRACKED_RGB}, ${NO_RETURN_ALPHA * 1.5})`;
    ctx.fill(noReturnTracked);
  }
  for (let level = 0; level < CONE_LEVELS; level++) {
    if (untracked[level]) {
      ctx.fillStyle = `rgba(${CONE_RGB}, ${coneAlpha(level)})`;
      ctx.fill(untracked[level]);
    }
    if (tracked[level]) {
      ctx.fillStyle = `rgba(${TRACKED_RGB}, ${coneAlpha(level)})`;
      ctx.fill(tracked[level]);
    }
  }
  if (tooClose) {
    ctx.fillStyle = `rgba(${TOO_CLOSE_RGB}, 0.65)`;
    ctx.fill(tooClose);
  }
  if (trackedOutline) {
    ctx.lineWidth = 1.25 * px;
    ctx.strokeStyle = `rgba(${TRACKED_RGB}, 0.95)`;
    ctx.stroke(trackedOutline);
  }
}

// The sonars of a robot that have a fault in force: [{sonar, fault}] (a laser's fault, or
// one naming a sensor the robot does not describe, has no cone to mark).
export function faultySonars(robot) {
  const out = [];
  for (const fault of robot.faults || []) {
    const sonar = (robot.sonars || []).find((s) => s.name === fault.sensor);
    if (sonar) out.push({ sonar, fault });
  }
  return out;
}

function drawFaults(ctx, px, robots) {
  let cones = null;
  let crosses = null;
  for (const r of robots) {
    if (!r.faults) continue;
    const c = Math.cos(r.theta || 0);
    const sn = Math.sin(r.theta || 0);
    for (const { sonar } of faultySonars(r)) {
      const m = sonar.mount || [0, 0, 0];
      const mx = r.x + c * m[0] - sn * m[1];
      const my = r.y + sn * m[0] + c * m[1];
      const dir = (r.theta || 0) + m[2];
      const half = (sonar.fov || 0.5236) / 2;
      cones ||= new Path2D();
      cones.moveTo(mx, my);
      cones.arc(mx, my, sonar.max_range || 3, dir - half, dir + half);
      cones.closePath();
      const k = 4 * px;
      crosses ||= new Path2D();
      crosses.moveTo(mx - k, my - k); crosses.lineTo(mx + k, my + k);
      crosses.moveTo(mx - k, my + k); crosses.lineTo(mx + k, my - k);
    }
  }
  if (!cones) return;
  ctx.lineWidth = 1.5 * px;
  ctx.strokeStyle = `rgba(${FAULT_RGB}, 0.9)`;
  ctx.setLineDash([5 * px, 4 * px]);
  ctx.stroke(cones);
  ctx.setLineDash([]);
  ctx.lineWidth = 2 * px;
  ctx.stroke(crosses);
}

// The recent collisions of the robots on screen, each as a ring at the stopped pose (a
// robot-robot contact also links the two bodies, when the other is on screen too).
export function recentBumps(robots, now) {
  const byId = new Map(robots.map((r) => [r.id, r]));
  const bumps = [];
  for (const r of robots) {
    const b = r.bump;
    if (!b || typeof now !== 'number' || !(now - b.stamp >= 0 && now - b.stamp < BUMP_SHOWN)) continue;
    const other = b.hit && b.hit !== 'wall' ? byId.get(b.hit) : undefined;
    bumps.push({ robot: r, x: b.x, y: b.y, age: now - b.stamp,
                 kind: b.hit === 'wall' ? 'wall' : (b.hit ? 'robot' : 'unknown'), other });
  }
  return bumps;
}

function drawBumps(ctx, px, robots, now) {
  for (const bump of recentBumps(robots, now)) {
    const alpha = 0.9 * (1 - bump.age / BUMP_SHOWN);
    const rgb = bump.kind === 'robot' ? BUMP_ROBOT_RGB : BUMP_WALL_RGB;
    const ring = (bump.robot.radius || 0.2) + 8 * px;
    ctx.lineWidth = 3 * px;
    ctx.strokeStyle = `rgba(${rgb}, ${alpha})`;
    ctx.beginPath();
    ctx.arc(bump.x, bump.y, ring, 0, Math.PI * 2);
    if (bump.other) {
      ctx.moveTo(bump.x, bump.y);
      ctx.lineTo(bump.other.x, bump.other.y);
    }
    ctx.stroke();
  }
}

// Laser scans: a dot at each return; for the selected robot, each ray as a faint line too.
function drawLasers(ctx, px, robots, selected) {
  const scanned = [];
  for (const r of robots) {
    if (!r.lasers || r.lasers.length === 0) continue;
    if (r.id === selected) scanned.unshift(r);
    else if (scanned.length < LASER_MAX_ROBOTS) scanned.push(r);
  }
  if (scanned.length === 0) return;
  scanned.length = Math.min(scanned.length, LASER_MAX_ROBOTS);
  const hits = new Path2D();
  let rays = null;
  const dot = 1.5 * px;
  for (const r of scanned) {
    const th = r.theta || 0;
    const c = Math.cos(th);
    const sn = Math.sin(th);
    const withRays = r.id === selected;
    for (const l of r.lasers) {
      const m = l.mount || [0, 0, 0];
      const ox = r.x + c * m[0] - sn * m[1];
      const oy = r.y + sn * m[0] + c * m[1];
      const ranges = l.ranges || [];
      const inc = l.angle_increment || 0;
      const base = th + m[2] + (l.angle_min || 0);
      if (withRays) rays ||= new Path2D();
      for (let i = 0; i < ranges.length; i++) {
        const d = ranges[i];
        const a = base + i * inc;
        const ca = Math.cos(a);
        const sa = Math.sin(a);
        if (withRays) {
          const reach = typeof d === 'number' ? d : l.range_max || 0;
          rays.moveTo(ox, oy);
          rays.lineTo(ox + reach * ca, oy + reach * sa);
        }
        if (typeof d !== 'number') continue;  // no return (or too close)
        hits.rect(ox + d * ca - dot, oy + d * sa - dot, 2 * dot, 2 * dot);
      }
    }
  }
  if (rays) {
    ctx.lineWidth = px;
    ctx.strokeStyle = `rgba(${LASER_RGB}, 0.18)`;
    ctx.stroke(rays);
  }
  ctx.fillStyle = `rgba(${LASER_RGB}, 0.9)`;
  ctx.fill(hits);
}

function drawBodies(ctx, px, robots, selected) {
  const bodies = Object.fromEntries(CLASSES.map((k) => [k, null]));
  const headings = new Path2D();
  let selection = null;
  for (const r of robots) {
    const radius = Math.max(r.radius || 0.2, 3 * px);  // never smaller than 3 px
    const cls = modeClass(r.mode);
    const body = bodies[cls] ||= new Path2D();
    body.moveTo(r.x + radius, r.y);
    body.arc(r.x, r.y, radius, 0, Math.PI * 2);
    const th = r.theta || 0;
    headings.moveTo(r.x, r.y);
    headings.lineTo(r.x + radius * Math.cos(th), r.y + radius * Math.sin(th));
    if (r.id === selected) {
      selection = new Path2D();
      const ring = radius + 5 * px;
      selection.moveTo(r.x + ring, r.y);
      selection.arc(r.x, r.y, ring, 0, Math.PI * 2);
    }
  }
  ctx.lineWidth = Math.max(1.25 * px, 0.01);
  ctx.strokeStyle = COLOUR.outline;
  for (const cls of CLASSES) {
    const body = bodies[cls];
    if (!body) continue;
    ctx.fillStyle = COLOUR[cls];
    ctx.fill(body);
    ctx.stroke(body);
  }
  ctx.lineWidth = 2 * px;
  ctx.strokeStyle = COLOUR.heading;
  ctx.stroke(headings);
  if (selection) {
    ctx.lineWidth = 2.5 * px;
    ctx.strokeStyle = COLOUR.selected;
    ctx.stroke(selection);
  }
}
