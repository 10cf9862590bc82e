"""``wallsim robot``: one robot client running the wall follower over Zenoh.

It spawns its body through ``P/robots/spawn``, declares ``P/alive/robots/<id>`` (so a dead
client leaves no ghost), and runs the controller on the latest sonar readings: readings land
in a tiny callback that only stores them, and the loop steps once per sensor tick on
whatever is newest, so a slow step never works through a backlog.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import msgspec
import zenoh

from common import args as flags
from common import keys, wire
from common.description import load_description
from common.errors import WallsimError
from common.args import add_region_arguments, region_from_args
from common.logs import RateLimitedLog, setup_logging
from common.messages import (
    DeleteRequest,
    Error,
    Range,
    Region,
    RobotDescription,
    RobotState,
    Spawned,
    SpawnRequest,
    Twist,
    encode,
)
from common.session import (
    DEFAULT_ENDPOINT,
    Stopped,
    add_zenoh_arguments,
    config_from_args,
    open_session,
    stop_on_signals,
)
from robot.controller import load_params
from robot.pilot import Pilot

log = logging.getLogger("wallsim.robot")

SIBLING_GRACE = 0.05  # wall s to wait for the other sonars of the same tick
STATE_PERIOD = 1.0    # simulated s between state heartbeats


class SpawnRefused(WallsimError):
    pass


class LatestReadings:
    """The newest Range of each sonar; filled by a Zenoh callback, read by the loop.

    Only the described sonars are kept, and only readings that decode within the limits
    (common/wire.py) with a finite stamp, a seq >= 0 and a range that is not NaN: anything
    else is dropped, counted in ``rejected`` and logged once in a while.
    """

    def __init__(self, sensors=None):
        self._lock = threading.Lock()
        self._latest: dict[str, Range] = {}
        self.sensors = None if sensors is None else frozenset(sensors)
        self.arrived = threading.Event()
        self.rejected = 0
        self._log = RateLimitedLog(log)

    def _drop(self, key: str, why: str) -> None:
        self.rejected += 1
        self._log.warning("bad_range", f"dropped a bad Range on {wire.echo(key)}: "
                          f"{wire.clip(why)}", self.rejected)

    def on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            self._on_sample(key, sample.payload)
        except Exception as exc:  # never let one sample take the callback thread down
            self._drop(key, f"{type(exc).__name__}: {exc}")

    def _on_sample(self, key: str, payload) -> None:
        name = key.rsplit("/", 1)[-1]
        if self.sensors is not None and name not in self.sensors:
            self._drop(key, "not one of this robot's sonars")
            return
        limit = wire.CLIENT_LIMITS[Range].max_bytes
        if len(payload) > limit:
            self._drop(key, f"payload of {len(payload)} bytes, more than {limit}")
            return
        try:
            reading = wire.client_decode(payload.to_bytes(), Range)
        except (wire.PayloadRefused, msgspec.DecodeError) as exc:
            self._drop(key, str(exc))
            return
        if not math.isfinite(reading.stamp) or reading.seq < 0 or math.isnan(reading.range):
            self._drop(key, "a stamp that is not finite, a negative seq or a NaN range")
            return
        with self._lock:
            self._latest[name] = reading
        self.arrived.set()

    def snapshot(self) -> dict[str, Range]:
        with self._lock:
            return dict(self._latest)


@dataclass
class RobotOptions:
    prefix: str = keys.DEFAULT_PREFIX
    robot_id: str | None = None
    region: Region | None = None
    seed: int | None = None
    spawn_timeout: float = 30.0
    respawn_after: float = 3.0  # wall s without a reading before asking for the body again


class RobotNode:
    def __init__(self, session: zenoh.Session, description: RobotDescription, pilot: Pilot,
                 options: RobotOptions):
        self.session = session
        self.description = description
        self.pilot = pilot
        self.options = options
        self.prefix = options.prefix
        self.robot_id: str | None = None
        self.readings = LatestReadings(s.name for s in description.sensors)
        self._periods = pilot.readings.periods
        self._entities: list = []  # keep every declared entity referenced

    # ------------------------------------------------------------------ life cycle
    def spawn_key(self, robot_id: str | None) -> str:
        """A robot with an id asks on its own key (which an ACL can allow it alone)."""
        return (keys.robot_spawn_key(self.prefix, robot_id) if robot_id is not None
                else keys.spawn_key(self.prefix))

    def spawn(self, stop: threading.Event) -> Spawned:
        """Ask the server for a body, retrying until it answers (or refuses)."""
        asked = self.options.robot_id
        request = SpawnRequest(asked, self.description, self.options.region, None,
                               self.options.seed)
        key = self.spawn_key(asked)
        deadline = time.monotonic() + self.options.spawn_timeout
        while not stop.is_set():
            for reply in self.session.get(key, payload=encode(request), timeout=2.0):
                if reply.ok is not None:
                    spawned = _spawned(reply.ok.payload.to_bytes(), asked)
                    self._attach(spawned.id)
                    return spawned
                raise SpawnRefused("spawn", _error_text(reply.err.payload.to_bytes()))
            if time.monotonic() > deadline:
                raise WallsimError("spawn", f"no server answered on {key} within "
                                   f"{self.options.spawn_timeout:g} s")
            stop.wait(0.5)
        raise Stopped()

    def _attach(self, robot_id: str) -> None:
        self.robot_id = robot_id
        p = self.prefix
        s = self.session
        # the token comes last: once the server sees it, this robot can hear its sonars
        block = zenoh.CongestionControl.BLOCK  # a lost answer would stall a lockstep tick
        self._cmd = s.declare_publisher(keys.cmd_vel_key(p, robot_id), express=True,
                                        congestion_control=block)
        self._state = s.declare_publisher(keys.state_key(p, robot_id), congestion_control=block)
        self._entities = [
            s.declare_subscriber(keys.sonar_key(p, robot_id, "*"), self.readings.on_sample),
            s.liveliness().declare_token(keys.alive_key(p, robot_id)),
        ]

    def run(self, stop: threading.Event) -> None:
        """Step the controller on each new sensor tick until ``stop`` is set.

        Silence for ``respawn_after`` seconds asks the server for the body again: a
        restarted server has forgotten it (a server that still has it says "duplicate").
        """
        last_stamp = -math.inf
        last_state, last_state_time = None, -math.inf
        heard = time.monotonic()
        while not stop.is_set():
            if not self.readings.arrived.wait(0.1):
                if time.monotonic() - heard > self.options.respawn_after:
                    heard = time.monotonic()
                    if self._respawn():
                        last_stamp, last_state = -math.inf, None
                continue
            self.readings.arrived.clear()
            heard = time.monotonic()
            snapshot = self._wait_for_siblings(stop)
            if not snapshot:
                continue
            stamp = max(r.stamp for r in snapshot.values())
            if stamp < last_stamp - 1.0:  # the clock went back: a new world (reset server)
                log.info("%s: simulated time went back to %.2f s: starting again",
                         self.robot_id, stamp)
                self.pilot.reset()
                last_stamp, last_state = -math.inf, None
            if stamp <= last_stamp:
                continue
            last_stamp = stamp
            previous = self.pilot.state.behaviour
            command = self.pilot.step(stamp, ((name, r.stamp, r.range)
                                              for name, r in snapshot.items()))
            seq = max(r.seq for r in snapshot.values() if r.stamp == stamp)
            self._cmd.put(encode(Twist(command.linear, command.angular, seq)))
            state = self.state_message(stamp)
            if state.behaviour != previous:
                log.info("%s: %s -> %s (tracking %s, zone %s)", self.robot_id, previous,
                         state.behaviour, state.tracked_sonar, state.zone)
            changed = last_state is None or (state.behaviour, state.tracked_sonar, state.zone) \
                != (last_state.behaviour, last_state.tracked_sonar, last_state.zone)
            if changed or stamp - last_state_time >= STATE_PERIOD:
                self._state.put(encode(state))
                last_state, last_state_time = state, stamp

    def _respawn(self) -> bool:
        """Ask for this robot's body again, under the same id; True if a new one was made."""
        request = SpawnRequest(self.robot_id, self.description, self.options.region, None,
                               self.options.seed)
        try:
            replies = list(self.session.get(self.spawn_key(self.robot_id),
                                            payload=encode(request), timeout=1.0))
        except zenoh.ZError:
            return False
        for reply in replies:
            if reply.ok is None:
                return False  # e.g. a duplicate id: the server still has the body
            try:
                spawned = _spawned(reply.ok.payload.to_bytes(), self.robot_id)
            except WallsimError as exc:
                log.warning("%s: %s", self.robot_id, exc)
                return False
            self.pilot.reset()
            log.info("%s: the server had lost the body: spawned again at (%.3f, %.3f, %.3f)",
                     self.robot_id, spawned.pose.x, spawned.pose.y, spawned.pose.theta)
            return True
        return False

    def _wait_for_siblings(self, stop: threading.Event) -> dict[str, Range]:
        """The readings of the newest tick: wait briefly for the other sonars expected at it
        (those that reported at their previous period; a silent one is not waited for)."""
        deadline = time.monotonic() + SIBLING_GRACE
        while True:
            snapshot = self.readings.snapshot()
            if not snapshot:
                return snapshot
            newest = max(r.stamp for r in snapshot.values())
            complete = all(
                (r := snapshot.get(name)) is not None and r.stamp == newest
                for name, period in self._periods.items()
                if name not in snapshot or newest - snapshot[name].stamp <= 1.5 * period)
            left = deadline - time.monotonic()
            if complete or left <= 0 or stop.is_set():
                return snapshot
            if self.readings.arrived.wait(left):
                self.readings.arrived.clear()

    def state_message(self, stamp: float) -> RobotState:
        state = self.pilot.state
        return RobotState(stamp, state.behaviour, state.tracked,
                          state.zone.value if state.zone else None, state.mode.value)

    def shutdown(self) -> None:
        """Stop the body, delete it, drop the token; quick enough for a 2 s exit."""
        if self.robot_id is None:
            return
        try:
            self._cmd.put(encode(Twist(0.0, 0.0)))
            for _ in self.session.get(keys.robot_delete_key(self.prefix, self.robot_id),
                                      payload=encode(DeleteRequest(self.robot_id)), timeout=1.0):
                break
        except zenoh.ZError as exc:
            log.warning("%s: could not delete the body: %s", self.robot_id, exc)
        for entity in self._entities:
            entity.undeclare()
        self._entities = []


