"""What can go wrong with a reading: injected sensor faults and the descriptions' range noise.

Faults (``--fault ROBOT:SENSOR:KIND@T[:ARG]``, and at run time ``P/robots/<id>/faults``)
start T simulated seconds after their robot was spawned. ROBOT may be ``*`` (every robot):

    silent@T         the sensor stops publishing (the paper's failing sonar)
    stuck@T          from T on it repeats the value it read at T
    noisy@T:STD      Gaussian noise of STD metres on every finite reading
    dropout@T:P      each reading is lost (not published) with probability P

Range noise of a sensor's description (``SensorDescription``), on from the start:
``noise_std`` (Gaussian, constant; applied by the engine itself), ``noise_proportional``
(Gaussian, a fraction of the range), ``dropout_probability`` (no echo: +inf) and
``outlier_probability`` (a spurious echo anywhere in [min_range, max_range]).

``corrupt`` is the pure part: one reading in, one reading out. ``ReadingFaults`` holds the
faults, each sensor's held value and its seeded generator, and applies ``corrupt`` to the
readings the engine produced (one hook in ``World._sense``). Everything random is drawn
from a generator seeded by the world's seed, the robot id and the sensor name, so a run
is deterministic and a robot's draws do not depend on the other robots.
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from common.errors import WallsimError
from common.wire import echo

KINDS = ("silent", "stuck", "noisy", "dropout")
MAX_NOISE_STD = 100.0  # m: a noisy fault's std at most
NEEDS_ARG = {"noisy": "STD (metres, 0..100)", "dropout": "P (a probability, 0..1)"}
_FORM = re.compile(r"^(?P<robot>[^:]+):(?P<sensor>[^:]+):(?P<kind>[a-z_]+)@(?P<at>[^@:]+)"
                   r"(?::(?P<arg>[^:@]+))?$")
FORM = "ROBOT:SENSOR:KIND@T[:ARG]"


@dataclass(frozen=True)
class Fault:
    robot: str   # a robot id, or "*" for every robot
    sensor: str
    kind: str
    after: float  # simulated seconds after the robot's spawn
    arg: float | None = None  # noisy: the std in metres; dropout: the probability

    def applies_to(self, robot_id: str, sensor: str) -> bool:
        return self.robot in ("*", robot_id) and self.sensor == sensor

    @property
    def text(self) -> str:
        arg = "" if self.arg is None else f":{self.arg:g}"
        return f"{self.robot}:{self.sensor}:{self.kind}@{self.after:g}{arg}"


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def make_fault(robot: str, sensor: str, kind: str, after: float, arg: float | None = None,
               source: str = "--fault") -> Fault:
    """A checked Fault; WallsimError(source, ...) names what is wrong."""
    if kind not in KINDS:
        raise WallsimError(source, f"unknown fault kind {echo(kind)} (known: "
                           f"{', '.join(KINDS)})")
    if not (isinstance(after, (int, float)) and math.isfinite(after) and after >= 0):
        raise WallsimError(source, f"T must be a non-negative number of seconds, got "
                           f"{echo(after)}")
    if kind in NEEDS_ARG:
        if arg is None:
            raise WallsimError(source, f"{kind} needs an argument: {kind}@T:{NEEDS_ARG[kind]}")
        high = 1.0 if kind == "dropout" else MAX_NOISE_STD
        if not (isinstance(arg, (int, float)) and math.isfinite(arg) and 0 <= arg <= high):
            raise WallsimError(source, f"{kind}: expected {NEEDS_ARG[kind]}, got {echo(arg)}")
    elif arg is not None:
        raise WallsimError(source, f"{kind} takes no argument, got {echo(arg)}")
    if not sensor:
        raise WallsimError(source, "SENSOR: expected a sensor name")
    return Fault(robot, sensor, kind, float(after), None if arg is None else float(arg))


def parse_fault(text: str) -> Fault:
    match = _FORM.match(text)
    if not match:
        raise WallsimError("--fault", f"expected {FORM} (e.g. *:left:silent@30, "
                           f"*:left:dropout@10:0.3), got {echo(text)}")
    if match["kind"] not in KINDS:
        raise WallsimError("--fault", f"unknown fault kind {echo(match['kind'])} (known: "
                           f"{', '.join(KINDS)})")
    after = _number(match["at"])
    if not math.isfinite(after) or after < 0:
        raise WallsimError("--fault", f"T must be a non-negative number of seconds, got "
                           f"{echo(match['at'])}")
    arg = None if match["arg"] is None else _number(match["arg"])
    return make_fault(match["robot"], match["sensor"], match["kind"], after, arg)


# --------------------------------------------------------------------------- one reading
def corrupt(value: float, speaks: bool, kind: str | None, arg: float | None, held: float,
            noise: tuple[float, float, float], min_range: float, max_range: float,
            rng: np.random.Generator | None) -> tuple[float, bool]:
    """One reading through the description's noise, then through a fault (``kind`` None:
    none active). ``held`` is the value a ``stuck`` sensor repeats;
    ``noise`` is (proportional std, dropout probability, outlier probability). Returns
    the value (REP-117: +inf no return, -inf too close) and whether it is published."""
    proportional, dropout, outlier = noise
    if rng is not None:
        if proportional > 0 and math.isfinite(value):
            value = value + rng.normal(0.0, proportional * value)
        if dropout > 0 and rng.random() < dropout:
            value = math.inf
        if outlier > 0 and rng.random() < outlier:
            value = float(rng.uniform(min_range, max_range))
    if kind == "silent":
        speaks = False
    elif kind == "stuck":
        value = held
    elif kind == "noisy" and math.isfinite(value) and arg and rng is not None:
        value = value + rng.normal(0.0, arg)
    elif kind == "dropout" and rng is not None and rng.random() < (arg or 0.0):
        speaks = False
    if value > max_range:
        value = math.inf
    elif value < min_range:
        value = -math.inf
    return value, speaks


# --------------------------------------------------------------------------- the engine's side
class ReadingFaults:
    """The faults of a world and the state they need, applied to the readings the engine
    made (``World._sense``), one reading at a time. ``silent`` faults from the command line
    never reach it: the engine's kernel silences those sensors (``_s_silent_at``), so a
    world with no other fault, and no sensor with more range noise, never calls ``apply``.
    """

    def __init__(self, faults: Iterable[Fault] = (), seed: int = 0):
        self.faults = list(faults)       # from the command line: every robot they name
        self.runtime: dict[str, list[Fault]] = {}  # set at run time, per robot id
        self._hooked = [f for f in self.faults if f.kind != "silent"]  # the engine does those
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """A new world: fresh generators from ``seed``, no held values, no runtime faults."""
        self.seed = int(seed)
        self.runtime = {}
        self._rngs: dict[tuple[str, str], np.random.Generator] = {}
        self._held: dict[tuple[str, str], float] = {}  # stuck: the value read at T

    @property
    def active(self) -> bool:
        """Any fault for ``apply`` to look at (not counting the engine's silent ones)."""
        return bool(self._hooked or self.runtime)

    @property
    def every_robot(self) -> bool:
        """A command-line fault (other than silent) names ``*``: every robot may have one."""
        return any(f.robot == "*" for f in self._hooked)

    def robots(self) -> set[str]:
        """The ids ``apply`` must look at (besides every robot when ``every_robot``)."""
        return {f.robot for f in self._hooked if f.robot != "*"} | set(self.runtime)

    def set(self, robot_id: str, faults: list[Fault]) -> None:
        """Replace the run-time faults of one robot (an empty list clears them)."""
        if faults:
            self.runtime[robot_id] = list(faults)
        else:
            self.runtime.pop(robot_id, None)
        for key in [k for k in self._held if k[0] == robot_id]:
            del self._held[key]

    def of(self, robot_id: str) -> list[Fault]:
        """The faults that apply to a robot: the command line's, then the run-time ones."""
        return [f for f in self.faults if f.robot in ("*", robot_id)] + \
            self.runtime.get(robot_id, [])

    def in_force(self, robot_id: str, sensors: Iterable[str], age: float) -> list[Fault]:
        """The fault in force on each of ``sensors`` of a robot ``age`` s after its spawn
        (at most one a sensor: the one that started last)."""
        found = (self._active_fault(robot_id, name, age) for name in sensors)
        return [fault for fault in found if fault is not None]

    def named_robots(self) -> tuple[bool, set[str]]:
        """(whether a fault names every robot, the ids named), silent faults included."""
        every = any(f.robot == "*" for f in self.faults)
        return every, {f.robot for f in self.faults if f.robot != "*"} | set(self.runtime)

    def forget(self, robot_id: str) -> None:
        self.runtime.pop(robot_id, None)
        for table in (self._rngs, self._held):
            for key in [k for k in table if k[0] == robot_id]:
                del table[key]

    def _active_fault(self, robot_id: str, sensor: str, age: float) -> Fault | None:
        """The fault in force ``age`` s after the spawn: the one that started last."""
        found = None
        for fault in self.faults + self.runtime.get(robot_id, []):
            if fault.applies_to(robot_id, sensor) and fault.after <= age + 1e-9:
                if found is None or fault.after >= found.after:
                    found = fault
        return found

    def _rng(self, key: tuple[str, str]) -> np.random.Generator:
        rng = self._rngs.get(key)
        if rng is None:
            words = [self.seed & 0xFFFFFFFF, self.seed >> 32, zlib.crc32(key[0].encode()),
                     zlib.crc32(key[1].encode()), 0xFA17]
            rng = self._rngs[key] = np.random.default_rng(words)
        return rng

    def apply(self, robot_id: str, sensor, age: float, value: float) -> tuple[float, bool]:
        """One reading of ``sensor`` (a SensorDescription) of ``robot_id``, ``age`` s after
        its spawn, through the description's range noise and the fault in force: the value
        and whether it is published."""
        key = (robot_id, sensor.name)
        fault = self._active_fault(robot_id, sensor.name, age)
        noise = noise_of(sensor)
        if fault is None and noise == NO_NOISE:
            self._held.pop(key, None)
            return value, True
        kind = fault.kind if fault is not None else None
        if kind != "stuck":
            self._held.pop(key, None)
        value, speak = corrupt(value, True, None if kind == "stuck" else kind,
                               fault.arg if fault is not None else None, math.inf, noise,
                               sensor.min_range, sensor.max_range, self._rng(key))
        if kind == "stuck":  # the first reading under the fault is the one it repeats
            value = self._held.setdefault(key, value)
        return value, speak


NO_NOISE = (0.0, 0.0, 0.0)


def noise_of(sensor) -> tuple[float, float, float]:
    """A description's range noise beyond ``noise_std``: (proportional std, dropout
    probability, outlier probability)."""
    return (float(sensor.noise_proportional), float(sensor.dropout_probability),
            float(sensor.outlier_probability))
