"""``wallsim view``: a live browser view of a wallsim simulation (or a PNG snapshot of it).

Threads, each with one job:
- Zenoh callbacks decode and store into the Scene (viewer/scene.py), nothing more;
- the Zenoh worker opens the session (retrying until a router answers), polls
  ``P/server/status`` at 1 Hz, queries ``P/map`` (again after a server restart) and each new
  robot's description;
- the frame publisher turns the Scene into FRAME JSON at most ``--max-fps`` times a second,
  only after a change, plus a heartbeat every second, and hands it to every SSE client;
- the HTTP server (viewer/http.py): the page, the JSON API, the event stream.
The contract with the page is viewer/INTERFACE.md; docs/viewer.md is the user's guide.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time

from common import args as flags
from common import keys
from common.errors import WallsimError
from common.wire import echo
from common.session import DEFAULT_ENDPOINT, add_zenoh_arguments, config_from_args, stop_on_signals
from viewer.http import Hub, ViewerHTTPServer
from viewer.link import ZenohLink
from viewer.scene import Scene

HEARTBEAT = 1.0         # s between frames when nothing changes
CPU_SHARE = 0.2         # frame building may take at most this share of one core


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
    parser.add_argument("--prefix", type=flags.prefix, default=keys.DEFAULT_PREFIX,
                        help="key prefix of the simulation (default %(default)s)")
    parser.add_argument("--http", default="127.0.0.1:8000", metavar="HOST:PORT",
                        help="where to serve the page (default %(default)s; "
                        "0.0.0.0:8000 for every interface, port 0 for any free port)")
    parser.add_argument("--max-fps", type=flags.number(0.01, 1000), default=30.0,
                        metavar="N", help="most frames per second sent to the page, in "
                        "[0.01, 1000] (default %(default)s)")
    parser.add_argument("--snapshot", type=flags.output_file, default=None, metavar="OUT.png",
                        help="no page: write one picture of the simulation as a PNG and exit")
    parser.add_argument("--snapshot-timeout", type=flags.number(0.01, 3600, unit="s"),
                        default=5.0, metavar="S", help="seconds --snapshot waits for the "
                        "simulator, in [0.01, 3600] (default %(default)s)")
    add_zenoh_arguments(parser, default_mode="client", default_connect=[DEFAULT_ENDPOINT])


def parse_http(text: str) -> tuple[str, int]:
    host, sep, port_text = text.rpartition(":")
    if not sep or not host or len(host) > 255 or not host.isprintable() \
            or any(c.isspace() or c in "/\\" for c in host):
        raise WallsimError("--http", f"expected HOST:PORT, got {echo(text)}")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        raise WallsimError("--http", f"expected a port number, got {echo(port_text)}") from None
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
        from viewer.snapshot import take_snapshot
        return take_snapshot(config, args.prefix, args.snapshot, args.snapshot_timeout,
                             _endpoints(args))
    host, port = parse_http(args.http)
    scene, hub, stop = Scene(args.prefix), Hub(), stop_on_signals()
    link = ZenohLink(config, scene, args.prefix, notice=_notice)
    try:
        httpd = ViewerHTTPServer((host, port), hub, scene, link)
    except OSError as exc:
        raise WallsimError("--http", f"cannot listen on {host}:{port}: "
                           f"{exc.strerror or exc}") from None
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
