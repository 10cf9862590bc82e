"""``wallsim demo``: a server and N robot clients as separate processes, watched live.

Processes are started with ``subprocess`` (never ``fork`` after Zenoh is open). The demo
watches them through its own Zenoh client session: a status line per robot while it runs,
a summary table at the end, and with ``--json`` the figures as a file.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import zenoh

from common import args as flags
from common import keys
from common.args import resolve_map
from common.description import load_description
from common.errors import WallsimError
from common.maps import WorldMap, load_map
from common.messages import (
    FOLLOWING,
    SEARCHING,
    Clock,
    Collision,
    Odometry,
    Range,
    RobotState,
    decode,
)
from common.processes import free_port, start_wallsim, stop_all
from common.session import (
    add_zenoh_arguments,
    make_config,
    open_session,
    stop_on_signals,
    wait_for_status,
)
from lab.metrics import Limits, Trajectory, episode_metrics
from robot.controller import FOLLOW_CHOICES, load_params
from robot.pilot import sonar_range

DEFAULT_MAP = "maps/dd.yaml"

MAX_ROBOTS = 100   # one process each
MAX_SEED = 10**15  # robot i's seed is seed * 1000 + i, which must stay below 2^63


@dataclass
class RobotWatch:
    """What the demo knows of one robot, from the server's and the robot's messages."""

    id: str
    behaviour: str = "-"
    tracked: str | None = None
    mode: str | None = None
    reading: float | None = None
    collisions: int = 0
    found_wall_at: float | None = None
    tracking_losses: int = 0
    t: list[float] = field(default_factory=list)   # the true trajectory, from odometry
    xy: list[tuple[float, float]] = field(default_factory=list)

    @property
    def distance(self) -> float:
        return sum(math.dist(a, b) for a, b in zip(self.xy, self.xy[1:]))

    def summary(self, world_map: WorldMap, limits: Limits) -> dict:
        """The same measures as ``wallsim eval``, from the true trajectory (lab/metrics.py)."""
        metrics = episode_metrics(Trajectory(self.t, self.xy), world_map, limits,
                                  collisions=self.collisions,
                                  tracking_losses=self.tracking_losses,
                                  found_wall_at=self.found_wall_at)
        return {"id": self.id, "collisions": metrics.collisions,
                "found_wall_at": metrics.found_wall_at, "wall": metrics.wall,
                "time_in_limits": metrics.time_in_limits, "time_in_band": metrics.time_in_band,
                "tracking_losses": metrics.tracking_losses,
                "distance_travelled": round(metrics.distance_travelled, 3)}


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
            if not robot.t or odom.stamp >= robot.t[-1]:
                robot.t.append(odom.stamp)
                robot.xy.append((odom.x, odom.y))

    def _on_state(self, sample) -> None:
        robot, state = self._robot(sample), self._decode(sample, RobotState)
        if robot is None or state is None:
            return
        with self.lock:
            robot.behaviour, robot.tracked = state.behaviour, state.tracked_sonar
            if state.mode == SEARCHING and robot.mode == FOLLOWING:
                robot.tracking_losses += 1
            robot.mode = state.mode
            if state.mode == FOLLOWING and robot.found_wall_at is None:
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
            if sensor == robot.tracked:
                robot.reading = reading.range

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
    head = (f"{'robot':<10} {'collisions':>10} {'found wall at':>14} {'wall':>8} "
            f"{'in limits':>10} {'in band':>8} {'travelled':>10}")
    rows = [head, "-" * len(head)]

    def percent(value):
        return "-" if value is None else f"{100 * value:.1f} %"

    for r in robots:
        found = "-" if r["found_wall_at"] is None else f"{r['found_wall_at']:.1f} s"
        rows.append(f"{r['id']:<10} {r['collisions']:>10} {found:>14} {r['wall'] or '-':>8} "
                    f"{percent(r['time_in_limits']):>10} {percent(r['time_in_band']):>8} "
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
    parser.add_argument("--map", type=flags.input_file, default=DEFAULT_MAP,
                        help="map file (default %(default)s)")
    parser.add_argument("--robots", type=flags.integer(1, MAX_ROBOTS), default=2,
                        help=f"robot count, in [1, {MAX_ROBOTS}] (default 2)")
    parser.add_argument("--params", type=flags.input_file, default=None, metavar="FILE",
                        help="the robots' wall follower parameters (e.g. "
                        "robot/params/wall_follower_extended.yaml)")
    parser.add_argument("--follow", choices=FOLLOW_CHOICES, default=None,
                        help="the wall the robots follow (default: the params file's)")
    parser.add_argument("--duration", type=flags.number(0.001, 1e6, unit="s"),
                        default=None, metavar="S", help="simulated seconds to run, in "
                        "[0.001, 1e6] (default: until Ctrl-C)")
    parser.add_argument("--seed", type=flags.integer(0, MAX_SEED), default=0,
                        help=f"world seed, in [0, {MAX_SEED}] (robot i gets seed*1000 + i)")
    parser.add_argument("--realtime-factor", type=flags.number(0.001, 1000),
                        default=1.0, metavar="F", help="in [0.001, 1000] (default %(default)s)")
    parser.add_argument("--json", type=flags.output_file, default=None, metavar="OUT",
                        help="write the summary as JSON")
    parser.add_argument("--headless", action="store_true", help="no viewer")
    parser.add_argument("--description", type=flags.input_file, default=None, metavar="FILE",
                        help="the robots' description YAML (e.g. "
                        "common/descriptions/laser.yaml: a laser the viewer draws; "
                        "common/descriptions/front_sonar.yaml: a sonar ahead, for the "
                        "extended controller)")
    parser.add_argument("--http", default="127.0.0.1:8000", metavar="HOST:PORT",
                        help="where the viewer serves its page (default %(default)s)")
    parser.add_argument("--prefix", type=flags.prefix, default=keys.DEFAULT_PREFIX)
    parser.add_argument("--log-dir", default=None, help="where the processes' logs go")
    # Zenoh's flags go to the server; the robots and the viewer connect to its first
    # listen endpoint (by default a free port on 127.0.0.1)
    add_zenoh_arguments(parser, default_mode="router")


def _robot_flags(args) -> list[str]:
    flags = []
    for flag, value in (("--params", args.params), ("--description", args.description),
                        ("--follow", args.follow)):
        if value is not None:
            flags += [flag, str(value)]
    return flags


def _validate(args) -> tuple[Path, WorldMap]:
    if args.robots < 1:
        raise WallsimError("--robots", f"expected at least 1, got {args.robots}")
    if args.duration is not None and not args.duration > 0:
        raise WallsimError("--duration", f"expected a positive number, got {args.duration}")
    if not (math.isfinite(args.realtime_factor) and args.realtime_factor > 0):
        raise WallsimError("--realtime-factor", "expected a positive number")
    if args.config:
        make_config(config_file=args.config)  # the server would refuse it: say so now
    if not args.headless:
        from viewer.node import parse_http
        parse_http(args.http)  # the viewer would refuse it: say so before anything starts
    if args.log_dir is not None:
        flags.make_folder("--log-dir", args.log_dir)
    path = resolve_map(args.map)
    world_map = load_map(path)  # a bad map fails here, in one line, before any process starts
    return path, world_map


def run(args) -> int:
    map_path, world_map = _validate(args)
    description, params = load_description(args.description), load_params(args.params)
    limits = Limits.for_params(params, sonar_range(description))
    listen = args.listen or [f"tcp/127.0.0.1:{free_port()}"]
    endpoint = listen[0].replace("/0.0.0.0:", "/127.0.0.1:").replace("/[::]:", "/[::1]:")
    log_dir = Path(args.log_dir or tempfile.mkdtemp(prefix="wallsim-demo-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    robot_ids = [f"robot{i}" for i in range(args.robots)]
    stop = stop_on_signals()
    children = Processes(log_dir)
    session = None
    try:
        children.start("server", ["server", "--map", str(map_path),
                                  "--realtime-factor", str(args.realtime_factor),
                                  "--seed", str(args.seed), "--prefix", args.prefix,
                                  *_zenoh_flags(args, listen)])
        session = _connect(endpoint, args.prefix, stop, children)
        watcher = Watcher(session, args.prefix, robot_ids)
        for i, robot_id in enumerate(robot_ids):
            children.start(robot_id, ["robot", "--id", robot_id, "-e", endpoint,
                                      "--seed", str(args.seed * 1000 + i),
                                      "--prefix", args.prefix, *_robot_flags(args)])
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
    with watcher.lock:
        robots = [watcher.robots[rid].summary(world_map, limits) for rid in robot_ids]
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


def _connect(endpoint: str, prefix: str, stop: threading.Event, children: Processes,
             timeout: float = 20.0) -> zenoh.Session:
    """A client session, once the server is up and answers its status query."""
    server = children.children[0][1]
    session = open_session(make_config("client", connect=[endpoint]), retry_for=timeout,
                           stop=stop)
    try:
        wait_for_status(session, prefix, timeout, stop, alive=lambda: server.poll() is None)
    except BaseException:
        session.close()
        raise
    return session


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
