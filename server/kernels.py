"""The engine's inner loops, compiled with numba (plain Python loops without it).

One call moves every robot through a batch of ticks, or reads every sonar that fell due,
so that a tick costs a few calls whatever the robot count. The functions use only scalar
arithmetic and arrays, which numba compiles and CPython also runs (slowly) as written.

Walls are found through a uniform grid (``server/geometry.py`` builds it): ``wgrid`` is
(x0, y0, cell, nx, ny) as floats, ``cell_start``/``cell_items`` a CSR table of the segments
touching each cell. A ray walks the cells it crosses (Amanatides-Woo) and stops once its
best hit is nearer than the next cell; a point's nearest wall is searched in rings of cells
around it. Each segment's hit and distance are computed by the same formulas as the
brute-force loops (``ray_distance``, ``wall_distance``, kept as the reference), so the
minima are bit-identical. Robot bodies are in a second grid of linked lists (``rgrid``:
x0, y0, cell, nx, ny; ``rhead`` per cell, ``rnext``/``rprev``/``rcell`` per robot row).
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; this keeps imports working
    numba = None


def _jit(function):
    if numba is None:
        return function
    return numba.njit(cache=True, nogil=True)(function)


COMPILED = numba is not None
TWO_PI = 2.0 * math.pi
# Above this many sample points per tick (a body faster than 16 diameters a tick), a move
# is checked as MAX_PIECES swept discs instead: the work per tick stays bounded.
MAX_PIECES = 32
NO_HIT = -2  # ev_hit: -1 a wall (or the arena's edge), >= 0 the row of the robot hit


@_jit
def wrap(theta: float) -> float:
    """Wrap to [-pi, pi)."""
    wrapped = (theta + math.pi) % TWO_PI - math.pi
    return wrapped - TWO_PI if wrapped >= math.pi else wrapped


@_jit
def arc(x: float, y: float, theta: float, v: float, w: float, elapsed: float):
    """Exact unicycle motion for constant (v, w) over ``elapsed`` seconds."""
    turn = w * elapsed
    if abs(turn) < 1e-9:  # second-order straight step
        mid = theta + turn / 2.0
        return x + v * elapsed * math.cos(mid), y + v * elapsed * math.sin(mid), \
            wrap(theta + turn)
    new_theta = theta + turn
    return (x + (v / w) * (math.sin(new_theta) - math.sin(theta)),
            y - (v / w) * (math.cos(new_theta) - math.cos(theta)), wrap(new_theta))


# ---------------------------------------------------------------------- one segment
@_jit
def ray_segment(ox, oy, dx, dy, segments, j, best):
    """The hit of a ray on segment j if nearer than ``best`` (else ``best``)."""
    ax, ay = segments[j, 0], segments[j, 1]
    bx, by = segments[j, 2], segments[j, 3]
    # a segment whose box lies further than ``best`` in x or y cannot be nearer
    if (ax - ox > best and bx - ox > best) or (ox - ax > best and ox - bx > best) or \
            (ay - oy > best and by - oy > best) or (oy - ay > best and oy - by > best):
        return best
    ex, ey = bx - ax, by - ay
    denom = dx * ey - dy * ex
    if denom == 0.0:
        return best
    qx, qy = ax - ox, ay - oy
    t = (qx * ey - qy * ex) / denom
    if t < 0.0 or t >= best:
        return best
    u = (qx * dy - qy * dx) / denom
    if 0.0 <= u <= 1.0:
        return t
    return best


@_jit
def point_segment_sq(px, py, segments, j):
    """Squared distance from a point to segment j (a zero-length one is a point)."""
    ax, ay = segments[j, 0], segments[j, 1]
    ex, ey = segments[j, 2] - ax, segments[j, 3] - ay
    rx, ry = px - ax, py - ay
    length_sq = ex * ex + ey * ey
    s = 0.0
    if length_sq > 0.0:
        s = min(1.0, max(0.0, (rx * ex + ry * ey) / length_sq))
    dx, dy = rx - s * ex, ry - s * ey
    return dx * dx + dy * dy


# ---------------------------------------------------------------------- brute force (reference)
@_jit
def ray_distance(ox, oy, dx, dy, segments, best):
    """Distance along a ray to the nearest segment, if nearer than ``best`` (every segment)."""
    for j in range(segments.shape[0]):
        best = ray_segment(ox, oy, dx, dy, segments, j, best)
    return best


@_jit
def wall_distance(px, py, segments):
    """Distance from a point to the nearest segment (+inf without segments; every segment)."""
    best = math.inf
    for j in range(segments.shape[0]):
        d = point_segment_sq(px, py, segments, j)
        if d < best:
            best = d
    return math.sqrt(best)


# ---------------------------------------------------------------------- the wall grid
@_jit
def _touches_box(ax, ay, bx, by, x0, y0, x1, y1):
    """Whether segment a-b meets the box [x0, x1] x [y0, y1] (Liang-Barsky clipping)."""
    t0, t1 = 0.0, 1.0
    dx, dy = bx - ax, by - ay
    for side in range(4):
        if side == 0:
            p, q = -dx, ax - x0
        elif side == 1:
            p, q = dx, x1 - ax
        elif side == 2:
            p, q = -dy, ay - y0
        else:
            p, q = dy, y1 - ay
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            r = q / p
            if p < 0.0:
                if r > t0:
                    t0 = r
            elif r < t1:
                t1 = r
            if t0 > t1:
                return False
    return True


@_jit
def _cell_range(lo, hi, origin, cell, count):
    first = int(math.floor((lo - origin) / cell))
    last = int(math.floor((hi - origin) / cell))
    return max(0, min(count - 1, first)), max(0, min(count - 1, last))


@_jit
def grid_fill(segments, wgrid, pad, cell_start, cell_items, fill):
    """Count (``fill`` False: into cell_start[c + 1]) or list (True) the segments touching
    each cell, boxes widened by ``pad`` so that rounding never loses a segment."""
    x0, y0, h = wgrid[0], wgrid[1], wgrid[2]
    nx, ny = int(wgrid[3]), int(wgrid[4])
    cursor = cell_start.copy()
    for j in range(segments.shape[0]):
        ax, ay, bx, by = segments[j, 0], segments[j, 1], segments[j, 2], segments[j, 3]
        ix0, ix1 = _cell_range(min(ax, bx) - pad, max(ax, bx) + pad, x0, h, nx)
        iy0, iy1 = _cell_range(min(ay, by) - pad, max(ay, by) + pad, y0, h, ny)
        for iy in range(iy0, iy1 + 1):
            for ix in range(ix0, ix1 + 1):
                cx0, cy0 = x0 + ix * h - pad, y0 + iy * h - pad
                if _touches_box(ax, ay, bx, by, cx0, cy0, cx0 + h + 2 * pad, cy0 + h + 2 * pad):
                    c = iy * nx + ix
                    if fill:
                        cell_items[cursor[c]] = j
                        cursor[c] += 1
                    else:
                        cell_start[c + 1] += 1


@_jit
def grid_ray(ox, oy, dx, dy, best, segments, wgrid, cell_start, cell_items):
    """``ray_distance`` through the grid: the cells the ray crosses, nearest first, until
    the best hit is nearer than the next cell (or the grid ends)."""
    if not (math.isfinite(ox) and math.isfinite(oy) and math.isfinite(dx)
            and math.isfinite(dy)):
        return best
    x0, y0, h = wgrid[0], wgrid[1], wgrid[2]
    nx, ny = int(wgrid[3]), int(wgrid[4])
    x1, y1 = x0 + nx * h, y0 + ny * h
    t_in, t_out = 0.0, best
    if dx != 0.0:
        ta, tb = (x0 - ox) / dx, (x1 - ox) / dx
        t_in, t_out = max(t_in, min(ta, tb)), min(t_out, max(ta, tb))
    elif ox < x0 or ox > x1:
        return best
    if dy != 0.0:
        ta, tb = (y0 - oy) / dy, (y1 - oy) / dy
        t_in, t_out = max(t_in, min(ta, tb)), min(t_out, max(ta, tb))
    elif oy < y0 or oy > y1:
        return best
    if t_in > t_out:
        return best
    ix = max(0, min(nx - 1, int(math.floor((ox + t_in * dx - x0) / h))))
    iy = max(0, min(ny - 1, int(math.floor((oy + t_in * dy - y0) / h))))
    step_x = step_y = 0
    next_x = next_y = delta_x = delta_y = math.inf
    if dx > 0.0:
        step_x, next_x, delta_x = 1, (x0 + (ix + 1) * h - ox) / dx, h / dx
    elif dx < 0.0:
        step_x, next_x, delta_x = -1, (x0 + ix * h - ox) / dx, -h / dx
    if dy > 0.0:
        step_y, next_y, delta_y = 1, (y0 + (iy + 1) * h - oy) / dy, h / dy
    elif dy < 0.0:
        step_y, next_y, delta_y = -1, (y0 + iy * h - oy) / dy, -h / dy
    margin = 1e-9 * h
    while True:
        c = iy * nx + ix
        for k in range(cell_start[c], cell_start[c + 1]):
            best = ray_segment(ox, oy, dx, dy, segments, cell_items[k], best)
        if next_x < next_y:
            if next_x > best + margin:
                break
            ix += step_x
            next_x += delta_x
            if ix < 0 or ix >= nx:
                break
        else:
            if next_y > best + margin or step_y == 0:
                break
            iy += step_y
            next_y += delta_y
            if iy < 0 or iy >= ny:
                break
    return best


@_jit
def _nearest_in_cell(c, px, py, best, segments, cell_start, cell_items):
    for q in range(cell_start[c], cell_start[c + 1]):
        d = point_segment_sq(px, py, segments, cell_items[q])
        if d < best:
            best = d
    return best


@_jit
def grid_distance(px, py, cap, segments, wgrid, cell_start, cell_items):
    """``wall_distance`` through the grid, searching rings of cells around the point until
    the nearest segment found is nearer than any unsearched cell. Exact below ``cap``; at
    or beyond it, the search may stop early with a lower bound that is >= cap."""
    if not (math.isfinite(px) and math.isfinite(py)):
        return 0.0
    x0, y0, h = wgrid[0], wgrid[1], wgrid[2]
    nx, ny = int(wgrid[3]), int(wgrid[4])
    cx = max(0, min(nx - 1, int(math.floor((px - x0) / h))))
    cy = max(0, min(ny - 1, int(math.floor((py - y0) / h))))
    best = _nearest_in_cell(cy * nx + cx, px, py, math.inf, segments, cell_start, cell_items)
    k = 0
    while True:
        # every unsearched segment lies beyond the searched square's inner sides
        reach = math.inf
        if cx - k > 0:
            reach = min(reach, px - (x0 + (cx - k) * h))
        if cx + k < nx - 1:
            reach = min(reach, x0 + (cx + k + 1) * h - px)
        if cy - k > 0:
            reach = min(reach, py - (y0 + (cy - k) * h))
        if cy + k < ny - 1:
            reach = min(reach, y0 + (cy + k + 1) * h - py)
        if reach == math.inf:
            return math.sqrt(best)
        reach -= 1e-9 * (h + abs(reach))
        if reach > 0.0 and best <= reach * reach:
            return math.sqrt(best)
        if reach >= cap:
            return min(math.sqrt(best), reach)
        k += 1  # the next ring: its top and bottom rows, then its two columns
        for ix in range(max(0, cx - k), min(nx - 1, cx + k) + 1):
            if cy - k >= 0:
                best = _nearest_in_cell((cy - k) * nx + ix, px, py, best, segments,
                                        cell_start, cell_items)
            if cy + k < ny:
                best = _nearest_in_cell((cy + k) * nx + ix, px, py, best, segments,
                                        cell_start, cell_items)
        for iy in range(max(0, cy - k + 1), min(ny - 1, cy + k - 1) + 1):
            if cx - k >= 0:
                best = _nearest_in_cell(iy * nx + cx - k, px, py, best, segments,
                                        cell_start, cell_items)
            if cx + k < nx:
                best = _nearest_in_cell(iy * nx + cx + k, px, py, best, segments,
                                        cell_start, cell_items)


@_jit
def cast_rays(origins, directions, limit, segments, wgrid, cell_start, cell_items):
    result = np.empty(origins.shape[0])
    for k in range(origins.shape[0]):
        # start just beyond the limit: a hit at the limit counts, nothing further is looked for
        best = grid_ray(origins[k, 0], origins[k, 1], directions[k, 0], directions[k, 1],
                        np.nextafter(limit[k], math.inf), segments, wgrid, cell_start,
                        cell_items)
        result[k] = best if best <= limit[k] else math.inf
    return result


@_jit
def point_distances(points, segments, wgrid, cell_start, cell_items):
    result = np.empty(points.shape[0])
    for k in range(points.shape[0]):
        result[k] = grid_distance(points[k, 0], points[k, 1], math.inf, segments, wgrid,
                                  cell_start, cell_items)
    return result


@_jit
def brute_cast_rays(origins, directions, segments, limit):
    result = np.empty(origins.shape[0])
    for k in range(origins.shape[0]):
        best = ray_distance(origins[k, 0], origins[k, 1], directions[k, 0], directions[k, 1],
                            segments, math.inf)
        result[k] = best if best <= limit[k] else math.inf
    return result


@_jit
def brute_point_distances(points, segments):
    result = np.empty(points.shape[0])
    for k in range(points.shape[0]):
        result[k] = wall_distance(points[k, 0], points[k, 1], segments)
    return result


# ---------------------------------------------------------------------- the robot grid
@_jit
def robot_cell(x, y, rgrid):
    nx, ny = int(rgrid[3]), int(rgrid[4])
    ix = int(math.floor((x - rgrid[0]) / rgrid[2])) if math.isfinite(x) else 0
    iy = int(math.floor((y - rgrid[1]) / rgrid[2])) if math.isfinite(y) else 0
    return max(0, min(ny - 1, iy)) * nx + max(0, min(nx - 1, ix))


@_jit
def link(row, cell, rhead, rnext, rprev, rcell):
    first = rhead[cell]
    rnext[row], rprev[row], rcell[row] = first, -1, cell
    if first >= 0:
        rprev[first] = row
    rhead[cell] = row


@_jit
def unlink(row, rhead, rnext, rprev, rcell):
    before, after = rprev[row], rnext[row]
    if before >= 0:
        rnext[before] = after
    else:
        rhead[rcell[row]] = after
    if after >= 0:
        rprev[after] = before


@_jit
def relink(row, x, y, rgrid, rhead, rnext, rprev, rcell):
    """Keep a robot's grid cell in step with its position."""
    cell = robot_cell(x, y, rgrid)
    if cell != rcell[row]:
        unlink(row, rhead, rnext, rprev, rcell)
        link(row, cell, rhead, rnext, rprev, rcell)


