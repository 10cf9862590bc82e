"""The paper's wall follower as a subsumption architecture. No Zenoh here.

Behaviours are layers. Each looks at the same percept and either proposes a command or
abstains; the arbiter takes the proposal of the highest layer that spoke, so a higher layer
subsumes every layer below it. A proposal may also change the controller's state (start
tracking a sonar, or give the wall up); that state is explicit in ``ControllerState``.

Layers, highest priority first:
    guard       -- beyond the paper, off by default: the untracked sonar too close: turn away;
    too_close (a), close (b), band (c), far (d)
        -- following: only the tracked sonar's reading matters;
    lost        -- following, but too far or out of range for ``lost_after`` on end: the
                   wall is lost (or the robot is circling without reaching it): search again;
    too_far (e), out_of_range (f)
        -- following, as (a)-(d);
    found_wall  -- searching, and a sonar returned something: track it;
    search      -- searching: drive straight, speeding up towards the fast velocity.

Zones of the tracked reading r (R = the tracked sonar's max range; boundaries are
half-open so every r has exactly one zone, and a reading exactly at a band edge counts as
inside the band):
    a too_close     r < minLimit (REP-117 -inf, closer than min_range, is here)
    b close         minLimit <= r < minRange
    c band          minRange <= r <= maxRange
    d far           maxRange < r < maxLimit
    e too_far       maxLimit <= r < R
    f out_of_range  r >= R, +inf (no return), NaN or no reading at all

"Towards the wall" is the side the tracked sonar looks to: counter-clockwise (+angular)
for a sonar mounted on the left (theta > 0), clockwise for one on the right.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from enum import StrEnum
from pathlib import Path

import msgspec

from common import messages
from common.errors import WallsimError
from common.yamlfile import decode_yaml, read_file

PARAMS_FILE = Path(__file__).resolve().parent / "params" / "wall_follower.yaml"


class Mode(StrEnum):  # the values of RobotState.mode on the wire
    SEARCHING = messages.SEARCHING
    FOLLOWING = messages.FOLLOWING


class Zone(StrEnum):
    TOO_CLOSE = "too_close"
    CLOSE = "close"
    BAND = "band"
    FAR = "far"
    TOO_FAR = "too_far"
    OUT_OF_RANGE = "out_of_range"


class ControllerParams(msgspec.Struct, forbid_unknown_fields=True):
    """Velocities and thresholds; defaults documented in robot/params/wall_follower.yaml."""

    fast_linear: float = 0.4      # m/s, band (c), out of range (f), and the search's goal
    low_linear: float = 0.3       # m/s, close (b) and far (d)
    angular: float = 0.6          # rad/s, turns in too_close (a), close (b) and too_far (e)
    far_angular: float | None = 0.1     # rad/s, the turn in far (d); None: ``angular``
    corner_angular: float | None = 0.3  # rad/s, the turn out of range (f); None: ``angular``
    search_start_linear: float = 0.1  # m/s, the search's first velocity
    search_acceleration: float = 0.1  # m/s^2, how fast the search speeds up
    lost_after: float = 12.0      # s too far / out of range before the wall is given up
    # Beyond the paper (off by default): the untracked sonar may still veto a collision
    guard: bool = False
    # The paper's thresholds, as fractions of the tracked sonar's max range R (R/8, R/4,
    # R/2, 7R/8): the one source of these numbers. ``Thresholds`` holds them in metres, under
    # the paper's names (minLimit, minRange, maxRange, maxLimit).
    min_limit_fraction: float = 1 / 8
    min_range_fraction: float = 2 / 8
    max_range_fraction: float = 4 / 8
    max_limit_fraction: float = 7 / 8


@dataclass(frozen=True)
class Thresholds:
    min_limit: float
    min_range: float
    max_range: float
    max_limit: float
    out_of_range: float

    @classmethod
    def for_range(cls, max_range: float, params: ControllerParams) -> Thresholds:
        return cls(params.min_limit_fraction * max_range, params.min_range_fraction * max_range,
                   params.max_range_fraction * max_range, params.max_limit_fraction * max_range,
                   max_range)

    def zone(self, reading: float | None) -> Zone:
        if reading is None or math.isnan(reading) or reading >= self.out_of_range:
            return Zone.OUT_OF_RANGE
        if reading < self.min_limit:
            return Zone.TOO_CLOSE
        if reading < self.min_range:
            return Zone.CLOSE
        if reading <= self.max_range:
            return Zone.BAND
        if reading < self.max_limit:
            return Zone.FAR
        return Zone.TOO_FAR


@dataclass(frozen=True)
class Sonar:
    """What the controller needs to know of a sonar: its side and its max range."""

    name: str
    side: int  # +1 looks left (turning towards it is counter-clockwise), -1 looks right
    max_range: float

    @classmethod
    def from_mount(cls, name: str, mount_theta: float, max_range: float) -> Sonar:
        return cls(name, 1 if mount_theta >= 0 else -1, max_range)


@dataclass(frozen=True)
class Command:
    linear: float
    angular: float


@dataclass
class ControllerState:
    mode: Mode = Mode.SEARCHING
    tracked: str | None = None
    zone: Zone | None = None
    behaviour: str = "search"
    linear: float = 0.0          # the last command
    angular: float = 0.0
    time: float | None = None    # time of the last step
    astray_since: float | None = None  # since when the reading is too_far or out_of_range
    wall_found_at: float | None = None  # the first time a wall was found (kept after losses)
    tracking_losses: int = 0


def zone_of(state: ControllerState, readings: Mapping[str, float | None],
            thresholds: Mapping[str, Thresholds]) -> Zone | None:
    """The tracked sonar's zone, or None while searching."""
    name = state.tracked
    if state.mode is not Mode.FOLLOWING or name is None:
        return None
    return thresholds[name].zone(readings.get(name))


