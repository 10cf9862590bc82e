"""``wallsim server``: the world engine served over Zenoh.

A thin shell. One loop owns the World: it drains every Zenoh channel (queries, commands,
liveliness), steps the engine in fixed physics ticks paced by the wall clock, and publishes
what the tick produced. Handlers are channels polled from the loop, never callbacks, so no
lock is needed and a slow client can never stall the simulation. The queryables' handlers
are in server/requests.py, the publishers in server/outputs.py.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass

import msgspec
import zenoh

from common import keys
from common.args import check_positive
from common.description import load_description, validate_description
from common.logs import Rejections, setup_logging
from common.maps import WorldMap, load_map
from common.messages import (
    RobotDescription,
    ServerStatus,
    SpawnRequest,
    Twist,
    decode,
    is_finite,
)
from common.session import (
    DEFAULT_ENDPOINT,
    add_zenoh_arguments,
    config_from_args,
    open_session,
    stop_on_signals,
)
from server.engine import World
from server.faults import parse_fault
from server.outputs import Outputs
from server.requests import Requests

log = logging.getLogger("wallsim.server")

MAX_CATCH_UP = 0.25  # s of simulated time: further behind than this, the clock re-anchors
CHANNEL_DEPTH = 65536
LATE_COMMANDS = 2.0  # wall s after a delete during which its robot's commands are dropped quietly


@dataclass
class ServerOptions:
    prefix: str = keys.DEFAULT_PREFIX
    realtime_factor: float = 1.0
    odom_rate: float = 10.0
    clock_rate: float = 10.0
    default_description: RobotDescription | None = None
    lockstep: bool = False
    lockstep_timeout: float = 1.0  # wall s a live robot may take to answer a sensor tick


class ServerNode:
    def __init__(self, session: zenoh.Session, world: World, options: ServerOptions):
        self.session = session
        self.world = world
        self.options = options
        self.prefix = p = options.prefix
        self.default_description = options.default_description or load_description()
        self.rejected = Rejections(log)
        # lockstep must lose nothing (a lost reading stalls a tick); otherwise, the newest wins
        congestion = (zenoh.CongestionControl.BLOCK if options.lockstep
                      else zenoh.CongestionControl.DROP)
        self.outputs = Outputs(session, p, congestion)
        self.requests = Requests(self)
        self._reset_clock = True  # (re)anchor the pacing on the next loop turn
        self._next_robot_number = 0
        # commands land in a queue the loop can block on (lockstep waits for answers)
        self._command_queue: queue.SimpleQueue = queue.SimpleQueue()
        self._commands = session.declare_subscriber(
            keys.any_robot(p, "cmd_vel"),
            lambda sample: self._command_queue.put((str(sample.key_expr),
                                                   sample.payload.to_bytes())))
        self._tokens: set[str] = set()        # ids whose liveliness token is present
        self._spawned_at: dict[str, float] = {}  # wall time of each spawn, for lockstep
        self._deleted_at: dict[str, float] = {}  # wall time of each delete (late commands)
        self._answers: dict[str, int] = {}    # lockstep: robot id -> the seq it must answer
        self._alive = session.liveliness().declare_subscriber(keys.any_alive(p),
                                                              zenoh.handlers.FifoChannel(4096),
                                                              history=True)

    # ------------------------------------------------------------------ the loop
    def run(self, stop: threading.Event) -> None:
        if self.options.lockstep:
            self.run_lockstep(stop)
        else:
            self.run_clocked(stop)

    def run_clocked(self, stop: threading.Event) -> None:
        """Step the world in real time (times the factor; 0: flat out) until ``stop``."""
        rtf = self.options.realtime_factor
        odom_period = 1.0 / self.options.odom_rate
        clock_period = 1.0 / self.options.clock_rate
        self._reset_clock = True
        while not stop.is_set():
            self.poll()
            world = self.world
            tick = world.tick_dt
            if self._reset_clock:
                self._reset_clock = False
                next_odom = next_clock = world.sim_time
                anchor_wall, anchor_sim = time.monotonic(), world.sim_time
            if rtf > 0:
                target = anchor_sim + (time.monotonic() - anchor_wall) * rtf
                if target - world.sim_time > MAX_CATCH_UP:  # too slow: drop time, not ticks
                    anchor_wall, anchor_sim = time.monotonic(), world.sim_time
                    target = world.sim_time + tick
                if target < world.sim_time + tick:
                    wait = (world.sim_time + tick - target) / rtf
                    stop.wait(min(wait, 0.005))
                    continue
            self.outputs.publish(world.step(tick), world)
            if world.sim_time >= next_odom - 1e-9:
                next_odom = world.sim_time + odom_period
                self.outputs.publish_odometry(world)
            if world.sim_time >= next_clock - 1e-9:
                next_clock = world.sim_time + clock_period
                self.outputs.publish_clock(world.sim_time, rtf)

    def run_lockstep(self, stop: threading.Event) -> None:
        """Each sensor tick waits until every live robot has answered its readings.

        A robot is live once its liveliness token is seen; while a robot spawned less than
        ``lockstep_timeout`` ago has no token yet, the clock holds (so that it misses no
        reading). A robot that does not answer within the timeout gets a zero command and
        is counted (``lockstep_timeout``); time moves on.
        """
        rtf = self.options.realtime_factor
        timeout = self.options.lockstep_timeout
        while not stop.is_set():
            self.poll()
            if not self._ready_for_tick():
                self._wait_for_input(0.005)
                self._reset_clock = True  # the clock held: pace from when it moves again
                continue
            world = self.world
            if self._reset_clock:
                self._reset_clock = False
                anchor_wall, anchor_sim = time.monotonic(), world.sim_time
            if rtf > 0:  # lockstep, but never faster than the factor
                ahead = (world.sim_time - anchor_sim) / rtf - (time.monotonic() - anchor_wall)
                if ahead > 0:
                    stop.wait(min(ahead, 0.05))
                    continue
            result = world.step_to_next_reading()
            self.outputs.publish(result, world)
            self.outputs.publish_odometry(world)
            self.outputs.publish_clock(world.sim_time, rtf)
            self._answers = {}
            readings = result.readings
            for row, seq in zip(readings.robot.tolist(), readings.seq.tolist()):
                robot_id = world.robot_id(row)
                if robot_id in self._tokens:
                    self._answers[robot_id] = max(self._answers.get(robot_id, -1), seq)
            deadline = time.monotonic() + timeout
            while self._answers and not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    for robot_id in list(self._answers):
                        self.rejected.count("lockstep_timeout", f"{robot_id} did not answer")
                        self.world.command(robot_id, 0.0, 0.0)
                    self._answers = {}
                    break
                self._wait_for_input(min(left, 0.05))
                self.poll()

    def _ready_for_tick(self) -> bool:
        """False while there is no robot, or a new robot's token has not arrived yet."""
        if len(self.world) == 0:
            return False
        now = time.monotonic()
        return all(rid in self._tokens or now - self._spawned_at.get(rid, 0.0) >
                   self.options.lockstep_timeout for rid in self.world.robot_ids)

    def _wait_for_input(self, timeout: float) -> None:
        """Block until a command arrives (then handle it), or for at most ``timeout``."""
        try:
            key, data = self._command_queue.get(timeout=timeout)
        except queue.Empty:
            return
        self._on_command(key, data)

    def poll(self) -> None:
        """Handle everything that arrived since the last tick."""
        while (sample := self._alive.try_recv()) is not None:
            self._on_liveliness(sample)
        while True:
            try:
                key, data = self._command_queue.get_nowait()
            except queue.Empty:
                break
            self._on_command(key, data)
        self.requests.poll()

    # ------------------------------------------------------------------ inputs
    def _on_command(self, key: str, data: bytes) -> None:
        robot_id = keys.robot_id_of(key, self.prefix)
        try:
            twist = decode(data, Twist)
        except msgspec.DecodeError as exc:
            self.rejected.count("malformed", f"{key}: {exc}")
            return
        if not is_finite(twist.linear, twist.angular):
            self.rejected.count("non_finite", f"{key}: {twist.linear}, {twist.angular}")
            return
        if robot_id not in self.world:
            if time.monotonic() - self._deleted_at.get(robot_id, -math.inf) > LATE_COMMANDS:
                self.rejected.count("unknown_robot", key)
            return  # a last stop command that the delete overtook is not an error
        if self.options.lockstep and robot_id in self._answers:
            if twist.seq != self._answers[robot_id]:
                return  # an answer to an earlier tick: the robot is catching up
            del self._answers[robot_id]
        self.world.command(robot_id, twist.linear, twist.angular)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        robot_id = keys.robot_id_of(str(sample.key_expr), self.prefix)
        if sample.kind == zenoh.SampleKind.PUT:
            self._tokens.add(robot_id)
            return
        self._tokens.discard(robot_id)
        if robot_id in self.world:
            self.remove_robot(robot_id, "its liveliness token is gone")

    # ------------------------------------------------------------------ world changes
    def status(self) -> ServerStatus:
        return ServerStatus(self.world.map.name, self.world.robot_ids, self.world.sim_time,
                            self.options.realtime_factor, dict(self.rejected.counts))

    def spawn_robot(self, request: SpawnRequest) -> str:
        robot_id = request.id if request.id is not None else self._new_robot_id()
        if not keys.valid_robot_id(robot_id):
            raise ValueError(f"invalid robot id {robot_id!r}: use letters, digits, '_', '-', "
                             "'.', at most 64, not 'spawn', 'delete' or 'move'")
        description = request.description or self.default_description
        if request.description is not None:
            validate_description(description, "description")
        region = request.region
        if region is not None and not is_finite(*region.x, *region.y):
            raise ValueError("region: limits must be finite")
        if request.seed is not None and not 0 <= request.seed < 2**63:
            raise ValueError(f"seed: expected an integer in [0, 2^63), got {request.seed}")
        if robot_id in self.world:
            raise ValueError(f"duplicate robot id {robot_id!r}")
        self.outputs.add_robot(robot_id, description)  # first: no body without publishers
        try:
            placement = self.world.spawn(robot_id, description, pose=request.pose,
                                         region=region, seed=request.seed)
        except Exception:
            self.outputs.remove_robot(robot_id)
            raise
        self._spawned_at[robot_id] = time.monotonic()
        pose = placement.pose
        how = (f", default pose after {placement.tries} tries" if placement.fallback else "")
        log.info("spawned %s at (%.3f, %.3f, %.3f)%s", robot_id, pose.x, pose.y, pose.theta, how)
        return robot_id

    def _new_robot_id(self) -> str:
        while True:  # a counter that is never reused, skipping ids taken by name
            robot_id = f"robot{self._next_robot_number}"
            self._next_robot_number += 1
            if robot_id not in self.world:
                return robot_id

    def remove_robot(self, robot_id: str, why: str) -> None:
        self.world.remove(robot_id)
        now = time.monotonic()
        self._deleted_at = {rid: t for rid, t in self._deleted_at.items()
                            if now - t <= LATE_COMMANDS}
        self._deleted_at[robot_id] = now
        self._answers.pop(robot_id, None)
        self._spawned_at.pop(robot_id, None)
        self.outputs.remove_robot(robot_id)
        log.info("deleted %s (%s)", robot_id, why)


