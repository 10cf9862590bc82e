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
        best = grid_ray(origins[k, 0], origins[k, 1], directions[k, 0], directions[k, 1],
                        math.inf, segments, wgrid, cell_start, cell_items)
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
def _cone_box(ox, oy, axis, half, reach):
    """The bounding box of a cone (apex, axis angle, half angle, length)."""
    if half >= 0.5 * math.pi:
        return ox - reach, oy - reach, ox + reach, oy + reach
    lo_x = hi_x = ox
    lo_y = hi_y = oy
    for q in range(6):
        if q == 0:
            a = axis - half
        elif q == 1:
            a = axis + half
        else:
            a = (q - 2) * 0.5 * math.pi
            if abs(wrap(a - axis)) > half:
                continue
        x, y = ox + reach * math.cos(a), oy + reach * math.sin(a)
        lo_x, hi_x, lo_y, hi_y = min(lo_x, x), max(hi_x, x), min(lo_y, y), max(hi_y, y)
    return lo_x, lo_y, hi_x, hi_y


@_jit
def sense(due, pose, s_robot, s_mount, s_rstart, s_rcount, r_angle, s_max, segments, wgrid,
          cell_start, cell_items, interact, n_robots, radius, r_max, rgrid, rhead, rnext,
          cand):
    """The nearest hit within range over each due sensor's rays, from its mount on its
    robot (+inf when nothing is within the sensor's max range). With ``interact``, other
    robots' discs are hit too (``cand``: scratch of n_robots rows)."""
    nearest = np.empty(due.shape[0])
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
        for q in range(first, first + count):
            a = th + mt + r_angle[q]
            best = grid_ray(ox, oy, math.cos(a), math.sin(a), best, segments, wgrid,
                            cell_start, cell_items)
        if interact and n_robots > 1:
            found = _cone_robots(i, ox, oy, th + mt, r_angle[first], r_angle[first + count - 1],
                                 best, pose, radius, r_max, rgrid, rhead, rnext, cand)
            for q in range(first, first + count):
                a = th + mt + r_angle[q]
                dx, dy = math.cos(a), math.sin(a)
                for k in range(found):
                    fx, fy = ox - cand[k, 0], oy - cand[k, 1]
                    b = fx * dx + fy * dy
                    inside = fx * fx + fy * fy - cand[k, 2] * cand[k, 2]
                    if inside <= 0.0:
                        best = 0.0  # the sensor is within another body
                        continue
                    disc = b * b - inside
                    if disc < 0.0 or b > 0.0:
                        continue
                    t = -b - math.sqrt(disc)
                    if t < best:
                        best = t
        nearest[j] = best if best < reach else math.inf
    return nearest


@_jit
def _cone_robots(row, ox, oy, axis, low, high, best, pose, radius, r_max, rgrid, rhead, rnext,
                 cand):
    """Robots (not ``row``) whose disc may meet the cone's rays before ``best``, into cand
    (x, y, r); returns their count."""
    half = max(abs(low), abs(high))
    lo_x, lo_y, hi_x, hi_y = _cone_box(ox, oy, axis, half, best)
    h, nx, ny = rgrid[2], int(rgrid[3]), int(rgrid[4])
    ix0, ix1 = _cell_range(lo_x - r_max, hi_x + r_max, rgrid[0], h, nx)
    iy0, iy1 = _cell_range(lo_y - r_max, hi_y + r_max, rgrid[1], h, ny)
    ca, sa = math.cos(axis), math.sin(axis)
    found = 0
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            j = rhead[iy * nx + ix]
            while j >= 0:
                if j != row:
                    qx, qy = pose[j, 0] - ox, pose[j, 1] - oy
                    dist = math.sqrt(qx * qx + qy * qy)
                    rj = radius[j]
                    if dist - rj < best:
                        near = dist <= rj
                        if not near:
                            bearing = math.atan2(ca * qy - sa * qx, ca * qx + sa * qy)
                            spread = math.asin(min(1.0, rj / dist)) + 1e-9
                            near = low - spread <= bearing <= high + spread
                        if near:
                            cand[found, 0], cand[found, 1], cand[found, 2] = pose[j, 0], \
                                pose[j, 1], rj
                            found += 1
                j = rnext[j]
    return found


