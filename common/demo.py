"""``wallsim demo``: a server and N robot clients as separate processes, watched live.

Processes are started with ``subprocess`` (never ``fork`` after Zenoh is open). The demo
watches them through its own Zenoh client session: a status line per robot while it runs,
a summary table at the end, and with ``--json`` the figures as a file.
"""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import msgspec
import zenoh

from common import keys
from common.errors import WallsimError
from common.maps import load_map
from common.messages import Clock, Collision, Odometry, Range, RobotState, ServerStatus, decode
from common.processes import PROJECT_ROOT, start_wallsim, stop_all
from common.zconfig import add_zenoh_arguments, make_config

DEFAULT_MAP = "maps/dd.yaml"
LIMIT_FRACTIONS = (1 / 8, 7 / 8)  # [minLimit, maxLimit] as fractions of the sonar range


def resolve_map(path: str) -> Path:
    """A map path as given, or relative to the project (so the default works anywhere)."""
    given = Path(path)
    if given.exists() or given.is_absolute():
        return given
    shipped = PROJECT_ROOT / given
    return shipped if shipped.exists() else given


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class RobotWatch:
    """What the demo knows of one robot, from the server's and the robot's messages."""

    id: str
    behaviour: str = "-"
    tracked: str | None = None
    reading: float | None = None
    collisions: int = 0
    distance: float = 0.0
    found_wall_at: float | None = None
    in_limits: int = 0
    readings_after_found: int = 0
    last_xy: tuple[float, float] | None = None

    @property
    def time_in_band(self) -> float | None:
        if not self.readings_after_found:
            return None
        return self.in_limits / self.readings_after_found

    def summary(self) -> dict:
        return {"id": self.id, "collisions": self.collisions, "found_wall_at": self.found_wall_at,
                "time_in_band": self.time_in_band, "distance_travelled": round(self.distance, 3)}


class Watcher:
    """Subscribes to every robot's streams; callbacks only update small records."""

    def __init__(self, session: zenoh.Session, prefix: str, robot_ids: list[str]):
        self.prefix = prefix
        self.robots = {rid: RobotWatch(rid) for rid in robot_ids}
        self.sim_time = 0.0
        self.lock = threading.Lock()
        p = prefix
        self._subscribers = [
            session.declare_subscriber(keys.any_robot(p, "odom"), self._on_odom),
            session.declare_subscriber(keys.any_robot(p, "state"), self._on_state),
            session.declare_subscriber(keys.any_robot(p, "collision"), self._on_collision),
            session.declare_subscriber(keys.any_robot(p, "sonar/*"), self._on_sonar),
            session.declare_subscriber(keys.clock_key(p), self._on_clock),
        ]

    def _robot(self, sample) -> RobotWatch | None:
        return self.robots.get(keys.robot_id_of(str(sample.key_expr), self.prefix))

    def _decode(self, sample, kind):
        try:
            return decode(sample.payload.to_bytes(), kind)
        except msgspec.DecodeError:
            return None

    def _on_clock(self, sample) -> None:
        clock = self._decode(sample, Clock)
        if clock is not None:
            self.sim_time = clock.sim_time

    def _on_odom(self, sample) -> None:
        robot, odom = self._robot(sample), self._decode(sample, Odometry)
        if robot is None or odom is None:
            return
        with self.lock:
            if robot.last_xy is not None:
                robot.distance += math.dist(robot.last_xy, (odom.x, odom.y))
            robot.last_xy = (odom.x, odom.y)

    def _on_state(self, sample) -> None:
        robot, state = self._robot(sample), self._decode(sample, RobotState)
        if robot is None or state is None:
            return
        with self.lock:
            robot.behaviour, robot.tracked = state.behaviour, state.tracked_sonar
            if state.tracked_sonar is not None and robot.found_wall_at is None:
                robot.found_wall_at = state.stamp

    def _on_collision(self, sample) -> None:
        robot, event = self._robot(sample), self._decode(sample, Collision)
        if robot is not None and event is not None:
            with self.lock:
                robot.collisions = max(robot.collisions, event.count)

    def _on_sonar(self, sample) -> None:
        robot, reading = self._robot(sample), self._decode(sample, Range)
        if robot is None or reading is None:
            return
        sensor = str(sample.key_expr).rsplit("/", 1)[-1]
        with self.lock:
            if sensor != robot.tracked:
                return
            robot.reading = reading.range
            if robot.found_wall_at is not None and reading.stamp >= robot.found_wall_at:
                low, high = (f * reading.max_range for f in LIMIT_FRACTIONS)
                robot.readings_after_found += 1
                robot.in_limits += low <= reading.range <= high

    def status_lines(self) -> list[str]:
        lines = [f"sim time {self.sim_time:7.1f} s"]
        with self.lock:
            for r in self.robots.values():
                reading = "-" if r.reading is None else f"{r.reading:5.2f} m"
                lines.append(f"  {r.id:<10} {r.behaviour:<13} tracking {r.tracked or '-':<6} "
                             f"reading {reading:<8} collisions {r.collisions:<3} "
                             f"travelled {r.distance:7.1f} m")
        return lines