@_jit
def overlapping_robot(row, x, y, r, gap, pose, radius, r_max, rgrid, rhead, rnext):
    """The first robot (not ``row``) whose disc comes within ``gap`` of the disc (x, y, r),
    touching included; -1 if none."""
    nx, ny, h = int(rgrid[3]), int(rgrid[4]), rgrid[2]
    reach = r + r_max + gap
    ix0 = max(0, int(math.floor((x - reach - rgrid[0]) / h)))
    ix1 = min(nx - 1, int(math.floor((x + reach - rgrid[0]) / h)))
    iy0 = max(0, int(math.floor((y - reach - rgrid[1]) / h)))
    iy1 = min(ny - 1, int(math.floor((y + reach - rgrid[1]) / h)))
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            j = rhead[iy * nx + ix]
            while j >= 0:
                if j != row:
                    dx, dy = pose[j, 0] - x, pose[j, 1] - y
                    limit = r + radius[j] + gap
                    if dx * dx + dy * dy <= limit * limit:
                        return j
                j = rnext[j]
    return -1


@_jit
def near_robots(row, x, y, r, cap, pose, radius, r_max, rgrid, rhead, rnext, rows, gaps):
    """The robots (not ``row``) whose disc's gap to the disc (x, y, r) is below ``cap``:
    into rows/gaps; returns their count."""
    nx, ny, h = int(rgrid[3]), int(rgrid[4]), rgrid[2]
    reach = r + r_max + cap
    ix0, ix1 = _cell_range(x - reach, x + reach, rgrid[0], h, nx)
    iy0, iy1 = _cell_range(y - reach, y + reach, rgrid[1], h, ny)
    found = 0
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            j = rhead[iy * nx + ix]
            while j >= 0:
                if j != row:
                    dx, dy = pose[j, 0] - x, pose[j, 1] - y
                    gap = math.sqrt(dx * dx + dy * dy) - r - radius[j]
                    if gap < cap:
                        rows[found], gaps[found] = j, gap
                        found += 1
                j = rnext[j]
    return found


