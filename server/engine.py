"""The world engine: robots' bodies, kinematics, collisions and sonars. No Zenoh here.

State is kept as arrays (one row per robot, one per sensor, one per distinct sonar cone)
so that a batch of ticks is a few calls to the compiled loops of ``server/kernels.py``
whatever the robot count. Walls are in a uniform grid (``server.geometry.SegmentGrid``) and
so are robot bodies, so a ray or a collision check costs what is near it. The stepping
contract (as Gymnasium's ``reset``/``step``, for many robots at once):

    world.reset(seed)                    time 0, fresh generators, no robots
    world.spawn(id, description, ...)    bodies; ``command(id, v, w)`` at any time
    world.step(dt) -> StepResult         whole physics ticks (50 Hz by default): the sonar
                                         readings that fell due (arrays, ``Readings``) and
                                         the collision events
    world.step_to_next_reading()         the same, up to the next tick a sensor reads at

The engine-controller loop is the last call, the readings handed to each robot's
controller (robot/pilot.py) and its command applied before time moves on: the in-process
episode runner, the lockstep server and a robot client differ only in transport.
Everything random comes from seeded generators, so a run is deterministic for its seeds.

Rows: robot ``row`` r is ``robot_ids[r]``. Spawning appends a row; removing one moves the
last row into the gap (so ``robot_ids`` is in spawn order until a removal), as do sensor
rows. Row numbers in a StepResult are valid until the next spawn or removal.

With ``robots_interact`` (the default) robots see and block each other: sonar rays hit
other bodies, and touching another body is a collision for both. With one robot, or with
``robots_interact=False`` (STDR's behaviour), each robot is alone with the walls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import msgspec
import numpy as np

from common.messages import Pose, Region, RobotDescription, SensorDescription
from server.faults import NO_NOISE, Fault, ReadingFaults, noise_of
from server import kernels
from server.faults import Fault
from server.geometry import SegmentGrid
from server.lasers import LaserTable, Scans, check_lasers

if TYPE_CHECKING:
    from common.maps import WorldMap

BODY_CACHE = 64  # distinct descriptions whose checked body is kept
_ENCODER = msgspec.msgpack.Encoder()
PLACEMENT_TRIES = 50  # the paper's rule: 50 random tries, then the map's default pose
MAX_RAYS = 1024       # rays in one sonar cone
MAX_BATCH = 1_000_000  # ticks in one batch (a step of more ticks takes several)
ROBOT_CELL = 0.5      # m: the robot grid's cell
GAP_HORIZON = 0.25    # m: how far a look for other robots goes
NEAR_BODIES, CONE_AREA, CROWD = 1.0, 2.4, 2.0  # see World._near_first
MAX_ROBOT_CELLS = 1 << 20
_EPS = 1e-9


class PlacementError(ValueError):
    """A pose that collides or leaves the arena, or an unknown / duplicate robot id."""


@dataclass(frozen=True)
class SonarReading:
    """One reading as an object (``World.sonar_readings``; the engine itself uses arrays)."""

    robot_id: str
    sensor: SensorDescription
    seq: int
    stamp: float
    range: float  # REP-117: +inf no return, -inf closer than min_range


@dataclass(frozen=True, eq=False)
class Readings:
    """Sonar readings as arrays, one entry per reading, in the order the engine made them.

    ``robot``: robot rows (``World.robot_id(row)``); ``sensor``: sensor rows
    (``World.sensor(i)``, ``World.sensor_name(i)``), both valid until the next spawn or
    removal; ``slot``: the sensor's index in its robot's ``description.sensors``. ``range``
    follows REP-117: +inf no return, -inf closer than min_range.
    """

    robot: np.ndarray   # int64: robot row
    sensor: np.ndarray  # int64: sensor row
    slot: np.ndarray    # int64: the sensor's place in its robot's description.sensors
    seq: np.ndarray     # int64
    stamp: np.ndarray   # float64, simulated s
    range: np.ndarray   # float64, m

    def __len__(self) -> int:
        return len(self.sensor)

    @classmethod
    def empty(cls) -> Readings:
        return _NO_READINGS

    @classmethod
    def join(cls, parts: list[Readings]) -> Readings:
        if not parts:
            return _NO_READINGS
        if len(parts) == 1:
            return parts[0]
        return cls(*(np.concatenate([getattr(p, name) for p in parts])
                     for name in ("robot", "sensor", "slot", "seq", "stamp", "range")))


def _no_readings() -> Readings:
    none, nothing = np.zeros(0, np.int64), np.zeros(0)
    for array in (none, nothing):
        array.setflags(write=False)
    return Readings(none, none, none, none, nothing, nothing)


_NO_READINGS = _no_readings()  # shared: empty and read-only


@dataclass(frozen=True)
class CollisionEvent:
    robot_id: str
    stamp: float
    x: float
    y: float
    count: int
    hit: str = "wall"  # "wall" (a wall or the arena's edge) or the other robot's id


@dataclass
class StepResult:
    sim_time: float
    readings: Readings = field(default_factory=Readings.empty)
    collisions: list[CollisionEvent] = field(default_factory=list)
    scans: Scans = field(default_factory=Scans.empty)  # the lasers' (server/lasers.py)


@dataclass(frozen=True)
class Placement:
    pose: Pose
    fallback: bool  # True when random placement failed and the default pose was used
    tries: int


# The engine's own (compiled, scalar) kinematics, vectorised for callers with arrays.
_wrap = np.vectorize(kernels.wrap, otypes=[float])
_arc = np.vectorize(kernels.arc, otypes=[float, float, float])


def wrap_angle(theta):
    """Wrap to [-pi, pi)."""
    return _wrap(theta)


def integrate_arc(x, y, theta, linear, angular, dt):
    """Exact unicycle motion along the arc for constant velocities over dt (broadcasts)."""
    return _arc(x, y, theta, linear, angular, dt)


def ray_count(sensor: SensorDescription) -> int:
    """Rays across a sonar cone: ``rays``, or one per degree of cone (STDR), at least 2."""
    if sensor.rays:
        return max(2, int(sensor.rays))
    return max(2, int(math.ceil(math.degrees(sensor.field_of_view))) + 1)


def ray_offsets(sensor: SensorDescription) -> np.ndarray:
    """Angles of the rays across a sonar cone, edges included (STDR: one per degree)."""
    half = sensor.field_of_view / 2
    return np.linspace(-half, half, ray_count(sensor))


def _finite(*values) -> bool:
    try:
        for v in values:
            if not math.isfinite(v):
                return False
    except TypeError:
        return False
    return True


@dataclass(frozen=True)
class _Body:
    """A robot description checked and turned into the numbers the tables hold."""

    radius: float
    limits: tuple[float, float]
    noisy: bool
    mounts: np.ndarray   # (k, 3)
    ranges: np.ndarray   # (k, 2) min, max
    noise: np.ndarray    # (k,)
    extra: np.ndarray    # (k,) bool: range noise beyond noise_std (server/faults.py)
    periods: np.ndarray  # (k,)
    cones: list          # (field_of_view, rays) per sensor
    noisy_sensors: int = 0  # sensors with noise_std > 0
    extra_noisy: int = 0    # sensors with noise beyond noise_std


def check_body(description: RobotDescription) -> _Body:
    """Every number the engine uses, finite and meaningful; ValueError naming the field."""
    if not (_finite(description.radius) and description.radius > 0):
        raise ValueError(f"radius: expected a positive finite number, got {description.radius!r}")
    limits = description.limits
    for name in ("linear", "angular"):
        value = getattr(limits, name)
        if not (_finite(value) and value > 0):
            raise ValueError(f"limits.{name}: expected a positive finite number, got {value!r}")
    noise = description.noise
    for name in ("linear", "angular"):
        value = getattr(noise, name)
        if not (_finite(value) and value >= 0):
            raise ValueError(f"noise.{name}: expected a finite number >= 0, got {value!r}")
    seen: set[str] = set()
    cones = []
    for i, s in enumerate(description.sensors):
        where = f"sensors[{i}]"
        if s.name in seen:
            raise ValueError(f"{where}.name: duplicate sensor name {s.name!r}")
        seen.add(s.name)
        if not _finite(s.pose.x, s.pose.y, s.pose.theta):
            raise ValueError(f"{where}.pose: values must be finite numbers")
        if not (_finite(s.field_of_view) and 0 < s.field_of_view <= 2 * math.pi + 1e-9):
            raise ValueError(f"{where}.field_of_view: expected (0, 2 pi] rad, got "
                             f"{s.field_of_view!r}")
        if not (_finite(s.min_range, s.max_range) and 0 <= s.min_range < s.max_range):
            raise ValueError(f"{where}: expected finite 0 <= min_range < max_range, got "
                             f"{s.min_range!r}, {s.max_range!r}")
        if not (_finite(s.rate) and s.rate > 0 and math.isfinite(1.0 / s.rate)):
            raise ValueError(f"{where}.rate: expected a positive rate with a finite period, "
                             f"got {s.rate!r}")
        if not (_finite(s.noise_std) and s.noise_std >= 0):
            raise ValueError(f"{where}.noise_std: expected a finite number >= 0, got "
                             f"{s.noise_std!r}")
        for name in ("noise_proportional", "dropout_probability", "outlier_probability"):
            value = getattr(s, name)
            if not (_finite(value) and 0 <= value <= 1):
                raise ValueError(f"{where}.{name}: expected a number in [0, 1], got "
                                 f"{value!r}")
        if not (isinstance(s.rays, int) and 0 <= s.rays <= MAX_RAYS
                and ray_count(s) <= MAX_RAYS):
            raise ValueError(f"{where}: at most {MAX_RAYS} rays a cone (rays {s.rays!r}, "
                             f"field_of_view {s.field_of_view!r})")
        cones.append((float(s.field_of_view), int(s.rays)))
    sensors = description.sensors
    noise_std = np.array([s.noise_std for s in sensors], float)
    extra = np.array([noise_of(s) != NO_NOISE for s in sensors], bool)
    body = _Body(
        radius=float(description.radius),
        limits=(float(limits.linear), float(limits.angular)),
        noisy=bool(noise.linear or noise.angular),
        mounts=np.array([[s.pose.x, s.pose.y, s.pose.theta] for s in sensors],
                        float).reshape(-1, 3),
        ranges=np.array([[s.min_range, s.max_range] for s in sensors], float).reshape(-1, 2),
        noise=noise_std,
        extra=extra,
        periods=np.array([1.0 / s.rate for s in sensors], float),
        cones=cones,
        noisy_sensors=int((noise_std > 0).sum()),
        extra_noisy=int(extra.sum()))
    for array in (body.mounts, body.ranges, body.noise, body.extra, body.periods):
        array.flags.writeable = False  # shared by every spawn of the same description
    return body


class _Cones:
    """The ray angles of each distinct sonar cone, shared by the sensors that have it
    (counted), in one flat array; compacted when most of it is no longer used."""

    def __init__(self):
        self.angles = np.zeros(64)
        self.cos = np.zeros(64)  # of each angle
        self.sin = np.zeros(64)
        self.used = 0            # entries of ``angles`` in use (live or dead)
        self.live = 0            # entries belonging to live cones
        self.ids: dict[tuple, int] = {}  # cone -> id
        self.start: list[int] = []
        self.count: list[int] = []
        self.refs: list[int] = []
        self.keys: list[tuple | None] = []

    def acquire(self, cones: list[tuple]) -> list[int]:
        """The ids of these cones, made if new (all or nothing)."""
        fresh = [cone for cone in dict.fromkeys(cones) if cone not in self.ids]
        offsets = [np.linspace(-fov / 2, fov / 2,
                               ray_count(SensorDescription("", Pose(0, 0), fov, rays=rays)))
                   for fov, rays in fresh]
        need = self.used + sum(len(o) for o in offsets)
        angles, cos, sin = self.angles, self.cos, self.sin
        if need > len(angles):
            angles, cos, sin = (_grown(a[:self.used], max(need, 2 * len(angles)))
                                for a in (angles, cos, sin))
        used = self.used
        starts = []
        for o in offsets:
            angles[used:used + len(o)] = o
            cos[used:used + len(o)] = np.cos(o)
            sin[used:used + len(o)] = np.sin(o)
            starts.append(used)
            used += len(o)
        # nothing above can fail half-way in a way that is seen; now commit
        self.angles, self.cos, self.sin, self.used = angles, cos, sin, used
        for cone, first, o in zip(fresh, starts, offsets):
            self.ids[cone] = len(self.start)
            self.start.append(first)
            self.count.append(len(o))
            self.refs.append(0)
            self.keys.append(cone)
            self.live += len(o)
        ids = [self.ids[cone] for cone in cones]
        for i in ids:
            self.refs[i] += 1
        return ids

    def mark(self, cones: list[tuple]):
        """What ``restore`` needs to undo an ``acquire`` of these cones."""
        known = {self.ids[cone]: self.refs[self.ids[cone]] for cone in cones if cone in self.ids}
        return len(self.start), self.used, self.live, (self.angles, self.cos, self.sin), known

    def restore(self, mark) -> None:
        length, self.used, self.live, (self.angles, self.cos, self.sin), refs = mark
        for key in self.keys[length:]:
            if key is not None and self.ids.get(key, -1) >= length:
                del self.ids[key]
        for table in (self.start, self.count, self.refs, self.keys):
            del table[length:]
        for i, count in refs.items():
            self.refs[i] = count

    def release(self, ids: list[int]) -> None:
        for i in ids:
            self.refs[i] -= 1
            if self.refs[i] == 0:
                del self.ids[self.keys[i]]
                self.keys[i] = None
                self.live -= self.count[i]

    def compact(self) -> bool:
        """Drop unused cones' angles if they are most of the table; True if anything moved."""
        if self.used - self.live <= max(self.live, 4096):
            return False
        tables = [np.zeros(max(64, 2 * self.live)) for _ in range(3)]
        used = 0
        for i, key in enumerate(self.keys):
            if key is None:
                continue
            n, first = self.count[i], self.start[i]
            for new, old in zip(tables, (self.angles, self.cos, self.sin)):
                new[used:used + n] = old[first:first + n]
            self.start[i] = used
            used += n
        (self.angles, self.cos, self.sin), self.used = tables, used
        return True

    def snapshot(self) -> tuple:
        return (self.angles[:self.used].copy(), dict(self.ids), list(self.start),
                list(self.count), list(self.refs), list(self.keys), self.live)


