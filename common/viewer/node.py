"""``wallsim view``: a live browser view of a wallsim simulation (or a PNG snapshot of it).

Threads, each with one job:
- Zenoh callbacks decode and store into the Scene (common/viewer/scene.py), nothing more;
- the Zenoh worker opens the session (retrying until a router answers), polls
  ``P/server/status`` at 1 Hz, queries ``P/map`` (again after a server restart) and each new
  robot's description;
- the frame publisher turns the Scene into FRAME JSON at most ``--max-fps`` times a second,
  only after a change, plus a heartbeat every second, and hands it to every SSE client;
- the HTTP server (common/viewer/http.py): the page, the JSON API, the event stream.
The contract with the page is common/viewer/INTERFACE.md; docs/viewer.md is the user's guide.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time

import msgspec
import zenoh

from common import keys
from common.errors import WallsimError
from common.messages import DeleteRequest, Error, Pose, Spawned, SpawnRequest, decode, encode
from common.viewer.http import Hub, ViewerHTTPServer
from common.viewer.scene import Scene
from common.zconfig import DEFAULT_ENDPOINT, add_zenoh_arguments, config_from_args

HEARTBEAT = 1.0         # s between frames when nothing changes
STATUS_PERIOD = 1.0     # s between status queries
QUERY_TIMEOUT = 1.0     # s for status, map and description queries
ACTION_TIMEOUT = 3.0    # s for spawn and delete on behalf of the page
CPU_SHARE = 0.2         # frame building may take at most this share of one core
EXACT_DESCRIPTIONS = 8  # more new robots than this: one wildcard description query


def _guard(scene: Scene, handler):
    """A Zenoh callback: the handler, and any surprise counted as a bad payload."""
    def callback(sample: zenoh.Sample) -> None:
        try:
            handler(str(sample.key_expr), sample.payload.to_bytes())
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
        told = False
        while not self.stop.is_set():
            try:
                session = zenoh.open(self.config)
            except zenoh.ZError as exc:
                if self.notice and not told:
                    reason = " ".join(str(exc).split()).split(" at /")[0] or "failed"
                    self.notice(f"no Zenoh router to connect to yet ({reason}); retrying")
                    told = True
                self.stop.wait(0.5)
                continue
            with self._lock:
                if self.stop.is_set():
                    session.close()
                    return None
                self.session = session
            if told and self.notice:
                self.notice("connected")
            return session
        return None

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

        streams = [
            (keys.any_robot(p, "odom"), robot(scene.on_odom)),
            (keys.any_robot(p, "sonar/*"), sonar),
            (keys.any_robot(p, "state"), robot(scene.on_state)),
            (keys.any_robot(p, "collision"), robot(scene.on_collision)),
            (keys.clock_key(p), lambda key, data: scene.on_clock(data)),
        ]
        self._subscribers = [session.declare_subscriber(key, _guard(scene, handler))
                             for key, handler in streams]

    def tick(self, session: zenoh.Session) -> None:
        """One status poll; the map and descriptions when they are wanted."""
        scene, p = self.scene, self.prefix
        sent = time.monotonic()
        for reply in session.get(keys.status_key(p), timeout=QUERY_TIMEOUT):
            if reply.ok is not None:
                scene.apply_status(reply.ok.payload.to_bytes(), sent)
                break
        scene.server_down_check()
        if scene.need_map or scene.map is None:
            for reply in session.get(keys.map_key(p), timeout=QUERY_TIMEOUT):
                if reply.ok is not None and scene.set_map(reply.ok.payload.to_bytes()):
                    break
        wanted = scene.undescribed()
        if wanted and not self.stop.is_set():
            scene.description_asked(wanted)
            asked = ([keys.description_key(p, i) for i in wanted]
                     if len(wanted) <= EXACT_DESCRIPTIONS else
                     [keys.any_robot(p, "description")])
            for key in asked:
                for reply in session.get(key, timeout=QUERY_TIMEOUT):
                    if reply.ok is not None:
                        scene.set_description(keys.robot_id_of(str(reply.ok.key_expr), p),
                                              reply.ok.payload.to_bytes())

    # ------------------------------------------------------------------ the page's requests
    def _ask(self, key: str, payload: bytes) -> tuple[bool, bytes | str]:
        session = self.session
        if session is None:
            return False, "not connected to the simulator yet"
        try:
            for reply in session.get(key, payload=payload, timeout=ACTION_TIMEOUT):
                if reply.ok is not None:
                    return True, reply.ok.payload.to_bytes()
                try:
                    return False, decode(reply.err.payload.to_bytes(), Error).error
                except msgspec.DecodeError:
                    return False, "the simulator refused (its reason did not decode)"
        except zenoh.ZError as exc:
            return False, f"zenoh: {exc}"
        return False, "the simulator did not answer"

    def spawn(self, x: float, y: float, theta: float, robot_id: str | None):
        ok, answer = self._ask(keys.spawn_key(self.prefix),
                               encode(SpawnRequest(id=robot_id, pose=Pose(x, y, theta))))
        if not ok:
            return False, answer
        try:
            spawned = decode(answer, Spawned)
        except msgspec.DecodeError:
            return False, "the simulator's reply did not decode"
        pose = spawned.pose
        if keys.valid_robot_id(spawned.id) and all(map(math.isfinite, (pose.x, pose.y,
                                                                        pose.theta))):
            self.scene.add_robot(spawned.id, pose.x, pose.y, pose.theta, spawned.stamp)
        self.poke.set()  # its description, and a fresh status
        return True, {"id": spawned.id,
                      "pose": {"x": pose.x, "y": pose.y, "theta": pose.theta}}

    def delete(self, robot_id: str):
        ok, answer = self._ask(keys.delete_key(self.prefix), encode(DeleteRequest(robot_id)))
        if not ok:
            return False, answer
        self.scene.remove_robot(robot_id)
        self.poke.set()
        return True, {"id": robot_id}


class FramePublisher:
    """Builds frames after changes (at most max_fps a second) and a heartbeat every second."""

    def __init__(self, scene: Scene, hub: Hub, max_fps: float, stop: threading.Event):
        self.scene, self.hub, self.stop = scene, hub, stop
        self.min_interval = 1.0 / max_fps
        self.frames = 0
        self.build_time = 0.0   # s, the last frame's
        scene.map_listeners.append(
            lambda world_map: hub.publish_map(json.dumps(world_map, separators=(",", ":"))))
        self._thread = threading.Thread(target=self._run, name="wallsim-view-frames",
                                        daemon=True)

    def start(self) -> None:
        self.publish()
        self._thread.start()

    def join(self, timeout: float) -> None:
        self.scene.changed.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def publish(self) -> None:
        started = time.perf_counter()
        text = self.scene.frame_json()
        self.build_time = time.perf_counter() - started
        self.hub.publish_frame(text)
        self.frames += 1

    def _run(self) -> None:
        changed, stop = self.scene.changed, self.stop
        last = time.monotonic()
        interval = self.min_interval
        while not stop.is_set():
            changed.wait(max(0.0, last + HEARTBEAT - time.monotonic()))
            if stop.is_set():
                break
            gap = last + interval - time.monotonic()
            if gap > 0 and stop.wait(gap):  # coalesce: at most one frame per interval
                break
            changed.clear()
            last = time.monotonic()
            self.publish()
            # never spend more than CPU_SHARE of a core building frames (huge scenes)
            interval = max(self.min_interval, self.build_time / CPU_SHARE)


# ---------------------------------------------------------------------- CLI
def add_arguments(parser) -> None:
    parser.add_argument("--prefix", default=keys.DEFAULT_PREFIX,
                        help="key prefix of the simulation (default %(default)s)")
    parser.add_argument("--http", default="127.0.0.1:8000", metavar="HOST:PORT",
                        help="where to serve the page (default %(default)s; "
                        "0.0.0.0:8000 for every interface, port 0 for any free port)")
    parser.add_argument("--max-fps", type=float, default=30.0, metavar="N",
                        help="most frames per second sent to the page (default %(default)s)")
    parser.add_argument("--snapshot", default=None, metavar="OUT.png",
                        help="no page: write one picture of the simulation as a PNG and exit")
    parser.add_argument("--snapshot-timeout", type=float, default=5.0, metavar="S",
                        help="seconds --snapshot waits for the simulator (default %(default)s)")
    add_zenoh_arguments(parser, default_mode="client", default_connect=[DEFAULT_ENDPOINT])


def parse_http(text: str) -> tuple[str, int]:
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise WallsimError("--http", f"expected HOST:PORT, got {text!r}")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        raise WallsimError("--http", f"expected a port number, got {port_text!r}") from None
    if not 0 <= port <= 65535:
        raise WallsimError("--http", f"port out of range: {port}")
    return host, port


def _endpoints(args) -> str:
    if args.connect:
        return ", ".join(args.connect)
    return "the configured endpoints" if args.config else ", ".join(args._default_connect)


def _notice(text: str) -> None:
    print(f"wallsim view: {text}", file=sys.stderr, flush=True)


def run(args) -> int:
    if not (math.isfinite(args.max_fps) and args.max_fps > 0):
        raise WallsimError("--max-fps", f"expected a positive number, got {args.max_fps}")
    config = config_from_args(args)
    if args.snapshot:
        if not (math.isfinite(args.snapshot_timeout) and args.snapshot_timeout > 0):
            raise WallsimError("--snapshot-timeout", "expected a positive number, got "
                               f"{args.snapshot_timeout}")
        from common.viewer.snapshot import take_snapshot
        return take_snapshot(config, args.prefix, args.snapshot, args.snapshot_timeout,
                             _endpoints(args))
    host, port = parse_http(args.http)
    scene, hub, stop = Scene(args.prefix), Hub(), threading.Event()
    link = ZenohLink(config, scene, args.prefix, notice=_notice)
    try:
        httpd = ViewerHTTPServer((host, port), hub, scene, link)
    except OSError as exc:
        raise WallsimError("--http", f"cannot listen on {host}:{port}: "
                           f"{exc.strerror or exc}") from None
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    publisher = FramePublisher(scene, hub, args.max_fps, stop)
    server_thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                     name="wallsim-view-http", daemon=True)
    try:
        publisher.start()
        server_thread.start()
        link.start()
        bound_host, bound_port = httpd.server_address[:2]
        shown = host or bound_host
        shown = f"[{shown}]" if ":" in shown else shown
        print(f"wallsim view: http://{shown}:{bound_port}/", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        stop.set()
        httpd.stopping.set()
        hub.close()
        if server_thread.is_alive():
            httpd.shutdown()
        httpd.server_close()
        publisher.join(2.0)
        link.shutdown()
    return 0