@_jit
def robot_gap(row, x, y, r, cap, pose, radius, r_max, rgrid, rhead, rnext):
    """The gap from the disc (x, y, r) to the nearest other robot's, or ``cap`` if none is
    nearer (a lower bound of the free travel before touching one)."""
    nx, ny, h = int(rgrid[3]), int(rgrid[4]), rgrid[2]
    reach = r + r_max + cap
    ix0, ix1 = _cell_range(x - reach, x + reach, rgrid[0], h, nx)
    iy0, iy1 = _cell_range(y - reach, y + reach, rgrid[1], h, ny)
    best = cap
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            j = rhead[iy * nx + ix]
            while j >= 0:
                if j != row:
                    dx, dy = pose[j, 0] - x, pose[j, 1] - y
                    gap = math.sqrt(dx * dx + dy * dy) - r - radius[j]
                    if gap < best:
                        best = gap
                j = rnext[j]
    return best


@_jit
def _segment_distance_sq(ax, ay, bx, by, px, py):
    ex, ey = bx - ax, by - ay
    rx, ry = px - ax, py - ay
    length_sq = ex * ex + ey * ey
    s = 0.0
    if length_sq > 0.0:
        s = min(1.0, max(0.0, (rx * ex + ry * ey) / length_sq))
    dx, dy = rx - s * ex, ry - s * ey
    return dx * dx + dy * dy


