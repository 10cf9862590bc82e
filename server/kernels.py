"""The engine's inner loops, compiled with numba (plain Python loops without it).

One call moves every robot through a batch of ticks, or reads every sonar that fell due,
so that a tick costs a few calls whatever the robot count. The functions use only scalar
arithmetic and arrays, which numba compiles and CPython also runs (slowly) as written.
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


@_jit
def ray_distance(ox, oy, dx, dy, segments, best):
    """Distance along a ray to the nearest segment, if nearer than ``best``."""
    for j in range(segments.shape[0]):
        ax, ay = segments[j, 0], segments[j, 1]
        bx, by = segments[j, 2], segments[j, 3]
        # a segment whose box lies further than ``best`` in x or y cannot be nearer
        if (ax - ox > best and bx - ox > best) or (ox - ax > best and ox - bx > best) or \
                (ay - oy > best and by - oy > best) or (oy - ay > best and oy - by > best):
            continue
        ex, ey = bx - ax, by - ay
        denom = dx * ey - dy * ex
        if denom == 0.0:
            continue
        qx, qy = ax - ox, ay - oy
        t = (qx * ey - qy * ex) / denom
        if t < 0.0 or t >= best:
            continue
        u = (qx * dy - qy * dx) / denom
        if 0.0 <= u <= 1.0:
            best = t
    return best


@_jit
def wall_distance(px, py, segments):
    """Distance from a point to the nearest segment (+inf without segments)."""
    best = math.inf
    for j in range(segments.shape[0]):
        ax, ay = segments[j, 0], segments[j, 1]
        ex, ey = segments[j, 2] - ax, segments[j, 3] - ay
        rx, ry = px - ax, py - ay
        length_sq = ex * ex + ey * ey
        s = 0.0
        if length_sq > 0.0:
            s = min(1.0, max(0.0, (rx * ex + ry * ey) / length_sq))
        dx, dy = rx - s * ex, ry - s * ey
        d = dx * dx + dy * dy
        if d < best:
            best = d
    return math.sqrt(best)


@_jit
def cast_rays(origins, directions, segments, limit):
    result = np.empty(origins.shape[0])
    for k in range(origins.shape[0]):
        best = ray_distance(origins[k, 0], origins[k, 1], directions[k, 0], directions[k, 1],
                            segments, math.inf)
        result[k] = best if best <= limit[k] else math.inf
    return result


@_jit
def point_distances(points, segments):
    result = np.empty(points.shape[0])
    for k in range(points.shape[0]):
        result[k] = wall_distance(points[k, 0], points[k, 1], segments)
    return result


@_jit
def sense(pose, s_robot, s_mount, r_start, r_count, r_angle, due, segments, s_max):
    """The nearest hit within range over each due sensor's rays, from its mount on its
    robot (+inf when nothing is within the sensor's max range)."""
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
        for q in range(r_start[s], r_start[s] + r_count[s]):
            a = th + mt + r_angle[q]
            best = ray_distance(ox, oy, math.cos(a), math.sin(a), segments, best)
        nearest[j] = best if best < reach else math.inf
    return nearest


@_jit
def _inside(x, y, r, bounds):
    return (x - r >= bounds[0]) and (x + r <= bounds[2]) and (y - r >= bounds[1]) and \
        (y + r <= bounds[3])


@_jit
def move_bodies(pose, anchor, anchor_tick, applied, radius, clearance, blocked, distance,
                segments, bounds, start, batch, tick_dt, bump_tick, vel):
    """Move every robot through ``batch`` ticks from tick ``start`` (arrays updated in place).

    A robot's pose is integrated from its anchor (where its velocity began). A robot whose
    clearance (a lower bound of its distance to any wall) exceeds the batch's path skips
    the geometry (conservative advancement); the others are checked at every tick, and
    every half radius for fast ones. A move that would collide leaves the robot at its last
    free pose, blocked; ``bump_tick[i]`` is the tick of a new bump (not a held push), or -1.
    ``vel`` gets the velocities applied over the batch (zero for a blocked robot).
    """
    end = start + batch
    for i in range(pose.shape[0]):
        bump_tick[i] = -1
        v, w = applied[i, 0], applied[i, 1]
        vel[i, 0], vel[i, 1] = v, w
        if v == 0.0 and w == 0.0:
            blocked[i] = False
            anchor[i, 0], anchor[i, 1], anchor[i, 2] = pose[i, 0], pose[i, 1], pose[i, 2]
            anchor_tick[i] = end
            continue
        ax, ay, ath, at = anchor[i, 0], anchor[i, 1], anchor[i, 2], anchor_tick[i]
        speed = abs(v)
        path = speed * batch * tick_dt
        if clearance[i] > path + 1e-9:
            pose[i, 0], pose[i, 1], pose[i, 2] = arc(ax, ay, ath, v, w, (end - at) * tick_dt)
            clearance[i] -= path
            distance[i] += path
            blocked[i] = False
            continue
        r = radius[i]
        step = speed * tick_dt
        pieces = max(1, int(math.ceil(step / (0.5 * r))))
        free_ticks = 0
        hit = False
        last_clear = 0.0
        for k in range(1, batch * pieces + 1):
            x, y, th = arc(ax, ay, ath, v, w, (start + k / pieces - at) * tick_dt)
            clear = wall_distance(x, y, segments)
            if clear <= r or not _inside(x, y, r, bounds):
                hit = True
                break
            if k % pieces == 0:
                free_ticks = k // pieces
                pose[i, 0], pose[i, 1], pose[i, 2] = x, y, th
                last_clear = clear
        if not hit:
            edge = min(pose[i, 0] - bounds[0], bounds[2] - pose[i, 0],
                       pose[i, 1] - bounds[1], bounds[3] - pose[i, 1])
            clearance[i] = min(last_clear, edge) - r
            distance[i] += step * batch
            blocked[i] = False
            continue
        distance[i] += step * free_ticks
        vel[i, 0], vel[i, 1] = 0.0, 0.0
        if free_ticks > 0 or not blocked[i]:
            bump_tick[i] = start + free_ticks + 1
        blocked[i] = True
        clearance[i] = 0.0
        anchor[i, 0], anchor[i, 1], anchor[i, 2] = pose[i, 0], pose[i, 1], pose[i, 2]
        anchor_tick[i] = end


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