# ---------------------------------------------------------------------- motion
@_jit
def _inside(x, y, r, bounds):
    return (x - r >= bounds[0]) and (x + r <= bounds[2]) and (y - r >= bounds[1]) and \
        (y + r <= bounds[3])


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
                interact, r_max, rgrid, rhead, rnext, rprev, rcell, start, batch, tick_dt,
                active, ev_row, ev_tick, ev_hit, ev_x, ev_y):
    """Move every robot through ``batch`` ticks from tick ``start`` (arrays updated in place);
    returns the number of collision events written to ev_* (robot row, tick, what it hit:
    -1 a wall or the arena's edge, else the other robot's row; where the robot is).

    A robot's pose is integrated from its anchor (where its velocity began). A robot whose
    clearance (a lower bound of its distance to any wall) exceeds the batch's path, and that
    no other robot can reach in the batch, skips the geometry (conservative advancement).
    The others are checked tick by tick, all of them in row order within a tick (so that
    robots see each other's current positions): at every tick, and every half radius for
    fast ones (at most MAX_PIECES points a tick; a faster body is checked as swept discs).
    A move that would collide leaves the robot at its last free pose, blocked; a new bump
    (not a held push) is an event, and one robot bumping into another is an event for both.
    ``vel`` gets the velocities applied over the batch (zero for a blocked robot).
    """
    end = start + batch
    crowd = interact and n > 1
    fastest = 0.0
    if crowd:
        for i in range(n):
            fastest = max(fastest, abs(applied[i, 0]))
    reach_all = fastest * batch * tick_dt
    n_active = 0
    for i in range(n):
        v, w = applied[i, 0], applied[i, 1]
        vel[i, 0], vel[i, 1] = v, w
        if v == 0.0 and w == 0.0:
            blocked[i] = False
            anchor[i, 0], anchor[i, 1], anchor[i, 2] = pose[i, 0], pose[i, 1], pose[i, 2]
            anchor_tick[i] = end
            continue
        path = abs(v) * batch * tick_dt
        free = clearance[i] > path + 1e-9
        if free and crowd:
            free = overlapping_robot(i, pose[i, 0], pose[i, 1], radius[i],
                                     path + reach_all + 1e-9, pose, radius, r_max, rgrid, rhead,
                                     rnext) < 0
        if free:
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
                    clear = grid_distance(x, y, r + horizon, segments, wgrid, cell_start,
                                          cell_items)
                    if clear <= r or not _inside(x, y, r, bounds):
                        hit = -1
                    elif crowd:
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
            clearance[i] = 0.0
            anchor[i, 0], anchor[i, 1], anchor[i, 2] = pose[i, 0], pose[i, 1], pose[i, 2]
            anchor_tick[i] = end
    for a in range(n_active):
        if done[a]:
            continue
        i = active[a]
        r = radius[i]
        edge = min(pose[i, 0] - bounds[0], bounds[2] - pose[i, 0],
                   pose[i, 1] - bounds[1], bounds[3] - pose[i, 1])
        clearance[i] = min(last_clear[a], edge) - r
        distance[i] += abs(applied[i, 0]) * tick_dt * batch
        blocked[i] = False
    return events


@_jit
def finish_readings(values, due, s_min, s_max, s_seq, s_next, s_period, s_silent_at, now,
                    eps, advance, seqs, speaks):
    """REP-117 classification, sequence numbers, the next due time, silence; in place."""
    for j in range(due.shape[0]):
        s = due[j]
        value = values[j]
        if value > s_max[s]:
            values[j] = math.inf
        elif value < s_min[s]:
            values[j] = -math.inf
        seqs[j] = s_seq[s]
        speaks[j] = s_silent_at[s] > now + eps  # a silent sensor keeps its schedule only
        if advance:
            s_seq[s] += 1
            nxt = s_next[s] + s_period[s]
            # a sensor never fires twice in one tick, even after a long step
            s_next[s] = now + s_period[s] if nxt <= now + eps else nxt