def _format_table(robots: list[dict]) -> str:
    head = f"{'robot':<10} {'collisions':>10} {'found wall at':>14} {'time in band':>13} " \
           f"{'travelled':>10}"
    rows = [head, "-" * len(head)]
    for r in robots:
        found = "-" if r["found_wall_at"] is None else f"{r['found_wall_at']:.1f} s"
        band = "-" if r["time_in_band"] is None else f"{100 * r['time_in_band']:.1f} %"
        rows.append(f"{r['id']:<10} {r['collisions']:>10} {found:>14} {band:>13} "
                    f"{r['distance_travelled']:>8.1f} m")
    return "\n".join(rows)


class Processes:
    """Child processes, stopped in order on exit: robots first (they delete their bodies)."""

    def __init__(self, log_dir: Path):
        self.log_dir = log_dir
        self.children: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        child = start_wallsim(argv, open(self.log_dir / f"{name}.log", "wb"))
        self.children.append((name, child))
        return child

    def stop(self, timeout: float = 3.0) -> None:
        robots = [c for c in self.children if c[0] not in ("server", "viewer")]
        viewers = [c for c in self.children if c[0] == "viewer"]
        servers = [c for c in self.children if c[0] == "server"]
        for group in (robots, viewers, servers):
            stop_all([child for _, child in group], timeout)


def add_arguments(parser) -> None:
    parser.add_argument("--map", default=DEFAULT_MAP, help="map file (default %(default)s)")
    parser.add_argument("--robots", type=int, default=2, help="robot count (default 2)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds to run (default: until Ctrl-C)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--realtime-factor", type=float, default=1.0, metavar="F")
    parser.add_argument("--json", default=None, metavar="OUT", help="write the summary as JSON")
    parser.add_argument("--headless", action="store_true", help="no viewer")
    parser.add_argument("--http", default="127.0.0.1:8000", metavar="HOST:PORT",
                        help="where the viewer serves its page (default %(default)s)")
    parser.add_argument("--prefix", default=keys.DEFAULT_PREFIX)
    parser.add_argument("--log-dir", default=None, help="where the processes' logs go")
    # Zenoh's flags go to the server; the robots and the viewer connect to its first
    # listen endpoint (by default a free port on 127.0.0.1)
    add_zenoh_arguments(parser, default_mode="router")


def _validate(args) -> Path:
    if args.robots < 1:
        raise WallsimError("--robots", f"expected at least 1, got {args.robots}")
    if args.duration is not None and not args.duration > 0:
        raise WallsimError("--duration", f"expected a positive number, got {args.duration}")
    if not (math.isfinite(args.realtime_factor) and args.realtime_factor > 0):
        raise WallsimError("--realtime-factor", "expected a positive number")
    path = resolve_map(args.map)
    load_map(path)  # a bad map fails here with its one-line error, before any process starts
    return path


