"""The viewer's Zenoh side: a session opened (and retried) in the background, the streams
fed into the Scene, a status poll, and the spawn/delete requests the page makes.

Used by the live viewer (viewer/node.py) and by ``--snapshot`` (viewer/snapshot.py).
"""

from __future__ import annotations

import math
import threading
import time

import msgspec
import zenoh

from common import keys, wire
from common.messages import (Clock, Collision, DeleteRequest, Error, LaserScan, MapInfo,
                             Odometry, Pose, Range, RobotDescription, RobotState, ServerStatus,
                             Spawned, SpawnRequest, encode)
from common.session import Stopped, open_session
from viewer.scene import Scene

STATUS_PERIOD = 1.0     # s between status queries
QUERY_TIMEOUT = 1.0     # s for status, map and description queries
ACTION_TIMEOUT = 3.0    # s for spawn and delete on behalf of the page
EXACT_DESCRIPTIONS = 8  # more new robots than this: one wildcard description query


def _within_limits(scene: Scene, kind: type, payload: zenoh.ZBytes) -> bytes | None:
    """The payload's bytes if it is within the decoding limits for ``kind`` (common/wire.py);
    otherwise None, counted as a bad payload. A payload too big is never copied."""
    limits = wire.CLIENT_LIMITS[kind]
    if len(payload) > limits.max_bytes:
        scene._bad()
        return None
    data = payload.to_bytes()
    try:
        wire.check(data, limits)
    except wire.PayloadRefused:
        scene._bad()
        return None
    return data


def _guard(scene: Scene, kind: type, handler):
    """A Zenoh callback: the handler on a payload within limits, and any surprise counted
    as a bad payload."""
    def callback(sample: zenoh.Sample) -> None:
        try:
            data = _within_limits(scene, kind, sample.payload)
            if data is not None:
                handler(str(sample.key_expr), data)
        except Exception:  # never let one sample take the callback thread down
            scene._bad()
    return callback