# The per-row tables: name -> (shape after the row axis, dtype).
_ROBOT_TABLES = {
    "_pose": ((3,), np.float64), "_cmd": ((2,), np.float64), "_vel": ((2,), np.float64),
    "_applied": ((2,), np.float64),   # the velocity being integrated (cmd, or noisy cmd)
    "_anchor": ((3,), np.float64),    # the pose where the applied velocity began...
    "_anchor_tick": ((), np.int64),   # ...and its tick
    "_cmd_time": ((), np.float64), "_blocked": ((), np.bool_), "_collisions": ((), np.int64),
    "_distance": ((), np.float64),
    "_clearance": ((), np.float64),   # lower bound of free travel before any wall
    "_noisy": ((), np.bool_), "_spawn_time": ((), np.float64), "_radius": ((), np.float64),
    "_limits": ((2,), np.float64),
    "_serial": ((), np.int64),        # a number never reused, for contacts
    "_touch": ((), np.int64),         # serial of the robot last bumped (until moving free)
    "_rnext": ((), np.int64), "_rprev": ((), np.int64), "_rcell": ((), np.int64),  # grid
    "_rclear": ((), np.float64),      # lower bound of the gap to any other robot
    "_stuck": ((), np.bool_), "_stuck_vw": ((2,), np.float64),  # see kernels.move_bodies
    "_active": ((), np.int64), "_cand": ((5,), np.float64), "_gaps": ((), np.float64),
}  # the last three: the kernels' scratch
_EVENT_TABLES = {"_ev_row": np.int64, "_ev_tick": np.int64, "_ev_hit": np.int64,
                 "_ev_x": np.float64, "_ev_y": np.float64}  # two per robot row
