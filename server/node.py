"""``wallsim server``: the world engine served over Zenoh.

A thin shell. One loop owns the World: it drains every Zenoh channel (queries, commands,
liveliness), steps the engine in fixed physics ticks paced by the wall clock, and publishes
what the tick produced. Handlers are channels polled from the loop, never callbacks, so no
lock is needed and a slow client can never stall the simulation. The queryables' handlers
are in server/requests.py, the publishers in server/outputs.py.

World changes (spawn, delete, move, reset, a robot's token gone, an orphan body) wait in one
queue, in arrival order. The clocked loop applies them only in the slack before the next
tick is due, ``CHANGE_BUDGET`` of wall time at a go (at least one change), and while the
clock is behind only one every ``CHANGE_STARVATION``: a storm of requests delays its own
replies, not the clock. Flat out and in lockstep, each loop turn has the same budget.
A new robot's publishers are declared after the changes waiting, in the same slack
(``declare_streams``): each declaration costs Zenoh time in proportion to the session's
entities, and a spawn's reply does not wait for them. Its streams start once they are.
Every input is decoded within the limits of common/wire.py; anything a handler raises is
counted (``internal_error``), logged once in a while, and the loop goes on.
"""

from __future__ import annotations

import argparse
import bisect
import logging
import math
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import msgspec
import zenoh

from common import args as flags
from common import heap, keys, ros2, wire
from common.description import MAX_RATE, load_description, validate_description
from common.errors import WallsimError
from common.logs import RateLimitedLog, Rejections, setup_logging
from common.maps import WorldMap, load_map
from common.messages import (
    CommandBatch,
    Pose,
    RobotDescription,
    SensorFault,
    ServerStats,
    ServerStatus,
    SpawnRequest,
    Twist,
    encode,
    is_finite,
)
from common.wire import echo
from common.session import (
    DEFAULT_ENDPOINT,
    add_zenoh_arguments,
    config_from_args,
    open_session,
    stop_on_signals,
)
from server.engine import PlacementError, World
from server.faults import parse_fault
from server.outputs import Outputs
from server.requests import Requests, check_pose, check_seed, clip_region, key_id
from server.ros2_face import Ros2Face, decode_command, parse_spawn

log = logging.getLogger("wallsim.server")

MAX_CATCH_UP = 0.25  # s of simulated time: further behind than this, the clock re-anchors
MAX_REQUEST_ID = 64  # characters in SpawnRequest.request_id
VALID_DESCRIPTIONS = 64  # distinct spawn descriptions remembered as valid (_validate)
BATCH = "batch"  # the command queue's tag for a fleet's CommandBatch
LATE_COMMANDS = 2.0  # wall s after a delete during which its robot's commands are dropped quietly
CHANGE_BUDGET = 0.004  # wall s of world changes per go (at least one change a go)
CHANGE_QUIET = 0.02  # wall s without new world changes before streams are declared
CHANGE_STARVATION = 0.1  # wall s: a clock that is behind still makes one change this often
COMMAND_BUDGET = 0.005   # wall s of cmd_vel handling per loop turn (the rest waits its turn)
MAX_QUEUED_COMMANDS = 65536  # cmd_vel waiting at most; more are dropped, counted (overflow)
ORPHAN_CHECK = 0.25    # wall s between looks for bodies without a token
# command latency histogram: upper edges from 50 us to about 13 s, 25 % apart
LATENCY_EDGES = [5e-5 * 1.25 ** k for k in range(57)]


@dataclass
class ServerOptions:
    prefix: str = keys.DEFAULT_PREFIX
    realtime_factor: float = 1.0
    odom_rate: float = 10.0
    clock_rate: float = 10.0
    default_description: RobotDescription | None = None
    lockstep: bool = False
    lockstep_timeout: float = 1.0  # wall s a live robot may take to answer a sensor tick
    orphan_grace: float = 5.0  # wall s a body may go without a token before it is deleted
    ros2_domain: int | None = None  # the ROS 2 face's domain id; None: off (no cost at all)
    limits: dict[str, wire.Limits] = field(default_factory=lambda: dict(wire.SERVER_LIMITS))


