"""The robot's side of the engine-controller loop, with no transport. No Zenoh here.

Each sensor tick: the readings that arrived go into a ``ReadingBuffer`` (the newest value of
each sonar), the controller steps on what is fresh, and its command goes back to the body.
The robot node feeds a ``Pilot`` from Zenoh samples; the in-process episode runner feeds one
straight from ``World.step_to_next_reading()``; so both run this same code, and a lockstep
run over Zenoh gives the in-process trajectory bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterable

from common.errors import WallsimError
from common.messages import RobotDescription
from robot.controller import Command, ControllerParams, ControllerState, WallFollower, sonars_of
from robot.laser_sectors import sector_periods, sector_sonars

STALE_PERIODS = 3.0  # a reading older than this many sensor periods counts as missing


class ReadingBuffer:
    """The latest (stamp, range) of each sonar, and which of them are fresh at a time."""

    def __init__(self, description: RobotDescription):
        self.periods = {s.name: 1.0 / s.rate for s in description.sensors}
        self.periods.update(sector_periods(description))  # lasers' sectors (opt-in)
        self._latest: dict[str, tuple[float, float]] = {}

    def put(self, name: str, stamp: float, value: float) -> None:
        self._latest[name] = (stamp, value)

    def put_all(self, readings: Iterable[tuple[str, float, float]]) -> None:
        for name, stamp, value in readings:
            self.put(name, stamp, value)

    def fresh(self, now: float) -> dict[str, float | None]:
        """The controller's input: each sonar's latest range, or None when it is older than
        three of the sensor's periods (missing, as a silent sonar is) or never came."""
        return {name: (value if now - stamp <= STALE_PERIODS * self.periods.get(name, 0.1)
                       + 1e-9 else None)
                for name, (stamp, value) in self._latest.items()}

    def latest(self, name: str) -> tuple[float, float] | None:
        return self._latest.get(name)

    def clear(self) -> None:
        self._latest.clear()


class Pilot:
    """A robot's brain for one body: readings in, a command out, the state readable."""

    def __init__(self, description: RobotDescription, params: ControllerParams | None = None):
        self.readings = ReadingBuffer(description)
        self.controller = WallFollower(sonars_of(description) + sector_sonars(description),
                                       params)

    @property
    def state(self) -> ControllerState:
        return self.controller.state

    def step(self, now: float, readings: Iterable[tuple[str, float, float]]) -> Command:
        """One sensor tick at simulated time ``now``: (sonar name, stamp, range) readings."""
        self.readings.put_all(readings)
        return self.controller.step(now, self.readings.fresh(now))

    def reset(self) -> None:
        """A new world (a reset or restarted server): forget the readings and the state."""
        self.readings.clear()
        self.controller.reset()


def require_senses(description, source) -> None:
    """The wall follower reads sonars, or a laser's sectors as sonars: a description with
    neither is refused (``source``: the file or flag to name in the error)."""
    if not description.sensors and not any(laser.sectors for laser in description.lasers):
        raise WallsimError(source, "sensors: the wall follower needs at least one sonar "
                           "(or a laser's sectors), got none")


def sonar_range(description) -> float:
    """The shortest ``max_range`` of what the wall follower reads as sonars (sonars and
    lasers' sectors): the paper's thresholds are fractions of it."""
    return min([s.max_range for s in description.sensors]
               + [laser.max_range for laser in description.lasers if laser.sectors])
