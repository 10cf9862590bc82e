"""A laser's sectors read as sonars (opt-in: a LaserDescription's ``sectors``). No Zenoh here.

Each sector is the nearest return among the scan's rays within half its field of view of its
angle: what a sonar of that cone, mounted on the laser and turned to the sector's angle,
would read. The controller then treats it as one more sonar, named after the sector. A
robot whose lasers have no sectors gets nothing from here: the paper's robot is unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from robot.controller import Sonar


def sector_sonars(description) -> list[Sonar]:
    """The controller's view of every sector of the description's lasers."""
    return [Sonar.from_mount(sector.name, laser.pose.theta + sector.angle, laser.max_range)
            for laser in description.lasers for sector in laser.sectors]


def sector_periods(description) -> dict[str, float]:
    """Each sector's reading period: its laser's."""
    return {sector.name: 1.0 / laser.rate
            for laser in description.lasers for sector in laser.sectors}


def sector_readings(laser, stamp: float, ranges) -> list[tuple[str, float, float]]:
    """(sector name, stamp, range) of one scan of ``laser``: the nearest finite return in
    the sector; else -inf if a ray in it read too close; else +inf (REP-117, as a sonar)."""
    if not laser.sectors:
        return []
    ranges = np.asarray(ranges, dtype=float)
    step = (laser.max_angle - laser.min_angle) / (len(ranges) - 1)
    angles = laser.min_angle + step * np.arange(len(ranges))
    out = []
    for sector in laser.sectors:
        inside = ranges[np.abs(angles - sector.angle) <= sector.field_of_view / 2 + 1e-9]
        finite = inside[np.isfinite(inside)]
        if len(finite):
            value = float(finite.min())
        elif (inside == -math.inf).any():
            value = -math.inf
        else:
            value = math.inf
        out.append((sector.name, stamp, value))
    return out
