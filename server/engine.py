"""The world engine: robots' bodies, kinematics, collisions and sonars. No Zenoh here.

State is kept as arrays (one row per robot, one per sensor, one per ray) so that a batch of
ticks is a few calls to the compiled loops of ``server/kernels.py`` whatever the robot
count. The stepping contract (as Gymnasium's ``reset``/``step``, for many robots at once):

    world.reset(seed)                    time 0, fresh generators, no robots
    world.spawn(id, description, ...)    bodies; ``command(id, v, w)`` at any time
    world.step(dt) -> StepResult         whole physics ticks (50 Hz by default): the sonar
                                         readings that fell due and the collision events
    world.step_to_next_reading()         the same, up to the next tick a sensor reads at

The engine-controller loop is the last call, the readings handed to each robot's
controller (robot/pilot.py) and its command applied before time moves on: the in-process
episode runner, the lockstep server and a robot client differ only in transport.
Everything random comes from seeded generators, so a run is deterministic for its seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from common.messages import Pose, Region, RobotDescription, SensorDescription
from server.faults import Fault
from server import kernels
from server.geometry import point_segment_distance

if TYPE_CHECKING:
    from common.maps import WorldMap

PLACEMENT_TRIES = 50  # the paper's rule: 50 random tries, then the map's default pose
_EPS = 1e-9


class PlacementError(ValueError):
    """A pose that collides or leaves the arena, or an unknown / duplicate robot id."""


@dataclass(frozen=True)
class SonarReading:
    robot_id: str
    sensor: SensorDescription
    seq: int
    stamp: float
    range: float  # REP-117: +inf no return, -inf closer than min_range


@dataclass(frozen=True)
class CollisionEvent:
    robot_id: str
    stamp: float
    x: float
    y: float
    count: int


@dataclass
class StepResult:
    sim_time: float
    readings: list[SonarReading] = field(default_factory=list)
    collisions: list[CollisionEvent] = field(default_factory=list)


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


def ray_offsets(sensor: SensorDescription) -> np.ndarray:
    """Angles of the rays across a sonar cone, edges included (STDR: one per degree)."""
    count = sensor.rays or max(2, int(math.ceil(math.degrees(sensor.field_of_view))) + 1)
    half = sensor.field_of_view / 2
    return np.linspace(-half, half, max(2, count))


class World:
    """Every robot's body in one map; call ``step(dt)`` to advance simulated time."""

    def __init__(self, world_map: WorldMap, *, physics_rate: float = 50.0, seed: int = 0,
                 cmd_timeout: float | None = 0.5, faults: list[Fault] | tuple = ()):
        if physics_rate <= 0:
            raise ValueError("physics_rate must be positive")
        self.map = world_map
        self.tick_dt = 1.0 / physics_rate
        self.cmd_timeout = cmd_timeout
        self.seed = seed
        self.faults = list(faults)
        self._segments = np.ascontiguousarray(world_map.segments, dtype=float).reshape(-1, 4)
        self._bounds = np.array(world_map.bounds, dtype=float)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Start again: simulated time 0, fresh generators from ``seed`` (None: the world's
        seed so far), no robots. The map, rates, timeout and faults stay."""
        if seed is not None:
            self.seed = seed
        self._rng = np.random.default_rng(self.seed)
        self._ticks = 0
        self._pending = 0.0  # dt not yet worth a whole tick
        self._ids: list[str] = []
        self._index: dict[str, int] = {}
        self._descriptions: list[RobotDescription] = []
        self._noise_rngs: list[np.random.Generator] = []
        # one row per robot
        self._pose = np.zeros((0, 3))
        self._cmd = np.zeros((0, 2))
        self._vel = np.zeros((0, 2))
        self._cmd_time = np.zeros(0)
        self._blocked = np.zeros(0, bool)
        self._collisions = np.zeros(0, int)
        self._distance = np.zeros(0)
        self._applied = np.zeros((0, 2))     # the velocity being integrated (cmd, or noisy cmd)
        self._anchor = np.zeros((0, 3))      # the pose where the applied velocity began...
        self._anchor_tick = np.zeros(0, np.int64)  # ...and its tick
        self._clearance = np.zeros(0)        # lower bound of free travel before any wall
        self._noisy = np.zeros(0, bool)
        self._spawn_time = np.zeros(0)
        self._rebuild_sensor_tables()

    # ------------------------------------------------------------------ queries
    @property
    def sim_time(self) -> float:
        return self._ticks * self.tick_dt

    @property
    def robot_ids(self) -> list[str]:
        return list(self._ids)

    def __contains__(self, robot_id: str) -> bool:
        return robot_id in self._index

    def __len__(self) -> int:
        return len(self._ids)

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
        return self._pose.copy()

    def is_free(self, x: float, y: float, radius: float) -> bool:
        return bool(self._free(np.array([[x, y]]), np.array([radius]))[0])

    # ------------------------------------------------------------------ robots
    def _place(self, radius: float, region: Region | None, rng: np.random.Generator) -> Placement:
        """The paper's rule: random pose in the region, 50 tries, then the default pose.

        The heading is random in every case; without a region the map's default start
        region is used, and without either the default spawn position.
        """
        region = region or self.map.start_region
        tries = 0
        if region is not None:
            while tries < PLACEMENT_TRIES:
                # maps-wild: the map draws x, y (vector maps: uniform in the region, as
                # before; image maps: on free cells in it); None: no free cell to try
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
        return Placement(Pose(spawn.x, spawn.y, theta), region is not None, tries)

    def spawn(self, robot_id: str, description: RobotDescription, *, pose: Pose | None = None,
              region: Region | None = None, seed: int | None = None) -> Placement:
        """Add a robot at ``pose`` (must be free) or by the placement rule."""
        if robot_id in self._index:
            raise PlacementError(f"duplicate robot id {robot_id!r}")
        seed = int(self._rng.integers(2**63)) if seed is None else seed
        rng = np.random.default_rng(seed)
        if pose is not None:
            self._check_free(pose, description.radius)
            placement = Placement(Pose(pose.x, pose.y, float(wrap_angle(pose.theta))), False, 0)
        else:
            placement = self._place(description.radius, region, rng)
        self._ids.append(robot_id)
        self._index[robot_id] = len(self._ids) - 1
        self._descriptions.append(description)
        self._noise_rngs.append(np.random.default_rng([seed, 1]))
        p = placement.pose
        self._pose = np.vstack([self._pose, [p.x, p.y, p.theta]])
        self._cmd = np.vstack([self._cmd, [0.0, 0.0]])
        self._vel = np.vstack([self._vel, [0.0, 0.0]])
        self._cmd_time = np.append(self._cmd_time, self.sim_time)
        self._blocked = np.append(self._blocked, False)
        self._collisions = np.append(self._collisions, 0)
        self._distance = np.append(self._distance, 0.0)
        self._applied = np.vstack([self._applied, [0.0, 0.0]])
        self._anchor = np.vstack([self._anchor, [p.x, p.y, p.theta]])
        self._anchor_tick = np.append(self._anchor_tick, self._ticks).astype(np.int64)
        self._clearance = np.append(self._clearance, self._clearance_at(
            np.array([[p.x, p.y]]), np.array([description.radius]))[0])
        self._noisy = np.append(self._noisy, bool(description.noise.linear
                                                  or description.noise.angular))
        self._spawn_time = np.append(self._spawn_time, self.sim_time)
        self._rebuild_sensor_tables()
        return placement

    def remove(self, robot_id: str) -> None:
        row = self._row(robot_id)
        keep = np.arange(len(self._ids)) != row
        del self._ids[row], self._descriptions[row], self._noise_rngs[row]
        self._index = {rid: i for i, rid in enumerate(self._ids)}
        for name in ("_pose", "_cmd", "_vel", "_cmd_time", "_blocked", "_collisions", "_distance",
                     "_applied", "_anchor", "_anchor_tick", "_clearance", "_noisy",
                     "_spawn_time"):
            setattr(self, name, getattr(self, name)[keep])
        self._rebuild_sensor_tables()

    def move(self, robot_id: str, pose: Pose) -> None:
        """Teleport a robot (STDR's "replace"); refused if the footprint would collide."""
        row = self._row(robot_id)
        self._check_free(pose, self._descriptions[row].radius)
        self._pose[row] = (pose.x, pose.y, float(wrap_angle(pose.theta)))
        self._vel[row] = 0.0
        self._blocked[row] = False
        self._clearance[row] = self._clearance_at(self._pose[row:row + 1, :2],
                                                  self._radius[row:row + 1])[0]
        self._re_anchor(self._mask(row))

    def command(self, robot_id: str, linear: float, angular: float) -> None:
        """Set the velocity command, clamped to the description's limits."""
        if not (math.isfinite(linear) and math.isfinite(angular)):
            raise ValueError("velocities must be finite")
        row = self._row(robot_id)
        limits = self._descriptions[row].limits
        self._cmd[row] = (min(max(linear, -limits.linear), limits.linear),
                          min(max(angular, -limits.angular), limits.angular))
        self._cmd_time[row] = self.sim_time
        self._anchor[row] = self._pose[row]  # integrate the new command from here
        self._anchor_tick[row] = self._ticks
        self._applied[row] = self._cmd[row]

    def _mask(self, row: int) -> np.ndarray:
        mask = np.zeros(len(self._ids), bool)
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
        result = StepResult(self.sim_time)
        self._pending += dt
        ticks = int(self._pending / self.tick_dt + 1e-6)
        self._pending = max(0.0, self._pending - ticks * self.tick_dt)
        while ticks > 0:
            ticks -= self._advance(min(ticks, self._ticks_to_next_event()), result)
        result.sim_time = self.sim_time
        return result

    def step_to_next_reading(self) -> StepResult:
        """Advance to the next tick at which some sensor falls due (at least one tick), and
        return what happened: the loop's one engine call (the readings then go to each
        robot's controller, whose commands apply before the next call)."""
        return self.step(self.tick_dt * self._ticks_to_next_event())

    def sense_all(self) -> list[SonarReading]:
        """Every sonar's noise-free reading now, for tools and tests; schedules, sequence
        numbers and generators are untouched."""
        return self._sense(np.ones(len(self._s_robot), bool), advance=False)

    def _ticks_to_next_event(self) -> int:
        """Ticks until (and including) the next one at which a sensor falls due."""
        if len(self._s_next) == 0:
            return 1_000_000
        due_tick = int(np.ceil(np.min(self._s_next) / self.tick_dt - 1e-6))
        return max(1, due_tick - self._ticks)

    def _advance(self, batch: int, result: StepResult) -> int:
        """Advance at most ``batch`` ticks (fewer if a command goes stale first); sensors are
        read at the last one if they fall due. Returns the ticks advanced."""
        if len(self._ids):
            batch = self._apply_cmd_timeout(batch)
            if self._any_noisy:
                batch = 1
                self._apply_noise()
            self._move_bodies(batch, result)
        else:
            self._ticks += batch
        now = self.sim_time
        due = self._s_next <= now + _EPS
        if due.any():
            result.readings.extend(self._sense(due, advance=True))
        return batch

    def _apply_cmd_timeout(self, batch: int) -> int:
        """Zero the commands stale at the next tick; cut the batch before the next stale one."""
        if self.cmd_timeout is None:
            return batch
        # a command is stale at the first tick whose time passes cmd_time + timeout
        deadline = np.where(self._cmd.any(axis=1), self._cmd_time + self.cmd_timeout + _EPS,
                            math.inf)
        earliest = float(deadline.min())
        if earliest == math.inf:
            return batch
        next_time = (self._ticks + 1) * self.tick_dt
        if next_time > earliest:
            stale = deadline < next_time
            self._cmd[stale] = 0.0
            self._re_anchor(stale)
            deadline[stale] = math.inf
            earliest = float(deadline.min())
            if earliest == math.inf:
                return batch
        first_stale_tick = math.floor(earliest / self.tick_dt) + 1
        return max(1, min(batch, first_stale_tick - self._ticks - 1))

    def _apply_noise(self) -> None:
        """Kinematic noise: a fresh draw every tick, so noisy robots re-anchor every tick."""
        for row in np.flatnonzero(self._noisy):
            noise = self._descriptions[row].noise
            rng = self._noise_rngs[row]
            self._applied[row, 0] = self._cmd[row, 0] * (1.0 + rng.normal(0.0, noise.linear))
            self._applied[row, 1] = self._cmd[row, 1] * (1.0 + rng.normal(0.0, noise.angular))
        self._re_anchor(self._noisy, keep_applied=True)

    def _re_anchor(self, rows: np.ndarray, keep_applied: bool = False) -> None:
        """Integrate these robots from their current pose from now on."""
        self._anchor[rows] = self._pose[rows]
        self._anchor_tick[rows] = self._ticks
        if not keep_applied:
            self._applied[rows] = self._cmd[rows]

    def _move_bodies(self, batch: int, result: StepResult) -> None:
        start = self._ticks
        bumps = self._bump_tick
        kernels.move_bodies(self._pose, self._anchor, self._anchor_tick, self._applied,
                            self._radius, self._clearance, self._blocked, self._distance,
                            self._segments, self._bounds, start, batch, self.tick_dt, bumps,
                            self._vel)
        self._ticks = start + batch
        if bumps.max(initial=-1) >= 0:
            for row in np.flatnonzero(bumps >= 0):
                self._collisions[row] += 1
                px, py, _ = self._pose[row]
                result.collisions.append(CollisionEvent(
                    self._ids[row], int(bumps[row]) * self.tick_dt, float(px), float(py),
                    int(self._collisions[row])))

    # ------------------------------------------------------------------ sensing
    def _rebuild_sensor_tables(self) -> None:
        """Flat per-sensor and per-ray tables; rebuilt on spawn and remove (rare)."""
        sensors = [(row, s) for row, d in enumerate(self._descriptions) for s in d.sensors]
        old = {}
        if hasattr(self, "_s_key"):
            old = {k: (n, q) for k, n, q in zip(self._s_key, self._s_next, self._s_seq)}
        self._radius = np.array([d.radius for d in self._descriptions], float)
        self._any_noisy = bool(self._noisy.any())
        self._s_list = [s for _, s in sensors]
        self._s_robot = np.array([row for row, _ in sensors], int)
        self._s_key = [(self._ids[row], s.name) for row, s in sensors]
        self._s_mount = np.array([[s.pose.x, s.pose.y, s.pose.theta] for _, s in sensors],
                                 float).reshape(-1, 3)
        self._s_min = np.array([s.min_range for _, s in sensors], float)
        self._s_max = np.array([s.max_range for _, s in sensors], float)
        self._s_noise = np.array([s.noise_std for _, s in sensors], float)
        self._s_period = np.array([1.0 / s.rate for _, s in sensors], float)
        self._s_silent_at = np.array([self._silent_at(row, s.name) for row, s in sensors], float)
        # schedule and sequence survive a rebuild; a new sensor reads on the next tick, then
        # every period after that
        first = self.sim_time + self.tick_dt
        self._s_next = np.array([old.get(k, (first, 0))[0] for k in self._s_key], float)
        self._s_seq = np.array([old.get(k, (0, 0))[1] for k in self._s_key], np.int64)
        self._sensor_noise = bool((self._s_noise > 0).any())
        offsets = [ray_offsets(s) for _, s in sensors]
        counts = np.array([len(o) for o in offsets], dtype=np.int64)
        self._r_count = counts
        self._r_start = (np.cumsum(counts) - counts).astype(np.int64)
        self._r_angle = np.concatenate(offsets) if offsets else np.zeros(0)
        self._s_robot = self._s_robot.astype(np.int64)
        self._bump_tick = np.full(len(self._ids), -1, dtype=np.int64)

    def _silent_at(self, row: int, sensor: str) -> float:
        """Simulated time from which a fault silences this sensor (+inf: never)."""
        afters = [f.after for f in self.faults
                  if f.kind == "silent" and f.applies_to(self._ids[row], sensor)]
        return self._spawn_time[row] + min(afters) if afters else math.inf

    def _sense(self, due: np.ndarray, advance: bool) -> list[SonarReading]:
        now = self.sim_time
        sensor_ids = np.flatnonzero(due)
        values = kernels.sense(self._pose, self._s_robot, self._s_mount, self._r_start,
                               self._r_count, self._r_angle, sensor_ids, self._segments,
                               self._s_max)
        if advance and self._sensor_noise:
            for i in np.flatnonzero((self._s_noise[sensor_ids] > 0) & np.isfinite(values)):
                s = sensor_ids[i]
                rng = self._noise_rngs[self._s_robot[s]]
                values[i] += rng.normal(0.0, self._s_noise[s])
        seqs = np.empty(len(sensor_ids), np.int64)
        speaks = np.empty(len(sensor_ids), np.bool_)
        kernels.finish_readings(values, sensor_ids, self._s_min, self._s_max, self._s_seq,
                                self._s_next, self._s_period, self._s_silent_at, now, _EPS,
                                advance, seqs, speaks)
        return [SonarReading(self._s_key[s][0], self._s_list[s], seq, now, value)
                for s, seq, value, speaking in zip(sensor_ids.tolist(), seqs.tolist(),
                                                   values.tolist(), speaks.tolist())
                if speaking]

    # ------------------------------------------------------------------ geometry
    def _inside(self, xy: np.ndarray, radius: np.ndarray) -> np.ndarray:
        xmin, ymin, xmax, ymax = self.map.bounds
        return ((xy[:, 0] - radius >= xmin) & (xy[:, 0] + radius <= xmax)
                & (xy[:, 1] - radius >= ymin) & (xy[:, 1] + radius <= ymax))

    def _free(self, xy: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Footprints clear of every wall and inside the arena bounds (and, on an image
        map, on free cells clear of occupied and unknown ones: maps-wild)."""
        clear = point_segment_distance(xy, self._segments) > radius
        return self._inside(xy, radius) & clear & self.map.start_is_free(xy, radius)

    def _clearance_at(self, xy: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """A lower bound of how far each footprint can move before touching a wall or the
        arena's edge (0 if it touches already)."""
        xmin, ymin, xmax, ymax = self.map.bounds
        edge = np.minimum.reduce([xy[:, 0] - xmin, xmax - xy[:, 0], xy[:, 1] - ymin,
                                  ymax - xy[:, 1]])
        wall = point_segment_distance(xy, self._segments)
        return np.maximum(0.0, np.minimum(edge, wall) - radius)

    def _check_free(self, pose: Pose, radius: float) -> None:
        if not all(map(math.isfinite, (pose.x, pose.y, pose.theta))):
            raise PlacementError("pose must be finite")
        if not self.is_free(pose.x, pose.y, radius):
            raise PlacementError(f"pose ({pose.x:.3f}, {pose.y:.3f}) collides with a wall "
                                 "or leaves the arena")

    def _row(self, robot_id: str) -> int:
        try:
            return self._index[robot_id]
        except KeyError:
            raise PlacementError(f"unknown robot id {robot_id!r}") from None