@_jit
def _segments_distance_sq(ax, ay, bx, by, cx, cy, ex, ey):
    """Squared distance between segments a-b and c-e."""
    d1x, d1y, d2x, d2y = bx - ax, by - ay, ex - cx, ey - cy
    o1 = d1x * (cy - ay) - d1y * (cx - ax)
    o2 = d1x * (ey - ay) - d1y * (ex - ax)
    o3 = d2x * (ay - cy) - d2y * (ax - cx)
    o4 = d2x * (by - cy) - d2y * (bx - cx)
    if ((o1 > 0.0 and o2 < 0.0) or (o1 < 0.0 and o2 > 0.0)) and \
            ((o3 > 0.0 and o4 < 0.0) or (o3 < 0.0 and o4 > 0.0)):
        return 0.0  # they cross
    return min(_segment_distance_sq(ax, ay, bx, by, cx, cy),
               _segment_distance_sq(ax, ay, bx, by, ex, ey),
               _segment_distance_sq(cx, cy, ex, ey, ax, ay),
               _segment_distance_sq(cx, cy, ex, ey, bx, by))


@_jit
def swept_hit(row, ax, ay, bx, by, r, bounds, segments, wgrid, cell_start, cell_items,
              interact, pose, radius, r_max, rgrid, rhead, rnext):
    """What a disc of radius r swept from a to b touches: -1 a wall or the arena's edge,
    a robot's row, or NO_HIT. Cost: the cells under the sweep's box, within the arena."""
    if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(bx) and math.isfinite(by)
            and math.isfinite(r)):
        return -1
    lo_x, hi_x, lo_y, hi_y = min(ax, bx) - r, max(ax, bx) + r, min(ay, by) - r, max(ay, by) + r
    if lo_x < bounds[0] or hi_x > bounds[2] or lo_y < bounds[1] or hi_y > bounds[3]:
        return -1
    h, nx, ny = wgrid[2], int(wgrid[3]), int(wgrid[4])
    ix0, ix1 = _cell_range(lo_x, hi_x, wgrid[0], h, nx)
    iy0, iy1 = _cell_range(lo_y, hi_y, wgrid[1], h, ny)
    limit = r * r
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            c = iy * nx + ix
            for q in range(cell_start[c], cell_start[c + 1]):
                j = cell_items[q]
                if _segments_distance_sq(ax, ay, bx, by, segments[j, 0], segments[j, 1],
                                         segments[j, 2], segments[j, 3]) <= limit:
                    return -1
    if interact:
        h, nx, ny = rgrid[2], int(rgrid[3]), int(rgrid[4])
        ix0, ix1 = _cell_range(lo_x - r_max, hi_x + r_max, rgrid[0], h, nx)
        iy0, iy1 = _cell_range(lo_y - r_max, hi_y + r_max, rgrid[1], h, ny)
        for iy in range(iy0, iy1 + 1):
            for ix in range(ix0, ix1 + 1):
                j = rhead[iy * nx + ix]
                while j >= 0:
                    if j != row:
                        reach = r + radius[j]
                        if _segment_distance_sq(ax, ay, bx, by, pose[j, 0], pose[j, 1]) <= \
                                reach * reach:
                            return j
                    j = rnext[j]
    return NO_HIT


# ---------------------------------------------------------------------- sensing
@_jit
def _cone_box(ox, oy, ca, sa, edge_cos, edge_sin, half, reach):
    """The bounding box of a cone: apex, axis (ca, sa), its right edge's offset from the axis
    (edge_cos, edge_sin: the cosine and sine of -half), half angle, length. Padded."""
    pad = 1e-9 * (1.0 + reach)
    if half >= 0.5 * math.pi:
        return ox - reach - pad, oy - reach - pad, ox + reach + pad, oy + reach + pad
    rx, ry = ca * edge_cos - sa * edge_sin, sa * edge_cos + ca * edge_sin  # the two edges
    lx, ly = ca * edge_cos + sa * edge_sin, sa * edge_cos - ca * edge_sin
    lo_x, hi_x = min(0.0, rx, lx), max(0.0, rx, lx)
    lo_y, hi_y = min(0.0, ry, ly), max(0.0, ry, ly)
    # an axis direction between the edges (less than a half turn apart) is an extreme too
    if rx * 0.0 - ry * 1.0 >= 0.0 and 1.0 * ly - 0.0 * lx >= 0.0:
        hi_x = 1.0
    if rx * 0.0 - ry * -1.0 >= 0.0 and -1.0 * ly - 0.0 * lx >= 0.0:
        lo_x = -1.0
    if rx * 1.0 - ry * 0.0 >= 0.0 and 0.0 * ly - 1.0 * lx >= 0.0:
        hi_y = 1.0
    if rx * -1.0 - ry * 0.0 >= 0.0 and 0.0 * ly + 1.0 * lx >= 0.0:
        lo_y = -1.0
    return (ox + reach * lo_x - pad, oy + reach * lo_y - pad, ox + reach * hi_x + pad,
            oy + reach * hi_y + pad)


