"""Laser scanners: their table (arrays, one row per laser), their schedule and their casting.
No Zenoh here; the engine (server/engine.py) owns one ``LaserTable`` and calls it where it
reads the sonars.

A laser casts ``rays`` rays evenly from ``min_angle`` to ``max_angle`` from its mount, at its
own rate, and reports every ray (sensor_msgs/LaserScan), where a sonar reports the nearest of
its cone's. The walls are hit through the engine's own grid walk (``kernels.grid_ray``, the
same per-segment formula as the sonars, so a ray's range is the sonar's bit for bit) and,
robots interacting, other bodies through the sonars' own candidate search
(``kernels._cone_robots``) and disc formula. The cost is one grid walk per ray: it follows
the ray count, and a world without lasers pays one integer test per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.messages import MAX_LASER_RAYS, RobotDescription
from server import kernels

_EPS = 1e-9


@dataclass(frozen=True, eq=False)
class Scans:
    """The scans taken in a step, as arrays: scan k is laser row ``laser[k]`` of robot row
    ``robot[k]`` (its ``slot``-th in ``description.lasers``), and its ranges are
    ``ranges[start[k]:start[k + 1]]`` (REP-117: +inf no return, -inf closer than
    min_range). Rows are valid until the next spawn or removal, as ``Readings``'."""

    laser: np.ndarray   # int64
    robot: np.ndarray   # int64
    slot: np.ndarray    # int64
    seq: np.ndarray     # int64
    stamp: np.ndarray   # float64, simulated s
    start: np.ndarray   # int64, len + 1 offsets into ranges
    ranges: np.ndarray  # float64, m

    def __len__(self) -> int:
        return len(self.laser)

    def ranges_of(self, k: int) -> np.ndarray:
        return self.ranges[self.start[k]:self.start[k + 1]]

    @classmethod
    def empty(cls) -> Scans:
        return _NO_SCANS

    def then(self, other: Scans) -> Scans:
        """These scans followed by ``other``'s."""
        if not len(other):
            return self
        if not len(self):
            return other
        return Scans(*(np.concatenate([getattr(self, n), getattr(other, n)])
                       for n in ("laser", "robot", "slot", "seq", "stamp")),
                     np.concatenate([self.start[:-1], other.start + self.start[-1]]),
                     np.concatenate([self.ranges, other.ranges]))


def _no_scans() -> Scans:
    ints, floats = np.zeros(0, np.int64), np.zeros(0)
    start = np.zeros(1, np.int64)
    for array in (ints, floats, start):
        array.setflags(write=False)
    return Scans(ints, ints, ints, ints, floats, start, floats)


_NO_SCANS = _no_scans()


def _finite(*values) -> bool:
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


def check_lasers(description: RobotDescription) -> None:
    """Every number the engine uses, finite and meaningful; ValueError naming the field
    (common/description.py checks the protocol's bounds; this is the engine's own floor)."""
    for i, laser in enumerate(description.lasers):
        where = f"lasers[{i}]"
        if not _finite(laser.pose.x, laser.pose.y, laser.pose.theta):
            raise ValueError(f"{where}.pose: values must be finite numbers")
        if not (_finite(laser.min_angle, laser.max_angle)
                and laser.min_angle < laser.max_angle <= laser.min_angle + 2 * math.pi):
            raise ValueError(f"{where}: expected finite min_angle < max_angle within a turn, "
                             f"got {laser.min_angle!r}, {laser.max_angle!r}")
        if not (_finite(laser.min_range, laser.max_range)
                and 0 <= laser.min_range < laser.max_range):
            raise ValueError(f"{where}: expected finite 0 <= min_range < max_range, got "
                             f"{laser.min_range!r}, {laser.max_range!r}")
        if not (isinstance(laser.rays, int) and 2 <= laser.rays <= MAX_LASER_RAYS):
            raise ValueError(f"{where}.rays: expected an integer in [2, {MAX_LASER_RAYS}], "
                             f"got {laser.rays!r}")
        if not (_finite(laser.rate) and laser.rate > 0 and math.isfinite(1.0 / laser.rate)):
            raise ValueError(f"{where}.rate: expected a positive rate with a finite period, "
                             f"got {laser.rate!r}")


def increment(laser) -> float:
    """The angle between two rays (sensor_msgs/LaserScan's angle_increment)."""
    return (laser.max_angle - laser.min_angle) / (laser.rays - 1)


# name -> (shape after the row axis, dtype)
_TABLES = {
    "robot": ((), np.int64), "slot": ((), np.int64), "mount": ((3,), np.float64),
    "min": ((), np.float64), "max": ((), np.float64), "angle_min": ((), np.float64),
    "increment": ((), np.float64), "rays": ((), np.int64), "period": ((), np.float64),
    "next": ((), np.float64), "seq": ((), np.int64),
}


