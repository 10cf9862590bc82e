"""Episodes of the wall follower, run in one process or over Zenoh, and their records.

``inproc`` steps the engine and the controller in this process, exactly as a lockstep
server and a robot client do across processes: ``World.step_to_next_reading()``, the
readings handed to the robot's ``Pilot``, its command applied before time moves on. So for
the same seed both transports give the same trajectory, sample for sample.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common import keys
from common.errors import WallsimError
from common.messages import (
    Collision,
    Odometry,
    Region,
    ResetRequest,
    RobotDescription,
    RobotState,
    ServerStatus,
    decode,
    encode,
)
from common.messages import FOLLOWING, SEARCHING
from common.processes import start_wallsim, stop
from common.session import make_config, open_session, wait_for_status
from robot.laser_sectors import sector_readings
from robot.pilot import Pilot
from server.engine import PlacementError, World

EPISODE_ROBOT = "robot0"
ROBOT_SEED_STRIDE = 1_000_003  # robot k of an episode with seed s draws its start from s + k * this


def robot_ids(count: int) -> list[str]:
    """The robots of an episode: robot0 (seeded by the episode's seed, as with one), robot1..."""
    return [f"robot{k}" for k in range(count)]


def robot_seed(seed: int, k: int) -> int:
    return seed + k * ROBOT_SEED_STRIDE


@dataclass(frozen=True)
class EpisodeSpec:
    index: int
    seed: int
    duration: float  # simulated seconds
    region: Region | None = None
    robots: int = 1  # robots in the episode's world, each from its own random start


@dataclass
class EpisodeRecord:
    """What an episode produced: sampled true poses and the controller's events."""

    spec: EpisodeSpec
    start: tuple[float, float, float] | None = None  # x, y, theta
    t: list[float] = field(default_factory=list)      # at every sensor tick
    xy: list[tuple[float, float]] = field(default_factory=list)
    tracked: list[bool] = field(default_factory=list)
    heading: list[float] = field(default_factory=list)  # the true theta at each sample
    robot: str = EPISODE_ROBOT
    collisions: int = 0
    found_wall_at: float | None = None
    tracking_losses: int = 0
    start_fallback: bool | None = None  # the start is the map's default pose (no free try)
    start_tries: int | None = None  # random tries the placement took (50: all failed)


# ---------------------------------------------------------------------- in one process
def run_inproc(spec: EpisodeSpec, world_map, description: RobotDescription, params,
               faults=()) -> EpisodeRecord:
    """One episode with the engine and the controller in this process (no Zenoh): the
    engine-controller loop of server/engine.py and robot/pilot.py, with no transport.
    The record of robot0 (``run_inproc_robots`` gives every robot's)."""
    return run_inproc_robots(spec, world_map, description, params, faults)[0]


def run_inproc_robots(spec: EpisodeSpec, world_map, description: RobotDescription, params,
                      faults=()) -> list[EpisodeRecord]:
    """One episode with ``spec.robots`` robots in one world, each with its own pilot (robot
    k placed from seed ``robot_seed(spec.seed, k)``); a record per robot, in id order."""
    world = World(world_map, faults=list(faults))
    world.reset(spec.seed)
    ids = robot_ids(spec.robots)
    pilots, records = {}, {}
    for k, robot_id in enumerate(ids):
        placement = _spawn_apart(world, robot_id, description, spec, k)
        pilots[robot_id] = Pilot(description, params)
        pose = placement.pose
        records[robot_id] = EpisodeRecord(spec, (pose.x, pose.y, pose.theta), robot=robot_id,
                                          start_fallback=placement.fallback,
                                          start_tries=placement.tries)
    rows = [world.row(robot_id) for robot_id in ids]
    while world.sim_time < spec.duration - 1e-9:
        result = world.step_to_next_reading()
        for event in result.collisions:
            if event.stamp <= spec.duration + 1e-9:
                records[event.robot_id].collisions += 1
        if result.sim_time > spec.duration + 1e-9:
            break
        poses = world.poses()  # a sample per sensor tick, as the lockstep odometry
        for robot_id, row in zip(ids, rows):
            x, y, theta = poses[row]
            record = records[robot_id]
            record.t.append(result.sim_time)
            record.xy.append((float(x), float(y)))
            record.heading.append(float(theta))
        if not len(result.readings) and not len(result.scans):
            continue  # every sonar silent: the robot client has nothing to answer
        for row, robot_readings in readings_by_robot(world, result).items():
            robot_id = world.robot_id(row)
            command = pilots[robot_id].step(result.sim_time, robot_readings)
            world.command(robot_id, command.linear, command.angular)
    for robot_id in ids:
        record, state = records[robot_id], pilots[robot_id].state
        record.found_wall_at = state.wall_found_at
        record.tracking_losses = state.tracking_losses
        record.tracked = _tracked_at(record)
    return [records[robot_id] for robot_id in ids]


def _spawn_apart(world: World, robot_id: str, description, spec: EpisodeSpec, k: int):
    """Robot k from seed robot_seed(seed, k); while its body overlaps an earlier robot's
    (the engine refuses that, or gives the map's default pose), again from further seeds."""
    for attempt in range(PLACEMENT_ATTEMPTS):
        seed = robot_seed(spec.seed, k) + attempt * ROBOT_SEED_STRIDE * MAX_ROBOTS
        try:
            placement = world.spawn(robot_id, description, region=spec.region, seed=seed)
        except PlacementError:
            if k == 0:
                raise
            continue
        pose, others = placement.pose, world.poses()[:-1]
        if not len(others) or np.min(np.hypot(others[:, 0] - pose.x, others[:, 1] - pose.y)) \
                > 2 * description.radius + 1e-9:
            return placement
        world.remove(robot_id)
    raise WallsimError(robot_id, f"no start clear of the other robots in "
                       f"{PLACEMENT_ATTEMPTS} tries")


PLACEMENT_ATTEMPTS = 50
MAX_ROBOTS = 1000  # seeds of robot k's further attempts stay clear of the other robots'


def readings_by_robot(world: World, result) -> dict[int, list]:
    """A step's readings as each robot's client gets them: robot row -> [(sensor name,
    stamp, range)], its sonars then its lasers' sectors (none: nothing to answer)."""
    readings = result.readings
    names = map(world.sensor_name, readings.sensor.tolist())
    each: dict[int, list] = {}
    for row, name, stamp, value in zip(readings.robot.tolist(), names,
                                       readings.stamp.tolist(), readings.range.tolist()):
        each.setdefault(row, []).append((name, stamp, value))
    for row, sectors in _sector_readings(world, result.scans).items():
        if sectors:  # its lasers' sectors (opt-in), after its sonars
            each.setdefault(row, []).extend(sectors)
    return each


def _sector_readings(world: World, scans) -> dict[int, list]:
    """The step's scans reduced to their lasers' sectors (robot/laser_sectors.py), by robot
    row."""
    out: dict[int, list] = {}
    for k, (laser_row, row) in enumerate(zip(scans.laser.tolist(), scans.robot.tolist())):
        out.setdefault(row, []).extend(sector_readings(world.laser(laser_row),
                                                       float(scans.stamp[k]),
                                                       scans.ranges_of(k)))
    return out


# ---------------------------------------------------------------------- over Zenoh
class LockstepServer:
    """A ``wallsim server --lockstep`` process and a client session to it."""

    def __init__(self, map_path: Path, endpoint: str, log_path: Path, faults: list[str],
                 description: Path | None, prefix: str = keys.DEFAULT_PREFIX):
        self.endpoint, self.prefix = endpoint, prefix
        argv = ["server", "--map", str(map_path), "-l", endpoint, "--lockstep",
                "--realtime-factor", "0", "--prefix", prefix]
        for fault in faults:
            argv += ["--fault", fault]
        if description is not None:
            argv += ["--description", str(description)]
        self.log = open(log_path, "ab")
        self.process = start_wallsim(argv, self.log)
        self.session = None
        try:
            self.session = open_session(make_config("client", connect=[endpoint]),
                                        retry_for=30.0)
            wait_for_status(self.session, prefix, timeout=30.0,
                            alive=lambda: self.process.poll() is None)
        except WallsimError:
            self.close()
            raise WallsimError(log_path, "the lockstep server did not start") from None

    def query(self, key: str, payload, kind, wait: float = 5.0):
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            data = encode(payload) if payload is not None else None
            for reply in self.session.get(key, payload=data, timeout=min(2.0, wait)):
                if reply.ok is not None:
                    return decode(reply.ok.payload.to_bytes(), kind)
                raise WallsimError(key, reply.err.payload.to_bytes().decode("utf-8", "replace"))
        raise WallsimError(key, "no reply from the lockstep server")

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None
        stop(self.process)
        self.log.close()


def run_zenoh(spec: EpisodeSpec, server: LockstepServer, log_path: Path,
              description: Path | None, params: Path | None,
              follow: str | None = None) -> EpisodeRecord:
    """One episode over Zenoh; robot0's record (``run_zenoh_robots`` gives every robot's)."""
    return run_zenoh_robots(spec, server, log_path, description, params, follow)[0]


def run_zenoh_robots(spec: EpisodeSpec, server: LockstepServer, log_path: Path,
                     description: Path | None, params: Path | None,
                     follow: str | None = None) -> list[EpisodeRecord]:
    """One episode: reset the lockstep server, start a real robot process per robot of the
    spec (robot k seeded as in ``run_inproc_robots``), record each one."""
    p = server.prefix
    server.query(keys.reset_key(p), ResetRequest(seed=spec.seed), ServerStatus)
    ids = robot_ids(spec.robots)
    records = {robot_id: EpisodeRecord(spec, robot=robot_id) for robot_id in ids}
    samples: queue.SimpleQueue = queue.SimpleQueue()
    lock = threading.Lock()
    within = spec.duration + 1e-9
    modes: dict[str, list] = {robot_id: [] for robot_id in ids}  # each state message's mode

    def on_odom(sample) -> None:
        samples.put((keys.robot_id_of(str(sample.key_expr), p),
                     decode(sample.payload.to_bytes(), Odometry)))

    def on_state(sample) -> None:
        robot_id = keys.robot_id_of(str(sample.key_expr), p)
        message = decode(sample.payload.to_bytes(), RobotState)
        if message.stamp > within or robot_id not in records:
            return
        with lock:
            record, seen = records[robot_id], modes[robot_id]
            if message.mode == FOLLOWING and record.found_wall_at is None:
                record.found_wall_at = message.stamp
            if message.mode == SEARCHING and seen and seen[-1] == FOLLOWING:
                record.tracking_losses += 1  # the wall given up
            seen.append(message.mode)

    def on_collision(sample) -> None:
        robot_id = keys.robot_id_of(str(sample.key_expr), p)
        event = decode(sample.payload.to_bytes(), Collision)
        if event.stamp <= within and robot_id in records:
            with lock:
                records[robot_id].collisions += 1

    session = server.session
    subscribers = []
    for robot_id in ids:
        subscribers += [
            session.declare_subscriber(keys.odom_key(p, robot_id), on_odom),
            session.declare_subscriber(keys.state_key(p, robot_id), on_state),
            session.declare_subscriber(keys.collision_key(p, robot_id), on_collision),
        ]
    robots = []
    with open(log_path, "ab") as log:
        try:
            for k, robot_id in enumerate(ids):
                argv = ["robot", "--id", robot_id, "-e", server.endpoint, "--seed",
                        str(robot_seed(spec.seed, k)), "--prefix", p]
                if spec.region is not None:
                    argv += ["--x-range", *map(repr, spec.region.x),
                             "--y-range", *map(repr, spec.region.y)]
                if description is not None:
                    argv += ["--description", str(description)]
                if params is not None:
                    argv += ["--params", str(params)]
                if follow is not None:
                    argv += ["--follow", follow]
                robots.append(start_wallsim(argv, log))
            finished: set[str] = set()
            while len(finished) < len(ids):
                try:
                    robot_id, odom = samples.get(timeout=30)
                except queue.Empty:
                    raise WallsimError(log_path, "the robots stopped answering") from None
                record = records.get(robot_id)
                if record is None or robot_id in finished:
                    continue
                if odom.seq == 0:
                    record.start = (odom.x, odom.y, odom.theta)
                if odom.stamp > within:
                    finished.add(robot_id)  # the answers to the last tick came before this
                    continue
                record.t.append(odom.stamp)
                record.xy.append((odom.x, odom.y))
                record.heading.append(odom.theta)
        finally:
            for robot in robots:
                stop(robot)
            for subscriber in subscribers:
                subscriber.undeclare()
    for record in records.values():
        record.tracked = _tracked_at(record)
    return [records[robot_id] for robot_id in ids]


def replay_placement(spec: EpisodeSpec, world_map, description: RobotDescription):
    """The placement a server makes for this episode's robot (the same seed, region and
    map give the same draws), for transports that do not report it."""
    return World(world_map).spawn(EPISODE_ROBOT, description, region=spec.region,
                                  seed=spec.seed)


def _tracked_at(record: EpisodeRecord) -> list[bool]:
    """Whether the controller was following at each sample (from its first find on)."""
    if record.found_wall_at is None:
        return [False] * len(record.t)
    return [t >= record.found_wall_at for t in record.t]


def as_arrays(record: EpisodeRecord) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.asarray(record.t, float), np.asarray(record.xy, float).reshape(-1, 2),
            np.asarray(record.tracked, bool))


def headings(record: EpisodeRecord) -> np.ndarray | None:
    return np.asarray(record.heading, float) if len(record.heading) == len(record.t) else None


def start_pose(record: EpisodeRecord) -> dict:
    if record.start is None:
        return {"x": math.nan, "y": math.nan, "theta": math.nan}
    x, y, theta = record.start
    return {"x": x, "y": y, "theta": theta}