ANGLE_MARGIN = 2e-5  # rad: beyond the error of bearing() (below 2e-6) and its rounding


@_jit
def bearing(y, x):
    """atan2(y, x) within 2e-6 rad, for the conservative spans below (a minimax polynomial
    for atan on [0, 1], then the octant; twice as fast as math.atan2). (0, 0) gives NaN."""
    ax, ay = abs(x), abs(y)
    a = min(ax, ay) / max(ax, ay)
    s = a * a
    r = a * (0.99997726 + s * (-0.33262347 + s * (0.19354346 + s * (-0.11643287 + s * (
        0.05265332 + s * -0.01172120)))))
    if ay > ax:
        r = 0.5 * math.pi - r
    if x < 0.0:
        r = math.pi - r
    return -r if y < 0.0 else r


@_jit
def _ray_span(phi_lo, phi_hi, first_offset, spacing, count):
    """The rays (indices, inclusive) whose offsets may lie in [phi_lo, phi_hi], one more
    each side; (1, 0) for none."""
    lo = max(0, int(math.ceil((phi_lo - ANGLE_MARGIN - first_offset) / spacing)) - 1)
    hi = min(count - 1, int(math.floor((phi_hi + ANGLE_MARGIN - first_offset) / spacing)) + 1)
    return lo, hi


@_jit
def sense(due, pose, s_robot, s_mount, s_rstart, s_rcount, r_angle, r_cos, r_sin, s_max,
          segments, wgrid, cell_start, cell_items, seen, stamp, interact, n_robots, radius,
          near_first, r_max, rgrid, rhead, rnext, cand, spans, span_near, dirs, dir_stamp):
    """The nearest hit within range over each due sensor's rays, from its mount on its
    robot (+inf when nothing is within the sensor's max range). With ``interact``, other
    robots' discs are hit too.

    Per sensor, the segments in the grid cells under its cone are gathered once (each once:
    ``seen``, stamped), and each is tried only with the rays that point at it (its bearing
    span, with a margin), so a ray is cast only where something may be hit; each hit is the
    formula of ``ray_segment`` as in the brute-force loop: the same minimum, bit for bit.
    Bodies are hit by the same rays, turned from the cone's own (``r_cos``, ``r_sin``: the
    offsets' cosines and sines), only those in the cone, nearest first; in a crowd, those
    within ``near_first`` m first of all (the nearest hides the rest). Segments are tried
    nearest first too, and those beyond the best hit not at all. Scratch: ``cand`` (robot
    rows, 5), ``spans[:, 0]`` and ``span_near`` (a row per segment), ``dirs`` (MAX_RAYS, 2),
    ``dir_stamp`` (MAX_RAYS); ``stamp`` a one-element counter.
    """
    nearest = np.empty(due.shape[0])
    h, nx, ny = wgrid[2], int(wgrid[3]), int(wgrid[4])
    for j in range(due.shape[0]):
        s = due[j]
        i = s_robot[s]
        x, y, th = pose[i, 0], pose[i, 1], pose[i, 2]
        mx, my, mt = s_mount[s, 0], s_mount[s, 1], s_mount[s, 2]
        c, si = math.cos(th), math.sin(th)
        ox, oy = x + c * mx - si * my, y + si * mx + c * my
        reach = s_max[s] * (1.0 + 1e-9) + 1e-9  # nothing further matters: it is no return
        best = reach
        first, count = s_rstart[s], s_rcount[s]
        axis = th + mt
        low, high = r_angle[first], r_angle[first + count - 1]
        spacing = (high - low) / (count - 1)
        stamp[0] += 1
        mark = stamp[0]
        ca, sa = math.cos(axis), math.sin(axis)
        # other bodies first (cheap rays, turned from the cone's own): they may shorten the
        # reach that the walls are then looked for in
        if interact and n_robots > 1:
            # near ones first: in a crowd the nearest body is close, and hides the rest
            half = max(abs(low), abs(high))
            near = min(best, near_first)
            best = _hit_bodies(i, ox, oy, ca, sa, r_cos, r_sin, first, count, low, spacing,
                               half, -1.0, near, best, pose, radius, r_max, rgrid, rhead, rnext,
                               cand)
            if best >= near and near < reach:
                best = _hit_bodies(i, ox, oy, ca, sa, r_cos, r_sin, first, count, low,
                                   spacing, half, near, best, best, pose, radius, r_max, rgrid,
                                   rhead, rnext, cand)
        # the walls, within what the bodies left
        lo_x, lo_y, hi_x, hi_y = _cone_box(ox, oy, ca, sa, r_cos[first], r_sin[first],
                                           max(abs(low), abs(high)), best)
        pad = 1e-6 * h
        ix0, ix1 = _cell_range(lo_x - pad, hi_x + pad, wgrid[0], h, nx)
        iy0, iy1 = _cell_range(lo_y - pad, hi_y + pad, wgrid[1], h, ny)
        limit_sq = (best * (1.0 + 1e-9)) ** 2
        found = 0
        for iy in range(iy0, iy1 + 1):
            for ix in range(ix0, ix1 + 1):
                cell = iy * nx + ix
                for k in range(cell_start[cell], cell_start[cell + 1]):
                    g = cell_items[k]
                    if seen[g] == mark:
                        continue
                    seen[g] = mark
                    near_sq = point_segment_sq(ox, oy, segments, g)
                    if near_sq > limit_sq:
                        continue
                    at = found  # in by distance, nearest first
                    while at > 0 and span_near[at - 1] > near_sq:
                        spans[at, 0], span_near[at] = spans[at - 1, 0], span_near[at - 1]
                        at -= 1
                    spans[at, 0], span_near[at] = g, near_sq
                    found += 1
        for k in range(found):
            near_sq = span_near[k]
            if near_sq > (best * (1.0 + 1e-9)) ** 2:
                break  # this one and the rest lie beyond the best hit
            g = spans[k, 0]
            lo, hi = 0, count - 1
            if near_sq > 1e-12:  # the rays that point at it: its bearing span
                ux, uy = segments[g, 0] - ox, segments[g, 1] - oy
                vx, vy = segments[g, 2] - ox, segments[g, 3] - oy
                p1 = bearing(ca * uy - sa * ux, ca * ux + sa * uy)
                p2 = bearing(ca * vy - sa * vx, ca * vx + sa * vy)
                if abs(p1 - p2) < math.pi - ANGLE_MARGIN:  # else: it spans behind
                    lo, hi = _ray_span(min(p1, p2), max(p1, p2), low, spacing, count)
            for q in range(lo, hi + 1):
                if dir_stamp[q] != mark:
                    a = axis + r_angle[first + q]
                    dirs[q, 0], dirs[q, 1] = math.cos(a), math.sin(a)
                    dir_stamp[q] = mark
                best = ray_segment(ox, oy, dirs[q, 0], dirs[q, 1], segments, g, best)
        nearest[j] = best if best < reach else math.inf
    return nearest


