"""What the robot makes of its sonars beyond the paper: which are dead, and less noisy readings.

The paper's controller takes each reading as it comes; a sonar that stops answering looks
like one that sees nothing (``None``), and one that repeats the same value looks like a
wall that never moves. ``SonarMonitor`` notices both from the readings alone:

* **silent**: no reading (``None``: missing or stale) for ``dead_after`` seconds on end;
* **stuck**: the same finite value (bit for bit) while the robot turned ``stuck_turn``
  radians: a real echo changes when the sonar sweeps round. (Driving straight beside a
  straight wall can give the same value for ever, so turning is what it takes to tell.)

When two sonars or more freeze together, with the robot turning or driving on
(``BLOCKED_DRIVE`` metres), the sonars are not at fault: the robot is not moving, it is
**blocked** against something (``blocked``), and no sonar is called dead for it.

A dead sonar reads ``None`` in the monitor's view, and comes back to life as soon as it
answers again with a value that changes. ``median`` filtering (the last three readings of
each sonar) removes a single lost echo (+inf) or a single outlier at the price of a tenth of
a second of lag. No Zenoh, no clocks: simulated time and the controller's own heading only.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

SILENT, STUCK = "silent", "stuck"
BLOCKED_DRIVE = 0.3  # m commanded with two sonars frozen: the robot is blocked


@dataclass
class SonarHealth:
    value: float | None = None       # the last reading that came
    since: float | None = None       # when it came (the last change for finite readings)
    heading_then: float = 0.0        # the robot's heading when the value first came
    odometer_then: float = 0.0       # ... and its odometer
    quiet_since: float | None = None  # since when no reading came (None: it answers)
    dead: str | None = None          # SILENT, STUCK or None
    recent: deque = field(default_factory=lambda: deque(maxlen=3))


class SonarMonitor:
    """Per-sonar health and filtered readings; ``update`` once per controller step."""

    def __init__(self, names: Iterable[str], dead_after: float, stuck_turn: float,
                 median: bool):
        self.dead_after, self.stuck_turn, self.median = dead_after, stuck_turn, median
        self.health = {name: SonarHealth() for name in names}
        self.blocked = False

    def update(self, time: float, heading: float, readings: Mapping[str, float | None],
               odometer: float = 0.0) -> None:
        frozen, driven = [], []
        for name, health in self.health.items():
            value = readings.get(name)
            if value is None or math.isnan(value):
                if health.quiet_since is None:
                    health.quiet_since = time
                if time - health.quiet_since >= self.dead_after - 1e-9:
                    health.dead = SILENT
                continue
            health.quiet_since = None
            health.recent.append(value)
            if value != health.value or not math.isfinite(value):
                health.value, health.since = value, time
                health.heading_then, health.odometer_then = heading, odometer
                if health.dead == STUCK:
                    health.dead = None
                if health.dead == SILENT:
                    health.dead = None
                continue
            turned = abs(heading - health.heading_then) >= self.stuck_turn
            if turned or odometer - health.odometer_then >= BLOCKED_DRIVE:
                driven.append(name)
                if turned:
                    frozen.append(name)
        self.blocked = len(driven) >= 2
        if not self.blocked:
            for name in frozen:
                self.health[name].dead = STUCK

    def dead(self, name: str) -> str | None:
        health = self.health.get(name)
        return health.dead if health is not None else None

    def healthy(self, name: str) -> bool:
        return self.dead(name) is None

    def view(self, readings: Mapping[str, float | None]) -> dict[str, float | None]:
        """The readings the behaviours see: None for a dead sonar, else the median of its
        last three readings when filtering (the reading itself otherwise)."""
        out: dict[str, float | None] = dict(readings)
        for name, health in self.health.items():
            if health.dead is not None:
                out[name] = None
            elif self.median and readings.get(name) is not None and health.recent:
                out[name] = _median(health.recent)
        return out


def _median(values) -> float:
    ordered = sorted(values)
    n = len(ordered)
    if n % 2:
        return ordered[n // 2]
    low, high = ordered[n // 2 - 1], ordered[n // 2]
    if math.isinf(low) or math.isinf(high):
        return low if abs(low) < abs(high) else high  # never average with infinity
    return (low + high) / 2
