"""The paper's wall follower as a subsumption architecture. No Zenoh here.

Behaviours are layers. Each looks at the same percept and either proposes a command or
abstains; the arbiter takes the proposal of the highest layer that spoke, so a higher layer
subsumes every layer below it. A proposal may also change the controller's state (start
tracking a sonar, or give the wall up); that state is explicit in ``ControllerState``.

Layers, highest priority first (robot/beyond.py adds the layers beyond the paper, each off
unless its parameter switches it on: ``ALL_LAYERS`` there is the whole stack):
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
from dataclasses import dataclass, field
from functools import cached_property
from enum import StrEnum
from pathlib import Path
from typing import Literal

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


FOLLOW_CHOICES = ("any", "outer", "inner", "left", "right")  # which wall: the ``follow`` param
Follow = Literal["any", "outer", "inner", "left", "right"]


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
    # Beyond the paper, each layer off by default (robot/beyond.py; robot/README.md)
    avoid: bool = False           # obstacles ahead: go round them, back to the wall
    avoid_distance: float = 1.0   # m: a front return nearer than this is in the way
    check_sensors: bool = False   # a silent or stuck sonar is dead: follow with another
    dead_after: float = 1.0       # s without a reading: silent
    stuck_turn: float = 0.5       # rad turned with the same reading: stuck
    filter: bool = False          # the median of each sonar's last three readings
    follow: Follow = "any"        # the wall to follow (robot/beyond.py Leave, ChooseSide)
    classify_turn: float = 2.5    # rad turned round a wall before it counts as outer/inner
    leave_outer_turn: float = 5.0  # rad turned along an outer wall before it is left
    cross_distance: float = 8.0   # m driven straight at most, away from a wall left behind
    hold_wall: bool = False       # follow: any: keep to the kind (outer / inner) of the first wall
    hold_judge: float = 1.0       # m driven steadily along the other kind before it is left
    look_round: bool = False      # the start, no wall within maxLimit: turn round once for one
    corner: bool = False          # a tight swing round a corner of a small wall
    corner_linear: float = 0.4    # m/s, and ...
    corner_angular_tight: float = 0.5  # rad/s: the corner layer's swing (a 0.8 m circle)
    corner_window: float = 12.0   # s after the wall was last within maxLimit
    corner_clear: float = 0.0     # s: no swing this soon after the wall was too close (0: off)
    approach: bool = False        # drive to a wall seen far off instead of turning on the spot
    give_way: bool = False        # other robots: stop for one close on the right
    give_way_distance: float = 0.9  # m
    yield_for: float = 5.0        # s at most
    meet: bool = False            # other robots head-on: the one with the wall on its right waits
    meet_distance: float = 1.5    # m: a front return nearer than this, closing faster than ...
    meet_margin: float = 0.15     # m/s: ... the robot's own speed by this, is a robot coming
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


FRONT_ANGLE = 0.35  # rad: a sonar mounted within this of the heading looks ahead


@dataclass(frozen=True)
class Sonar:
    """What the controller needs to know of a sonar: its side and its max range."""

    name: str
    side: int  # +1 looks left (turning towards it is counter-clockwise), -1 looks right
    max_range: float
    angle: float = field(default=math.nan, compare=False)  # mount theta, if known

    @classmethod
    def from_mount(cls, name: str, mount_theta: float, max_range: float) -> Sonar:
        return cls(name, 1 if mount_theta >= 0 else -1, max_range, mount_theta)

    @property
    def front(self) -> bool:
        """Looks ahead rather than to a side (beyond the paper: never the tracked one)."""
        return abs(self.angle) < FRONT_ANGLE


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
    # beyond the paper (robot/beyond.py)
    heading: float = 0.0         # rad: the commanded angular velocity, integrated
    odometer: float = 0.0        # m: the commanded linear velocity, integrated
    x: float = 0.0               # m: the commanded motion, integrated (dead reckoning)
    y: float = 0.0
    path_sum: tuple[float, float, float] = (0.0, 0.0, 0.0)  # sum of x ds, y ds, ds since found
    turned: float = 0.0          # rad turned towards the tracked wall since it was found
    wall_kind: str | None = None  # outer / inner, once ``turned`` says so
    held_kind: str | None = None  # hold_wall: the kind of the first wall classified, ...
    held_sum: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ... the path along it (as path_sum)
    wrong_from: float | None = None  # ... and the odometer where the other kind was first judged
    looked: bool = False         # look_round: turned round once already (or needs not)
    task: str | None = None      # a manoeuvre of a layer beyond the paper, in progress
    task_heading: float = 0.0    # the heading and the odometer where it began
    task_odometer: float = 0.0
    task_side: int = 0           # its turn: +1 counter-clockwise, -1 clockwise
    task_target: float = 0.0     # a heading it turns to
    avoid_side: int = 0          # avoid: the way it turns
    wait_since: float = 0.0      # give_way: waiting since, ...
    wait_still: float = 0.0      # ... since the range last moved, ...
    wait_reading: float = 0.0    # ... the range of what it waits for
    gave_way: bool = False       # ... and waited for this one already
    front_seen: tuple = ()       # meet: (time, front reading, odometer) of the last ticks
    meet_since: float | None = None  # meet: waiting since (None: not waiting)
    met: bool = False            # meet: waited already, not again before the way is clear
    seen_at: float | None = None  # when the tracked reading was last within maxLimit
    too_close_at: float | None = None  # ... and when it was last too close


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
    monitor: object | None = None  # beyond the paper: robot/senses.py SonarMonitor
    trackable: tuple[str, ...] | None = None  # the sonars FoundWall may take (None: all)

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
    task: str | None = None     # beyond the paper: start ("name") or end ("") a manoeuvre
    target: float | None = None  # ... and the heading it turns to


class Behaviour:
    """A layer: ``propose`` returns a Proposal or None (abstain)."""

    name = "behaviour"
    beyond = False  # a layer beyond the paper

    def __init__(self, params: ControllerParams):
        self.params = params

    @classmethod
    def enabled(cls, params: ControllerParams) -> bool:
        """Whether these parameters switch the layer on (the paper's layers always are)."""
        return True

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
            if name == state.tracked or sonar.front:  # a sonar ahead is avoid's (beyond.py)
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
        allowed = percept.trackable
        hits = [(reading, name) for name, sonar in percept.sonars.items()
                if (allowed is None or name in allowed)
                and returns_something(reading := percept.readings.get(name), sonar)]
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
    """The controller: ``step(time, readings) -> Command``; ``state`` can be read out.

    ``layers`` defaults to every layer (robot/beyond.py ``ALL_LAYERS``); a layer beyond the
    paper whose parameter is off is left out, so the paper's defaults run the paper's layers.
    """

    def __init__(self, sonars: Sequence[Sonar], params: ControllerParams | None = None,
                 layers: Sequence[type[Behaviour]] | None = None):
        if not sonars:
            raise ValueError("the wall follower needs at least one sonar")
        self.params = params or ControllerParams()
        self.sonars = {s.name: s for s in sonars}
        self.thresholds = {s.name: Thresholds.for_range(s.max_range, self.params) for s in sonars}
        if layers is None:
            from robot.beyond import ALL_LAYERS  # the layers beyond the paper build on these
            layers = [layer for layer in ALL_LAYERS if layer.enabled(self.params)]
        self.layers = [layer(self.params) for layer in layers]
        self.extended = any(getattr(layer, "beyond", False) for layer in self.layers)
        self.trackable = self._trackable()
        self.reset()

    def _trackable(self) -> tuple[str, ...] | None:
        """The sonars a wall may be tracked with: the paper's robot takes any; beyond the
        paper, never one that looks ahead (``avoid`` uses those), and only the side asked."""
        p = self.params
        if not self.extended:
            return None
        names = [s.name for s in self.sonars.values()
                 if not (p.avoid and s.front)
                 and (p.follow not in ("left", "right") or s.side == (1 if p.follow == "left"
                                                                      else -1))]
        return tuple(names)

    def reset(self) -> None:
        self.state = ControllerState()
        self.monitor = None
        if self.extended:
            from robot.senses import SonarMonitor

            p = self.params
            self.monitor = SonarMonitor(self.sonars, p.dead_after if p.check_sensors
                                        else math.inf, p.stuck_turn if p.check_sensors
                                        else math.inf, p.filter)

    def step(self, time: float, readings: Mapping[str, float | None]) -> Command:
        state = self.state
        dt = 0.0 if state.time is None else max(0.0, time - state.time)
        if self.monitor is not None:  # beyond the paper: odometry and the sonars' health
            step = state.linear * dt
            middle = state.heading + state.angular * dt / 2
            state.x += step * math.cos(middle)
            state.y += step * math.sin(middle)
            state.heading += state.angular * dt
            state.odometer += abs(step)
            if state.mode is Mode.FOLLOWING:
                sx, sy, total = state.path_sum
                state.path_sum = (sx + state.x * abs(step), sy + state.y * abs(step),
                                  total + abs(step))
                if state.held_kind is not None and state.wrong_from is None:
                    sx, sy, total = state.held_sum
                    state.held_sum = (sx + state.x * abs(step), sy + state.y * abs(step),
                                      total + abs(step))
            self.monitor.update(time, state.heading, readings, state.odometer)
            readings = self.monitor.view(readings)
        percept = Percept(time, dt, readings, state, self.sonars, self.thresholds,
                          self.monitor, self.trackable)
        winner = arbitrate([layer.propose(percept) for layer in self.layers])
        self._apply(winner, percept)
        return winner.command

    def _apply(self, winner: Proposal, percept: Percept) -> None:
        state = self.state
        if winner.track is not None:
            state.mode, state.tracked = Mode.FOLLOWING, winner.track
            state.turned, state.wall_kind, state.path_sum = 0.0, None, (0.0, 0.0, 0.0)
            state.task = None  # a new wall: no manoeuvre carries over
            state.wrong_from = None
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
        if winner.task is not None:  # a manoeuvre starts ("name") or ends ("")
            state.task = winner.task or None
            state.task_heading, state.task_odometer = state.heading, state.odometer
            state.task_side = int(math.copysign(1, winner.command.angular)) \
                if winner.command.angular else 0
            if winner.target is not None:
                state.task_target = winner.target
        if self.extended and state.mode is Mode.FOLLOWING:
            sonar = self.sonars[state.tracked]
            state.turned += state.angular * percept.dt * sonar.side
            if zone in (Zone.TOO_CLOSE, Zone.CLOSE, Zone.BAND, Zone.FAR):
                state.seen_at = percept.time
            if zone is Zone.TOO_CLOSE:
                state.too_close_at = percept.time


RENAMED = ("min_limit", "min_range", "max_range", "max_limit")  # before: fractions of R


def with_follow(params: ControllerParams, follow: str | None) -> ControllerParams:
    """The parameters with ``follow`` replaced (None: unchanged), e.g. from --follow."""
    return params if follow is None else msgspec.structs.replace(params, follow=follow)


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
    # beyond the paper (robot/beyond.py)
    "avoid_distance": (0.0, 100.0, True, "m"),
    "dead_after": (0.0, 86400.0, True, "s"),
    "stuck_turn": (0.0, 1000.0, True, "rad"),
    "classify_turn": (0.0, 1000.0, True, "rad"),
    "leave_outer_turn": (0.0, 1000.0, True, "rad"),
    "cross_distance": (0.0, 1e6, True, "m"),
    "hold_judge": (0.0, 1e6, False, "m"),
    "corner_linear": (0.0, 100.0, True, "m/s"),
    "corner_angular_tight": (0.0, 100.0, True, "rad/s"),
    "corner_window": (0.0, 86400.0, True, "s"),
    "corner_clear": (0.0, 86400.0, False, "s"),
    "give_way_distance": (0.0, 100.0, True, "m"),
    "yield_for": (0.0, 86400.0, True, "s"),
    "meet_distance": (0.0, 100.0, True, "m"),
    "meet_margin": (0.0, 100.0, False, "m/s"),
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
           "Mode", "Thresholds", "load_params", "with_follow", "sonars_of", "arbitrate",
           "LAYERS"]