@_jit
def _hit_bodies(row, ox, oy, ca, sa, r_cos, r_sin, first, count, low, spacing, half, done,
                reach, best, pose, radius, r_max, rgrid, rhead, rnext, cand):
    """The nearest hit of the cone's rays on other bodies whose gap is in [done, reach),
    if nearer than ``best`` (else ``best``)."""
    found = _cone_robots(row, ox, oy, ca, sa, r_cos[first], r_sin[first], half, reach, pose,
                         radius, r_max, rgrid, rhead, rnext, cand)
    for k in range(found):  # nearest first: the rest may be beyond the best hit
        if cand[k, 3] >= best:
            break
        if cand[k, 3] < done:
            continue  # looked at already (a gap below ``done``)
        fx, fy, rj, dist = ox - cand[k, 0], oy - cand[k, 1], cand[k, 2], cand[k, 4]
        inside = fx * fx + fy * fy - rj * rj
        if inside <= 0.0 or dist <= rj + 1e-9:
            return 0.0  # the sensor is within another body
        toward = bearing(-(ca * fy - sa * fx), -(ca * fx + sa * fy))
        spread = rj / math.sqrt(inside)  # tan(asin(r / d)) bounds the half angle
        lo, hi = _ray_span(toward - spread, toward + spread, low, spacing, count)
        for q in range(lo, hi + 1):
            oc, os = r_cos[first + q], r_sin[first + q]
            b = fx * (ca * oc - sa * os) + fy * (sa * oc + ca * os)
            disc = b * b - inside
            if disc < 0.0 or b > 0.0:
                continue
            t = -b - math.sqrt(disc)
            if t < best:
                best = t
    return best


@_jit
def _cone_robots(row, ox, oy, ca, sa, edge_cos, edge_sin, half, best, pose, radius, r_max,
                 rgrid, rhead, rnext, cand):
    """Robots (not ``row``) whose disc may meet the cone's rays before ``best``: into cand
    (x, y, r, the gap to it, its centre's distance), nearest gap first; returns their
    count. ``edge_cos``/``edge_sin``: the first ray's offset (the right edge, -half)."""
    lo_x, lo_y, hi_x, hi_y = _cone_box(ox, oy, ca, sa, edge_cos, edge_sin, half, best)
    h, nx, ny = rgrid[2], int(rgrid[3]), int(rgrid[4])
    ix0, ix1 = _cell_range(lo_x - r_max, hi_x + r_max, rgrid[0], h, nx)
    iy0, iy1 = _cell_range(lo_y - r_max, hi_y + r_max, rgrid[1], h, ny)
    # the cone's edges: right (offset -half) and left (+half, its mirror image)
    rx, ry = ca * edge_cos - sa * edge_sin, sa * edge_cos + ca * edge_sin
    lx, ly = ca * edge_cos + sa * edge_sin, sa * edge_cos - ca * edge_sin
    wedge = half < 0.5 * math.pi
    found = 0
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            j = rhead[iy * nx + ix]
            while j >= 0:
                if j != row:
                    qx, qy = pose[j, 0] - ox, pose[j, 1] - oy
                    rj = radius[j]
                    margin = rj + 1e-9
                    if not (wedge and (ca * qx + sa * qy < -margin or rx * qy - ry * qx < -margin
                                       or qx * ly - qy * lx < -margin)):  # not beside, behind
                        dist = math.sqrt(qx * qx + qy * qy)
                        gap = dist - rj
                        if gap < best:
                            k = found  # insertion by gap
                            while k > 0 and cand[k - 1, 3] > gap:
                                for c in range(5):
                                    cand[k, c] = cand[k - 1, c]
                                k -= 1
                            cand[k, 0], cand[k, 1], cand[k, 2] = pose[j, 0], pose[j, 1], rj
                            cand[k, 3], cand[k, 4] = gap, dist
                            found += 1
                j = rnext[j]
    return found


# ---------------------------------------------------------------------- motion
@_jit
def _inside(x, y, r, bounds):
    return (x - r >= bounds[0]) and (x + r <= bounds[2]) and (y - r >= bounds[1]) and \
        (y + r <= bounds[3])


