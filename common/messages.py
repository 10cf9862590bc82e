"""Every message on the wire, as msgspec Structs.

Payloads are MessagePack maps keyed by these field names (see docs/protocol.md). SI units,
REP-103 axes (x forward, y left, counter-clockwise yaw positive). Optional fields may be
added over time; none of these are renamed. Unknown fields in wire messages are ignored so
that newer clients can talk to older servers; robot descriptions forbid them, because a
misspelt field in a description file would otherwise be silently dropped.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import msgspec
from msgspec import Meta, Struct

PositiveFloat = Annotated[float, Meta(gt=0)]
NonNegativeFloat = Annotated[float, Meta(ge=0)]
Probability = Annotated[float, Meta(ge=0, le=1)]

ULTRASOUND = 0  # sensor_msgs/Range radiation types
INFRARED = 1


class Pose(Struct):
    """A planar pose: metres and radians in the map frame (or the body frame for mounts)."""

    x: float
    y: float
    theta: float = 0.0


class Region(Struct):
    """An axis-aligned start region: x = [min, max], y = [min, max] in metres."""

    x: tuple[float, float]
    y: tuple[float, float]


# --- robot descriptions (also loaded from YAML files) -----------------------------------


class SensorDescription(Struct, forbid_unknown_fields=True):
    """A sonar: a cone of rays cast from its mounting pose on the body."""

    name: str
    pose: Pose
    field_of_view: PositiveFloat = 0.5236
    min_range: NonNegativeFloat = 0.3
    max_range: PositiveFloat = 3.0
    rate: PositiveFloat = 10.0
    noise_std: NonNegativeFloat = 0.0  # m: Gaussian range noise, constant part
    # More range noise (server/faults.py applies it; all seeded): Gaussian with a std of
    # this fraction of the range; a lost echo (+inf); a spurious echo, uniform in range
    noise_proportional: Annotated[float, Meta(ge=0, le=1)] = 0.0
    dropout_probability: Probability = 0.0
    outlier_probability: Probability = 0.0
    rays: Annotated[int, Meta(ge=0, le=361)] = 0  # 0: one ray per degree of cone, at least 2
    type: Literal["sonar"] = "sonar"


MAX_LASER_RAYS = 2048  # rays in one laser scan (the bound checked in common/description.py)


class LaserSector(Struct, forbid_unknown_fields=True):
    """A sector of a laser's rays read as one virtual sonar by the robot's controller (opt-in):
    the nearest return among the rays whose angles lie within ``field_of_view`` of
    ``angle`` (rad, in the laser's frame, as its rays' angles)."""

    name: str
    angle: float
    field_of_view: PositiveFloat = 0.5236


class LaserDescription(Struct, forbid_unknown_fields=True):
    """A laser scanner (STDR's laser: minAngle, maxAngle, minRange, maxRange, numRays,
    frequency): ``rays`` rays evenly from ``min_angle`` to ``max_angle`` (both included, rad
    in the laser's frame: 0 along its mount's theta, counter-clockwise positive)."""

    name: str
    pose: Pose
    min_angle: float = -1.5708
    max_angle: float = 1.5708
    min_range: NonNegativeFloat = 0.15
    max_range: PositiveFloat = 4.0
    rays: Annotated[int, Meta(ge=2, le=MAX_LASER_RAYS)] = 181
    rate: PositiveFloat = 10.0
    sectors: list[LaserSector] = msgspec.field(default_factory=list)


class KinematicNoise(Struct, forbid_unknown_fields=True):
    """Gaussian noise on the applied velocities, as a fraction of the commanded value."""

    linear: NonNegativeFloat = 0.0
    angular: NonNegativeFloat = 0.0


class VelocityLimits(Struct, forbid_unknown_fields=True):
    """Largest |linear| (m/s) and |angular| (rad/s) velocity the body accepts."""

    linear: PositiveFloat = 0.5
    angular: PositiveFloat = 1.5


class RobotDescription(Struct, forbid_unknown_fields=True):
    """A robot body: circular footprint, velocity limits, kinematic noise and sensors."""

    name: str = "robot"
    radius: PositiveFloat = 0.2
    limits: VelocityLimits = msgspec.field(default_factory=VelocityLimits)
    noise: KinematicNoise = msgspec.field(default_factory=KinematicNoise)
    sensors: list[SensorDescription] = msgspec.field(default_factory=list)
    lasers: list[LaserDescription] = msgspec.field(default_factory=list)


# --- queries ---------------------------------------------------------------------------


class SpawnRequest(Struct):
    id: str | None = None
    description: RobotDescription | None = None  # None: the server's default robot
    region: Region | None = None
    pose: Pose | None = None
    seed: int | None = None
    # A body no client owns (the viewer's, or one a ROS node drives): it is kept without a
    # liveliness token and goes only when deleted. False: the spawner declares the token.
    static: bool = False
    # The client's name for this one body (e.g. a random hex string, at most 64 characters):
    # a spawn repeated with the same request_id while its body exists gets that body back
    # instead of a second one (a retry after a reply that was lost or came late).
    request_id: str | None = None


class Spawned(Struct):
    id: str
    pose: Pose
    stamp: float | None = None  # simulated time of the spawn (or move)


class ResetRequest(Struct):
    """Start the world again at simulated time 0 (only when no robot is in it)."""

    seed: int | None = None  # None: keep the server's seed


class DeleteRequest(Struct):
    id: str


class MoveRequest(Struct):
    id: str
    pose: Pose


class SensorFault(Struct):
    """A sensor fault (server/faults.py): ``kind`` silent, stuck, noisy (``arg`` the std,
    m) or dropout (``arg`` the probability), from ``at`` s after the robot's spawn."""

    sensor: str
    kind: str
    at: float = 0.0
    arg: float | None = None


