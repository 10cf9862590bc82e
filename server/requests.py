"""The server's queryables: map, status, descriptions, reset, spawn, delete and move.

Each handler decodes its request, asks the node for the change, and answers: a reply on the
queryable's own key, or an error reply (``Error``) that is also counted by reason.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import msgspec
import zenoh

from common import keys
from common.errors import WallsimError
from common.messages import (
    DeleteRequest,
    Error,
    FaultsRequest,
    MapInfo,
    MoveRequest,
    ResetRequest,
    RobotFaults,
    SensorFault,
    Spawned,
    SpawnRequest,
    decode,
    encode,
)
from server.engine import PlacementError
from server.faults import make_fault

if TYPE_CHECKING:
    from server.node import ServerNode

log = logging.getLogger("wallsim.server")


class Requests:
    """The handlers, bound to a node; ``queryables`` maps each key to (queryable, handler)."""

    def __init__(self, node: ServerNode):
        self.node = node
        self.prefix = p = node.prefix
        session = node.session
        world = node.world
        fifo = zenoh.handlers.FifoChannel
        self.queryables = {
            keys.map_key(p): (session.declare_queryable(keys.map_key(p), fifo(256)),
                              self._on_map),
            keys.spawn_key(p): (session.declare_queryable(keys.spawn_key(p), fifo(1024)),
                                self._on_spawn),
            keys.delete_key(p): (session.declare_queryable(keys.delete_key(p), fifo(1024)),
                                 self._on_delete),
            keys.move_key(p): (session.declare_queryable(keys.move_key(p), fifo(1024)),
                               self._on_move),
            keys.status_key(p): (session.declare_queryable(keys.status_key(p), fifo(256)),
                                 self._on_status),
            keys.reset_key(p): (session.declare_queryable(keys.reset_key(p), fifo(64)),
                                self._on_reset),
        }
        self._descriptions = session.declare_queryable(keys.any_robot(p, "description"),
                                                       fifo(1024))
        self._faults = session.declare_queryable(keys.any_robot(p, "faults"), fifo(256))
        self._map_reply = encode(MapInfo(world.map.name, tuple(world.map.bounds),
                                         [tuple(s) for s in world.map.segments.tolist()]))

    def poll(self) -> None:
        """Answer every query that arrived since the last call."""
        for key, (queryable, handler) in self.queryables.items():
            while (query := queryable.try_recv()) is not None:
                with query:
                    handler(query, key)
        while (query := self._descriptions.try_recv()) is not None:
            with query:
                self._on_description(query)
        while (query := self._faults.try_recv()) is not None:
            with query:
                self._on_faults(query)

    # Replies go out on the queryable's own key, so that a wildcard query gets one distinct
    # reply per queryable; requests that change the world must name their key exactly.
    def _on_map(self, query: zenoh.Query, key: str) -> None:
        query.reply(key, self._map_reply)

    def _on_status(self, query: zenoh.Query, key: str) -> None:
        query.reply(key, encode(self.node.status()))

    def _on_description(self, query: zenoh.Query) -> None:
        """``P/robots/<id>/description``: one reply per robot the query's key names."""
        asked = zenoh.KeyExpr(str(query.key_expr))
        for robot_id in self.node.world.robot_ids:
            key = keys.description_key(self.prefix, robot_id)
            if asked.intersects(zenoh.KeyExpr(key)):
                query.reply(key, encode(self.node.world.description(robot_id)))

    def _on_faults(self, query: zenoh.Query) -> None:
        """``P/robots/<id>/faults``: with ``faults``, replace the robot's run-time faults
        (exact key only); without, reply with those in force (one reply per robot named)."""
        asked = str(query.key_expr)
        payload = query.payload
        data = payload.to_bytes() if payload is not None else b""
        try:
            request = decode(data, FaultsRequest) if data else FaultsRequest()
        except msgspec.DecodeError as exc:
            self._refuse(query, "bad_query", f"{asked}: invalid payload: {exc}")
            return
        world = self.node.world
        if request.faults is not None:
            robot_id = keys.robot_id_of(asked, self.prefix)
            if asked != keys.faults_key(self.prefix, robot_id or ""):
                self._refuse(query, "bad_query", f"{asked}: name one robot's faults key "
                             "exactly, without wildcards")
                return
            if robot_id not in world:
                self._refuse(query, "faults", f"unknown robot id {robot_id!r}")
                return
            sensors = {sensor.name for sensor in world.description(robot_id).sensors}
            try:
                faults = [make_fault(robot_id, f.sensor, f.kind, f.at, f.arg, source=asked)
                          for f in request.faults]
                for fault in faults:
                    if fault.sensor not in sensors:
                        raise WallsimError(asked, f"{robot_id} has no sensor {fault.sensor!r}")
            except WallsimError as exc:
                self._refuse(query, "faults", str(exc))
                return
            world.set_faults(robot_id, faults)
            log.info("faults of %s: %s", robot_id, ", ".join(f.text for f in faults) or "none")
        pattern = zenoh.KeyExpr(asked)
        for robot_id in world.robot_ids:
            key = keys.faults_key(self.prefix, robot_id)
            if pattern.intersects(zenoh.KeyExpr(key)):
                faults = [SensorFault(f.sensor, f.kind, f.after, f.arg)
                          for f in world.reading_faults.of(robot_id)]
                query.reply(key, encode(RobotFaults(robot_id, faults)))

    def _on_reset(self, query: zenoh.Query, key: str) -> None:
        request = self._decode_query(query, key, ResetRequest, empty_ok=True)
        if request is None:
            return
        if len(self.node.world):
            self._refuse(query, "reset", f"delete the {len(self.node.world)} robots first")
            return
        if request.seed is not None and not 0 <= request.seed < 2**63:
            self._refuse(query, "reset", "seed: expected an integer in [0, 2^63)")
            return
        self.node.world.reset(request.seed)
        self.node._reset_clock = True
        log.info("reset: simulated time 0, seed %d", self.node.world.seed)
        query.reply(key, encode(self.node.status()))

    def _on_spawn(self, query: zenoh.Query, key: str) -> None:
        request = self._decode_query(query, key, SpawnRequest, empty_ok=True)
        if request is None:
            return
        try:
            robot_id = self.node.spawn_robot(request)
        except (PlacementError, WallsimError, ValueError, zenoh.ZError) as exc:
            self._refuse(query, "spawn", str(exc))
            return
        query.reply(key, encode(Spawned(robot_id, self.node.world.pose(robot_id),
                                        self.node.world.sim_time)))

    def _on_delete(self, query: zenoh.Query, key: str) -> None:
        request = self._decode_query(query, key, DeleteRequest)
        if request is None:
            return
        if request.id not in self.node.world:
            self._refuse(query, "delete", f"unknown robot id {request.id!r}")
            return
        self.node.remove_robot(request.id, "deleted on request")
        query.reply(key, encode(DeleteRequest(request.id)))

    def _on_move(self, query: zenoh.Query, key: str) -> None:
        request = self._decode_query(query, key, MoveRequest)
        if request is None:
            return
        try:
            self.node.world.move(request.id, request.pose)
        except PlacementError as exc:
            self._refuse(query, "move", str(exc))
            return
        pose = self.node.world.pose(request.id)
        log.info("moved %s to (%.3f, %.3f, %.3f)", request.id, pose.x, pose.y, pose.theta)
        query.reply(key, encode(Spawned(request.id, pose, self.node.world.sim_time)))

    # ------------------------------------------------------------------ helpers
    def _decode_query(self, query: zenoh.Query, key: str, kind: type, empty_ok: bool = False):
        if str(query.key_expr) != key:
            self._refuse(query, "bad_query", f"{query.key_expr}: name {key} exactly, "
                         "without wildcards")
            return None
        payload = query.payload
        data = payload.to_bytes() if payload is not None else b""
        if not data and empty_ok:
            return kind()
        try:
            return decode(data, kind)
        except msgspec.DecodeError as exc:
            self._refuse(query, "bad_query", f"{query.key_expr}: invalid payload: {exc}")
            return None

    def _refuse(self, query: zenoh.Query, reason: str, message: str) -> None:
        self.node.rejected.count(reason, message)
        query.reply_err(encode(Error(message)))