_SENSOR_TABLES = {
    "_s_robot": ((), np.int64), "_s_mount": ((3,), np.float64), "_s_min": ((), np.float64),
    "_s_max": ((), np.float64), "_s_noise": ((), np.float64), "_s_period": ((), np.float64),
    "_s_silent_at": ((), np.float64), "_s_next": ((), np.float64), "_s_seq": ((), np.int64),
    "_s_cone": ((), np.int64), "_s_rstart": ((), np.int64), "_s_rcount": ((), np.int64),
    "_s_slot": ((), np.int64),        # the sensor's place in its description
    "_s_extra": ((), np.bool_),       # range noise beyond noise_std (server/faults.py)
}


def _grown(array: np.ndarray, capacity: int) -> np.ndarray:
    bigger = np.zeros((capacity,) + array.shape[1:], array.dtype)
    bigger[:len(array)] = array
    return bigger


class World:
    """Every robot's body in one map; call ``step(dt)`` to advance simulated time."""

    def __init__(self, world_map: WorldMap, *, physics_rate: float = 50.0, seed: int = 0,
                 cmd_timeout: float | None = 0.5, faults: list[Fault] | tuple = (),
                 robots_interact: bool = True, cell_size: float | None = None):
        if not (_finite(physics_rate) and physics_rate > 0 and math.isfinite(1 / physics_rate)):
            raise ValueError("physics_rate must be a positive finite number")
        if cmd_timeout is not None and not (_finite(cmd_timeout) and cmd_timeout >= 0):
            raise ValueError("cmd_timeout must be a finite number >= 0, or None")
        self.map = world_map
        self.tick_dt = 1.0 / physics_rate
        self.cmd_timeout = cmd_timeout
        self.seed = seed
        self.faults = list(faults)
        self.robots_interact = bool(robots_interact)
        self.reading_faults = ReadingFaults(self.faults, seed)  # faults beyond silent
        self._bounds = np.array(world_map.bounds, dtype=float)
        if not np.isfinite(self._bounds).all():
            raise ValueError("the map's bounds must be finite")
        self._walls = SegmentGrid(world_map.segments, world_map.bounds, cell_size)
        self._wall_arrays = self._walls.arrays
        self._horizon = self._walls.cell  # how far ahead a wall check looks
        xmin, ymin, xmax, ymax = world_map.bounds
        cell = ROBOT_CELL
        while math.ceil((xmax - xmin) / cell) * math.ceil((ymax - ymin) / cell) > MAX_ROBOT_CELLS:
            cell *= 2
        nx, ny = max(1, math.ceil((xmax - xmin) / cell)), max(1, math.ceil((ymax - ymin) / cell))
        self._rgrid = np.array([xmin, ymin, cell, nx, ny], dtype=float)
        self._bodies: dict[bytes, _Body] = {}  # checked descriptions by value (_checked_body)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Start again: simulated time 0, fresh generators from ``seed`` (None: the world's
        seed so far), no robots. The map, rates, timeout and faults stay."""
        if seed is not None:
            self.seed = seed
        self._rng = np.random.default_rng(self.seed)
        self.reading_faults.reset(self.seed)
        self._ticks = 0
        self._pending = 0.0  # dt not yet worth a whole tick
        self._n = 0          # robot rows in use
        self._ns = 0         # sensor rows in use
        self._next_serial = 0
        self._ids: list[str] = []
        self._index: dict[str, int] = {}
        self._descriptions: list[RobotDescription] = []
        self._seeds: list[int] = []
        self._r_sensors: list[list[int]] = []  # each robot's sensor rows
        self._s_desc: list[SensorDescription] = []
        self._noise_rngs: dict[str, np.random.Generator] = {}  # made when first needed
        self._n_noisy = 0          # robots with kinematic noise
        self._n_noisy_sensors = 0  # sensors with range noise
        self._n_extra_noise = 0    # sensors with range noise beyond noise_std
        self._next_due = None      # when the next sensor falls due (None: to be found)
        self._r_max = 0.0
        self._cones = _Cones()
        self._lasers = LaserTable()
        capacity = 16
        for name, (shape, dtype) in _ROBOT_TABLES.items():
            setattr(self, name, np.zeros((capacity,) + shape, dtype))
        for name, dtype in _EVENT_TABLES.items():
            setattr(self, name, np.zeros(2 * capacity, dtype))
        for name, (shape, dtype) in _SENSOR_TABLES.items():
            setattr(self, name, np.zeros((capacity,) + shape, dtype))
        self._rhead = np.full(int(self._rgrid[3] * self._rgrid[4]), -1, np.int64)
        segments = len(self._wall_arrays[0])
        self._seen = np.zeros(segments, np.int64)      # sense's scratch: segment stamps
        self._seg_spans = np.zeros((max(segments, 16), 3), np.int64)
        self._seg_near = np.zeros(max(segments, 16))
        self._dirs = np.zeros((MAX_RAYS, 2))
        self._dir_stamp = np.zeros(MAX_RAYS, np.int64)
        self._stamp = np.zeros(1, np.int64)

    # ------------------------------------------------------------------ queries
    @property
    def sim_time(self) -> float:
        return self._ticks * self.tick_dt

    @property
    def robot_ids(self) -> list[str]:
        """Ids in row order: spawn order until a removal moves the last row into the gap."""
        return list(self._ids)

    def __contains__(self, robot_id: str) -> bool:
        return robot_id in self._index

    def __len__(self) -> int:
        return self._n

    def row(self, robot_id: str) -> int:
        return self._row(robot_id)

    def robot_id(self, row: int) -> str:
        return self._ids[row]

    def sensor(self, i: int) -> SensorDescription:
        """The description of sensor row ``i`` (as in ``Readings.sensor``)."""
        return self._s_desc[i]

    def sensor_name(self, i: int) -> str:
        return self._s_desc[i].name

    def laser(self, i: int):
        """The LaserDescription of laser row ``i`` (as in ``Scans.laser``)."""
        return self._lasers.descriptions[i]

    def scan_all(self) -> Scans:
        """Every laser's scan now, for tools and tests; schedules and sequence numbers are
        untouched."""
        return self._lasers.scan(self, self.sim_time, np.arange(self._lasers.n))

    def sensor_slot(self, i: int) -> int:
        """Sensor row ``i``'s place in its robot's description (``sensors[k]``)."""
        return int(self._s_slot[i])

    def description(self, robot_id: str) -> RobotDescription:
        return self._descriptions[self._row(robot_id)]

    def pose(self, robot_id: str) -> Pose:
        x, y, theta = self._pose[self._row(robot_id)]
        return Pose(float(x), float(y), float(theta))

    def velocity(self, robot_id: str) -> tuple[float, float]:
        linear, angular = self._vel[self._row(robot_id)]
        return float(linear), float(angular)

    def collisions(self, robot_id: str) -> int:
        return int(self._collisions[self._row(robot_id)])

    def distance_travelled(self, robot_id: str) -> float:
        return float(self._distance[self._row(robot_id)])

    def poses(self) -> np.ndarray:
        """(N, 3) array of x, y, theta, rows in ``robot_ids`` order (a copy)."""
        return self._pose[:self._n].copy()

    def velocities(self) -> np.ndarray:
        """(N, 2) array of the applied linear and angular velocities, by row (a copy)."""
        return self._vel[:self._n].copy()

    def is_free(self, x: float, y: float, radius: float) -> bool:
        """Whether a disc there touches no wall, stays in the arena and (robots
        interacting) touches no robot."""
        return self._free_at(x, y, radius, -1) < -1

    def sonar_readings(self, readings: Readings) -> list[SonarReading]:
        """The readings as objects (for tools and tests; slow for many)."""
        return [SonarReading(self._ids[row], self._s_desc[s], seq, stamp, value)
                for row, s, seq, stamp, value in zip(
                    readings.robot.tolist(), readings.sensor.tolist(), readings.seq.tolist(),
                    readings.stamp.tolist(), readings.range.tolist())]

    # ------------------------------------------------------------------ robots
    def spawn(self, robot_id: str, description: RobotDescription, *, pose: Pose | None = None,
              region: Region | None = None, seed: int | None = None) -> Placement:
        """Add a robot at ``pose`` (must be free) or by the placement rule. All or nothing:
        a refused spawn (ValueError, PlacementError) leaves the world as it was."""
        if robot_id in self._index:
            raise PlacementError(f"duplicate robot id {robot_id!r}")
        body = self._checked_body(description)
        state = self._rng.bit_generator.state
        try:
            seed = int(self._rng.integers(2**63)) if seed is None else seed
            placement = self._placement(body.radius, pose, region, seed)
            self._add_body(robot_id, description, body, placement.pose, seed)
        except BaseException:
            self._rng.bit_generator.state = state
            raise
        if description.lasers:  # a new laser scans on the next tick, as a new sonar reads
            self._lasers.add(self._n - 1, description, self.sim_time + self.tick_dt)
        return placement

    def _checked_body(self, description: RobotDescription) -> _Body:
        """``check_body`` (and ``check_lasers``), remembered by the description's value: a
        fleet or a storm spawns the same description again and again."""
        try:
            key = _ENCODER.encode(description)
        except (TypeError, ValueError, OverflowError):  # not wire-shaped: check it afresh
            key = None
        body = self._bodies.get(key) if key is not None else None
        if body is None:
            body = check_body(description)
            check_lasers(description)
            if key is not None:
                if len(self._bodies) >= BODY_CACHE:
                    self._bodies.clear()
                self._bodies[key] = body
        return body

    def _placement(self, radius: float, pose: Pose | None, region: Region | None,
                   seed: int) -> Placement:
        try:
            rng = np.random.default_rng(seed)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"seed: {exc}") from None
        if pose is not None:
            self._check_free(pose, radius, -1)
            return Placement(Pose(float(pose.x), float(pose.y), float(wrap_angle(pose.theta))),
                             False, 0)
        return self._place(radius, region, rng)

    def _place(self, radius: float, region: Region | None, rng: np.random.Generator) -> Placement:
        """The paper's rule: random pose in the region, 50 tries, then the default pose.

        The heading is random in every case; without a region the map's default start
        region is used, and without either the default spawn position. With robots
        interacting, a default pose that another robot covers is refused.
        """
        region = region or self.map.start_region
        tries = 0
        if region is not None:
            (x0, x1), (y0, y1) = sorted(region.x), sorted(region.y)
            if not (_finite(x0, x1, y0, y1) and _finite(x1 - x0, y1 - y0)):
                raise PlacementError("region: limits must be finite numbers no further apart "
                                     "than the largest float")
            while tries < PLACEMENT_TRIES:
                # the map draws x, y (vector maps: uniform in the region, x then y, the
                # paper's draws; image maps: on free cells in it); None: no free cell to try
                xy = self.map.sample_free(region, radius, rng)
                if xy is None:
                    break
                tries += 1
                x, y = xy
                theta = rng.uniform(-math.pi, math.pi)
                if self.is_free(x, y, radius):
                    return Placement(Pose(float(x), float(y), float(theta)), False, tries)
        spawn = self.map.spawn
        theta = float(rng.uniform(-math.pi, math.pi))
        if self.robots_interact and self._n:
            other = kernels.overlapping_robot(-1, spawn.x, spawn.y, radius, 0.0, self._pose,
                                              self._radius, self._r_max, self._rgrid,
                                              self._rhead, self._rnext)
            if other >= 0:
                raise PlacementError(f"no free pose after {tries} tries, and robot "
                                     f"{self._ids[other]!r} is at the map's spawn pose")
        return Placement(Pose(spawn.x, spawn.y, theta), region is not None, tries)

    def _add_body(self, robot_id: str, description: RobotDescription, body: _Body, pose: Pose,
                  seed: int) -> None:
        """Build the body in the tables, all or nothing: each step can be undone, and the
        rows are written beyond the live ones until the last step makes them live."""
        row, first, k = self._n, self._ns, len(description.sensors)
        counters = (self._n, self._ns, self._next_serial, self._n_noisy, self._r_max,
                    self._n_noisy_sensors, self._next_due, self._n_extra_noise)
        cell = kernels.robot_cell(pose.x, pose.y, self._rgrid)
        mark = self._cones.mark(body.cones)
        undo = [lambda: self._cones.restore(mark)]
        try:
            self._reserve(row + 1, first + k)
            near, gaps, own_gap = self._neighbours(row, pose.x, pose.y, body.radius)
            cones = self._acquire_cones(body.cones)
            self._write_body(row, first, body, pose, cones, own_gap)
            undo.append(lambda: self._unlink_new(row, cell))
            self._link_new(row, cell)
            before = self._rclear[near]
            undo.append(lambda: self._unregister(robot_id, row, first, counters, near, before))
            self._register(robot_id, description, body, seed, row, first, k, near, gaps)
        except BaseException:
            for step in reversed(undo):
                step()
            raise

    def _reserve(self, robots: int, sensors: int) -> None:
        """Room for this many robot and sensor rows (capacity doubles)."""
        if robots > len(self._pose):
            capacity = max(robots, 2 * len(self._pose))
            grown = {name: _grown(getattr(self, name), capacity) for name in _ROBOT_TABLES}
            grown.update({name: _grown(getattr(self, name), 2 * capacity)
                          for name in _EVENT_TABLES})
            for name, array in grown.items():
                setattr(self, name, array)
        if sensors > len(self._s_robot):
            capacity = max(sensors, 2 * len(self._s_robot))
            grown = {name: _grown(getattr(self, name), capacity) for name in _SENSOR_TABLES}
            for name, array in grown.items():
                setattr(self, name, array)

    def _neighbours(self, row: int, x: float, y: float, radius: float):
        """Robots within GAP_HORIZON of a disc there (not ``row``): their rows, their gaps
        to it, and its gap to the nearest (GAP_HORIZON if none; inf for ghosts)."""
        if not (self.robots_interact and self._n):
            return np.zeros(0, np.int64), np.zeros(0), (GAP_HORIZON if self.robots_interact
                                                         else math.inf)
        found = kernels.near_robots(row, x, y, radius, GAP_HORIZON, self._pose, self._radius,
                                    self._r_max, self._rgrid, self._rhead, self._rnext,
                                    self._active, self._gaps)
        rows, gaps = self._active[:found].copy(), self._gaps[:found].copy()
        return rows, gaps, float(gaps.min(initial=GAP_HORIZON))

    def _acquire_cones(self, cones: list[tuple]) -> list[int]:
        return self._cones.acquire(cones)

    def _write_body(self, row: int, first: int, body: _Body, pose: Pose, cones: list[int],
                    gap: float) -> None:
        """The new rows (not live yet)."""
        now = self.sim_time
        x, y, theta = pose.x, pose.y, pose.theta
        self._pose[row] = self._anchor[row] = (x, y, theta)
        self._cmd[row] = self._vel[row] = self._applied[row] = 0.0
        self._anchor_tick[row] = self._ticks
        self._cmd_time[row] = self._spawn_time[row] = now
        self._blocked[row] = self._stuck[row] = False
        self._collisions[row] = 0
        self._distance[row] = 0.0
        self._noisy[row] = body.noisy
        self._radius[row] = body.radius
        self._limits[row] = body.limits
        self._serial[row] = self._next_serial
        self._touch[row] = -1
        self._clearance[row] = self._clearance_at(x, y, body.radius)
        self._rclear[row] = gap
        end = first + len(cones)
        self._s_robot[first:end] = row
        self._s_mount[first:end] = body.mounts
        self._s_min[first:end] = body.ranges[:, 0]
        self._s_max[first:end] = body.ranges[:, 1]
        self._s_noise[first:end] = body.noise
        self._s_extra[first:end] = body.extra
        self._s_period[first:end] = body.periods
        self._s_next[first:end] = now + self.tick_dt  # a new sensor reads on the next tick
        self._s_seq[first:end] = 0
        self._s_cone[first:end] = cones
        self._s_rstart[first:end] = [self._cones.start[c] for c in cones]
        self._s_rcount[first:end] = [self._cones.count[c] for c in cones]
        self._s_slot[first:end] = np.arange(len(cones))

    def _link_new(self, row: int, cell: int) -> None:
        if self.robots_interact:
            kernels.link(row, cell, self._rhead, self._rnext, self._rprev, self._rcell)

    def _unlink_new(self, row: int, cell: int) -> None:
        """Undo ``_link_new`` if it happened (the new row is first in its cell)."""
        if self.robots_interact and self._rhead[cell] == row:
            after = self._rnext[row]
            self._rhead[cell] = after
            if after >= 0:
                self._rprev[after] = -1

    def _register(self, robot_id: str, description: RobotDescription, body: _Body, seed: int,
                  row: int, first: int, k: int, near: np.ndarray, gaps: np.ndarray) -> None:
        """Make the new rows live (and the robots near them know it)."""
        self._ids.append(robot_id)
        self._descriptions.append(description)
        self._seeds.append(seed)
        self._r_sensors.append(list(range(first, first + k)))
        self._s_desc.extend(description.sensors)
        for s, sensor in enumerate(description.sensors):
            self._s_silent_at[first + s] = self._silent_at(robot_id, sensor.name, self.sim_time)
        self._index[robot_id] = row
        self._n, self._ns = row + 1, first + k
        self._next_serial += 1
        self._n_noisy += body.noisy
        self._n_noisy_sensors += body.noisy_sensors
        self._n_extra_noise += body.extra_noisy
        self._next_due = None
        self._r_max = max(self._r_max, body.radius)
        if len(near):
            self._rclear[near] = np.minimum(self._rclear[near], gaps)

    def _unregister(self, robot_id: str, row: int, first: int, counters: tuple,
                    near: np.ndarray, before: np.ndarray) -> None:
        """Undo ``_register``, whatever part of it happened."""
        self._rclear[near] = before
        if self._index.get(robot_id) == row:
            del self._index[robot_id]
        for table, length in ((self._ids, row), (self._descriptions, row), (self._seeds, row),
                              (self._r_sensors, row), (self._s_desc, first)):
            del table[length:]
        (self._n, self._ns, self._next_serial, self._n_noisy, self._r_max,
         self._n_noisy_sensors, self._next_due, self._n_extra_noise) = counters

    def set_faults(self, robot_id: str, faults: list[Fault]) -> None:
        """Replace a robot's run-time faults (``P/robots/<id>/faults``); [] clears them."""
        self._row(robot_id)
        self.reading_faults.set(robot_id, faults)

    def faults_in_force(self) -> dict[str, list[Fault]]:
        """Each robot's sensor faults in force now (``--fault`` and run-time ones; one a
        sensor, the one that started last), only for robots that have one."""
        faults = self.reading_faults
        every, named = faults.named_robots()
        ids = self._ids[:self._n] if every else [r for r in named if r in self._index]
        out = {}
        for robot_id in ids:
            row = self._index[robot_id]
            names = [self._s_desc[s].name for s in self._r_sensors[row]]
            found = faults.in_force(robot_id, names, self.sim_time - float(self._spawn_time[row]))
            if found:
                out[robot_id] = found
        return out

    def remove(self, robot_id: str) -> None:
        """Delete a body. The last robot row moves into its row (and the last sensor rows
        into its sensors' rows): O(1) whatever the robot count."""
        row = self._row(robot_id)
        self.reading_faults.forget(robot_id)
        for s in sorted(self._r_sensors[row], reverse=True):
            self._remove_sensor(s)
        last = self._n - 1
        if self._lasers.n:
            self._lasers.remove_robot(row, last)
        if self.robots_interact:
            kernels.unlink(row, self._rhead, self._rnext, self._rprev, self._rcell)
        radius = self._radius[row]
        self._n_noisy -= bool(self._noisy[row])
        if row != last:
            if self.robots_interact:
                kernels.unlink(last, self._rhead, self._rnext, self._rprev, self._rcell)
            for name in _ROBOT_TABLES:
                table = getattr(self, name)
                table[row] = table[last]
            if self.robots_interact:
                kernels.link(row, int(self._rcell[last]), self._rhead, self._rnext, self._rprev,
                             self._rcell)
            moved = self._ids[last]
            self._ids[row], self._descriptions[row] = moved, self._descriptions[last]
            self._seeds[row], self._r_sensors[row] = self._seeds[last], self._r_sensors[last]
            self._index[moved] = row
            self._s_robot[self._r_sensors[row]] = row
        for table in (self._ids, self._descriptions, self._seeds, self._r_sensors):
            table.pop()
        del self._index[robot_id]
        self._noise_rngs.pop(robot_id, None)
        self._n = last
        if radius >= self._r_max:
            self._r_max = float(self._radius[:last].max(initial=0.0))
        if self._cones.compact():
            cones = self._s_cone[:self._ns]
            self._s_rstart[:self._ns] = np.array(self._cones.start, np.int64)[cones]

    def _remove_sensor(self, s: int) -> None:
        last = self._ns - 1
        self._n_noisy_sensors -= bool(self._s_noise[s] > 0)
        self._n_extra_noise -= bool(self._s_extra[s])
        self._next_due = None
        self._cones.release([int(self._s_cone[s])])
        if s != last:
            for name in _SENSOR_TABLES:
                table = getattr(self, name)
                table[s] = table[last]
            self._s_desc[s] = self._s_desc[last]
            owned = self._r_sensors[int(self._s_robot[s])]
            owned[owned.index(last)] = s
        self._s_desc.pop()
        self._ns = last

    def move(self, robot_id: str, pose: Pose) -> None:
        """Teleport a robot (STDR's "replace"); refused if the footprint would collide."""
        row = self._row(robot_id)
        radius = float(self._radius[row])
        self._check_free(pose, radius, row)
        self._pose[row] = (pose.x, pose.y, float(wrap_angle(pose.theta)))
        self._vel[row] = 0.0
        self._blocked[row] = self._stuck[row] = False
        self._touch[row] = -1
        self._clearance[row] = self._clearance_at(pose.x, pose.y, radius)
        if self.robots_interact:
            kernels.relink(row, pose.x, pose.y, self._rgrid, self._rhead, self._rnext,
                           self._rprev, self._rcell)
            near, gaps, self._rclear[row] = self._neighbours(row, pose.x, pose.y, radius)
            self._rclear[near] = np.minimum(self._rclear[near], gaps)
        self._re_anchor(self._mask(row))

    def command(self, robot_id: str, linear: float, angular: float) -> None:
        """Set the velocity command, clamped to the description's limits."""
        if not (math.isfinite(linear) and math.isfinite(angular)):
            raise ValueError("velocities must be finite")
        row = self._row(robot_id)
        lin_limit, ang_limit = self._limits[row]
        self._cmd[row] = (min(max(linear, -lin_limit), lin_limit),
                          min(max(angular, -ang_limit), ang_limit))
        self._cmd_time[row] = self.sim_time
        self._anchor[row] = self._pose[row]  # integrate the new command from here
        self._anchor_tick[row] = self._ticks
        self._applied[row] = self._cmd[row]

    def command_rows(self, rows, linear, angular) -> None:
        """``command`` for many robots at once, by row (each row at most once)."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        linear = np.broadcast_to(np.asarray(linear, dtype=float), rows.shape)
        angular = np.broadcast_to(np.asarray(angular, dtype=float), rows.shape)
        if not (np.isfinite(linear).all() and np.isfinite(angular).all()):
            raise ValueError("velocities must be finite")
        if len(rows) and (rows.min() < 0 or rows.max() >= self._n):
            raise PlacementError("command_rows: a row is out of range")
        limits = self._limits[rows]
        self._cmd[rows, 0] = np.minimum(np.maximum(linear, -limits[:, 0]), limits[:, 0])
        self._cmd[rows, 1] = np.minimum(np.maximum(angular, -limits[:, 1]), limits[:, 1])
        self._cmd_time[rows] = self.sim_time
        self._anchor[rows] = self._pose[rows]
        self._anchor_tick[rows] = self._ticks
        self._applied[rows] = self._cmd[rows]

    def _mask(self, row: int) -> np.ndarray:
        mask = np.zeros(self._n, bool)
        mask[row] = True
        return mask

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float) -> StepResult:
        """Advance by dt seconds of simulated time, in whole physics ticks.

        A dt that is not a multiple of the tick is carried over to the next call. Ticks are
        advanced in batches between events (a sensor falling due, a command going stale),
        and a robot's pose is always integrated from the pose where its current command
        began: one ``step(0.1)`` and five ``step(0.02)`` give bit-identical results.
        """
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ValueError(f"dt must be a finite number >= 0, got {dt!r}") from None
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be a finite number >= 0, got {dt!r}")
        result = StepResult(self.sim_time)
        self._pending += dt
        ticks = int(self._pending / self.tick_dt + 1e-6)
        self._pending = max(0.0, self._pending - ticks * self.tick_dt)
        parts: list[Readings] = []
        while ticks > 0:
            ticks -= self._advance(min(ticks, self._ticks_to_next_event()), result, parts)
        result.readings = Readings.join(parts)
        result.sim_time = self.sim_time
        return result

    def step_to_next_reading(self) -> StepResult:
        """Advance to the next tick at which some sensor falls due (at least one tick, at
        most MAX_BATCH), and return what happened: the loop's one engine call (the readings
        then go to each robot's controller, whose commands apply before the next call)."""
        return self.step(self.tick_dt * self._ticks_to_next_event())

    def sense_all(self) -> Readings:
        """Every sonar's noise-free reading now, for tools and tests; schedules, sequence
        numbers and generators are untouched."""
        return self._sense(np.arange(self._ns, dtype=np.int64), advance=False)

    def _due_time(self) -> float:
        """When the next sensor falls due (+inf without sensors); kept until it changes."""
        if self._next_due is None:
            self._next_due = float(self._s_next[:self._ns].min(initial=math.inf))
        return self._next_due

    def _ticks_to_next_event(self) -> int:
        """Ticks until (and including) the next one at which a sensor falls due."""
        due = self._due_time()
        if self._lasers.n:
            due = min(due, self._lasers.next_due())
        if due == math.inf:
            return MAX_BATCH
        due_tick = math.ceil(due / self.tick_dt - 1e-6)
        return max(1, min(MAX_BATCH, due_tick - self._ticks))

    def _advance(self, batch: int, result: StepResult, parts: list[Readings]) -> int:
        """Advance at most ``batch`` ticks (fewer if a command goes stale first); sensors are
        read at the last one if they fall due. Returns the ticks advanced."""
        if self._n:
            batch = self._apply_cmd_timeout(batch)
            if self._n_noisy:
                batch = 1
                self._apply_noise()
            self._move_bodies(batch, result)
        else:
            self._ticks += batch
        if self._ns and self._due_time() <= self.sim_time + _EPS:
            due = np.flatnonzero(self._s_next[:self._ns] <= self.sim_time + _EPS)
            parts.append(self._sense(due, advance=True))
        if self._lasers.n and self._lasers.next_due() <= self.sim_time + _EPS:
            result.scans = result.scans.then(self._lasers.scan(self, self.sim_time))
        return batch

    def _apply_cmd_timeout(self, batch: int) -> int:
        """Zero the commands stale at the next tick; cut the batch before the next stale one."""
        if self.cmd_timeout is None:
            return batch
        # a command is stale at the first tick whose time passes cmd_time + timeout
        earliest = kernels.cmd_timeout(self._n, self._cmd, self._cmd_time, self._applied,
                                       self._anchor, self._anchor_tick, self._pose, self._ticks,
                                       self.cmd_timeout, _EPS, (self._ticks + 1) * self.tick_dt)
        if earliest == math.inf:
            return batch
        first_stale_tick = math.floor(earliest / self.tick_dt) + 1
        return max(1, min(batch, first_stale_tick - self._ticks - 1))

    def _noise_rng(self, row: int) -> np.random.Generator:
        robot_id = self._ids[row]
        rng = self._noise_rngs.get(robot_id)
        if rng is None:
            rng = self._noise_rngs[robot_id] = np.random.default_rng([self._seeds[row], 1])
        return rng

    def _apply_noise(self) -> None:
        """Kinematic noise: a fresh draw every tick, so noisy robots re-anchor every tick."""
        noisy = self._noisy[:self._n]
        for row in np.flatnonzero(noisy):
            noise = self._descriptions[row].noise
            rng = self._noise_rng(row)
            self._applied[row, 0] = self._cmd[row, 0] * (1.0 + rng.normal(0.0, noise.linear))
            self._applied[row, 1] = self._cmd[row, 1] * (1.0 + rng.normal(0.0, noise.angular))
        self._re_anchor(noisy, keep_applied=True)

    def _re_anchor(self, rows: np.ndarray, keep_applied: bool = False) -> None:
        """Integrate these robots (a mask over the live rows) from their current pose."""
        n = self._n
        self._anchor[:n][rows] = self._pose[:n][rows]
        self._anchor_tick[:n][rows] = self._ticks
        if not keep_applied:
            self._applied[:n][rows] = self._cmd[:n][rows]

    def _move_bodies(self, batch: int, result: StepResult) -> None:
        start = self._ticks
        events = kernels.move_bodies(
            self._n, self._pose, self._anchor, self._anchor_tick, self._applied, self._radius,
            self._clearance, self._blocked, self._distance, self._vel, self._serial,
            self._touch, *self._wall_arrays, self._horizon, self._bounds, self.robots_interact,
            self._r_max, self._rgrid, self._rhead, self._rnext, self._rprev, self._rcell,
            self._rclear, GAP_HORIZON, self._stuck, self._stuck_vw, start, batch, self.tick_dt,
            self._active, self._ev_row, self._ev_tick, self._ev_hit,
            self._ev_x, self._ev_y)
        self._ticks = start + batch
        for e in range(events):
            row, hit = int(self._ev_row[e]), int(self._ev_hit[e])
            self._collisions[row] += 1
            result.collisions.append(CollisionEvent(
                self._ids[row], int(self._ev_tick[e]) * self.tick_dt, float(self._ev_x[e]),
                float(self._ev_y[e]), int(self._collisions[row]),
                "wall" if hit < 0 else self._ids[hit]))

    # ------------------------------------------------------------------ sensing
    def _silent_at(self, robot_id: str, sensor: str, spawn_time: float) -> float:
        """Simulated time from which a fault silences this sensor (+inf: never)."""
        if not self.faults:
            return math.inf
        afters = [f.after for f in self.faults
                  if f.kind == "silent" and f.applies_to(robot_id, sensor)]
        return spawn_time + min(afters) if afters else math.inf

    def _sense(self, sensor_ids: np.ndarray, advance: bool) -> Readings:
        now = self.sim_time
        values = kernels.sense(sensor_ids, self._pose, self._s_robot, self._s_mount,
                               self._s_rstart, self._s_rcount, self._cones.angles,
                               self._cones.cos, self._cones.sin, self._s_max,
                               *self._wall_arrays, self._seen, self._stamp,
                               self.robots_interact, self._n, self._radius,
                               self._near_first(), self._r_max,
                               self._rgrid, self._rhead, self._rnext, self._cand,
                               self._seg_spans, self._seg_near, self._dirs, self._dir_stamp)
        if advance and self._n_noisy_sensors:
            noisy = np.flatnonzero((self._s_noise[sensor_ids] > 0) & np.isfinite(values))
            for i in noisy.tolist():
                s = sensor_ids[i]
                rng = self._noise_rng(int(self._s_robot[s]))
                values[i] += rng.normal(0.0, self._s_noise[s])
        if advance:
            self._next_due = None  # the schedule moves on
        readings = Readings(*kernels.finish_readings(
            values, sensor_ids, self._s_robot, self._s_slot, self._s_min, self._s_max,
            self._s_seq, self._s_next, self._s_period, self._s_silent_at, now, _EPS, advance))
        if advance and (self._n_extra_noise or self.reading_faults.active) and len(readings):
            readings = self._corrupt(readings, now)  # server/faults.py: faults, range noise
        return readings

    def _corrupt(self, readings: Readings, now: float) -> Readings:
        """The readings of faulty or noisier sensors through ``ReadingFaults``; those it
        loses (dropout, a run-time silent) are left out, as a silent sensor's are."""
        faults = self.reading_faults
        pick = self._s_extra[readings.sensor].copy()
        if faults.every_robot:
            pick[:] = True
        elif faults.active:
            rows = [self._index[r] for r in faults.robots() if r in self._index]
            if rows:
                pick |= np.isin(readings.robot, rows)
        chosen = np.flatnonzero(pick)
        if not len(chosen):
            return readings
        values = readings.range.copy()
        keep = np.ones(len(values), np.bool_)
        for i in chosen.tolist():
            row, s = int(readings.robot[i]), int(readings.sensor[i])
            values[i], keep[i] = faults.apply(self._ids[row], self._s_desc[s],
                                              now - float(self._spawn_time[row]),
                                              float(values[i]))
        return Readings(readings.robot[keep], readings.sensor[keep], readings.slot[keep],
                        readings.seq[keep], readings.stamp[keep], values[keep])

    def _near_first(self) -> float:
        """How far a sonar looks for bodies before looking further: 1 m in a crowd (more
        than CROWD bodies in a default cone's area, on average), else its whole range."""
        xmin, ymin, xmax, ymax = self.map.bounds
        crowded = self._n * CONE_AREA > CROWD * (xmax - xmin) * (ymax - ymin)
        return NEAR_BODIES if crowded else math.inf

    # ------------------------------------------------------------------ geometry
    def _free_at(self, x: float, y: float, radius: float, row: int) -> int:
        """-2 if a disc there is free; -1 if it touches a wall or leaves the arena; else the
        row of a robot it touches (not ``row``; only with robots interacting)."""
        b = self._bounds
        if not (x - radius >= b[0] and x + radius <= b[2] and y - radius >= b[1]
                and y + radius <= b[3]):
            return -1
        cap = radius + self._horizon
        if not kernels.grid_distance(x, y, cap, *self._wall_arrays) > radius:
            return -1
        if self.map.grid is not None and not self.map.start_is_free((x, y), radius)[0]:
            return -1  # an image map: on occupied or unknown cells, or too near them
        if self.robots_interact and self._n:
            return self._robot_at(row, x, y, radius)
        return -2

    def _robot_at(self, row: int, x: float, y: float, radius: float) -> int:
        other = kernels.overlapping_robot(row, x, y, radius, 0.0, self._pose, self._radius,
                                          self._r_max, self._rgrid, self._rhead, self._rnext)
        return -2 if other < 0 else other

    def _clearance_at(self, x: float, y: float, radius: float) -> float:
        """A lower bound of how far a footprint can move before touching a wall or the
        arena's edge (0 if it touches already)."""
        xmin, ymin, xmax, ymax = self._bounds
        edge = min(x - xmin, xmax - x, y - ymin, ymax - y)
        wall = kernels.grid_distance(x, y, radius + self._horizon, *self._wall_arrays)
        return max(0.0, min(edge, wall) - radius)

    def _check_free(self, pose: Pose, radius: float, row: int) -> None:
        if not _finite(pose.x, pose.y, pose.theta):
            raise PlacementError("pose must be finite")
        where = self._free_at(pose.x, pose.y, radius, row)
        if where == -1:
            raise PlacementError(f"pose ({pose.x:.3f}, {pose.y:.3f}) collides with a wall "
                                 "or leaves the arena")
        if where >= 0:
            raise PlacementError(f"pose ({pose.x:.3f}, {pose.y:.3f}) collides with robot "
                                 f"{self._ids[where]!r}")

    def _row(self, robot_id: str) -> int:
        try:
            return self._index[robot_id]
        except KeyError:
            raise PlacementError(f"unknown robot id {robot_id!r}") from None

    def _live_state(self) -> dict:
        """Copies of everything that makes the world's state (for tests: a refused change
        must leave it equal)."""
        n, ns = self._n, self._ns
        state = {name: getattr(self, name)[:n].copy() for name in _ROBOT_TABLES
                 if name not in ("_active", "_cand", "_gaps", "_rnext", "_rprev")}
        state.update({name: getattr(self, name)[:ns].copy() for name in _SENSOR_TABLES})
        state.update(
            rhead=self._rhead.copy(), links=self._links(), ids=list(self._ids),
            index=dict(self._index), descriptions=[id(d) for d in self._descriptions],
            seeds=list(self._seeds), r_sensors=[list(s) for s in self._r_sensors],
            s_desc=[id(d) for d in self._s_desc],
            noise_rngs=sorted(self._noise_rngs), counters=(
                self._n, self._ns, self._ticks, self._pending, self._next_serial,
                self._n_noisy, self._r_max, self._n_noisy_sensors, self._n_extra_noise),
            due=float(self._s_next[:ns].min(initial=math.inf)),
            rng=self._rng.bit_generator.state, cones=self._cones.snapshot())
        return state

    def _links(self) -> list:
        """Each robot grid cell's rows, in list order."""
        cells = []
        for cell in np.flatnonzero(self._rhead >= 0).tolist():
            rows, j = [], int(self._rhead[cell])
            while j >= 0:
                rows.append(j)
                j = int(self._rnext[j])
            cells.append((cell, rows))
        return cells