@dataclass(frozen=True)
class Percept:
    """One step's input: the time, the latest reading of each sonar, the state so far."""

    time: float
    dt: float
    readings: Mapping[str, float | None]
    state: ControllerState
    sonars: Mapping[str, Sonar]
    thresholds: Mapping[str, Thresholds]

    @cached_property  # every layer asks; the state does not change while they do
    def tracked_zone(self) -> Zone | None:
        return zone_of(self.state, self.readings, self.thresholds)

    @property
    def towards_wall(self) -> int:
        return self.sonars[self.state.tracked].side


@dataclass(frozen=True)
class Proposal:
    behaviour: str
    command: Command
    track: str | None = None    # start following this sonar
    give_up: bool = False       # stop following: search again


class Behaviour:
    """A layer: ``propose`` returns a Proposal or None (abstain)."""

    name = "behaviour"

    def __init__(self, params: ControllerParams):
        self.params = params

    def propose(self, percept: Percept) -> Proposal | None:
        raise NotImplementedError


class ZoneBehaviour(Behaviour):
    """A following layer that speaks only when the tracked reading is in its zone."""

    zone: Zone

    def propose(self, percept: Percept) -> Proposal | None:
        if percept.tracked_zone is not self.zone:
            return None
        linear, turn = self.action()
        return Proposal(self.name, Command(linear, turn * self.turn_rate()
                                           * percept.towards_wall))

    def action(self) -> tuple[float, int]:
        """(linear velocity, turn: +1 towards the wall, -1 away, 0 straight)."""
        raise NotImplementedError

    def turn_rate(self) -> float:
        return self.params.angular


class Guard(Behaviour):
    """Beyond the paper (``guard: true``): the sonar the paper ignores may still stop a bump.

    Following, if the untracked sonar reads closer than its minLimit (or -inf), stop and
    turn away from it. The paper's robot ignores that sonar, and can drive into a wall that
    only it sees (a concave corner approached at a bad angle: see docs/results.md).
    """

    name = "guard"

    def propose(self, percept: Percept) -> Proposal | None:
        state = percept.state
        if not self.params.guard or state.mode is not Mode.FOLLOWING:
            return None
        for name, sonar in percept.sonars.items():
            if name == state.tracked:
                continue
            if percept.thresholds[name].zone(percept.readings.get(name)) is Zone.TOO_CLOSE:
                return Proposal(self.name, Command(0.0, -sonar.side * self.params.angular))
        return None


class TooClose(ZoneBehaviour):
    # (a) The paper stops the linear velocity. Stopping the turn as well would freeze the
    # robot for ever (its reading could not change), so it keeps turning away from the wall.
    name, zone = "too_close", Zone.TOO_CLOSE

    def action(self):
        return 0.0, -1