class ZenohLink:
    """The viewer's Zenoh session: opened (and retried) in the background, closed on exit."""

    def __init__(self, config: zenoh.Config, scene: Scene, prefix: str,
                 status_period: float = STATUS_PERIOD, notice=None):
        self.config, self.scene, self.prefix = config, scene, prefix
        self.status_period = status_period
        self.notice = notice
        self.session: zenoh.Session | None = None
        self.opened = threading.Event()
        self.stop = threading.Event()
        self.poke = threading.Event()   # poll again now (after a spawn or delete)
        self._lock = threading.Lock()
        self._subscribers: list = []
        self._thread = threading.Thread(target=self._run, name="wallsim-view-zenoh",
                                        daemon=True)

    def start(self) -> None:
        self._thread.start()

    def shutdown(self, timeout: float = 3.0) -> None:
        self.stop.set()
        self.poke.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self._close()  # also when the thread is stuck: the session must be closed

    # ------------------------------------------------------------------ the worker
    def _run(self) -> None:
        try:
            session = self._open()
            if session is None:
                return
            self._declare(session)
            self.opened.set()
            complained = -math.inf
            while not self.stop.is_set():
                started = time.monotonic()
                try:
                    self.tick(session)
                except Exception as exc:  # a closed session, or a surprise: keep going
                    if self.stop.is_set():
                        break
                    if self.notice and started - complained > 10.0:
                        self.notice(f"Zenoh worker: {type(exc).__name__}: {exc}")
                        complained = started
                self.poke.wait(max(0.0, started + self.status_period - time.monotonic()))
                self.poke.clear()
        finally:
            self._close()

    def _open(self) -> zenoh.Session | None:
        told = []

        def retrying(reason: str) -> None:
            told.append(reason)
            if self.notice:
                self.notice(f"no Zenoh router to connect to yet ({reason}); retrying")

        try:
            session = open_session(self.config, retry_for=math.inf, stop=self.stop,
                                   on_retry=retrying)
        except Stopped:
            return None
        with self._lock:
            if self.stop.is_set():
                session.close()
                return None
            self.session = session
        if told and self.notice:
            self.notice("connected")
        return session

    def _close(self) -> None:
        with self._lock:
            session, self.session = self.session, None
            subscribers, self._subscribers = self._subscribers, []
        if session is not None:
            subscribers.clear()
            try:
                session.close()
            except zenoh.ZError:
                pass

    def _declare(self, session: zenoh.Session) -> None:
        scene, p = self.scene, self.prefix

        def robot(handler):
            return lambda key, data: handler(keys.robot_id_of(key, p), data)

        def sonar(key, data):
            scene.on_sonar(keys.robot_id_of(key, p), key.rsplit("/", 1)[-1], data)

        def scan(key, data):
            scene.on_scan(keys.robot_id_of(key, p), key.rsplit("/", 1)[-1], data)

        streams = [
            (keys.any_robot(p, "odom"), Odometry, robot(scene.on_odom)),
            (keys.any_robot(p, "sonar/*"), Range, sonar),
            (keys.any_robot(p, "scan/*"), LaserScan, scan),
            (keys.any_robot(p, "state"), RobotState, robot(scene.on_state)),
            (keys.any_robot(p, "collision"), Collision, robot(scene.on_collision)),
            (keys.clock_key(p), Clock, lambda key, data: scene.on_clock(data)),
        ]
        self._subscribers = [session.declare_subscriber(key, _guard(scene, kind, handler))
                             for key, kind, handler in streams]

    def tick(self, session: zenoh.Session) -> None:
        """One status poll; the map and descriptions when they are wanted."""
        scene, p = self.scene, self.prefix
        sent = time.monotonic()
        for reply in session.get(keys.status_key(p), timeout=QUERY_TIMEOUT):
            if reply.ok is not None:
                data = _within_limits(scene, ServerStatus, reply.ok.payload)
                if data is not None:
                    scene.apply_status(data, sent)
                break
        scene.server_down_check()
        if scene.need_map or scene.map is None:
            for reply in session.get(keys.map_key(p), timeout=QUERY_TIMEOUT):
                if reply.ok is None:
                    continue
                data = _within_limits(scene, MapInfo, reply.ok.payload)
                if data is not None and scene.set_map(data):
                    break
        wanted = scene.undescribed()
        if wanted and not self.stop.is_set():
            scene.description_asked(wanted)
            asked = ([keys.description_key(p, i) for i in wanted]
                     if len(wanted) <= EXACT_DESCRIPTIONS else
                     [keys.any_robot(p, "description")])
            for key in asked:
                for reply in session.get(key, timeout=QUERY_TIMEOUT):
                    if reply.ok is None:
                        continue
                    data = _within_limits(scene, RobotDescription, reply.ok.payload)
                    if data is not None:
                        scene.set_description(keys.robot_id_of(str(reply.ok.key_expr), p),
                                              data)

    # ------------------------------------------------------------------ the page's requests
    def _ask(self, key: str, payload: bytes, kind: type) -> tuple[bool, bytes | str]:
        session = self.session
        if session is None:
            return False, "not connected to the simulator yet"
        try:
            for reply in session.get(key, payload=payload, timeout=ACTION_TIMEOUT):
                if reply.ok is not None:
                    data = _within_limits(self.scene, kind, reply.ok.payload)
                    if data is None:
                        return False, "the simulator's reply is over the decoding limits"
                    return True, data
                try:
                    error = wire.client_decode(reply.err.payload.to_bytes(), Error).error
                    return False, wire.clip(error)
                except (wire.PayloadRefused, msgspec.DecodeError):
                    return False, "the simulator refused (its reason did not decode)"
        except zenoh.ZError as exc:
            return False, f"zenoh: {exc}"
        return False, "the simulator did not answer"

    def spawn(self, x: float, y: float, theta: float, robot_id: str | None):
        ok, answer = self._ask(keys.spawn_key(self.prefix),
                               encode(SpawnRequest(id=robot_id, pose=Pose(x, y, theta), static=True)),
                               Spawned)
        if not ok:
            return False, answer
        try:
            spawned = wire.client_decode(answer, Spawned)
        except (wire.PayloadRefused, msgspec.DecodeError):
            return False, "the simulator's reply did not decode"
        pose = spawned.pose
        if keys.valid_robot_id(spawned.id) and all(map(math.isfinite, (pose.x, pose.y,
                                                                        pose.theta))):
            self.scene.add_robot(spawned.id, pose.x, pose.y, pose.theta, spawned.stamp)
        self.poke.set()  # its description, and a fresh status
        return True, {"id": spawned.id,
                      "pose": {"x": pose.x, "y": pose.y, "theta": pose.theta}}

    def delete(self, robot_id: str):
        ok, answer = self._ask(keys.delete_key(self.prefix), encode(DeleteRequest(robot_id)),
                               DeleteRequest)
        if not ok:
            return False, answer
        self.scene.remove_robot(robot_id)
        self.poke.set()
        return True, {"id": robot_id}