class ServerNode:
    def __init__(self, session: zenoh.Session, world: World, options: ServerOptions):
        self.session = session
        self.world = world
        self.options = options
        self.prefix = p = options.prefix
        self.default_description = options.default_description or load_description()
        self.rejected = Rejections(log)
        self._errors = RateLimitedLog(log)  # internal errors: with their traceback
        self.changes: deque = deque()  # (function, args): world changes waiting their turn
        self._last_change = 0.0
        self._last_declared = 0.0
        self.requested = 0.0  # when the last world change was queued (Requests.poll)
        self._sensed = False  # a tick has made readings (heap.freeze once more then)
        self._valid_descriptions: dict[bytes, None] = {}  # encoded, passed _validate
        # lockstep must lose nothing (a lost reading stalls a tick); otherwise, the newest wins
        congestion = (zenoh.CongestionControl.BLOCK if options.lockstep
                      else zenoh.CongestionControl.DROP)
        self.outputs = Outputs(session, p, congestion, always=options.lockstep)
        self.requests = Requests(self, options.limits)
        self._reset_clock = True  # (re)anchor the pacing on the next loop turn
        self._next_robot_number = 0
        # commands land in a queue the loop can block on (lockstep waits for answers)
        self._command_queue: queue.SimpleQueue = queue.SimpleQueue()
        self._overflow = self._overflow_counted = 0  # commands dropped by the callback
        self._command_limits = options.limits["cmd_vel"]
        self._command_limit = self._command_limits.max_bytes
        self._commands = session.declare_subscriber(keys.any_robot(p, "cmd_vel"),
                                                    self._on_command_sample)
        self._batch_limits = options.limits["commands"]
        self._batches = session.declare_subscriber(keys.any_fleet_commands(p),
                                                   self._on_batch_sample)
        self._tokens: set[str] = set()        # ids whose liveliness token is present
        self._spawned_at: dict[str, float] = {}  # wall time of each spawn, for lockstep
        self._deleted_at: dict[str, float] = {}  # wall time of each delete, oldest first
        self._untokened: dict[str, float] = {}   # bodies without a token yet, oldest first
        self.static: set[str] = set()  # bodies no client owns (the orphan rule skips them)
        # SpawnRequest.request_id -> the body it made (and back), while the body lives
        self._made_for: dict[str, str] = {}
        self._request_of: dict[str, str] = {}
        self.ros2: Ros2Face | None = None
        if options.ros2_domain is not None:
            self.ros2 = Ros2Face(session, options.ros2_domain, self._on_ros_command)
        self._next_orphan_check = 0.0
        self._answers: dict[str, int] = {}    # lockstep: robot id -> the seq it must answer
        # ServerStats: each live robot's newest tick (seq, wall time published) not yet
        # answered, and the counters
        self._awaiting: dict[str, tuple[int, float]] = {}
        self._started = time.monotonic()
        self._readings = self._commands_applied = 0
        self._answered = self._unanswered = self._late = 0
        self._latency = [0] * (len(LATENCY_EDGES) + 1)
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
                now = time.monotonic()
                target = anchor_sim + (now - anchor_wall) * rtf
                if target - world.sim_time > MAX_CATCH_UP:  # too slow: drop time, not ticks
                    anchor_wall, anchor_sim = now, world.sim_time
                    target = world.sim_time + tick
                if target < world.sim_time + tick:  # ahead: world changes use the slack
                    wait = (world.sim_time + tick - target) / rtf
                    if self.changes:  # replies first, then the new robots' streams
                        self.apply_changes(now + min(wait, CHANGE_BUDGET))
                    elif self.streams_due(now):
                        self.declare_streams(now + min(wait, CHANGE_BUDGET))
                    else:  # idle until the next tick, but a command is applied on arrival
                        self._wait_for_input(min(wait, 0.005))
                    continue
                if self.changes and now - self._last_change > CHANGE_STARVATION:
                    self.apply_changes(now)  # behind for long: one change, then the tick
                elif self.outputs.has_work() and now - self._last_declared > CHANGE_STARVATION:
                    self.declare_streams(now)
            else:  # flat out: a budget per tick
                if self.changes:
                    self.apply_changes(time.monotonic() + CHANGE_BUDGET)
                if self.outputs.has_work():
                    self.declare_streams(time.monotonic() + CHANGE_BUDGET)
            self._publish(world.step(tick))
            if world.sim_time >= next_odom - 1e-9:
                next_odom = world.sim_time + odom_period
                self._publish_odometry()
            if world.sim_time >= next_clock - 1e-9:
                next_clock = world.sim_time + clock_period
                self._publish_clock(rtf)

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
            self.apply_changes(time.monotonic() + CHANGE_BUDGET)
            if self.outputs.has_work():
                self.declare_streams(time.monotonic() + CHANGE_BUDGET)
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
            self._publish(result)
            self._publish_odometry()
            self._publish_clock(rtf)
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
                self.apply_changes(time.monotonic() + CHANGE_BUDGET)

    def _ready_for_tick(self) -> bool:
        """False while there is no robot, a new robot's streams are not declared yet (it
        would miss readings), or its token has not arrived yet."""
        if len(self.world) == 0 or self.outputs.pending:
            return False
        now = time.monotonic()
        return all(rid in self._tokens or now - self._spawned_at.get(rid, 0.0) >
                   self.options.lockstep_timeout for rid in self.world.robot_ids)

    def _wait_for_input(self, timeout: float) -> None:
        """Block until a command arrives (then handle it), or for at most ``timeout``."""
        try:
            key, data, ros = self._command_queue.get(timeout=timeout)
        except queue.Empty:
            return
        self._guarded("cmd_vel", self._on_command, key, data, ros)

    def poll(self) -> None:
        """Handle everything that arrived since the last tick. World changes are queued
        (``changes``): the loops apply them with ``apply_changes`` when the clock allows."""
        while (sample := self._alive.try_recv()) is not None:
            self._guarded("liveliness", self._on_liveliness, sample)
        deadline = time.monotonic() + COMMAND_BUDGET
        commands = self._command_queue
        while True:
            try:
                key, data, ros = commands.get_nowait()
            except queue.Empty:
                break
            self._guarded("cmd_vel", self._on_command, key, data, ros)
            if time.monotonic() >= deadline:
                break  # a flood: the rest waits for the next turn, the tick goes first
        self._count_overflow()
        self._guarded("queries", self.requests.poll)
        now = time.monotonic()
        if now >= self._next_orphan_check:
            self._next_orphan_check = now + ORPHAN_CHECK
            self._find_orphans(now)

    def _count_overflow(self) -> None:
        """Count the commands the callback dropped since the last look."""
        dropped = self._overflow - self._overflow_counted
        if dropped:
            self._overflow_counted += dropped
            self.rejected.counts["overflow"] += dropped - 1
            self.rejected.count("overflow", f"{dropped} cmd_vel dropped: "
                                f"{MAX_QUEUED_COMMANDS} were waiting already")

    def apply_changes(self, deadline: float) -> int:
        """Apply queued world changes, oldest first, until ``deadline`` (at least one)."""
        done = 0
        changes = self.changes
        while changes:
            function, arguments = changes.popleft()
            self._guarded("world change", function, *arguments)
            done += 1
            if time.monotonic() >= deadline:
                break
        self._last_change = time.monotonic()
        return done

    def streams_due(self, now: float) -> bool:
        """Whether to declare the new robots' streams in this slack: once world changes
        have stopped coming for CHANGE_QUIET (a storm's replies go first: declarations cost
        in proportion to the session's entities), and at least every CHANGE_STARVATION."""
        return self.outputs.has_work() and (now - self.requested > CHANGE_QUIET
                                            or now - self._last_declared > CHANGE_STARVATION)

    def declare_streams(self, deadline: float) -> None:
        """Declare the new robots' publishers (and undeclare the removed ones') until
        ``deadline``; a robot whose streams cannot be declared is removed."""
        for robot_id in self.outputs.declare_pending(deadline):
            if robot_id in self.world:
                self.remove_robot(robot_id, "its streams could not be declared")
        self._last_declared = time.monotonic()

    def _guarded(self, where: str, function, *arguments) -> None:
        """Call a handler; whatever it raises is counted and logged, never propagated."""
        try:
            function(*arguments)
        except Exception as exc:
            self.internal_error(where, exc)

    def internal_error(self, where: str, exc: BaseException) -> None:
        """A handler raised: count it, log it (with its traceback) once in a while."""
        self.rejected.counts["internal_error"] += 1
        self._errors.warning("internal_error", f"internal error in {where}: "
                             f"{type(exc).__name__}: {wire.clip(str(exc))}",
                             self.rejected.counts["internal_error"], exc_info=exc)

    # ------------------------------------------------------------------ inputs
    def _on_command_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh's callback for a robot's Twist on its cmd_vel."""
        self._enqueue(str(sample.key_expr), sample.payload, self._command_limit, False)

    def _on_batch_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh's callback for a fleet's CommandBatch: queued like a command."""
        self._enqueue(str(sample.key_expr), sample.payload, self._batch_limits.max_bytes, BATCH)

    def _on_ros_command(self, key: str, payload: bytes) -> None:
        """The ROS 2 face's callback: a CDR geometry_msgs/Twist, queued like wallsim's own."""
        self._enqueue(key, payload, self._command_limit, True)

    def _enqueue(self, key: str, payload, limit: int, tag: bool | str) -> None:
        """Queue a command input for the loop (``payload``: Zenoh's bytes or bytes; one over
        ``limit`` by its size only: it is never copied). Past MAX_QUEUED_COMMANDS, drop it
        and count it (Zenoh's thread is the counter's only writer; the loop reads it)."""
        if self._command_queue.qsize() >= MAX_QUEUED_COMMANDS:
            self._overflow += 1
            return
        size = len(payload)
        if size > limit:
            self._command_queue.put((key, size, tag))
        else:
            self._command_queue.put((key, payload if isinstance(payload, bytes)
                                     else payload.to_bytes(), tag))

    def _decode_input(self, key: str, data: bytes | int, limit: int, decode_with):
        """``decode_with(data)``, or None once refused and counted: too large (``data`` is
        then its size), over a decoding limit (its own reason), or malformed."""
        # refusals pass their detail as a function: a flood of them formats nothing
        if isinstance(data, int):
            self.rejected.count("too_large", lambda: f"{echo(key)}: payload of {data} bytes, "
                                f"more than {limit}")
            return None
        try:
            return decode_with(data)
        except wire.PayloadRefused as exc:
            self.rejected.count(exc.reason, lambda exc=exc: f"{echo(key)}: {exc}")
        except (msgspec.DecodeError, ros2.Ros2WireError) as exc:
            self.rejected.count("malformed", lambda exc=exc: f"{echo(key)}: {exc}")
        return None

    def _on_command(self, key: str, data: bytes | int, ros: bool | str = False) -> None:
        """A Twist for a robot: wallsim's own (MessagePack) or, with ``ros``, a CDR
        geometry_msgs/Twist from the ROS 2 face (linear.x and angular.z; no lockstep seq);
        or (``ros`` is BATCH) a fleet's CommandBatch."""
        if ros == BATCH:
            self._on_batch(key, data)
            return
        twist = self._decode_input(
            key, data, self._command_limit,
            (lambda d: Twist(*decode_command(d))) if ros
            else (lambda d: wire.decode(d, Twist, self._command_limits)))
        if twist is None:
            return
        robot_id = ros2.robot_id_of(key) if ros else keys.robot_id_of(key, self.prefix)
        self._apply_twist(key, robot_id, twist, ros)

    def _on_batch(self, key: str, data: bytes | int) -> None:
        """A fleet's CommandBatch: each command as if it came on its robot's cmd_vel."""
        limits = self._batch_limits
        batch = self._decode_input(key, data, limits.max_bytes,
                                   lambda d: wire.decode(d, CommandBatch, limits))
        if batch is None:
            return
        for command in batch.commands:
            self._apply_twist(f"{key} ({command.id[:64]})", command.id,
                              Twist(command.linear, command.angular, command.seq), False)

    def _apply_twist(self, key: str, robot_id: str | None, twist: Twist, ros: bool) -> None:
        if not is_finite(twist.linear, twist.angular):
            self.rejected.count("non_finite", lambda: f"{echo(key)}: {twist.linear}, "
                                f"{twist.angular}")
            return
        if robot_id not in self.world:
            if time.monotonic() - self._deleted_at.get(robot_id, -math.inf) > LATE_COMMANDS:
                self.rejected.count("unknown_robot", lambda: echo(key))
            return  # a last stop command that the delete overtook is not an error (uncounted)
        if self.options.lockstep and robot_id in self._answers:
            if twist.seq != self._answers[robot_id]:
                self._late += 1
                return  # an answer to an earlier tick: the robot is catching up
            del self._answers[robot_id]
        self.world.command(robot_id, twist.linear, twist.angular)
        self._commands_applied += 1
        if not ros:
            self._answered_by(robot_id, twist.seq)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        robot_id = keys.robot_id_of(str(sample.key_expr), self.prefix)
        if not keys.valid_robot_id(robot_id or ""):
            return  # no body can have that id: nothing to track
        if sample.kind == zenoh.SampleKind.PUT:
            self._tokens.add(robot_id)
            self._untokened.pop(robot_id, None)
            return
        self._tokens.discard(robot_id)
        if robot_id in self.world:
            self.changes.append((self._token_gone, (robot_id,)))

    def _token_gone(self, robot_id: str) -> None:
        if robot_id in self.world and robot_id not in self._tokens:
            self.remove_robot(robot_id, "its liveliness token is gone")

    def _find_orphans(self, now: float) -> None:
        """Bodies that had no token for ``orphan_grace``: their client died between the
        spawn reply and its token (or never meant to have one). Queue their deletion."""
        grace = self.options.orphan_grace
        if grace <= 0:
            return
        while self._untokened:
            robot_id, since = next(iter(self._untokened.items()))
            if now - since <= grace:
                break  # oldest first: the rest are younger
            del self._untokened[robot_id]
            self.changes.append((self._orphan_gone, (robot_id, since)))

    def _orphan_gone(self, robot_id: str, since: float) -> None:
        if (robot_id in self.world and robot_id not in self._tokens
                and robot_id not in self.static and self._spawned_at.get(robot_id) == since):
            self.remove_robot(robot_id, f"no liveliness token within "
                              f"{self.options.orphan_grace:g} s of its spawn")

    # ------------------------------------------------------------------ outputs
    def _publish(self, result) -> None:
        if not self._sensed and len(result.readings.robot):
            self._sensed = True
            heap.freeze(collect=False)  # and the kernels the first readings loaded
        self.outputs.publish(result, self.world)
        if self.ros2 is not None:
            self.ros2.publish(result, self.world)
        readings = result.readings
        if len(readings.robot):
            self._readings += len(readings.robot)
            self._await_answers(readings)

    def _await_answers(self, readings) -> None:
        """Remember each live robot's newest tick, to time its answer (ServerStats)."""
        now, world, tokens, awaiting = time.monotonic(), self.world, self._tokens, self._awaiting
        ticks: dict[int, int] = {}
        for row, seq in zip(readings.robot.tolist(), readings.seq.tolist()):
            if ticks.get(row, -1) < seq:
                ticks[row] = seq
        for row, seq in ticks.items():
            robot_id = world.robot_id(row)
            if robot_id in tokens:
                if robot_id in awaiting:
                    self._unanswered += 1
                awaiting[robot_id] = (seq, now)

    def _answered_by(self, robot_id: str, seq: int | None) -> None:
        waiting = self._awaiting.get(robot_id)
        if waiting is None or seq is None:
            return
        if seq == waiting[0]:
            del self._awaiting[robot_id]
            self._answered += 1
            self._latency[bisect.bisect_left(LATENCY_EDGES, time.monotonic() - waiting[1])] += 1
        elif seq < waiting[0]:
            self._late += 1

    def stats(self) -> ServerStats:
        return ServerStats(self.world.sim_time, time.monotonic() - self._started,
                           self._readings, self._commands_applied, self._answered,
                           self._unanswered, self._late, list(LATENCY_EDGES),
                           list(self._latency))

    def _publish_odometry(self) -> None:
        self.outputs.publish_odometry(self.world)
        if self.ros2 is not None:
            self.ros2.publish_odometry(self.world)

    def _publish_clock(self, rtf: float) -> None:
        self.outputs.publish_clock(self.world.sim_time, rtf)
        if self.ros2 is not None:
            self.ros2.publish_clock(self.world.sim_time)

    # ------------------------------------------------------------------ world changes
    def spawn_static(self, robot_id: str, pose: Pose | None, seed: int) -> None:
        """A body made at start-up (``--spawn``) for a client that is not a wallsim robot
        (a ROS 2 node): the orphan rule skips it, and the cmd timeout still stops it.
        Without a pose: random in the map's start region."""
        region = None if pose is not None else self.world.map.start_region
        try:
            self.spawn_robot(SpawnRequest(robot_id, None, region, pose, seed), static=True)
        except (PlacementError, WallsimError, ValueError, zenoh.ZError) as exc:
            raise WallsimError("--spawn", f"{robot_id[:100]}: {exc}") from None

    def close(self) -> None:
        """Undeclare the ROS 2 face (its tokens leave the ROS graph at once)."""
        if self.ros2 is not None:
            self.ros2.close()
            self.ros2 = None

    def status(self) -> ServerStatus:
        faults = {robot_id: [SensorFault(f.sensor, f.kind, f.after, f.arg) for f in found]
                  for robot_id, found in self.world.faults_in_force().items()}
        return ServerStatus(self.world.map.name, self.world.robot_ids, self.world.sim_time,
                            self.options.realtime_factor, dict(self.rejected.counts), faults)

    def reset_world(self, seed: int | None) -> None:
        self.world.reset(seed)
        self._reset_clock = True
        log.info("reset: simulated time 0, seed %d", self.world.seed)

    def spawn_robot(self, request: SpawnRequest, key_robot: str | None = None,
                    static: bool = False) -> str:
        """Check a spawn request at the boundary, then make the body (ValueError or
        WallsimError says why not). ``key_robot``: the id of the key it came on
        (``P/robots/<id>/spawn``). A ``static`` body has no client: it is never taken for
        an orphan (bodies a server makes itself, e.g. for ROS-driven robots)."""
        static = static or request.static
        robot_id = key_id(request.id, key_robot)
        request_id = request.request_id
        if request_id is not None:
            if not (isinstance(request_id, str) and 0 < len(request_id) <= MAX_REQUEST_ID
                    and request_id.isprintable()):
                raise ValueError(f"request_id {echo(request_id)}: 1 to {MAX_REQUEST_ID} "
                                 "printable characters")
            made = self._made_for.get(request_id)
            if made is not None and made in self.world and robot_id in (None, made):
                log.info("spawn of %s asked again (request_id %s): the same body", made,
                         echo(request_id))
                return made  # a retry: the body this request made already
        if robot_id is None:
            robot_id = self._new_robot_id()
        if not keys.valid_robot_id(robot_id):
            raise ValueError(f"invalid robot id {echo(robot_id)}: use letters, digits, '_', "
                             "'-', '.', at most 64, not 'spawn', 'delete' or 'move'")
        description = request.description or self.default_description
        if request.description is not None:
            self._validate(description)
        bounds = self.world.map.bounds
        region = request.region
        if region is not None:
            region = clip_region(region, bounds)
        if request.pose is not None:
            check_pose(request.pose, bounds, "pose")
        check_seed(request.seed)
        if robot_id in self.world:
            raise ValueError(f"duplicate robot id {robot_id!r}")
        self.outputs.add_robot(robot_id, description)  # declared soon, between ticks
        try:
            if self.ros2 is not None:
                self.ros2.add_robot(robot_id, description)
            placement = self.world.spawn(robot_id, description, pose=request.pose,
                                         region=region, seed=request.seed)
        except Exception:
            self.outputs.remove_robot(robot_id)
            if self.ros2 is not None:
                self.ros2.remove_robot(robot_id)
            raise
        now = time.monotonic()
        self._spawned_at[robot_id] = now
        if request_id is not None:
            self._forget_request(self._made_for.get(request_id))  # its old body is gone
            self._made_for[request_id] = robot_id
            self._request_of[robot_id] = request_id
        if static:
            self.static.add(robot_id)
        elif robot_id not in self._tokens:
            self._untokened[robot_id] = now
        pose = placement.pose
        how = (f", default pose after {placement.tries} tries" if placement.fallback else "")
        log.info("spawned %s at (%.3f, %.3f, %.3f)%s, sim time %.3f s", robot_id, pose.x,
                 pose.y, pose.theta, how, self.world.sim_time)
        return robot_id

    def _validate(self, description: RobotDescription) -> None:
        """``validate_description`` for this world, remembered by the description's value:
        a storm or a fleet sends the same description again and again."""
        key = encode(description)
        if key in self._valid_descriptions:
            return
        validate_description(description, "description", max_rate=1.0 / self.world.tick_dt)
        if len(self._valid_descriptions) >= VALID_DESCRIPTIONS:
            self._valid_descriptions.clear()
        self._valid_descriptions[key] = None

    def _new_robot_id(self) -> str:
        while True:  # a counter that is never reused, skipping ids taken by name
            robot_id = f"robot{self._next_robot_number}"
            self._next_robot_number += 1
            if robot_id not in self.world:
                return robot_id

    def _forget_request(self, robot_id: str | None) -> None:
        request_id = self._request_of.pop(robot_id, None) if robot_id is not None else None
        if request_id is not None and self._made_for.get(request_id) == robot_id:
            del self._made_for[request_id]

    def remove_robot(self, robot_id: str, why: str) -> None:
        self.world.remove(robot_id)
        now = time.monotonic()
        deleted = self._deleted_at
        while deleted:  # oldest first: drop those past LATE_COMMANDS
            oldest, at = next(iter(deleted.items()))
            if now - at <= LATE_COMMANDS:
                break
            del deleted[oldest]
        deleted.pop(robot_id, None)
        deleted[robot_id] = now
        self._answers.pop(robot_id, None)
        self._awaiting.pop(robot_id, None)
        self._spawned_at.pop(robot_id, None)
        self._untokened.pop(robot_id, None)
        self.static.discard(robot_id)
        self._forget_request(robot_id)
        self.outputs.remove_robot(robot_id)
        if self.ros2 is not None:
            self.ros2.remove_robot(robot_id)
        log.info("deleted %s (%s)", robot_id, why)


