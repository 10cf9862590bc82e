"""``wallsim bench loop``: the closed loop over Zenoh, as a deployment runs it.

A ``wallsim server`` (real time) and F fleet processes (``wallsim robot --count``) of the
paper's wall follower, N robots in all, on this machine. Over a window after a warm-up:

- the real-time factor (simulated over wall seconds, both from the server's own stats);
- the reading-to-command latency (``P/server/stats``: from the server publishing a tick's
  readings to it applying the command that names the tick's seq), p50 / p90 / p99;
- commands lost (ticks whose robot got its next tick before any answer);
- collisions per robot per simulated hour, beside a replay without the wire: the same
  bodies made at the same poses and simulated times (from the server's log), the same
  controller stepped in one process over the same window (the wire must not add bumps);
- and, first, the floor: the raw Zenoh round trip between two Python processes through the
  same router, idle.
"""

from __future__ import annotations

import json
import math
import platform
import re
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from common import args as flags
from common import keys
from common.description import load_description
from common.errors import WallsimError
from common.maps import load_map
from common.messages import Collision, Pose, ServerStats, ServerStatus, decode
from common.processes import PROJECT_ROOT, free_endpoint, start_wallsim, stop, stop_all
from common.session import make_config, open_session, wait_for_status
from lab.episodes import readings_by_robot
from robot.controller import load_params
from robot.pilot import Pilot
from server.engine import World

P = keys.DEFAULT_PREFIX
FIELD = PROJECT_ROOT / "maps" / "field.yaml"
DD = PROJECT_ROOT / "maps" / "dd.yaml"
GOALS = {"realtime_factor": 0.99, "latency_p99_ms": 20.0, "commands_lost": 0}
REPLAYS = 8            # in-process replays of the run's spawns: as logged, then jittered
REPLAY_JITTER = 0.001  # m: each replayed start moved by up to this much
# Student's t, one-sided 99 %, by degrees of freedom: the bound on one more run drawn like
# the replays (a prediction interval), so that a wire adding no bumps fails 1 run in 100
T99 = {1: 31.821, 2: 6.965, 3: 4.541, 4: 3.747, 5: 3.365, 6: 3.143, 7: 2.998, 8: 2.896,
       9: 2.821, 10: 2.764, 11: 2.718, 12: 2.681, 13: 2.650, 14: 2.624, 15: 2.602}

_ECHO = """
import json, sys, zenoh
c = zenoh.Config()
c.insert_json5("mode", json.dumps("client"))
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
s = zenoh.open(c)
pong = s.declare_publisher("wallsim-bench/pong", express=True)
sub = s.declare_subscriber("wallsim-bench/ping", lambda x: pong.put(x.payload.to_bytes()))
print("ready", flush=True)
sys.stdin.read()
sub.undeclare(); s.close()
"""


def add_arguments(parser) -> None:
    parser.add_argument("--robots", type=flags.integer(1, 10_000), default=1000, metavar="N")
    parser.add_argument("--fleets", type=flags.integer(1, 64), default=4, metavar="F",
                        help="robot processes, N/F robots each (default %(default)s)")
    parser.add_argument("--seconds", type=flags.number(1, 3600, unit="s"), default=20.0,
                        help="wall seconds measured, after the warm-up (default %(default)s)")
    parser.add_argument("--warmup", type=flags.number(0, 600, unit="s"), default=5.0)
    parser.add_argument("--map", type=flags.input_file, default=None,
                        help="default maps/field.yaml (maps/dd.yaml with --quick)")
    parser.add_argument("--json", type=flags.output_file, metavar="OUT",
                        help="also write every figure as JSON")
    parser.add_argument("--quick", action="store_true",
                        help="40 robots in 2 fleets on dd for 5 s (checks the bench only)")