class LaserTable:
    """Every laser of a world, one row each (in spawn order; a removal closes the gap)."""

    def __init__(self):
        self.n = 0
        self.descriptions: list = []  # LaserDescription per row
        for name, (shape, dtype) in _TABLES.items():
            setattr(self, name, np.zeros((4,) + shape, dtype))
        self._next_due: float | None = math.inf

    def add(self, robot_row: int, description: RobotDescription, first_due: float) -> None:
        """A new robot's lasers (after ``check_lasers``); the first scan is at ``first_due``."""
        lasers = description.lasers
        start, end = self.n, self.n + len(lasers)
        if end > len(self.robot):
            capacity = max(end, 2 * len(self.robot))
            for name in _TABLES:
                table = getattr(self, name)
                bigger = np.zeros((capacity,) + table.shape[1:], table.dtype)
                bigger[:start] = table[:start]
                setattr(self, name, bigger)
        for row, (slot, laser) in enumerate(enumerate(lasers), start):
            self.robot[row], self.slot[row] = robot_row, slot
            self.mount[row] = (laser.pose.x, laser.pose.y, laser.pose.theta)
            self.min[row], self.max[row] = laser.min_range, laser.max_range
            self.angle_min[row], self.increment[row] = laser.min_angle, increment(laser)
            self.rays[row], self.period[row] = laser.rays, 1.0 / laser.rate
            self.next[row], self.seq[row] = first_due, 0
        self.descriptions.extend(lasers)
        self.n = end
        self._next_due = None

    def remove_robot(self, robot_row: int, last_row: int) -> None:
        """Drop a robot's lasers; the engine then moves robot row ``last_row`` into
        ``robot_row``, and so do the lasers' robot rows."""
        n = self.n
        keep = self.robot[:n] != robot_row
        if not keep.all():
            kept = int(keep.sum())
            for name in _TABLES:
                table = getattr(self, name)
                table[:kept] = table[:n][keep]
            self.descriptions = [d for d, k in zip(self.descriptions, keep.tolist()) if k]
            self.n = n = kept
            self._next_due = None
        self.robot[:n][self.robot[:n] == last_row] = robot_row

    def next_due(self) -> float:
        """When the next laser falls due (+inf without lasers)."""
        if self._next_due is None:
            self._next_due = float(self.next[:self.n].min(initial=math.inf))
        return self._next_due

    def scan(self, world, now: float, due: np.ndarray | None = None) -> Scans:
        """The scans of the lasers due at ``now`` (their schedule moves on), or with ``due``
        (laser rows) those lasers' scans now, schedule and sequence untouched."""
        advance = due is None
        if advance:
            due = np.flatnonzero(self.next[:self.n] <= now + _EPS)
        due = np.asarray(due, np.int64)
        counts = self.rays[due]
        start = np.zeros(len(due) + 1, np.int64)
        np.cumsum(counts, out=start[1:])
        ranges = np.empty(int(start[-1]))
        w = world
        cast_scans(due, start, ranges, w._pose, self.robot, self.mount, self.min, self.max,
                   self.angle_min, self.increment, self.rays, *w._wall_arrays,
                   w.robots_interact, w._n, w._radius, w._r_max, w._rgrid, w._rhead,
                   w._rnext, w._cand)
        seq = self.seq[due].copy()
        if advance:
            self.seq[due] += 1
            later = self.next[due] + self.period[due]
            # as the sonars: never twice in one tick, even after a long step
            self.next[due] = np.where(later <= now + _EPS, now + self.period[due], later)
            self._next_due = None
        return Scans(due, self.robot[due].copy(), self.slot[due].copy(), seq,
                     np.full(len(due), now), start, ranges)


@kernels._jit
def cast_scans(due, start, out, pose, l_robot, l_mount, l_min, l_max, l_angle_min, l_inc,
               l_rays, segments, wgrid, cell_start, cell_items, interact, n_robots, radius,
               r_max, rgrid, rhead, rnext, cand):
    """Every ray of each due laser into ``out[start[j]:start[j + 1]]``, REP-117 classified.

    Per laser, the bodies that may be hit are gathered once (the sonars' search, nearest
    gap first, into ``cand``); per ray, the nearest body hit bounds the walk of the wall
    grid, which then finds any nearer wall."""
    for j in range(due.shape[0]):
        s = due[j]
        i = l_robot[s]
        x, y, th = pose[i, 0], pose[i, 1], pose[i, 2]
        mx, my, mt = l_mount[s, 0], l_mount[s, 1], l_mount[s, 2]
        c, si = math.cos(th), math.sin(th)
        ox, oy = x + c * mx - si * my, y + si * mx + c * my
        count, first, inc = l_rays[s], l_angle_min[s], l_inc[s]
        reach = l_max[s] * (1.0 + 1e-9) + 1e-9
        lo, hi = l_min[s], l_max[s]
        half = 0.5 * inc * (count - 1)
        axis = th + mt + first + half
        ca, sa = math.cos(axis), math.sin(axis)
        found = 0
        blind = False
        if interact and n_robots > 1:
            found = kernels._cone_robots(i, ox, oy, ca, sa, math.cos(-half), math.sin(-half),
                                         half, reach, pose, radius, r_max, rgrid, rhead,
                                         rnext, cand)
            for k in range(found):
                fx, fy, rj = ox - cand[k, 0], oy - cand[k, 1], cand[k, 2]
                if fx * fx + fy * fy - rj * rj <= 0.0 or cand[k, 4] <= rj + 1e-9:
                    blind = True  # the laser is within another body: 0 on every ray
        base = start[j]
        for q in range(count):
            best = reach
            if blind:
                best = 0.0
            else:
                a = th + mt + first + q * inc
                dx, dy = math.cos(a), math.sin(a)
                for k in range(found):  # nearest gap first: the rest may be beyond
                    if cand[k, 3] >= best:
                        break
                    fx, fy, rj = ox - cand[k, 0], oy - cand[k, 1], cand[k, 2]
                    b = fx * dx + fy * dy
                    disc = b * b - (fx * fx + fy * fy - rj * rj)
                    if disc < 0.0 or b > 0.0:
                        continue
                    t = -b - math.sqrt(disc)
                    if t < best:
                        best = t
                best = kernels.grid_ray(ox, oy, dx, dy, best, segments, wgrid, cell_start,
                                        cell_items)
            if best >= reach or best > hi:
                out[base + q] = math.inf
            elif best < lo:
                out[base + q] = -math.inf
            else:
                out[base + q] = best
