"""The server's queryables: map, status, descriptions, reset, spawn, delete, move, faults.

Read-only queries (map, status, descriptions) are answered when the loop polls. Queries that
change the world (spawn, delete, move, reset: on the shared keys and on each robot's own
``P/robots/<id>/spawn|delete|move``; a robot's sensor faults on ``P/robots/<id>/faults``)
are queued in arrival order and applied between ticks within the node's budget
(``ServerNode.apply_changes``), so that a storm of them never stalls the clock. Each handler
decodes its request within the decoding limits (common/wire.py), asks the node for the
change and answers: a reply on the queried key, or an error reply (``Error``) that is also
counted by reason. A handler that raises is counted as ``internal_error`` and answered with
an error reply: a query never takes the server down.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING

import msgspec
import zenoh

from common import keys, wire
from common.errors import WallsimError
from common.messages import (
    DeleteRequest,
    Error,
    FaultsRequest,
    MapInfo,
    MoveRequest,
    Pose,
    Region,
    ResetRequest,
    RobotFaults,
    SensorFault,
    Spawned,
    SpawnRequest,
    decode,
    encode,
)
from common.wire import echo
from server.engine import PlacementError
from server.faults import make_fault

if TYPE_CHECKING:
    from server.node import ServerNode

log = logging.getLogger("wallsim.server")

SEED_LIMIT = 2**63
PASSED_BYTES = 4096     # payloads this small that passed the limits are remembered...
PASSED_PAYLOADS = 256   # ... this many at most (a storm repeats one spawn's bytes)
MAX_PENDING = 10_000  # world changes queued at most; more are refused at once (``busy``)


class OwnDelete(msgspec.Struct):
    """A delete on ``P/robots/<id>/delete``: the id may be left out (the key names it)."""

    id: str | None = None


class OwnMove(msgspec.Struct):
    """A move on ``P/robots/<id>/move``: the id may be left out (the key names it)."""

    pose: Pose
    id: str | None = None


# ---------------------------------------------------------------------- pure checks
def check_pose(pose: Pose, bounds, field: str) -> Pose:
    """A pose that is finite and inside the map's bounds, or ValueError naming the field."""
    if not all(map(math.isfinite, (pose.x, pose.y, pose.theta))):
        raise ValueError(f"{field}: x, y and theta must be finite")
    xmin, ymin, xmax, ymax = bounds
    if not (xmin <= pose.x <= xmax and ymin <= pose.y <= ymax):
        raise ValueError(f"{field}: ({pose.x:.6g}, {pose.y:.6g}) is outside the map "
                         f"[{xmin:g}, {ymin:g}, {xmax:g}, {ymax:g}]")
    return pose


def clip_region(region: Region, bounds) -> Region:
    """A finite region clipped to the map's bounds (each pair sorted); ValueError if it is
    not finite or lies wholly outside the map."""
    values = (*region.x, *region.y)
    if not all(map(math.isfinite, values)):
        raise ValueError("region: limits must be finite")
    xmin, ymin, xmax, ymax = bounds
    (x0, x1), (y0, y1) = sorted(region.x), sorted(region.y)
    x0, x1, y0, y1 = max(x0, xmin), min(x1, xmax), max(y0, ymin), min(y1, ymax)
    if x0 > x1 or y0 > y1:
        raise ValueError(f"region: x {region.x[0]:.6g}..{region.x[1]:.6g}, y "
                         f"{region.y[0]:.6g}..{region.y[1]:.6g} lies outside the map "
                         f"[{xmin:g}, {ymin:g}, {xmax:g}, {ymax:g}]")
    return Region((x0, x1), (y0, y1))


def check_seed(seed: int | None, field: str = "seed") -> int | None:
    if seed is not None and not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"{field}: expected an integer in [0, 2^63), got {echo(seed, 30)}")
    return seed


def key_id(asked_id: str | None, key_robot: str | None) -> str | None:
    """The robot a request is about: the key's id, which a payload's id must match."""
    if key_robot is None:
        return asked_id
    if asked_id is not None and asked_id != key_robot:
        raise ValueError(f"the id in the key ({key_robot}) and in the payload "
                         f"({echo(asked_id)}) differ")
    return key_robot


