"""Sensor faults to inject: ``ROBOT:SENSOR:silent@T`` (the paper's failing sonar).

A silent sensor stops publishing T simulated seconds after its robot was spawned. ROBOT may
be ``*`` (every robot). More fault kinds (noise bursts, stuck readings) fit the same form.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from common.errors import WallsimError
from common.wire import echo

KINDS = ("silent",)
_FORM = re.compile(r"^(?P<robot>[^:]+):(?P<sensor>[^:]+):(?P<kind>[a-z_]+)@(?P<at>[^@]+)$")


@dataclass(frozen=True)
class Fault:
    robot: str   # a robot id, or "*" for every robot
    sensor: str
    kind: str
    after: float  # simulated seconds after the robot's spawn

    def applies_to(self, robot_id: str, sensor: str) -> bool:
        return self.robot in ("*", robot_id) and self.sensor == sensor


def parse_fault(text: str) -> Fault:
    match = _FORM.match(text)
    if not match:
        raise WallsimError("--fault", f"expected ROBOT:SENSOR:silent@T, got {echo(text)}")
    if match["kind"] not in KINDS:
        raise WallsimError("--fault", f"unknown fault kind {echo(match['kind'])} (known: "
                           f"{', '.join(KINDS)})")
    try:
        after = float(match["at"])
    except ValueError:
        after = math.nan
    if not math.isfinite(after) or after < 0:
        raise WallsimError("--fault", f"T must be a non-negative number of seconds, got "
                           f"{echo(match['at'])}")
    return Fault(match["robot"], match["sensor"], match["kind"], after)
