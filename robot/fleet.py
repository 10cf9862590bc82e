"""Robot clients over Zenoh: one, or a fleet of N in one process, on one session.

Each member is a full protocol client: its own body (a spawn query), its own keys
(``cmd_vel``, ``state``, its sonars' scan) and its own liveliness token, so a killed process
leaves no ghost. One loop serves every member. Zenoh callbacks only append what arrived to
an inbox (they run on Zenoh's own thread: ``indirect=False``, no Python thread per
subscriber); the loop decodes, and steps a member's ``Pilot`` once per sensor tick on the
newest readings. A member listens to ``P/robots/<id>/sonars``: one ``SonarScan`` a tick
with every reading that fell due, so there is no waiting for the other sonars of the tick
(and half the samples of one ``Range`` per sonar). Queries (spawn, re-spawn, delete) never
block the loop: their replies land in the inbox too.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass, field

import msgspec
import zenoh

from common import keys, wire
from common.errors import WallsimError
from common.logs import Rejections
from common.messages import (
    CommandBatch,
    DeleteRequest,
    Error,
    LaserScan,
    Range,
    Region,
    RobotCommand,
    RobotDescription,
    RobotState,
    SonarScan,
    Spawned,
    SpawnRequest,
    Twist,
    decode,
    encode,
)
from common.session import Stopped
from robot.controller import ControllerParams
from robot.laser_sectors import sector_readings
from robot.pilot import Pilot

log = logging.getLogger("wallsim.robot")

STATE_PERIOD = 1.0    # simulated s between state heartbeats
# A query ends with its reply; the timeout only bounds a server that is slow to answer (a
# cold one compiles its kernels at the first spawn), and a reply after it is lost.
SPAWN_QUERY_TIMEOUT = 5.0   # wall s for one spawn query
SPAWN_RETRY_PAUSE = 0.5     # wall s between spawn queries nobody answered
RESPAWN_QUERY_TIMEOUT = 5.0
DELETE_TIMEOUT = 1.0        # wall s for the deletes at exit, all members together
HOUSEKEEPING = 0.1          # wall s between checks for silent members
# A member still silent after its body was found present waits twice as long before it asks
# again, up to this: streams not declared yet, or a server too busy to send them, are not
# a lost body, and 2,000 silent members asking every 3 s were half a fleet's time.
PROBE_BACKOFF_MAX = 30.0    # wall s
# A few robots send each command at once (express: the lowest latency, what a lockstep run
# waits on); a bigger fleet lets Zenoh batch them: an express put cost 17 us against 3 us,
# and 250 robots' express puts were most of a fleet process's time.
EXPRESS_MAX = 8


class SpawnRefused(WallsimError):
    pass


@dataclass
class FleetOptions:
    prefix: str = keys.DEFAULT_PREFIX
    robot_ids: list[str | None] = field(default_factory=lambda: [None])  # None: server names it
    region: Region | None = None
    seeds: list[int | None] = field(default_factory=lambda: [None])
    spawn_timeout: float = 30.0
    respawn_after: float = 3.0  # wall s without a reading before asking for the body again


class Member:
    """One robot of the fleet: what it asked for, its body's id, its pilot and its streams."""

    def __init__(self, index: int, wanted_id: str | None, seed: int | None, pilot: Pilot):
        self.index, self.wanted_id, self.seed, self.pilot = index, wanted_id, seed, pilot
        self.robot_id: str | None = None
        # one name for every spawn this member asks for: a retry gets the same body back
        self.request_id = uuid.uuid4().hex
        self.latest: dict[str, Range] = {}
        self.entities: list = []            # keep every declared entity referenced
        self.cmd: zenoh.Publisher | None = None
        self.state_pub: zenoh.Publisher | None = None
        self.heard = time.monotonic()       # wall time of the last reading (or the spawn)
        self.last_stamp = -math.inf
        self.last_state: RobotState | None = None
        self.last_state_time = -math.inf
        self.asking = False                 # a spawn query is out
        self.present_probes = 0  # probes that found the body while it stayed silent
        self.unanswered = False  # a spawn went unanswered: the server may have made it late

    def forget(self) -> None:
        """A new world (reset or restarted server): start from nothing."""
        self.pilot.reset()
        self.latest.clear()
        self.last_stamp, self.last_state, self.last_state_time = -math.inf, None, -math.inf