@_jit
def stuck_at(i, pose, anchor):
    """Whether the robot's anchor is its pose, bit for bit."""
    return anchor[i, 0] == pose[i, 0] and anchor[i, 1] == pose[i, 1] and \
        anchor[i, 2] == pose[i, 2]


@_jit
def cmd_timeout(n, cmd, cmd_time, applied, anchor, anchor_tick, pose, ticks, timeout, eps,
                next_time):
    """Zero the commands stale at ``next_time`` (re-anchored); the earliest deadline left."""
    earliest = math.inf
    for i in range(n):
        if cmd[i, 0] == 0.0 and cmd[i, 1] == 0.0:
            continue
        deadline = cmd_time[i] + timeout + eps
        if deadline < next_time:
            cmd[i, 0] = cmd[i, 1] = 0.0
            applied[i, 0] = applied[i, 1] = 0.0
            anchor[i, 0], anchor[i, 1], anchor[i, 2] = pose[i, 0], pose[i, 1], pose[i, 2]
            anchor_tick[i] = ticks
        elif deadline < earliest:
            earliest = deadline
    return earliest


@_jit
def move_bodies(n, pose, anchor, anchor_tick, applied, radius, clearance, blocked, distance,
                vel, serial, touch, segments, wgrid, cell_start, cell_items, horizon, bounds,
                interact, r_max, rgrid, rhead, rnext, rprev, rcell, rclear, gap_cap, stuck,
                stuck_vw, start, batch, tick_dt, active, ev_row, ev_tick, ev_hit, ev_x, ev_y):
    """Move every robot through ``batch`` ticks from tick ``start`` (arrays updated in place);
    returns the number of collision events written to ev_* (robot row, tick, what it hit:
    -1 a wall or the arena's edge, else the other robot's row; where the robot is).

    A robot's pose is integrated from its anchor (where its velocity began). A robot whose
    clearance (a lower bound of its distance to any wall) exceeds the batch's path, and whose
    ``rclear`` (a lower bound of its gap to any other robot, looked up again only when it
    runs out) exceeds what it and the fastest robot can travel in the batch, skips the
    geometry (conservative advancement).
    The others are checked tick by tick, all of them in row order within a tick (so that
    robots see each other's current positions): at every tick, and every half radius for
    fast ones (at most MAX_PIECES points a tick; a faster body is checked as swept discs).
    A move that would collide leaves the robot at its last free pose, blocked; a new bump
    (not a held push) is an event, and one robot bumping into another is an event for both.
    ``vel`` gets the velocities applied over the batch (zero for a blocked robot).

    ``stuck[i]``: the robot's first sample from its pose, one tick ahead, hit a wall, with
    the velocity ``stuck_vw[i]``: while it has that velocity from that pose, the sample would
    be computed again bit for bit (walls stay), so it stays blocked without the geometry.
    """
    end = start + batch
    crowd = interact and n > 1
    fastest = 0.0
    if crowd:
        for i in range(n):
            fastest = max(fastest, abs(applied[i, 0]))
    reach_all = fastest * batch * tick_dt
    n_active = 0
    checks = np.zeros(n, np.int64)
    for i in range(n):
        v, w = applied[i, 0], applied[i, 1]
        vel[i, 0], vel[i, 1] = v, w
        if v == 0.0 and w == 0.0:
            blocked[i] = False
            anchor[i, 0], anchor[i, 1], anchor[i, 2] = pose[i, 0], pose[i, 1], pose[i, 2]
            anchor_tick[i] = end
            continue
        if stuck[i] and blocked[i] and anchor_tick[i] == start and stuck_vw[i, 0] == v and \
                stuck_vw[i, 1] == w and stuck_at(i, pose, anchor):
            vel[i, 0], vel[i, 1] = 0.0, 0.0  # pushing on at the same wall: still blocked
            anchor_tick[i] = end
            continue
        stuck[i] = False
        path = abs(v) * batch * tick_dt
        walls_free = clearance[i] > path + 1e-9
        robots_free = True
        if crowd:
            need = path + reach_all + 1e-9
            if rclear[i] <= need:
                rclear[i] = robot_gap(i, pose[i, 0], pose[i, 1], radius[i], gap_cap, pose,
                                      radius, r_max, rgrid, rhead, rnext)
            robots_free = rclear[i] > need
        if walls_free and robots_free:
            pose[i, 0], pose[i, 1], pose[i, 2] = arc(anchor[i, 0], anchor[i, 1], anchor[i, 2],
                                                     v, w, (end - anchor_tick[i]) * tick_dt)
            clearance[i] -= path
            distance[i] += path
            blocked[i] = False
            if path > 0.0:
                touch[i] = -1
            if interact:
                relink(i, pose[i, 0], pose[i, 1], rgrid, rhead, rnext, rprev, rcell)
            continue
        active[n_active] = i
        n_active += 1
        # what this robot must be checked against, tick by tick (walls: 2, robots: 4)
        checks[n_active - 1] = (0 if walls_free else 2) + (0 if robots_free else 4)
    events = 0
    # per active robot: 0 moving, 1 done; free ticks so far; the clearance at the last one
    done = np.zeros(n_active, np.bool_)
    free_ticks = np.zeros(n_active, np.int64)
    last_clear = np.zeros(n_active)
    for t in range(batch):
        for a in range(n_active):
            if done[a]:
                continue
            i = active[a]
            v, w = applied[i, 0], applied[i, 1]
            ax, ay, ath, at = anchor[i, 0], anchor[i, 1], anchor[i, 2], anchor_tick[i]
            r = radius[i]
            step = abs(v) * tick_dt
            wanted = step / (0.5 * r)
            swept = not wanted <= MAX_PIECES  # also NaN
            pieces = MAX_PIECES if swept else max(1, int(math.ceil(wanted)))
            hit = NO_HIT
            px, py = pose[i, 0], pose[i, 1]
            for p in range(1, pieces + 1):
                k = t * pieces + p
                x, y, th = arc(ax, ay, ath, v, w, (start + k / pieces - at) * tick_dt)
                if swept:
                    # the disc swept along the chord, widened by how far the arc can bow
                    length = step / pieces
                    bow = 0.5 * length
                    if w != 0.0:  # an arc of radius |v / w|: its sagitta, or its diameter
                        turn = abs(w) * tick_dt / pieces
                        bend = 2.0 * abs(v / w)
                        if turn < math.pi:
                            bend *= math.sin(0.25 * turn) ** 2
                        bow = min(bow, bend)
                    hit = swept_hit(i, px, py, x, y, r + bow, bounds, segments, wgrid,
                                    cell_start, cell_items, interact, pose, radius, r_max,
                                    rgrid, rhead, rnext)
                    clear = 0.0
                    px, py = x, y
                else:
                    clear = math.inf
                    if checks[a] & 2:
                        clear = grid_distance(x, y, r + horizon, segments, wgrid, cell_start,
                                              cell_items)
                        if clear <= r or not _inside(x, y, r, bounds):
                            hit = -1
                    if hit == NO_HIT and checks[a] & 4:
                        j = overlapping_robot(i, x, y, r, 0.0, pose, radius, r_max, rgrid,
                                              rhead, rnext)
                        if j >= 0:
                            hit = j
                if hit != NO_HIT:
                    break
                if p == pieces:
                    free_ticks[a] = t + 1
                    pose[i, 0], pose[i, 1], pose[i, 2] = x, y, th
                    last_clear[a] = clear
                    touch[i] = -1
                    if interact:
                        relink(i, x, y, rgrid, rhead, rnext, rprev, rcell)
            if hit == NO_HIT:
                continue
            done[a] = True
            moved = free_ticks[a]
            distance[i] += step * moved
            vel[i, 0], vel[i, 1] = 0.0, 0.0
            new = moved > 0 or not blocked[i]
            if hit >= 0:
                new = new and touch[i] != serial[hit]
            if new:
                tick = start + moved + 1
                ev_row[events], ev_tick[events], ev_hit[events] = i, tick, hit
                ev_x[events], ev_y[events] = pose[i, 0], pose[i, 1]
                events += 1
                if hit >= 0:  # a collision for both
                    touch[i], touch[hit] = serial[hit], serial[i]
                    ev_row[events], ev_tick[events], ev_hit[events] = hit, tick, i
                    ev_x[events], ev_y[events] = pose[hit, 0], pose[hit, 1]
                    events += 1
            blocked[i] = True
            if hit < 0:
                clearance[i] = 0.0
                # the first sample, one tick from the anchor at the pose: it will be again
                stuck[i] = moved == 0 and pieces == 1 and not swept and at == start and \
                    stuck_at(i, pose, anchor)
                stuck_vw[i, 0], stuck_vw[i, 1] = v, w
            elif moved > 0:  # stopped by a robot: the walls' bound at the new pose
                if checks[a] & 2:
                    edge = min(pose[i, 0] - bounds[0], bounds[2] - pose[i, 0],
                               pose[i, 1] - bounds[1], bounds[3] - pose[i, 1])
                    clearance[i] = min(last_clear[a], edge) - r
                else:
                    clearance[i] -= step * moved
            anchor[i, 0], anchor[i, 1], anchor[i, 2] = pose[i, 0], pose[i, 1], pose[i, 2]
            anchor_tick[i] = end
    for a in range(n_active):
        if done[a]:
            continue
        i = active[a]
        r = radius[i]
        if checks[a] & 2:
            edge = min(pose[i, 0] - bounds[0], bounds[2] - pose[i, 0],
                       pose[i, 1] - bounds[1], bounds[3] - pose[i, 1])
            clearance[i] = min(last_clear[a], edge) - r
        else:  # walls were not in reach: as for a free robot
            clearance[i] -= abs(applied[i, 0]) * batch * tick_dt
        distance[i] += abs(applied[i, 0]) * tick_dt * batch
        blocked[i] = False
    if crowd:  # every gap may have shrunk by what both ends could travel
        for i in range(n):
            rclear[i] -= abs(applied[i, 0]) * batch * tick_dt + reach_all
    return events


