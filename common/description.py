"""Robot descriptions: YAML files decoded into RobotDescription, and the physical sanity every
description must have, wherever it comes from (a file, a spawn request).

The bounds below are the protocol's (docs/protocol.md, "RobotDescription"): a description
outside them is refused with one line naming the field, never accepted and then choked on.
"""

from __future__ import annotations

import math
from pathlib import Path

from common.errors import WallsimError
from common.messages import MAX_LASER_RAYS, RobotDescription
from common.wire import echo
from common.yamlfile import load_yaml_file

DESCRIPTIONS_DIR = Path(__file__).resolve().parent / "descriptions"
DEFAULT_DESCRIPTION = DESCRIPTIONS_DIR / "default.yaml"

MAX_NAME = 64              # characters, the robot's kind and each sensor's name
MIN_RADIUS, MAX_RADIUS = 0.01, 10.0   # m
MAX_LINEAR = 100.0         # m/s
MAX_ANGULAR = 100.0        # rad/s
MAX_VELOCITY_NOISE = 1.0   # std, as a fraction of the command
MAX_SENSORS = 64
MAX_LASERS = 8
MAX_SECTORS = 16           # a laser's sectors read as virtual sonars
MAX_MOUNT = 10.0           # m, |x| and |y| of a sensor's mounting pose on the body
MAX_RANGE = 1000.0         # m, a sensor's max_range (and its noise_std)
MIN_RATE = 0.1             # Hz
MAX_RATE = 10000.0         # Hz, the largest physics rate; a server allows its own at most
TWO_PI = 2 * math.pi
_NOT_IN_A_NAME = frozenset("/*$?#")


def _in(value: float, lo: float, hi: float, *, lo_open: bool = False) -> bool:
    """``value`` finite and within [lo, hi] (or (lo, hi] with ``lo_open``)."""
    return math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi


def _span(lo: float, hi: float, lo_open: bool = False) -> str:
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"


def validate_description(description: RobotDescription, source: str,
                         max_rate: float = MAX_RATE) -> RobotDescription:
    """Physical sanity, field by field; raises WallsimError(source, "field: why").

    ``max_rate`` is the physics rate of the server that will run the body: a sensor cannot
    read more often than once a tick.
    """
    def need(ok: bool, field: str, value, span: str, unit: str = "") -> None:
        if not ok:
            raise WallsimError(source, f"{field}: expected a finite number in {span}{unit}, "
                               f"got {echo(value)}")

    d = description
    if len(d.name) > MAX_NAME:
        raise WallsimError(source, f"name: at most {MAX_NAME} characters, got {len(d.name)}")
    need(_in(d.radius, MIN_RADIUS, MAX_RADIUS), "radius", d.radius,
         _span(MIN_RADIUS, MAX_RADIUS), " m")
    need(_in(d.limits.linear, 0, MAX_LINEAR, lo_open=True), "limits.linear", d.limits.linear,
         _span(0, MAX_LINEAR, True), " m/s")
    need(_in(d.limits.angular, 0, MAX_ANGULAR, lo_open=True), "limits.angular",
         d.limits.angular, _span(0, MAX_ANGULAR, True), " rad/s")
    for axis in ("linear", "angular"):
        value = getattr(d.noise, axis)
        need(_in(value, 0, MAX_VELOCITY_NOISE), f"noise.{axis}", value,
             _span(0, MAX_VELOCITY_NOISE))
    if len(d.sensors) > MAX_SENSORS:
        raise WallsimError(source, f"sensors: at most {MAX_SENSORS}, got {len(d.sensors)}")
    rate_span = _span(MIN_RATE, max_rate)
    seen: set[str] = set()
    for i, s in enumerate(d.sensors):
        where = f"sensors[{i}]"
        name = s.name
        if not name or len(name) > MAX_NAME or not name.isprintable() \
                or not _NOT_IN_A_NAME.isdisjoint(name):
            raise WallsimError(source, f"{where}.name: {echo(name)} is not a valid key chunk "
                               f"(1 to {MAX_NAME} printable characters, none of / * $ ? #)")
        if name in seen:
            raise WallsimError(source, f"{where}.name: duplicate sensor name {echo(name)}")
        seen.add(name)
        need(_in(s.pose.x, -MAX_MOUNT, MAX_MOUNT), f"{where}.pose.x", s.pose.x,
             _span(-MAX_MOUNT, MAX_MOUNT), " m")
        need(_in(s.pose.y, -MAX_MOUNT, MAX_MOUNT), f"{where}.pose.y", s.pose.y,
             _span(-MAX_MOUNT, MAX_MOUNT), " m")
        need(_in(s.pose.theta, -TWO_PI, TWO_PI), f"{where}.pose.theta", s.pose.theta,
             "[-2 pi, 2 pi]", " rad")
        need(_in(s.field_of_view, 0, TWO_PI, lo_open=True), f"{where}.field_of_view",
             s.field_of_view, "(0, 2 pi]", " rad")
        need(_in(s.max_range, 0, MAX_RANGE, lo_open=True), f"{where}.max_range", s.max_range,
             _span(0, MAX_RANGE, True), " m")
        need(_in(s.min_range, 0, MAX_RANGE), f"{where}.min_range", s.min_range,
             _span(0, MAX_RANGE), " m")
        if s.min_range >= s.max_range:
            raise WallsimError(source, f"{where}: min_range must be below max_range")
        need(_in(s.rate, MIN_RATE, max_rate), f"{where}.rate", s.rate,
             rate_span + " Hz" + (" (at most the physics rate)" if max_rate != MAX_RATE
                                  else ""))
        need(_in(s.noise_std, 0, MAX_RANGE), f"{where}.noise_std", s.noise_std,
             _span(0, MAX_RANGE), " m")
        for name in ("noise_proportional", "dropout_probability", "outlier_probability"):
            value = getattr(s, name)  # range noise beyond the paper's (server/faults.py)
            need(_in(value, 0, 1), f"{where}.{name}", value, _span(0, 1), "")
    _validate_lasers(d, source, max_rate, need, seen)
    return description