class FaultsRequest(Struct):
    """``P/robots/<id>/faults``: ``faults`` replaces the robot's run-time faults ([] clears
    them); None (or an empty payload) only asks which are in force."""

    faults: list[SensorFault] | None = None


class RobotFaults(Struct):
    """The faults in force on a robot: the server's ``--fault`` ones, then the run-time ones."""

    id: str
    faults: list[SensorFault]


class Error(Struct):
    """The payload of every error reply."""

    error: str


class MapInfo(Struct):
    name: str
    bounds: tuple[float, float, float, float]
    segments: list[tuple[float, float, float, float]]


class ServerStatus(Struct):
    map: str
    robots: list[str]
    sim_time: float
    realtime_factor: float
    rejected: dict[str, int]
    # robot id -> the sensor faults in force now (one per faulty sensor: the one that
    # started last); only robots with one. Absent from older servers.
    faults: dict[str, list[SensorFault]] = msgspec.field(default_factory=dict)


class ServerStats(Struct):
    """The reply on ``P/server/stats``: how the loop runs, cumulative since the server
    started (take two and subtract them for a window; a reset starts nothing over).

    A robot client answers each sensor tick with a Twist naming the tick's ``seq``; the
    latency of an answer runs from the server publishing the tick's readings to the
    server applying the command (wall clock, on the server: transport, the client's step
    and the server's own loop). Counted for robots whose liveliness token is present.
    """

    sim_time: float
    wall_time: float        # wall seconds since the server started
    readings: int           # sonar readings published
    commands: int           # Twists applied (wallsim's and the ROS 2 face's)
    answered: int           # ticks answered by a Twist carrying their seq
    unanswered: int         # ticks whose robot got its next tick before any answer
    late: int               # Twists answering a tick older than their robot's newest
    latency_edges: list[float]  # s: the upper edges of the latency histogram's buckets
    latency_counts: list[int]   # answered ticks per bucket (the last: beyond every edge)


# --- streams ---------------------------------------------------------------------------


class Twist(Struct):
    """Velocity command: m/s along the robot's +x, rad/s counter-clockwise.

    ``seq`` optionally names the sensor tick this command answers (used by lockstep runs).
    """

    linear: float
    angular: float
    seq: int | None = None


class RobotCommand(Struct):
    """One robot's Twist inside a ``CommandBatch``."""

    id: str
    linear: float
    angular: float
    seq: int | None = None


class CommandBatch(Struct):
    """The commands of many robots in one message (``P/fleets/<fleet>/commands``): what a
    fleet client answers a tick with, instead of one ``cmd_vel`` put a robot."""

    commands: list[RobotCommand]


class Range(Struct):
    """sensor_msgs/Range with REP-117 values: +inf no return, -inf closer than min_range."""

    stamp: float
    seq: int
    frame_id: str
    radiation_type: int
    field_of_view: float
    min_range: float
    max_range: float
    range: float


class SonarScan(Struct):
    """All of one robot's sonar readings that fell due at one tick, in one message (the
    same values as its ``Range`` messages, which go out too): what a robot client needs
    per tick, in one sample instead of one per sonar.

    ``seq`` is the highest ``seq`` among them (the one a lockstep answer names).
    """

    stamp: float
    seq: int
    names: list[str]
    ranges: list[float]  # REP-117, as in Range: +inf no return, -inf closer than min_range


class LaserScan(Struct):
    """sensor_msgs/LaserScan, field for field (no intensities): ``ranges[i]`` is along
    ``angle_min + i * angle_increment`` in the frame ``frame_id``; REP-117 values: +inf no
    return within range_max, -inf closer than range_min. Sent on ``P/robots/<id>/scan/<name>``."""

    stamp: float           # simulated s at which the whole scan was taken
    seq: int
    frame_id: str          # "<robot id>/<laser name>"
    angle_min: float       # rad
    angle_max: float       # rad
    angle_increment: float  # rad between rays
    time_increment: float  # s between rays: 0, every ray is cast at the same instant
    scan_time: float       # s between scans: 1 / rate
    range_min: float       # m
    range_max: float       # m
    ranges: list[float]    # m


class Odometry(Struct):
    """The true pose in the map frame and the current velocities (body frame)."""

    stamp: float
    seq: int
    x: float
    y: float
    theta: float
    linear: float
    angular: float


class Collision(Struct):
    stamp: float
    x: float
    y: float
    count: int
    hit: str | None = None  # "wall", or the id of the robot bumped into (None: older servers)


class Clock(Struct):
    """Simulated time, published by the server at 10 Hz or more."""

    sim_time: float
    realtime_factor: float


SEARCHING = "searching"  # RobotState.mode: looking for a wall...
FOLLOWING = "following"  # ...or following one (the controller's own mode, never guessed)
MODES = (SEARCHING, FOLLOWING)


class RobotState(Struct):
    """What a robot's controller is doing (published by the robot client).

    ``mode`` is the controller's mode (``searching`` or ``following``); readers colour and
    count by it, never by behaviour names. None from clients older than the field.
    """

    stamp: float
    behaviour: str
    tracked_sonar: str | None = None
    zone: str | None = None
    mode: str | None = None


_encoder = msgspec.msgpack.Encoder()


def encode(message: Struct) -> bytes:
    return _encoder.encode(message)


_decoders: dict[type, msgspec.msgpack.Decoder] = {}


def decode(data: bytes, kind: type[Struct]) -> Struct:
    """Decode and validate; raises msgspec.DecodeError (ValidationError is a subclass)."""
    decoder = _decoders.get(kind)
    if decoder is None:
        decoder = _decoders[kind] = msgspec.msgpack.Decoder(kind)
    return decoder.decode(data)


def is_finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