@_jit
def finish_readings(values, due, s_robot, s_slot, s_min, s_max, s_seq, s_next, s_period,
                    s_silent_at, now, eps, advance):
    """REP-117 classification, sequence numbers, the next due time, silence (in place);
    returns the readings of the sensors that speak: robot rows, sensor rows, slots,
    sequence numbers, stamps, ranges."""
    count = 0
    for j in range(due.shape[0]):
        count += s_silent_at[due[j]] > now + eps  # a silent sensor keeps its schedule only
    robot = np.empty(count, np.int64)
    sensor = np.empty(count, np.int64)
    slot = np.empty(count, np.int64)
    seq = np.empty(count, np.int64)
    stamp = np.full(count, now)
    value = np.empty(count)
    k = 0
    for j in range(due.shape[0]):
        s = due[j]
        v = values[j]
        if v > s_max[s]:
            v = math.inf
        elif v < s_min[s]:
            v = -math.inf
        if s_silent_at[s] > now + eps:
            robot[k], sensor[k], slot[k], seq[k], value[k] = s_robot[s], s, s_slot[s], \
                s_seq[s], v
            k += 1
        if advance:
            s_seq[s] += 1
            nxt = s_next[s] + s_period[s]
            # a sensor never fires twice in one tick, even after a long step
            s_next[s] = now + s_period[s] if nxt <= now + eps else nxt
    return robot, sensor, slot, seq, stamp, value