def _valid_name(name) -> bool:
    return (bool(name) and len(name) <= MAX_NAME and name.isprintable()
            and _NOT_IN_A_NAME.isdisjoint(name))


def _validate_lasers(d: RobotDescription, source: str, max_rate: float, need,
                     seen: set[str]) -> None:
    """The lasers' fields, with the sonars' bounds where they share one; names are unique
    among every sensor of the robot (sonars, lasers and sectors: they make frame ids)."""
    if len(d.lasers) > MAX_LASERS:
        raise WallsimError(source, f"lasers: at most {MAX_LASERS}, got {len(d.lasers)}")
    rate_span = _span(MIN_RATE, max_rate)
    for i, laser in enumerate(d.lasers):
        where = f"lasers[{i}]"
        names = [(f"{where}.name", laser.name)]
        names += [(f"{where}.sectors[{k}].name", sector.name)
                  for k, sector in enumerate(laser.sectors)]
        for field, name in names:
            if not _valid_name(name):
                raise WallsimError(source, f"{field}: {echo(name)} is not a valid key chunk "
                                   f"(1 to {MAX_NAME} printable characters, none of "
                                   "/ * $ ? #)")
            if name in seen:
                raise WallsimError(source, f"{field}: duplicate sensor name {echo(name)}")
            seen.add(name)
        for axis in ("x", "y"):
            value = getattr(laser.pose, axis)
            need(_in(value, -MAX_MOUNT, MAX_MOUNT), f"{where}.pose.{axis}", value,
                 _span(-MAX_MOUNT, MAX_MOUNT), " m")
        need(_in(laser.pose.theta, -TWO_PI, TWO_PI), f"{where}.pose.theta", laser.pose.theta,
             "[-2 pi, 2 pi]", " rad")
        need(_in(laser.min_angle, -math.pi, math.pi), f"{where}.min_angle", laser.min_angle,
             "[-pi, pi]", " rad")
        need(_in(laser.max_angle, -math.pi, math.pi), f"{where}.max_angle", laser.max_angle,
             "[-pi, pi]", " rad")
        if laser.min_angle >= laser.max_angle:
            raise WallsimError(source, f"{where}: min_angle must be below max_angle")
        need(_in(laser.max_range, 0, MAX_RANGE, lo_open=True), f"{where}.max_range",
             laser.max_range, _span(0, MAX_RANGE, True), " m")
        need(_in(laser.min_range, 0, MAX_RANGE), f"{where}.min_range", laser.min_range,
             _span(0, MAX_RANGE), " m")
        if laser.min_range >= laser.max_range:
            raise WallsimError(source, f"{where}: min_range must be below max_range")
        if not (isinstance(laser.rays, int) and 2 <= laser.rays <= MAX_LASER_RAYS):
            raise WallsimError(source, f"{where}.rays: expected an integer in "
                               f"[2, {MAX_LASER_RAYS}], got {echo(laser.rays)}")
        need(_in(laser.rate, MIN_RATE, max_rate), f"{where}.rate", laser.rate,
             rate_span + " Hz" + (" (at most the physics rate)" if max_rate != MAX_RATE
                                  else ""))
        if len(laser.sectors) > MAX_SECTORS:
            raise WallsimError(source, f"{where}.sectors: at most {MAX_SECTORS}, got "
                               f"{len(laser.sectors)}")
        for k, sector in enumerate(laser.sectors):
            at = f"{where}.sectors[{k}]"
            need(_in(sector.angle, laser.min_angle, laser.max_angle), f"{at}.angle",
                 sector.angle, _span(laser.min_angle, laser.max_angle), " rad (the laser's)")
            need(_in(sector.field_of_view, 0, TWO_PI, lo_open=True), f"{at}.field_of_view",
                 sector.field_of_view, "(0, 2 pi]", " rad")


def load_description(path: str | Path | None = None,
                     max_rate: float = MAX_RATE) -> RobotDescription:
    """Load and check a robot description file (the default robot when path is None)."""
    path = Path(path) if path is not None else DEFAULT_DESCRIPTION
    return validate_description(load_yaml_file(path, RobotDescription), str(path), max_rate)