# ---------------------------------------------------------------------- CLI
MAX_PAYLOAD = 64 * wire.MIB  # the largest --max-payload


def payload_limit(text: str) -> tuple[str | None, int]:
    """``--max-payload [KEY=]BYTES``: (the key's last chunk or None for every key, bytes)."""
    kind, sep, size = text.rpartition("=")
    if sep and kind not in wire.SERVER_LIMITS:
        raise argparse.ArgumentTypeError(f"expected KEY=BYTES with KEY one of "
                                         f"{', '.join(wire.SERVER_LIMITS)}, got {echo(kind, 40)}")
    return (kind or None), flags.integer(64, MAX_PAYLOAD)(size)


def limits_from_args(given: list[tuple[str | None, int]]) -> dict[str, wire.Limits]:
    limits = dict(wire.SERVER_LIMITS)
    for kind, size in given:  # in order: a later flag wins
        for name in ([kind] if kind else list(limits)):
            limits[name] = wire.Limits(size, limits[name].max_depth, limits[name].max_length)
    return limits


def add_arguments(parser) -> None:
    parser.add_argument("--map", required=True, type=flags.input_file, metavar="PATH",
                        help="vector or map_server map")
    parser.add_argument("--prefix", type=flags.prefix, default=keys.DEFAULT_PREFIX,
                        help="key prefix (default %(default)s)")
    parser.add_argument("--seed", type=flags.seed, default=0,
                        help="world seed, in [0, 2^63) (default %(default)s)")
    parser.add_argument("--realtime-factor", type=flags.number(0.001, 1000, zero=True),
                        default=1.0, metavar="F", help="simulated seconds per wall second, 0 "
                        "or in [0.001, 1000]; 0 = as fast as possible")
    parser.add_argument("--cmd-timeout", type=flags.number(0.001, 86400, zero=True, unit="s"),
                        default=0.5, metavar="S", help="simulated seconds without a command "
                        "before a robot stops, 0 or in [0.001, 86400]; 0 = never (default "
                        "%(default)s)")
    parser.add_argument("--physics-rate", type=flags.number(1, MAX_RATE, unit="Hz"),
                        default=50.0, metavar="HZ",
                        help=f"physics ticks per simulated second, in [1, {MAX_RATE:g}] "
                        "(default %(default)s)")
    parser.add_argument("--odom-rate", type=flags.number(0.1, MAX_RATE, unit="Hz"),
                        default=10.0, metavar="HZ", help="odometry per simulated second, "
                        f"in [0.1, {MAX_RATE:g}] (default %(default)s)")
    parser.add_argument("--description", type=flags.input_file, default=None, metavar="FILE",
                        help="the robot spawned when a request names none")
    parser.add_argument("--lockstep", action="store_true",
                        help="each sensor tick waits for every live robot's answer")
    parser.add_argument("--lockstep-timeout", type=flags.number(0.001, 3600, unit="s"),
                        default=1.0, metavar="S", help="wall seconds a robot may take to "
                        "answer, in [0.001, 3600] (default %(default)s)")
    parser.add_argument("--ghost-robots", action="store_true",
                        help="robots neither see nor block each other (as in STDR)")
    parser.add_argument("--fault", action="append", default=[],
                        metavar="ROBOT:SENSOR:KIND@T[:ARG]",
                        help="a sensor fault from T simulated seconds after the robot's spawn "
                        "(KIND silent, stuck, noisy@T:STD, dropout@T:P; ROBOT may be '*'); "
                        "repeatable")
    parser.add_argument("--orphan-grace", type=flags.number(0.1, 86400, zero=True, unit="s"),
                        default=5.0, metavar="S", help="wall seconds a body may go without its "
                        "client's liveliness token before it is deleted, 0 or in [0.1, 86400]; "
                        "0 = never (default %(default)s)")
    parser.add_argument("--max-payload", type=payload_limit, action="append", default=[],
                        metavar="[KEY=]BYTES", help="the largest payload accepted on every "
                        f"key, or on one ({', '.join(wire.SERVER_LIMITS)}), in [64, "
                        f"{MAX_PAYLOAD}] bytes; repeatable (defaults: docs/protocol.md)")
    parser.add_argument("--spawn", action="append", default=[], metavar="ID[@X,Y,THETA]",
                        help="a body made at start-up with no wallsim client (e.g. for a ROS 2 "
                        "node to drive); random in the map's start region without a pose; "
                        "repeatable")
    parser.add_argument("--ros2", action="store_true",
                        help="also speak ROS 2 (rmw_zenoh's wire format, Jazzy or newer): "
                        "each robot's sonars, odom, cmd_vel, /tf and /clock (docs/ros2.md)")
    parser.add_argument("--ros-domain-id", default=None, metavar="N",
                        help="the ROS 2 domain (default $ROS_DOMAIN_ID, else 0)")
    add_zenoh_arguments(parser, default_mode="router", default_listen=[DEFAULT_ENDPOINT])


