// The map-to-screen transform: a uniform scale (CSS pixels per metre) and an offset.
// World axes are REP-103 (x right, y up on screen); screen y grows downwards.

const MIN_SCALE = 0.5;    // px per metre: a 2 km map still fits a small window
const MAX_SCALE = 2000;   // px per metre: a 0.2 m robot becomes 400 px across

export class View {
  constructor() {
    this.scale = 40;
    this.ox = 0;       // screen position (CSS px) of the world origin
    this.oy = 0;
    this.width = 0;    // canvas size in CSS px
    this.height = 0;
    this.auto = true;  // true until the user pans or zooms: resizes re-fit the map
  }

  worldToScreen(x, y) {
    return [this.ox + x * this.scale, this.oy - y * this.scale];
  }

  screenToWorld(px, py) {
    return [(px - this.ox) / this.scale, (this.oy - py) / this.scale];
  }

  // Fit bounds [xmin, ymin, xmax, ymax] inside the canvas less the margins {top, right,
  // bottom, left} (CSS px, where the overlay panels sit), centred.
  fit(bounds, margins) {
    const [x0, y0, x1, y1] = bounds;
    const w = Math.max(x1 - x0, 1e-3);
    const h = Math.max(y1 - y0, 1e-3);
    let { top, right, bottom, left } = margins;
    // A window too small for the margins: use it all.
    if (this.width - left - right < 120) { left = right = 8; }
    if (this.height - top - bottom < 120) { top = bottom = 8; }
    const availW = Math.max(this.width - left - right, 1);
    const availH = Math.max(this.height - top - bottom, 1);
    this.scale = clamp(Math.min(availW / w, availH / h), MIN_SCALE, MAX_SCALE);
    const cx = left + availW / 2;
    const cy = top + availH / 2;
    this.ox = cx - ((x0 + x1) / 2) * this.scale;
    this.oy = cy + ((y0 + y1) / 2) * this.scale;
  }

  // Zoom by factor keeping the world point under (px, py) where it is.
  zoomAt(px, py, factor) {
    const [wx, wy] = this.screenToWorld(px, py);
    this.scale = clamp(this.scale * factor, MIN_SCALE, MAX_SCALE);
    this.ox = px - wx * this.scale;
    this.oy = py + wy * this.scale;
  }

  pan(dx, dy) {
    this.ox += dx;
    this.oy += dy;
  }

  // The world rectangle [xmin, ymin, xmax, ymax] that the canvas shows.
  visibleWorld() {
    const [xa, ya] = this.screenToWorld(0, this.height);
    const [xb, yb] = this.screenToWorld(this.width, 0);
    return [xa, ya, xb, yb];
  }
}

export function clamp(v, lo, hi) {
  return v < lo ? lo : v > hi ? hi : v;
}