# ---------------------------------------------------------------------- CLI
def add_arguments(parser) -> None:
    parser.add_argument("--map", required=True, metavar="PATH", help="vector or map_server map")
    parser.add_argument("--prefix", default=keys.DEFAULT_PREFIX, help="key prefix (default "
                        "%(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="world seed (default %(default)s)")
    parser.add_argument("--realtime-factor", type=float, default=1.0, metavar="F",
                        help="simulated seconds per wall second; 0 = as fast as possible")
    parser.add_argument("--cmd-timeout", type=float, default=0.5, metavar="S",
                        help="simulated seconds without a command before a robot stops")
    parser.add_argument("--physics-rate", type=float, default=50.0, metavar="HZ")
    parser.add_argument("--odom-rate", type=float, default=10.0, metavar="HZ")
    parser.add_argument("--description", default=None, metavar="FILE",
                        help="the robot spawned when a request names none")
    parser.add_argument("--lockstep", action="store_true",
                        help="each sensor tick waits for every live robot's answer")
    parser.add_argument("--lockstep-timeout", type=float, default=1.0, metavar="S",
                        help="wall seconds a robot may take to answer (default %(default)s)")
    parser.add_argument("--ghost-robots", action="store_true",
                        help="robots neither see nor block each other (as in STDR)")
    parser.add_argument("--fault", action="append", default=[], metavar="ROBOT:SENSOR:silent@T",
                        help="the sensor stops answering T simulated seconds after the "
                        "robot's spawn (ROBOT may be '*'); repeatable")
    add_zenoh_arguments(parser, default_mode="router", default_listen=[DEFAULT_ENDPOINT])


def run(args) -> int:
    setup_logging()
    check_positive(args.realtime_factor, "--realtime-factor", allow_zero=True)
    check_positive(args.cmd_timeout, "--cmd-timeout", allow_zero=True)
    check_positive(args.physics_rate, "--physics-rate")
    check_positive(args.odom_rate, "--odom-rate")
    check_positive(args.lockstep_timeout, "--lockstep-timeout")
    world_map: WorldMap = load_map(args.map)
    description = load_description(args.description)
    faults = [parse_fault(text) for text in args.fault]
    world = World(world_map, physics_rate=args.physics_rate, seed=args.seed,
                  cmd_timeout=args.cmd_timeout or None, faults=faults,
                  robots_interact=not args.ghost_robots)
    stop = stop_on_signals()
    with open_session(config_from_args(args)) as session:
        options = ServerOptions(args.prefix, args.realtime_factor, args.odom_rate,
                                default_description=description, lockstep=args.lockstep,
                                lockstep_timeout=args.lockstep_timeout)
        node = ServerNode(session, world, options)
        log.info("serving map %r (%d segments) on prefix %r, realtime factor %g%s",
                 world_map.name, len(world_map.segments), args.prefix, args.realtime_factor,
                 ", lockstep" if args.lockstep else "")
        node.run(stop)
    log.info("stopped")
    return 0