def run(args) -> int:
    setup_logging()
    world_map: WorldMap = load_map(args.map)
    description = load_description(args.description, max_rate=args.physics_rate)
    faults = [parse_fault(text) for text in args.fault]
    spawns = [parse_spawn(text) for text in args.spawn]
    for robot_id, _ in spawns:
        if not keys.valid_robot_id(robot_id):
            raise WallsimError("--spawn", f"invalid robot id {echo(robot_id)}")
    if len({robot_id for robot_id, _ in spawns}) != len(spawns):
        raise WallsimError("--spawn", "the same robot id twice")
    ros2_domain = None
    if args.ros2:
        ros2_domain = (ros2.domain_id_from(args.ros_domain_id, "--ros-domain-id")
                       if args.ros_domain_id is not None else ros2.default_domain_id())
    elif args.ros_domain_id is not None:
        raise WallsimError("--ros-domain-id", "only means something with --ros2")
    world = World(world_map, physics_rate=args.physics_rate, seed=args.seed,
                  cmd_timeout=args.cmd_timeout or None, faults=faults,
                  robots_interact=not args.ghost_robots)
    options = ServerOptions(args.prefix, args.realtime_factor, args.odom_rate,
                            default_description=description, lockstep=args.lockstep,
                            lockstep_timeout=args.lockstep_timeout,
                            orphan_grace=args.orphan_grace,
                            limits=limits_from_args(args.max_payload), ros2_domain=ros2_domain)
    stop = stop_on_signals()
    with open_session(config_from_args(args)) as session:
        node = ServerNode(session, world, options)
        try:
            for i, (robot_id, pose) in enumerate(spawns):
                node.spawn_static(robot_id, None if pose is None else Pose(*pose),
                                  seed=(args.seed * 1000 + i) % 2**63)
            log.info("serving map %r (%d segments) on prefix %r, realtime factor %g%s%s",
                     world_map.name, len(world_map.segments), args.prefix,
                     args.realtime_factor, ", lockstep" if args.lockstep else "",
                     f", ROS 2 domain {ros2_domain}" if ros2_domain is not None else "")
            heap.freeze()  # modules, kernels, the map: no full pass walks them again
            node.run(stop)
        finally:
            node.close()
    log.info("stopped")
    return 0