class Requests:
    """The queryables, bound to a node. ``limits`` maps each key's last chunk (``spawn``,
    ``map``, ...) to its decoding limits."""

    def __init__(self, node: ServerNode, limits: dict[str, wire.Limits]):
        self.node = node
        self.limits = limits
        # small payloads that passed wire.check, by kind (each kind has its own limits)
        self._passed: dict[tuple[str, bytes], None] = {}
        self.prefix = p = node.prefix
        session = node.session
        world = node.world
        fifo = zenoh.handlers.FifoChannel

        def declare(key: str, depth: int):
            return session.declare_queryable(key, fifo(depth))

        # (queryable, handler, kind): answered at once
        self.read_only = [
            (declare(keys.map_key(p), 256), self._on_map, "map"),
            (declare(keys.status_key(p), 256), self._on_status, "status"),
            (declare(keys.stats_key(p), 256), self._on_stats, "stats"),
            (declare(keys.any_robot(p, "description"), 1024), self._on_description,
             "description"),
        ]
        # (queryable, handler, kind, exact key; None: P/robots/<id>/<kind>): queued
        self.changes = [
            (declare(keys.spawn_key(p), 1024), self._on_spawn, "spawn", keys.spawn_key(p)),
            (declare(keys.delete_key(p), 1024), self._on_delete, "delete",
             keys.delete_key(p)),
            (declare(keys.move_key(p), 1024), self._on_move, "move", keys.move_key(p)),
            (declare(keys.reset_key(p), 64), self._on_reset, "reset", keys.reset_key(p)),
            *[(declare(keys.any_robot(p, kind), 1024), handler, kind, None)
              for kind, handler in (("spawn", self._on_spawn), ("delete", self._on_delete),
                                    ("move", self._on_move), ("faults", self._on_faults))],
        ]
        self._map_reply = encode(MapInfo(world.map.name, tuple(world.map.bounds),
                                         [tuple(s) for s in world.map.segments.tolist()]))

    def poll(self) -> None:
        """Answer the read-only queries; queue the world changes (``node.changes``)."""
        for queryable, handler, kind in self.read_only:
            while (query := queryable.try_recv()) is not None:
                self.answer(query, handler, kind, str(query.key_expr), None)
        node = self.node
        for queryable, handler, kind, exact in self.changes:
            while (query := queryable.try_recv()) is not None:
                asked = str(query.key_expr)
                robot_id = None
                if exact is None:
                    robot_id = keys.request_id_of(asked, self.prefix, kind)
                if (asked != exact) if exact is not None else robot_id is None:
                    with query:
                        self._refuse(query, "bad_query", f"{echo(asked)}: name "
                                     f"{exact or keys.any_robot(self.prefix, kind)} exactly, "
                                     "with a valid id and without wildcards")
                    continue
                if len(node.changes) >= MAX_PENDING:
                    with query:
                        self._refuse(query, "busy", f"{len(node.changes)} world changes are "
                                     "queued already: try again later")
                    continue
                node.changes.append((self.answer, (query, handler, kind, asked, robot_id)))
                node.requested = time.monotonic()

    def answer(self, query: zenoh.Query, handler, kind: str, key: str,
               robot_id: str | None) -> None:
        """Run one handler and finish the query, whatever it raises."""
        with query:
            try:
                handler(query, key, kind, robot_id)
            except Exception as exc:  # a bug must cost one query, never the server
                self.node.internal_error(f"{kind} query on {echo(key)}", exc)
                try:
                    query.reply_err(encode(Error("internal error (the server's log says "
                                                 "more)")))
                except zenoh.ZError:
                    pass

    # Replies go out on the queried key (for the read-only queryables, their own key, so
    # that a wildcard query gets one distinct reply per queryable).
    def _on_map(self, query: zenoh.Query, key: str, kind: str, _id) -> None:
        if self._payload(query, kind) is not None:
            query.reply(keys.map_key(self.prefix), self._map_reply)

    def _on_status(self, query: zenoh.Query, key: str, kind: str, _id) -> None:
        if self._payload(query, kind) is not None:
            query.reply(keys.status_key(self.prefix), encode(self.node.status()))

    def _on_stats(self, query: zenoh.Query, key: str, kind: str, _id) -> None:
        if self._payload(query, kind) is not None:
            query.reply(keys.stats_key(self.prefix), encode(self.node.stats()))

    def _on_description(self, query: zenoh.Query, key: str, kind: str, _id) -> None:
        """``P/robots/<id>/description``: one reply per robot the query's key names."""
        if self._payload(query, kind) is None:
            return
        world = self.node.world
        robot_id = keys.robot_id_of(key, self.prefix)
        if keys.valid_robot_id(robot_id or "") and key == keys.description_key(self.prefix,
                                                                                 robot_id):
            if robot_id in world:  # an exact key: no need to look at every robot
                query.reply(key, encode(world.description(robot_id)))
            return
        asked = zenoh.KeyExpr(key)
        for robot_id in world.robot_ids:
            robot_key = keys.description_key(self.prefix, robot_id)
            if asked.intersects(zenoh.KeyExpr(robot_key)):
                query.reply(robot_key, encode(world.description(robot_id)))

    def _on_faults(self, query: zenoh.Query, key: str, kind: str, robot_id: str) -> None:
        """``P/robots/<id>/faults``: a ``FaultsRequest`` with ``faults`` replaces the robot's
        run-time faults; an empty payload (or ``faults`` null) only asks. The reply is the
        faults in force (``RobotFaults``)."""
        request = self._decode_query(query, kind, FaultsRequest, empty_ok=True)
        if request is None:
            return
        world = self.node.world
        if robot_id not in world:
            self._refuse(query, "faults", f"unknown robot id {echo(robot_id)}")
            return
        if request.faults is not None:
            sensors = {sensor.name for sensor in world.description(robot_id).sensors}
            try:
                faults = [make_fault(robot_id, f.sensor, f.kind, f.at, f.arg, source=key)
                          for f in request.faults]
                for fault in faults:
                    if fault.sensor not in sensors:
                        raise WallsimError(key, f"{robot_id} has no sensor "
                                           f"{echo(fault.sensor)}")
            except WallsimError as exc:
                self._refuse(query, "faults", str(exc))
                return
            world.set_faults(robot_id, faults)
            log.info("faults of %s: %s", robot_id, ", ".join(f.text for f in faults) or "none")
        faults = [SensorFault(f.sensor, f.kind, f.after, f.arg)
                  for f in world.reading_faults.of(robot_id)]
        query.reply(key, encode(RobotFaults(robot_id, faults)))

    def _on_reset(self, query: zenoh.Query, key: str, kind: str, _id) -> None:
        request = self._decode_query(query, kind, ResetRequest, empty_ok=True)
        if request is None:
            return
        node = self.node
        if len(node.world):
            self._refuse(query, "reset", f"delete the {len(node.world)} robots first")
            return
        try:
            check_seed(request.seed)
        except ValueError as exc:
            self._refuse(query, "reset", str(exc))
            return
        node.reset_world(request.seed)
        query.reply(key, encode(node.status()))

    def _on_spawn(self, query: zenoh.Query, key: str, kind: str, key_robot) -> None:
        request = self._decode_query(query, kind, SpawnRequest, empty_ok=True)
        if request is None:
            return
        try:
            robot_id = self.node.spawn_robot(request, key_robot)
        except (PlacementError, WallsimError, ValueError, zenoh.ZError) as exc:
            self._refuse(query, "spawn", str(exc))
            return
        world = self.node.world
        query.reply(key, encode(Spawned(robot_id, world.pose(robot_id), world.sim_time)))

    def _on_delete(self, query: zenoh.Query, key: str, kind: str, key_robot) -> None:
        own = key_robot is not None
        request = self._decode_query(query, kind, OwnDelete if own else DeleteRequest,
                                     empty_ok=own)
        if request is None:
            return
        try:
            robot_id = key_id(request.id, key_robot)
        except ValueError as exc:
            self._refuse(query, "delete", str(exc))
            return
        if robot_id not in self.node.world:
            self._refuse(query, "delete", f"unknown robot id {echo(robot_id)}")
            return
        self.node.remove_robot(robot_id, "deleted on request")
        query.reply(key, encode(DeleteRequest(robot_id)))

    def _on_move(self, query: zenoh.Query, key: str, kind: str, key_robot) -> None:
        own = key_robot is not None
        request = self._decode_query(query, kind, OwnMove if own else MoveRequest)
        if request is None:
            return
        world = self.node.world
        try:
            robot_id = key_id(request.id, key_robot)
            if robot_id not in world:
                raise ValueError(f"unknown robot id {echo(robot_id)}")
            world.move(robot_id, check_pose(request.pose, world.map.bounds, "pose"))
        except ValueError as exc:  # PlacementError is one
            self._refuse(query, "move", str(exc))
            return
        pose = world.pose(robot_id)
        log.info("moved %s to (%.3f, %.3f, %.3f)", robot_id, pose.x, pose.y, pose.theta)
        query.reply(key, encode(Spawned(robot_id, pose, world.sim_time)))

    # ------------------------------------------------------------------ helpers
    def _payload(self, query: zenoh.Query, kind: str) -> bytes | None:
        """The query's payload within its limits (b"" for none); None once refused."""
        payload = query.payload
        if payload is None:
            return b""
        limits = self.limits[kind]
        try:
            if len(payload) > limits.max_bytes:  # before copying it out of Zenoh
                raise wire.PayloadRefused("too_large", f"payload of {len(payload)} bytes, "
                                          f"more than {limits.max_bytes}")
            data = payload.to_bytes()
            small = len(data) <= PASSED_BYTES
            if not (small and (kind, data) in self._passed):
                wire.check(data, limits)
                if small:  # a storm sends the same bytes again and again
                    if len(self._passed) >= PASSED_PAYLOADS:
                        self._passed.clear()
                    self._passed[kind, data] = None
        except wire.PayloadRefused as exc:
            self._refuse(query, exc.reason, f"{echo(str(query.key_expr))}: {exc}")
            return None
        return data

    def _decode_query(self, query: zenoh.Query, kind: str, message: type,
                      empty_ok: bool = False):
        data = self._payload(query, kind)
        if data is None:
            return None
        if not data and empty_ok:
            return message()
        try:
            return decode(data, message)  # _payload has scanned it within the limits
        except RecursionError:
            self._refuse(query, "too_deep", f"{echo(str(query.key_expr))}: nested too deeply")
        except msgspec.DecodeError as exc:
            self._refuse(query, "bad_query", f"{echo(str(query.key_expr))}: invalid payload: "
                         f"{exc}")
        return None

    def _refuse(self, query: zenoh.Query, reason: str, message: str) -> None:
        message = wire.clip(message)
        self.node.rejected.count(reason, message)
        query.reply_err(encode(Error(message)))
