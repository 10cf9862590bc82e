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
from server.engine import World

EPISODE_ROBOT = "robot0"


@dataclass(frozen=True)
class EpisodeSpec:
    index: int
    seed: int
    duration: float  # simulated seconds
    region: Region | None = None


@dataclass
class EpisodeRecord:
    """What an episode produced: sampled true poses and the controller's events."""

    spec: EpisodeSpec
    start: tuple[float, float, float] | None = None  # x, y, theta
    t: list[float] = field(default_factory=list)      # at every sensor tick
    xy: list[tuple[float, float]] = field(default_factory=list)
    tracked: list[bool] = field(default_factory=list)
    collisions: int = 0
    found_wall_at: float | None = None
    tracking_losses: int = 0
    start_fallback: bool | None = None  # the start is the map's default pose (no free try)
    start_tries: int | None = None  # random tries the placement took (50: all failed)


# ---------------------------------------------------------------------- in one process
def run_inproc(spec: EpisodeSpec, world_map, description: RobotDescription, params,
               faults=()) -> EpisodeRecord:
    """One episode with the engine and the controller in this process (no Zenoh): the
    engine-controller loop of server/engine.py and robot/pilot.py, with no transport."""
    world = World(world_map, faults=list(faults))
    world.reset(spec.seed)
    placement = world.spawn(EPISODE_ROBOT, description, region=spec.region, seed=spec.seed)
    pilot = Pilot(description, params)
    record = EpisodeRecord(spec, (placement.pose.x, placement.pose.y, placement.pose.theta),
                           start_fallback=placement.fallback, start_tries=placement.tries)
    while world.sim_time < spec.duration - 1e-9:
        result = world.step_to_next_reading()
        record.collisions += sum(e.stamp <= spec.duration + 1e-9 for e in result.collisions)
        if result.sim_time > spec.duration + 1e-9:
            break
        x, y, _ = world.poses()[0]  # a sample per sensor tick, as the lockstep odometry
        record.t.append(result.sim_time)
        record.xy.append((float(x), float(y)))
        readings = result.readings  # all this one robot's
        sectors = _sector_readings(world, result.scans)  # its lasers' sectors (opt-in)
        if not len(readings) and not sectors:
            continue  # every sonar silent: the robot client has nothing to answer
        names = map(world.sensor_name, readings.sensor.tolist())
        command = pilot.step(result.sim_time, [*zip(names, readings.stamp.tolist(),
                                                    readings.range.tolist()), *sectors])
        world.command(EPISODE_ROBOT, command.linear, command.angular)
    record.found_wall_at = pilot.state.wall_found_at
    record.tracking_losses = pilot.state.tracking_losses
    record.tracked = _tracked_at(record)
    return record


def _sector_readings(world: World, scans) -> list:
    """The step's scans reduced to their lasers' sectors (robot/laser_sectors.py)."""
    out = []
    for k, laser_row in enumerate(scans.laser.tolist()):
        out += sector_readings(world.laser(laser_row), float(scans.stamp[k]),
                               scans.ranges_of(k))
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
              description: Path | None, params: Path | None) -> EpisodeRecord:
    """One episode: reset the lockstep server, start a real robot process, record."""
    p = server.prefix
    server.query(keys.reset_key(p), ResetRequest(seed=spec.seed), ServerStatus)
    record = EpisodeRecord(spec)
    samples: queue.SimpleQueue = queue.SimpleQueue()
    lock = threading.Lock()
    within = spec.duration + 1e-9

    def on_odom(sample) -> None:
        samples.put(decode(sample.payload.to_bytes(), Odometry))

    modes = []  # the controller's mode at each state message (every change is one)

    def on_state(sample) -> None:
        message = decode(sample.payload.to_bytes(), RobotState)
        if message.stamp > within:
            return
        with lock:
            if message.mode == FOLLOWING and record.found_wall_at is None:
                record.found_wall_at = message.stamp
            if message.mode == SEARCHING and modes and modes[-1] == FOLLOWING:
                record.tracking_losses += 1  # the wall given up
            modes.append(message.mode)

    def on_collision(sample) -> None:
        event = decode(sample.payload.to_bytes(), Collision)
        if event.stamp <= within:
            with lock:
                record.collisions += 1

    session = server.session
    subscribers = [
        session.declare_subscriber(keys.odom_key(p, EPISODE_ROBOT), on_odom),
        session.declare_subscriber(keys.state_key(p, EPISODE_ROBOT), on_state),
        session.declare_subscriber(keys.collision_key(p, EPISODE_ROBOT), on_collision),
    ]
    argv = ["robot", "--id", EPISODE_ROBOT, "-e", server.endpoint, "--seed", str(spec.seed),
            "--prefix", p]
    if spec.region is not None:
        argv += ["--x-range", *map(repr, spec.region.x), "--y-range", *map(repr, spec.region.y)]
    if description is not None:
        argv += ["--description", str(description)]
    if params is not None:
        argv += ["--params", str(params)]
    with open(log_path, "ab") as log:
        robot = start_wallsim(argv, log)
        try:
            while True:
                try:
                    odom = samples.get(timeout=30)
                except queue.Empty:
                    raise WallsimError(log_path, "the robot stopped answering") from None
                if odom.seq == 0:
                    record.start = (odom.x, odom.y, odom.theta)
                if odom.stamp > within:
                    break  # the answers to the last tick (its state) came before this
                record.t.append(odom.stamp)
                record.xy.append((odom.x, odom.y))
        finally:
            stop(robot)
            for subscriber in subscribers:
                subscriber.undeclare()
    record.tracked = _tracked_at(record)
    return record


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


def start_pose(record: EpisodeRecord) -> dict:
    if record.start is None:
        return {"x": math.nan, "y": math.nan, "theta": math.nan}
    x, y, theta = record.start
    return {"x": x, "y": y, "theta": theta}