def _spawned(payload: bytes, asked: str | None) -> Spawned:
    """The server's spawn reply, checked: a valid id (the one asked for), a finite pose."""
    try:
        spawned = wire.client_decode(payload, Spawned)
    except (wire.PayloadRefused, msgspec.DecodeError) as exc:
        raise WallsimError("spawn", wire.clip(f"the server's reply did not decode: {exc}")) \
            from None
    pose = spawned.pose
    if not keys.valid_robot_id(spawned.id) or (asked is not None and spawned.id != asked) \
            or not all(map(math.isfinite, (pose.x, pose.y, pose.theta))):
        raise WallsimError("spawn", f"the server's reply names {wire.echo(spawned.id)} at a "
                           "pose that is not finite, or not the id asked for")
    return spawned


def _error_text(payload: bytes) -> str:
    """An error reply's reason, cut short (whatever the payload holds)."""
    try:
        return wire.clip(wire.client_decode(payload, Error).error)
    except (wire.PayloadRefused, msgspec.DecodeError):
        return wire.clip(payload[:1000].decode("utf-8", "replace"))


# ---------------------------------------------------------------------- CLI
def add_arguments(parser) -> None:
    parser.add_argument("--id", type=flags.robot_id, default=None,
                        help="robot id (default: the server names it)")
    parser.add_argument("--description", type=flags.input_file, default=None, metavar="FILE",
                        help="robot description YAML (default: the shipped default robot)")
    parser.add_argument("--params", type=flags.input_file, default=None, metavar="FILE",
                        help="wall follower parameters YAML (default: the shipped defaults)")
    add_region_arguments(parser)
    parser.add_argument("--seed", type=flags.seed, default=None,
                        help="start pose seed, in [0, 2^63)")
    parser.add_argument("--prefix", type=flags.prefix, default=keys.DEFAULT_PREFIX)
    parser.add_argument("--spawn-timeout", type=flags.number(0, 86400, unit="s"), default=30.0,
                        metavar="S", help="wall seconds to wait for a server, in [0, 86400] "
                        "(default %(default)s)")
    add_zenoh_arguments(parser, default_mode="client", default_connect=[DEFAULT_ENDPOINT])


def run(args) -> int:
    setup_logging()
    description = load_description(args.description)
    if not description.sensors:
        raise WallsimError(args.description or "description", "sensors: the wall follower "
                           "needs at least one sonar, got none")
    pilot = Pilot(description, load_params(args.params))
    options = RobotOptions(args.prefix, args.id, region_from_args(args), args.seed,
                           args.spawn_timeout)
    stop = stop_on_signals()
    node = None
    try:
        with open_session(config_from_args(args), retry_for=args.spawn_timeout,
                          stop=stop) as session:
            node = RobotNode(session, description, pilot, options)
            try:
                spawned = node.spawn(stop)
                log.info("%s: spawned at (%.3f, %.3f, %.3f)", spawned.id, spawned.pose.x,
                         spawned.pose.y, spawned.pose.theta)
                node.run(stop)
            finally:
                node.shutdown()
    except Stopped:
        pass
    log.info("%s: stopped", node.robot_id if node else "robot")
    return 0