def run(args) -> int:
    map_path = _validate(args)
    listen = args.listen or [f"tcp/127.0.0.1:{free_port()}"]
    endpoint = listen[0].replace("/0.0.0.0:", "/127.0.0.1:").replace("/[::]:", "/[::1]:")
    log_dir = Path(args.log_dir or tempfile.mkdtemp(prefix="wallsim-demo-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    robot_ids = [f"robot{i}" for i in range(args.robots)]
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    children = Processes(log_dir)
    session = None
    try:
        children.start("server", ["server", "--map", str(map_path),
                                  "--realtime-factor", str(args.realtime_factor),
                                  "--seed", str(args.seed), "--prefix", args.prefix,
                                  *_zenoh_flags(args, listen)])
        session = _connect(endpoint, args.prefix, stop)
        watcher = Watcher(session, args.prefix, robot_ids)
        for i, robot_id in enumerate(robot_ids):
            children.start(robot_id, ["robot", "--id", robot_id, "-e", endpoint,
                                      "--seed", str(args.seed * 1000 + i),
                                      "--prefix", args.prefix])
        if not args.headless:
            children.start("viewer", ["view", "-e", endpoint, "--http", args.http,
                                      "--prefix", args.prefix])
        print(f"wallsim demo: map {map_path}, {args.robots} robots, endpoint {endpoint}, "
              f"logs in {log_dir}", flush=True)
        if not args.headless:
            print(f"wallsim demo: the viewer is at http://{args.http}/", flush=True)
        _watch(watcher, children, args.duration, stop)
    finally:
        children.stop()
        if session is not None:
            session.close()
    robots = [watcher.robots[rid].summary() for rid in robot_ids]
    print(_format_table(robots))
    if args.json:
        report = {"map": str(args.map), "duration": round(watcher.sim_time, 3), "robots": robots}
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


def _zenoh_flags(args, listen: list[str]) -> list[str]:
    flags = ["-m", args.mode or "router"]
    for endpoint in listen:
        flags += ["-l", endpoint]
    for endpoint in args.connect or []:
        flags += ["-e", endpoint]
    if args.config:
        flags += ["-c", args.config]
    flags.append("--multicast-scouting" if args.multicast_scouting else
                 "--no-multicast-scouting")
    return flags


def _connect(endpoint: str, prefix: str, stop: threading.Event,
             timeout: float = 20.0) -> zenoh.Session:
    """A client session, once the server is up and answers its status query."""
    deadline = time.monotonic() + timeout
    config = make_config("client", connect=[endpoint])
    session = None
    try:
        while time.monotonic() < deadline and not stop.is_set():
            if session is None:
                try:
                    session = zenoh.open(config)
                except zenoh.ZError:
                    stop.wait(0.2)
                    continue
            for reply in session.get(keys.status_key(prefix), timeout=1.0):
                if reply.ok is not None:
                    decode(reply.ok.payload.to_bytes(), ServerStatus)
                    result, session = session, None
                    return result
            stop.wait(0.2)
    finally:
        if session is not None:
            session.close()
    raise WallsimError(endpoint, "the server did not come up (see its log)")


def _watch(watcher: Watcher, children: Processes, duration: float | None,
           stop: threading.Event) -> None:
    interactive = sys.stdout.isatty()
    last_print, drawn = 0.0, 0
    while not stop.is_set():
        if duration is not None and watcher.sim_time >= duration:
            break
        dead = [name for name, child in children.children if child.poll() is not None]
        if "server" in dead:
            print("wallsim demo: the server exited (see its log)", file=sys.stderr)
            break
        now = time.monotonic()
        if interactive and now - last_print >= 0.5:
            lines = watcher.status_lines()
            if drawn:
                sys.stdout.write(f"\x1b[{drawn}F")
            sys.stdout.write("".join(f"\x1b[2K{line}\n" for line in lines))
            sys.stdout.flush()
            drawn, last_print = len(lines), now
        elif not interactive and now - last_print >= 5.0:
            print("\n".join(watcher.status_lines()), flush=True)
            last_print = now
        stop.wait(0.1)