class Fleet:
    """``count`` wall followers on one session; ``spawn_all``, then ``run``, then ``shutdown``."""

    def __init__(self, session: zenoh.Session, description: RobotDescription,
                 params: ControllerParams | None, options: FleetOptions):
        if len(options.seeds) != len(options.robot_ids):
            raise ValueError("one seed (or None) per robot")
        self.session, self.description, self.options = session, description, options
        self.prefix = options.prefix
        self.members = [Member(i, rid, seed, Pilot(description, params))
                        for i, (rid, seed) in enumerate(zip(options.robot_ids, options.seeds))]
        self.periods = self.members[0].pilot.readings.periods if self.members else {}
        self.rejected = Rejections(log)
        self._inbox: deque = deque()        # (kind, member, data) from Zenoh's threads
        self._wake = threading.Event()
        self._pending: set[int] = set()     # members with readings not yet acted on
        self.quiet = len(self.members) > 1  # a fleet logs each member's changes at DEBUG
        self.sonars = frozenset(self.periods)  # only these readings are kept
        # More than EXPRESS_MAX robots answer a tick in one CommandBatch on the fleet's own
        # key (P/fleets/<fleet>/commands): one put a loop turn instead of one a robot (the
        # puts were a quarter of a 250-robot fleet's time). Fewer keep per-robot cmd_vel.
        self.batch: list[RobotCommand] | None = None
        self._batch_pub = None
        if len(self.members) > EXPRESS_MAX:
            self.batch = []
            self._batch_pub = session.declare_publisher(
                keys.fleet_commands_key(self.prefix, uuid.uuid4().hex[:16]),
                congestion_control=zenoh.CongestionControl.BLOCK)
        # lasers whose sectors the controller reads as sonars (opt-in, robot/laser_sectors.py)
        self.lasers = {laser.name: laser for laser in description.lasers if laser.sectors}

    @property
    def robot_ids(self) -> list[str]:
        return [m.robot_id for m in self.members if m.robot_id is not None]

    # ------------------------------------------------------------------ queries
    def _ask_for_body(self, member: Member, timeout: float) -> None:
        """A spawn query that never blocks: its reply (or its absence) lands in the inbox."""
        robot_id = member.robot_id or member.wanted_id
        request = SpawnRequest(robot_id, self.description, self.options.region, None,
                               member.seed, request_id=member.request_id)
        answered = []

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                answered.append(True)
                self._post("spawned", member, reply.ok.payload.to_bytes())
            elif _server_error(reply.err.payload.to_bytes()) is not None:
                answered.append(True)
                self._post("refused", member, reply.err.payload.to_bytes())
            # else: Zenoh's own error (a timeout): no answer from the server

        def on_done() -> None:
            if not answered:
                self._post("unanswered", member, b"")

        member.asking = True
        # a robot with an id asks on its own key (which an ACL can allow it alone)
        key = (keys.robot_spawn_key(self.prefix, robot_id) if robot_id is not None
               else keys.spawn_key(self.prefix))
        self.session.get(key, zenoh.handlers.Callback(on_reply, on_done, indirect=False),
                         payload=encode(request), timeout=timeout)

    def _probe(self, member: Member) -> None:
        """Is the body still there? A read-only question (its description) first, so that
        a silence that was only load asks for nothing the server would have to refuse; no
        answer means a server that has forgotten the body: ask for it again."""
        answered = []

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                answered.append(True)

        def on_done() -> None:
            self._post("present" if answered else "absent", member, b"")

        member.asking = True
        self.session.get(keys.description_key(self.prefix, member.robot_id),
                         zenoh.handlers.Callback(on_reply, on_done, indirect=False),
                         timeout=RESPAWN_QUERY_TIMEOUT)

    def _post(self, kind: str, member: Member, data: bytes) -> None:
        self._inbox.append((kind, member, data))
        self._wake.set()

    def _on_scan(self, member: Member):
        return self._on_stream("scan", member, wire.CLIENT_LIMITS[SonarScan].max_bytes)

    def _on_laser(self, member: Member, laser):
        return self._on_stream("laser", member, wire.CLIENT_LIMITS[LaserScan].max_bytes,
                               laser)

    def _on_stream(self, kind: str, member: Member, limit: int, *extra):
        """A Zenoh callback that posts each sample of a member's stream to the inbox as
        (key, bytes, *extra); an oversized one by its size only (never copied)."""
        def callback(sample: zenoh.Sample) -> None:
            payload = sample.payload
            size = len(payload)
            self._inbox.append((kind, member, (str(sample.key_expr), payload.to_bytes()
                                               if size <= limit else size, *extra)))
            self._wake.set()
        return zenoh.handlers.Callback(callback, indirect=False)

    # ------------------------------------------------------------------ life cycle
    def spawn_all(self, stop: threading.Event) -> None:
        """Ask for every member's body at once; retry the unanswered until the timeout.
        A refusal stops the fleet (``SpawnRefused``): the bodies already made are deleted
        by ``shutdown``."""
        deadline = time.monotonic() + self.options.spawn_timeout
        waiting = {m.index for m in self.members}
        retry_at: dict[int, float] = {}
        for member in self.members:
            self._ask_for_body(member, SPAWN_QUERY_TIMEOUT)
        while waiting:
            if stop.is_set():
                raise Stopped()
            now = time.monotonic()
            for index, when in list(retry_at.items()):
                if when <= now:
                    del retry_at[index]
                    self._ask_for_body(self.members[index], SPAWN_QUERY_TIMEOUT)
            self._wake.wait(0.05)
            self._wake.clear()
            while self._inbox:
                kind, member, data = self._inbox.popleft()
                if member.index not in waiting:
                    self._handle(kind, member, data)
                elif kind == "spawned":
                    spawned = decode(data, Spawned)
                    self._attach(member, spawned.id)
                    waiting.discard(member.index)
                    if not self.quiet:
                        log.info("%s: spawned at (%.3f, %.3f, %.3f)", spawned.id,
                                 spawned.pose.x, spawned.pose.y, spawned.pose.theta)
                elif kind == "refused":
                    text = _error_text(data)
                    if member.unanswered and member.wanted_id and "duplicate" in text:
                        # our own earlier spawn, answered too late: the body is ours
                        self._attach(member, member.wanted_id)
                        waiting.discard(member.index)
                        log.info("%s: spawned (its first spawn's reply came late)",
                                 member.wanted_id)
                        continue
                    raise SpawnRefused("spawn", text)
                elif kind == "unanswered":
                    member.unanswered = True
                    if time.monotonic() > deadline:
                        raise WallsimError("spawn", f"no server answered on "
                                           f"{keys.spawn_key(self.prefix)} within "
                                           f"{self.options.spawn_timeout:g} s")
                    retry_at[member.index] = time.monotonic() + SPAWN_RETRY_PAUSE
        if self.quiet:
            log.info("fleet: %d robots spawned (%s ... %s)", len(self.members),
                     self.members[0].robot_id, self.members[-1].robot_id)

    def _attach(self, member: Member, robot_id: str) -> None:
        member.robot_id = robot_id
        member.asking = member.unanswered = False
        member.heard = time.monotonic()
        p, s = self.prefix, self.session
        # the token comes last: once the server sees it, this robot can hear its sonars
        block = zenoh.CongestionControl.BLOCK  # a lost answer would stall a lockstep tick
        member.cmd = s.declare_publisher(keys.cmd_vel_key(p, robot_id),
                                         express=len(self.members) <= EXPRESS_MAX,
                                         congestion_control=block)
        member.state_pub = s.declare_publisher(keys.state_key(p, robot_id),
                                               congestion_control=block)
        member.entities = [
            s.declare_subscriber(keys.sonars_key(p, robot_id), self._on_scan(member)),
            *[s.declare_subscriber(keys.scan_key(p, robot_id, name),
                                   self._on_laser(member, laser))
              for name, laser in self.lasers.items()],
            s.liveliness().declare_token(keys.alive_key(p, robot_id)),
        ]

    def run(self, stop: threading.Event) -> None:
        """Step each member on each new sensor tick until ``stop`` is set.

        A member silent for ``respawn_after`` seconds asks whether its body is still there
        (its description), and for a new one if not: a restarted server has forgotten it."""
        next_housekeeping = time.monotonic() + HOUSEKEEPING
        while not stop.is_set():
            wait = next_housekeeping - time.monotonic()
            if wait > 0 and not self._inbox:
                self._wake.wait(wait)
            self._wake.clear()
            self._drain()
            for index in sorted(self._pending):
                self._serve(self.members[index])
            self._pending.clear()
            if self.batch:
                self._batch_pub.put(encode(CommandBatch(self.batch)))
                self.batch = []
            now = time.monotonic()
            if now >= next_housekeeping:
                next_housekeeping = now + HOUSEKEEPING
                self._housekeeping(now)

    def _drain(self) -> None:
        while self._inbox:
            self._handle(*self._inbox.popleft())

    def _handle(self, kind: str, member: Member, data) -> None:
        """One arrival for an attached member: a reading, or a re-spawn query's outcome."""
        if kind in ("scan", "laser"):
            readings = (self._scan_readings(*data) if kind == "scan"
                        else self._laser_readings(*data))
            if readings is None:
                return
            member.latest.update(readings)
            member.heard = time.monotonic()
            member.present_probes = 0
            self._pending.add(member.index)
        elif kind == "present":
            member.asking = False
            member.present_probes += 1
            if member.unanswered:  # the re-spawn was made after all; its reply came late
                member.unanswered = False
                member.forget()
                log.info("%s: the server had lost the body: spawned again", member.robot_id)
        elif kind == "absent":
            try:
                self._ask_for_body(member, RESPAWN_QUERY_TIMEOUT)
            except zenoh.ZError:
                member.asking = False
        elif kind == "spawned":
            member.asking = False
            member.unanswered = False
            member.present_probes = 0
            spawned = decode(data, Spawned)
            member.forget()
            log.info("%s: the server had lost the body: spawned again at "
                     "(%.3f, %.3f, %.3f)", spawned.id, spawned.pose.x, spawned.pose.y,
                     spawned.pose.theta)
        else:  # refused (e.g. a duplicate: the server still has the body) or unanswered
            member.asking = False
            member.unanswered = kind == "unanswered"

    def _scan_readings(self, key: str, payload: bytes | int) -> dict[str, Range] | None:
        """The readings of a scan the controller may use: within the decoding limits
        (common/wire.py), a finite stamp, seq >= 0, as many ranges as names, and of those
        only this robot's sonars with a range that is not NaN. Anything else is dropped,
        counted (``bad_range``) and logged once in a while."""
        if isinstance(payload, int):
            self.rejected.count("bad_range", lambda: f"{wire.echo(key)}: payload of "
                                f"{payload} bytes")
            return None
        try:
            scan = wire.client_decode(payload, SonarScan)
        except (wire.PayloadRefused, msgspec.DecodeError) as exc:
            self.rejected.count("bad_range", lambda exc=exc: f"{wire.echo(key)}: {exc}")
            return None
        if (not math.isfinite(scan.stamp) or scan.seq < 0
                or len(scan.names) != len(scan.ranges)):
            self.rejected.count("bad_range", lambda: f"{wire.echo(key)}: a stamp that is not "
                                "finite, a negative seq or names and ranges that differ")
            return None
        readings = {}
        for name, value in zip(scan.names, scan.ranges):
            if name not in self.sonars or math.isnan(value):
                self.rejected.count("bad_range", lambda name=name: f"{wire.echo(key)}: "
                                    f"{wire.echo(name)} is not one of this robot's sonars, "
                                    "or its range is NaN")
                continue
            readings[name] = Range(scan.stamp, scan.seq, "", 0, 0.0, 0.0, 0.0, value)
        return readings

    def _laser_readings(self, key: str, payload: bytes | int,
                        laser) -> dict[str, Range] | None:
        """A laser scan reduced to its sectors' readings, if it is one of this laser's
        scans (within the limits, a finite stamp, seq >= 0, its ray count, no NaN);
        anything else is dropped and counted (``bad_range``)."""
        try:
            if isinstance(payload, int):
                raise wire.PayloadRefused("too_large", f"payload of {payload} bytes")
            scan = wire.client_decode(payload, LaserScan)
        except (wire.PayloadRefused, msgspec.DecodeError) as exc:
            self.rejected.count("bad_range", lambda exc=exc: f"{wire.echo(key)}: {exc}")
            return None
        ranges = scan.ranges
        if (not math.isfinite(scan.stamp) or scan.seq < 0 or len(ranges) != laser.rays
                or any(math.isnan(r) for r in ranges)):
            self.rejected.count("bad_range", lambda: f"{wire.echo(key)}: a stamp that is not "
                                f"finite, a negative seq, not {laser.rays} rays, or a NaN")
            return None
        # seq -1: a sector's reading names no sonar tick (lockstep answers the sonars')
        return {name: Range(stamp, -1, "", 0, 0.0, 0.0, 0.0, value)
                for name, stamp, value in sector_readings(laser, scan.stamp, ranges)}

    def _patience(self, member: Member) -> float:
        """Wall s of silence before a member asks whether its body is still there."""
        first = self.options.respawn_after
        return min(first * 2 ** min(member.present_probes, 16), max(first, PROBE_BACKOFF_MAX))

    def _housekeeping(self, now: float) -> None:
        for member in self.members:
            if (member.robot_id is not None and not member.asking
                    and now - member.heard > self._patience(member)):
                member.heard = now
                try:
                    self._probe(member)
                except zenoh.ZError:
                    member.asking = False

    def _serve(self, member: Member) -> None:
        """Step the member on its newest tick: a scan holds every reading that fell due at
        its tick, so there is nothing more to wait for (the in-process runner steps on the
        same readings at the same tick)."""
        snapshot = member.latest
        if not snapshot:
            return
        newest = max(r.stamp for r in snapshot.values())
        if newest <= member.last_stamp and not newest < member.last_stamp - 1.0:
            return
        self._step(member, snapshot, newest)

    def _step(self, member: Member, snapshot: dict[str, Range], stamp: float) -> None:
        if stamp < member.last_stamp - 1.0:  # the clock went back: a new world (reset server)
            log.info("%s: simulated time went back to %.2f s: starting again",
                     member.robot_id, stamp)
            readings = dict(snapshot)
            member.forget()
            member.latest.update(readings)
        member.last_stamp = stamp
        previous = member.pilot.state.behaviour
        command = member.pilot.step(stamp, ((name, r.stamp, r.range)
                                            for name, r in snapshot.items()))
        seq = max(r.seq for r in snapshot.values() if r.stamp == stamp)
        seq = seq if seq >= 0 else None
        if self.batch is not None:
            self.batch.append(RobotCommand(member.robot_id, command.linear, command.angular,
                                           seq))
        else:
            member.cmd.put(encode(Twist(command.linear, command.angular, seq)))
        state = state_message(member.pilot, stamp)
        if state.behaviour != previous:
            (log.debug if self.quiet else log.info)(
                "%s: %s -> %s (tracking %s, zone %s)", member.robot_id, previous,
                state.behaviour, state.tracked_sonar, state.zone)
        last = member.last_state
        changed = last is None or (state.behaviour, state.tracked_sonar, state.zone) \
            != (last.behaviour, last.tracked_sonar, last.zone)
        if changed or stamp - member.last_state_time >= STATE_PERIOD:
            member.state_pub.put(encode(state))
            member.last_state, member.last_state_time = state, stamp

    def shutdown(self) -> None:
        """Stop every body, delete them (all at once, within ``DELETE_TIMEOUT``), drop the
        tokens; quick enough for a 2 s exit. A body whose spawn reply had not been read yet
        (the fleet stopped mid-spawn) is deleted too: it would be an orphan otherwise."""
        attached = [m for m in self.members if m.robot_id is not None and m.cmd is not None]
        for member in attached:
            try:
                member.cmd.put(encode(Twist(0.0, 0.0)))
            except zenoh.ZError as exc:
                log.warning("%s: could not stop the body: %s", member.robot_id, exc)
        doomed = [m.robot_id for m in attached] + self._unread_bodies(DELETE_TIMEOUT)
        outstanding = threading.Semaphore(0)
        for robot_id in doomed:
            try:
                self.session.get(keys.robot_delete_key(self.prefix, robot_id),
                                 zenoh.handlers.Callback(lambda reply: None,
                                                         outstanding.release, indirect=False),
                                 payload=encode(DeleteRequest(robot_id)),
                                 timeout=DELETE_TIMEOUT)
            except zenoh.ZError as exc:
                log.warning("%s: could not delete the body: %s", robot_id, exc)
                outstanding.release()
        deadline = time.monotonic() + DELETE_TIMEOUT + 0.5
        for _ in doomed:
            if not outstanding.acquire(timeout=max(0.0, deadline - time.monotonic())):
                break
        for member in self.members:
            for entity in member.entities:
                entity.undeclare()
            member.entities = []
        if self._batch_pub is not None:
            self._batch_pub.undeclare()
            self._batch_pub = None

    def _unread_bodies(self, wait: float) -> list[str]:
        """The ids of bodies made for members not attached yet: the spawn replies already in
        the inbox, and those of spawn queries still out (waited for, at most ``wait`` s)."""
        made: list[str] = []
        deadline = time.monotonic() + wait
        while True:
            while self._inbox:
                kind, member, data = self._inbox.popleft()
                if member.cmd is not None:
                    continue  # attached: deleted by its id anyway
                if kind in ("spawned", "refused", "unanswered"):
                    member.asking = False
                if kind == "spawned":
                    try:
                        made.append(decode(data, Spawned).id)
                    except msgspec.DecodeError as exc:
                        log.warning("a spawn reply could not be read: %s", exc)
            out = any(m.asking and m.cmd is None for m in self.members)
            left = deadline - time.monotonic()
            if not out or left <= 0:
                return made
            self._wake.wait(min(0.05, left))
            self._wake.clear()


def state_message(pilot: Pilot, stamp: float) -> RobotState:
    state = pilot.state
    return RobotState(stamp, state.behaviour, state.tracked,
                      state.zone.value if state.zone else None, state.mode.value)


def _server_error(payload: bytes) -> str | None:
    """The server's refusal (an ``Error`` message), or None for Zenoh's own error replies
    (e.g. "Timeout": the query ended with no answer from the server)."""
    try:
        return decode(payload, Error).error[:200]
    except msgspec.DecodeError:
        return None


def _error_text(payload: bytes) -> str:
    try:
        return decode(payload, Error).error[:200]
    except msgspec.DecodeError:
        return payload[:200].decode("utf-8", "replace")