class Close(ZoneBehaviour):
    name, zone = "close", Zone.CLOSE  # (b) turn away, low linear velocity

    def action(self):
        return self.params.low_linear, -1


class Band(ZoneBehaviour):
    name, zone = "band", Zone.BAND  # (c) no turning, fast linear velocity

    def action(self):
        return self.params.fast_linear, 0


class Far(ZoneBehaviour):
    name, zone = "far", Zone.FAR  # (d) turn towards the wall, low linear velocity

    def action(self):
        return self.params.low_linear, 1

    def turn_rate(self) -> float:
        return _or(self.params.far_angular, self.params.angular)


class TooFar(ZoneBehaviour):
    name, zone = "too_far", Zone.TOO_FAR  # (e) linear velocity zero, turn towards the wall

    def action(self):
        return 0.0, 1


class OutOfRange(ZoneBehaviour):
    # (f) the paper's answer to the D's abrupt turns: swing round towards the wall, fast.
    name, zone = "out_of_range", Zone.OUT_OF_RANGE

    def action(self):
        return self.params.fast_linear, 1

    def turn_rate(self) -> float:
        return _or(self.params.corner_angular, self.params.angular)


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


ASTRAY = (Zone.TOO_FAR, Zone.OUT_OF_RANGE)


class Lost(Behaviour):
    """Too far or out of range for ``lost_after`` on end: the wall is gone, search again.

    Too far counts as well as out of range: a robot that swings between the two is circling
    beside a wall it never reaches, and the paper's answer to that is a new search.
    """

    name = "lost"

    def propose(self, percept: Percept) -> Proposal | None:
        since = percept.state.astray_since
        if percept.tracked_zone not in ASTRAY or since is None:
            return None
        if percept.time - since < self.params.lost_after:
            return None
        return Proposal(self.name, Command(self.params.search_start_linear, 0.0), give_up=True)


def returns_something(reading: float | None, sonar: Sonar) -> bool:
    """A return: a finite reading below max range, or -inf (something too close)."""
    return reading is not None and not math.isnan(reading) and reading < sonar.max_range


class FoundWall(Behaviour):
    """Searching and a sonar hits: follow that one sonar from now on (the nearest if several)."""

    name = "found_wall"

    def propose(self, percept: Percept) -> Proposal | None:
        if percept.state.mode is not Mode.SEARCHING:
            return None
        hits = [(reading, name) for name, sonar in percept.sonars.items()
                if returns_something(reading := percept.readings.get(name), sonar)]
        if not hits:
            return None
        _, name = min(hits)
        return Proposal(self.name, Command(self.params.fast_linear, 0.0), track=name)


class Search(Behaviour):
    """Searching: straight ahead, raising the linear velocity towards the fast velocity."""

    name = "search"

    def propose(self, percept: Percept) -> Proposal | None:
        if percept.state.mode is not Mode.SEARCHING:
            return None
        p = self.params
        # the ramp carries on from the last search command (or from Lost's slow restart)
        previous = percept.state.linear if percept.state.behaviour in ("search", "lost") else 0.0
        linear = max(p.search_start_linear, previous + p.search_acceleration * percept.dt)
        return Proposal(self.name, Command(min(p.fast_linear, linear), 0.0))


LAYERS: tuple[type[Behaviour], ...] = (  # highest priority first
    Guard, TooClose, Close, Band, Far, Lost, TooFar, OutOfRange, FoundWall, Search)


def arbitrate(proposals: Sequence[Proposal | None]) -> Proposal:
    """Subsumption: the first (highest) layer that proposed wins."""
    for proposal in proposals:
        if proposal is not None:
            return proposal
    raise RuntimeError("no layer proposed a command")  # Search always speaks when searching