def run(args) -> int:
    if args.quick:
        report = bench(40, 2, 5.0, 2.0, Path(args.map or DD))
    else:
        report = bench(args.robots, args.fleets, args.seconds, args.warmup,
                       Path(args.map or FIELD))
    print(table(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return 0


# ---------------------------------------------------------------------- measuring
def round_trip(endpoint: str, count: int = 300) -> dict:
    """Ping-pong between this process and a child, through the server's router."""
    import subprocess

    child = subprocess.Popen([sys.executable, "-c", _ECHO, endpoint], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    session = open_session(make_config("client", connect=[endpoint]), retry_for=10)
    try:
        if child.stdout.readline().strip() != "ready":
            raise WallsimError("bench", "the echo process did not start")
        got = threading.Event()
        sub = session.declare_subscriber("wallsim-bench/pong", lambda _: got.set())
        ping = session.declare_publisher("wallsim-bench/ping", express=True)
        rtts = []
        for i in range(count + 20):
            got.clear()
            start = time.perf_counter()
            ping.put(b"x" * 64)
            if not got.wait(2.0):
                continue  # the subscriber was not matched yet: the warm-up absorbs it
            if i >= 20:
                rtts.append(time.perf_counter() - start)
        sub.undeclare()
    finally:
        session.close()
        child.stdin.close()
        child.wait(10)
    rtts.sort()
    return {"count": len(rtts), "p50_ms": 1e3 * rtts[len(rtts) // 2],
            "p99_ms": 1e3 * rtts[int(0.99 * (len(rtts) - 1))]}


def _stats(session) -> ServerStats:
    for reply in session.get(keys.stats_key(P), timeout=5.0):
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), ServerStats)
    raise WallsimError(keys.stats_key(P), "the server did not answer")


def _percentile(edges: list[float], counts: list[int], q: float) -> float | None:
    total = sum(counts)
    if total == 0:
        return None
    running = 0
    for i, count in enumerate(counts):
        running += count
        if running >= q * total:
            return edges[i] if i < len(edges) else float("inf")
    return float("inf")


def bench(robots: int, fleets: int, seconds: float, warmup: float, map_path: Path) -> dict:
    logs = Path(tempfile.mkdtemp(prefix="wallsim-bench-loop-"))
    endpoint = free_endpoint()
    server = start_wallsim(["server", "--map", str(map_path), "-l", endpoint,
                            "--realtime-factor", "1"], open(logs / "server.log", "wb"))
    children = []
    session = None
    try:
        session = open_session(make_config("client", connect=[endpoint]), retry_for=30)
        wait_for_status(session, timeout=60, alive=lambda: server.poll() is None)
        floor = round_trip(endpoint)
        per = [robots // fleets + (1 if k < robots % fleets else 0) for k in range(fleets)]
        for k, count in enumerate(per):
            children.append(start_wallsim(
                ["robot", "--count", str(count), "--id-prefix", f"f{k}_", "-e", endpoint,
                 "--seed", str(k * 100_000)], open(logs / f"fleet{k}.log", "wb")))
        deadline = time.monotonic() + 120 + robots / 20
        while True:
            listed = _status(session).robots
            if len(listed) >= robots:
                break
            if time.monotonic() > deadline or any(c.poll() is not None for c in children):
                raise WallsimError(logs, f"only {len(listed)} of {robots} robots came up")
            time.sleep(0.5)  # a status poll while the fleets spawn: nothing to await
        bumps: list[float] = []
        collisions = session.declare_subscriber(
            keys.any_robot(P, "collision"),
            lambda s: bumps.append(decode(s.payload.to_bytes(), Collision).stamp))
        time.sleep(warmup)  # the warm-up of a benchmark's window, not a wait for an event
        first = _stats(session)
        time.sleep(seconds)
        last = _stats(session)
        time.sleep(0.5)  # the window's last collision events still on their way
        collisions.undeclare()
    finally:
        stop_all(children, timeout=10)
        if session is not None:
            session.close()
        stop(server)
    sim = last.sim_time - first.sim_time
    counts = [b - a for a, b in zip(first.latency_counts, last.latency_counts)]
    answered = last.answered - first.answered
    figures = {
        "machine": {"python": platform.python_version(), "load": _load()},
        "setup": {"robots": robots, "fleets": fleets, "map": map_path.name,
                  "window_s": seconds, "warmup_s": warmup},
        "zenoh_round_trip": floor,
        "realtime_factor": sim / (last.wall_time - first.wall_time),
        "answered": answered,
        "commands_lost": last.unanswered - first.unanswered,
        "late": last.late - first.late,
        "latency_ms": {f"p{int(q * 100)}": _ms(_percentile(last.latency_edges, counts, q))
                       for q in (0.5, 0.9, 0.99)},
        "logs": str(logs),
    }
    start, end = first.sim_time, last.sim_time
    over_zenoh = sum(start < stamp <= end for stamp in bumps)
    schedule = spawn_schedule(logs / "server.log")
    # the crowd is chaotic: 1 mm at the start is another run; the replays give the spread
    replays = [replay_collisions(map_path, schedule, start, end, jitter=k and REPLAY_JITTER,
                                 seed=k) for k in range(REPLAYS)]
    counts = [r["collisions"] for r in replays]
    bound = collision_bound(counts)
    figures["collisions"] = {"over_zenoh": over_zenoh, "in_process": counts,
                             "in_process_bound": bound, "robots": robots,
                             "replayed": replays[0]["robots"],
                             "sim_window": [start, end]}
    figures["collisions_per_robot_hour"] = over_zenoh / robots / sim * 3600
    figures["inproc_collisions_per_robot_hour"] = replays[0]["per_robot_hour"]
    figures["goals"] = {
        "realtime_factor": figures["realtime_factor"] >= GOALS["realtime_factor"],
        "latency_p99_ms": (figures["latency_ms"]["p99"] or 0) <= GOALS["latency_p99_ms"],
        "commands_lost": figures["commands_lost"] <= GOALS["commands_lost"],
        "collisions": over_zenoh <= bound}
    return figures


def collision_bound(counts: list[int]) -> float:
    """The most collisions one more run drawn like these replays would show, at 99 %
    (one-sided): mean + t * sd * sqrt(1 + 1/n). A crowd of 1,000 is chaotic, so the run over
    the wire is one more draw; only a wire that adds bumps goes above this, but for 1 run
    in 100."""
    n = len(counts)
    if n < 2:
        return float(counts[0]) if counts else 0.0
    spread = float(np.std(counts, ddof=1)) * math.sqrt(1 + 1 / n)
    return float(np.mean(counts)) + T99[min(n - 1, max(T99))] * spread


def _status(session) -> ServerStatus:
    return wait_for_status(session, P, timeout=10)


def _ms(value: float | None) -> float | None:
    return None if value is None else round(1e3 * value, 3)


def _load() -> str:
    try:
        return Path("/proc/loadavg").read_text().split(" ")[0]
    except OSError:
        return "?"


# The server's log line for each body it makes (server/node.py spawn_robot).
SPAWNED = re.compile(r"spawned (\S+) at \((-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\)"
                     r"(?:, default pose after \d+ tries)?, sim time (-?[\d.]+) s$")


# ... and for the first SonarScan it sent each robot (server/outputs.py publish).
FIRST_SCAN = re.compile(r"first sonar scan of (\S+) sent, sim time (-?[\d.]+) s$")


def spawn_schedule(server_log: Path) -> list[tuple[float, str, Pose, float]]:
    """Each body the server made: the simulated time it was made at, its id and pose, and
    the simulated time of the first scan its client got (its controller's first step; inf
    if none went out)."""
    made, first_scan = [], {}
    for line in server_log.read_text(encoding="utf-8", errors="replace").splitlines():
        found = SPAWNED.search(line)
        if found:
            robot_id, x, y, theta, when = found.groups()
            made.append((float(when), robot_id, Pose(float(x), float(y), float(theta))))
        elif found := FIRST_SCAN.search(line):
            first_scan.setdefault(found.group(1), float(found.group(2)))
    return sorted(((when, robot_id, pose, first_scan.get(robot_id, math.inf))
                   for when, robot_id, pose in made), key=lambda entry: entry[0])


def replay_collisions(map_path: Path, schedule: list[tuple[float, str, Pose, float]],
                      start: float, end: float, jitter: float = 0.0, seed: int = 0) -> dict:
    """The run's robots again, without the wire: each body made at its pose and simulated
    time (as the server logged them), still until the tick of the first scan its client
    got, then the same controller stepped in this process and its command applied at
    once; collisions counted over the same window of simulated time. The robots' ages,
    the crowd and the window are the run's; only the wire is gone. ``jitter``: each start
    moved by up to that much in x and y (seeded), for the spread."""
    if jitter:
        rng = np.random.default_rng(seed)
        schedule = [(when, robot_id, Pose(pose.x + dx, pose.y + dy, pose.theta), first)
                    for (when, robot_id, pose, first), (dx, dy)
                    in zip(schedule, rng.uniform(-jitter, jitter, (len(schedule), 2)))]
    world = World(load_map(map_path))
    description, params = load_description(), load_params()
    pilots: dict[str, Pilot] = {}
    first_scan: dict[str, float] = {}
    pending = deque(schedule)
    bumps = 0
    while world.sim_time < end:
        while pending and pending[0][0] <= world.sim_time + 1e-9:
            _, robot_id, pose, first = pending.popleft()
            try:
                world.spawn(robot_id, description, pose=pose)
            except ValueError:
                continue  # the floor has moved on here: that pose is taken
            pilots[robot_id] = Pilot(description, params)
            first_scan[robot_id] = first
        if not pilots:  # nothing made yet: on to the first spawn's time
            world.step(max(world.tick_dt, pending[0][0] - world.sim_time) if pending
                       else end - world.sim_time)
            continue
        result = world.step_to_next_reading()
        bumps += sum(start < event.stamp <= end for event in result.collisions)
        rows, linear, angular = [], [], []
        for row, ticks in readings_by_robot(world, result).items():
            robot_id = world.robot_id(row)
            if result.sim_time < first_scan[robot_id] - 1e-9:
                continue  # its client had no scan yet: the body stands still
            command = pilots[robot_id].step(result.sim_time, ticks)
            rows.append(row)
            linear.append(command.linear)
            angular.append(command.angular)
        if rows:
            world.command_rows(np.array(rows), np.array(linear), np.array(angular))
    window = max(end - start, 1e-9)
    return {"collisions": bumps, "robots": len(pilots),
            "distance_m": sum(world.distance_travelled(r) for r in world.robot_ids),
            "per_robot_hour": bumps / max(1, len(pilots)) / window * 3600}


# ---------------------------------------------------------------------- output
def table(report: dict) -> str:
    s = report["setup"]
    floor = report["zenoh_round_trip"]
    lat = report["latency_ms"]
    goals = report["goals"]
    bumps = report["collisions"]

    def met(flag: bool) -> str:
        return "met" if flag else "NOT met"

    rows = [
        f"closed loop: {s['robots']} robots in {s['fleets']} fleet processes + the server, "
        f"{s['map']}, {s['window_s']:g} s window after {s['warmup_s']:g} s "
        f"(load {report['machine']['load']})",
        "| measure | value | goal |",
        "|---|---|---|",
        f"| Zenoh round trip, two Python processes via the router, idle (the floor) | "
        f"p50 {floor['p50_ms']:.2f} ms, p99 {floor['p99_ms']:.2f} ms | |",
        f"| real-time factor | {report['realtime_factor']:.3f} | >= 0.99: "
        f"{met(goals['realtime_factor'])} |",
        f"| reading-to-command latency | p50 {lat['p50']} ms, p90 {lat['p90']} ms, "
        f"p99 {lat['p99']} ms | p99 <= 20 ms: {met(goals['latency_p99_ms'])} |",
        f"| ticks answered / lost / late | {report['answered']} / {report['commands_lost']} / "
        f"{report['late']} | none lost: {met(goals['commands_lost'])} |",
        f"| collisions in the window, over Zenoh / the same starts replayed in one process "
        f"(as logged, then moved by up to {1e3 * REPLAY_JITTER:g} mm) | "
        f"{bumps['over_zenoh']} / {', '.join(map(str, bumps['in_process']))} "
        f"({report['collisions_per_robot_hour']:.1f} / "
        f"{report['inproc_collisions_per_robot_hour']:.1f} per robot-hour) | the wire adds "
        f"none (at most one more draw like the replays, 99 %: "
        f"{bumps['in_process_bound']:.0f}): "
        f"{met(goals['collisions'])} |",
    ]
    return "\n".join(rows)