class WallFollower:
    """The controller: ``step(time, readings) -> Command``; ``state`` can be read out."""

    def __init__(self, sonars: Sequence[Sonar], params: ControllerParams | None = None,
                 layers: Sequence[type[Behaviour]] = LAYERS):
        if not sonars:
            raise ValueError("the wall follower needs at least one sonar")
        self.params = params or ControllerParams()
        self.sonars = {s.name: s for s in sonars}
        self.thresholds = {s.name: Thresholds.for_range(s.max_range, self.params) for s in sonars}
        self.layers = [layer(self.params) for layer in layers]
        self.state = ControllerState()

    def reset(self) -> None:
        self.state = ControllerState()

    def step(self, time: float, readings: Mapping[str, float | None]) -> Command:
        state = self.state
        dt = 0.0 if state.time is None else max(0.0, time - state.time)
        percept = Percept(time, dt, readings, state, self.sonars, self.thresholds)
        winner = arbitrate([layer.propose(percept) for layer in self.layers])
        self._apply(winner, percept)
        return winner.command

    def _apply(self, winner: Proposal, percept: Percept) -> None:
        state = self.state
        if winner.track is not None:
            state.mode, state.tracked = Mode.FOLLOWING, winner.track
            if state.wall_found_at is None:
                state.wall_found_at = percept.time
        elif winner.give_up:
            state.mode, state.tracked = Mode.SEARCHING, None
            state.tracking_losses += 1
        zone = zone_of(state, percept.readings, self.thresholds)  # after the transition
        if zone in ASTRAY:
            if state.astray_since is None:
                state.astray_since = percept.time
        else:
            state.astray_since = None
        state.zone = zone
        state.behaviour = winner.behaviour
        state.linear, state.angular = winner.command.linear, winner.command.angular
        state.time = percept.time


RENAMED = ("min_limit", "min_range", "max_range", "max_limit")  # before: fractions of R


# Each velocity and time parameter: (lowest, highest, lowest excluded?, unit). Checked in
# load_params, so that a file can never make the robot send a non-finite command.
PARAM_RANGES = {
    "fast_linear": (0.0, 100.0, True, "m/s"),
    "low_linear": (0.0, 100.0, True, "m/s"),
    "angular": (0.0, 100.0, True, "rad/s"),
    "far_angular": (0.0, 100.0, False, "rad/s"),      # or null: ``angular``
    "corner_angular": (0.0, 100.0, False, "rad/s"),   # or null: ``angular``
    "search_start_linear": (0.0, 100.0, True, "m/s"),
    "search_acceleration": (0.0, 100.0, False, "m/s^2"),
    "lost_after": (0.0, 86400.0, True, "s"),
}


def load_params(path: str | Path | None = None) -> ControllerParams:
    """Controller parameters from YAML (the shipped defaults when path is None).

    Every number must be finite and in its range (PARAM_RANGES; the thresholds are ordered
    fractions in (0, 1]); otherwise a one-line WallsimError names the file and the field.
    YAML 1.2 floats such as ``5e-2`` are read as numbers (common/yamlfile.py).
    """
    path = Path(path) if path is not None else PARAMS_FILE
    try:
        params = decode_yaml(read_file(path), ControllerParams, path)
    except WallsimError as exc:
        message = exc.message
        for old in RENAMED:
            if f"unknown field `{old}`" in message:
                message = f"{old}: renamed {old}_fraction (a fraction of the sonar's range R)"
        raise WallsimError(path, message) from None
    fractions = (params.min_limit_fraction, params.min_range_fraction,
                 params.max_range_fraction, params.max_limit_fraction)
    if not all(0 < a < b for a, b in zip(fractions, fractions[1:] + (1.0 + 1e-12,))):
        raise WallsimError(path, "thresholds must satisfy 0 < min_limit_fraction < "
                           "min_range_fraction < max_range_fraction < max_limit_fraction <= 1")
    for name, (lo, hi, lo_open, unit) in PARAM_RANGES.items():
        value = getattr(params, name)
        if value is None and name in ("far_angular", "corner_angular"):
            continue
        if not (math.isfinite(value) and (value > lo if lo_open else value >= lo)
                and value <= hi):
            raise WallsimError(path, f"{name}: expected a finite number in "
                               f"{'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}, got {value!r}")
    return params


def sonars_of(description) -> list[Sonar]:
    """The controller's view of a RobotDescription's sonars."""
    return [Sonar.from_mount(s.name, s.pose.theta, s.max_range) for s in description.sensors]


__all__ = ["WallFollower", "ControllerParams", "ControllerState", "Command", "Sonar", "Zone",
           "Mode", "Thresholds", "load_params", "sonars_of", "arbitrate",
           "LAYERS"]
