"""``wallsim eval``: the paper's claim as numbers, over many random starts.

Each episode draws a random start in the region (the map's default start region when none
is given) and a random heading from its own seed (``--seed K``: episodes K, K+1, ...), runs
for ``--duration`` simulated seconds, and is judged from the true pose and the map's
geometry. ``--transport inproc`` steps the engine and the controller in this process;
``zenoh`` runs real ``wallsim server --lockstep`` and ``wallsim robot`` processes. Both give
the same trajectories for the same seed. Each episode also records how its start was found
(``start_fallback``: the map's default pose after the random tries failed; ``start_tries``),
the table shows it and a run whose starts fell back says so on stderr. The map is loaded
once and handed to the worker processes.

Beyond the paper: ``--robots K`` puts K robots in each episode's world (robot k from its own
start; metrics per robot, the summary over every robot; over Zenoh, the robots join the
world as their processes come up), ``--follow`` asks for a wall (``any``, the paper's,
``outer``, ``inner``, ``left``, ``right``: the controller's ``follow`` parameter) and reports
whether the robot followed that one, ``--sensor-noise`` adds range noise to every sonar.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing
import sys
import tempfile
import threading
from pathlib import Path

import msgspec

from common import args as flags
from common.args import add_region_arguments, region_from_args, resolve_map
from common.description import load_description
from common.errors import WallsimError
from common.maps import WorldMap, load_map
from common.processes import free_endpoint
from common.wire import echo
from lab.episodes import (
    EpisodeRecord,
    EpisodeSpec,
    LockstepServer,
    as_arrays,
    headings,
    replay_placement,
    robot_seed,
    run_inproc_robots,
    run_zenoh_robots,
    start_pose,
)
from lab.metrics import Limits, Trajectory, episode_metrics, summarize
from robot.controller import FOLLOW_CHOICES, load_params, with_follow
from robot.pilot import require_senses, sonar_range
from server.faults import parse_fault

MAX_EPISODES = 1_000_000
MAX_JOBS = 256
MAX_ROBOTS = 1000  # robots in one episode's world (lab/episodes.py MAX_ROBOTS)

EPISODE_KEYS = ("seed", "start", "start_fallback", "start_tries", "success", "collisions",
                "found_wall_at", "wall", "time_in_band", "time_in_limits", "mean_abs_error",
                "tracking_losses", "laps", "distance_travelled", "robot", "wall_kind",
                "wall_side", "on_obstacle", "settled_at", "as_asked")


def add_arguments(parser) -> None:
    parser.add_argument("--map", required=True, type=flags.input_file, metavar="PATH")
    parser.add_argument("--description", type=flags.input_file, default=None, metavar="FILE",
                        help="robot description (default: the shipped robot)")
    parser.add_argument("--params", type=flags.input_file, default=None, metavar="FILE",
                        help="wall follower parameters (default: the shipped ones)")
    parser.add_argument("--episodes", type=flags.integer(1, MAX_EPISODES), default=20,
                        help=f"in [1, {MAX_EPISODES}] (default %(default)s)")
    parser.add_argument("--duration", type=flags.number(0.1, 1e6, unit="s"),
                        default=300.0, metavar="SIM_S", help="simulated seconds per episode, "
                        "in [0.1, 1e6] (default %(default)s)")
    parser.add_argument("--seed", type=flags.seed, default=0, metavar="K",
                        help="the first episode's seed, in [0, 2^63) (episodes K, K+1, ...)")
    add_region_arguments(parser)
    parser.add_argument("--transport", choices=["inproc", "zenoh"], default="inproc")
    parser.add_argument("--jobs", type=flags.integer(1, MAX_JOBS), default=1, metavar="J",
                        help="episodes run side by side (processes; servers for zenoh)")
    parser.add_argument("--fault", action="append", default=[], metavar="SENSOR:KIND@T[:ARG]",
                        help="a sensor fault from T simulated seconds into each episode: "
                        "silent, stuck, noisy@T:STD, dropout@T:P (ROBOT:SENSOR:KIND@T[:ARG] "
                        "also accepted); repeatable")
    parser.add_argument("--sensor-noise", type=sensor_noise, default={},
                        metavar="FIELD=VALUE,...", help="range noise on every sensor of the "
                        "description: noise_std (m, in [0, 100]), noise_proportional, "
                        "dropout_probability, outlier_probability (each in [0, 1]), e.g. "
                        "noise_std=0.02,dropout_probability=0.05")
    parser.add_argument("--robots", type=flags.integer(1, MAX_ROBOTS), default=1, metavar="K",
                        help=f"robots in each episode's world, each from its own start, in "
                        f"[1, {MAX_ROBOTS}] (default 1)")
    parser.add_argument("--follow", choices=FOLLOW_CHOICES, default=None,
                        help="the wall to follow (default: the params file's, 'any' as the "
                        "paper: the first one met)")
    parser.add_argument("--json", type=flags.output_file, default=None, metavar="OUT")
    parser.add_argument("--csv", type=flags.output_file, default=None, metavar="OUT")
    parser.add_argument("--plot", type=flags.output_file, default=None, metavar="OUT.png")
    parser.add_argument("--log-dir", default=None, help="zenoh transport: process logs")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _fault_texts(faults: list[str]) -> list[str]:
    texts = [f if f.split("@", 1)[0].count(":") >= 2 else f"*:{f}" for f in faults]
    for text in texts:
        parse_fault(text)  # a bad fault fails now, with its one-line error
    return texts


NOISE_FIELDS = ("noise_std", "noise_proportional", "dropout_probability", "outlier_probability")
MAX_NOISE_STD = 100.0  # m


def sensor_noise(text: str) -> dict[str, float]:
    """An argparse type: ``noise_std=0.02,dropout_probability=0.05`` as a dict (checked)."""
    noise = {}
    for item in text.split(",") if text else ():
        name, _, value = item.partition("=")
        name = name.strip()
        if name not in NOISE_FIELDS:
            raise argparse.ArgumentTypeError(f"unknown field {echo(name, 40)} (known: "
                                             f"{', '.join(NOISE_FIELDS)})")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        high = MAX_NOISE_STD if name == "noise_std" else 1.0
        if not (math.isfinite(number) and 0 <= number <= high):
            raise argparse.ArgumentTypeError(f"{name}: expected a number in [0, {high:g}], "
                                             f"got {echo(value, 40)}")
        noise[name] = number
    return noise


def with_sensor_noise(description, noise: dict[str, float]):
    """The description with these noise fields on every sensor."""
    if not noise:
        return description
    sensors = [msgspec.structs.replace(s, **noise) for s in description.sensors]
    return msgspec.structs.replace(description, sensors=sensors)


def _validate(args):
    if args.episodes < 1:
        raise WallsimError("--episodes", f"expected at least 1, got {args.episodes}")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise WallsimError("--duration", f"expected a positive number, got {args.duration}")
    if args.jobs < 1:
        raise WallsimError("--jobs", f"expected at least 1, got {args.jobs}")
    if not 1 <= args.robots <= MAX_ROBOTS:
        raise WallsimError("--robots", f"expected 1 to {MAX_ROBOTS}, got {args.robots}")
    if args.seed + args.episodes - 1 + robot_seed(0, args.robots - 1) > flags.SEED_MAX:
        raise WallsimError("--seed", f"with --robots {args.robots}, the robots' seeds go "
                           "beyond 2^63")
    if args.seed < 0 or args.seed + args.episodes > flags.SEED_MAX + 1:
        raise WallsimError("--seed", f"the episodes' seeds K .. K + {args.episodes - 1} must "
                           f"be in [0, 2^63), got K = {args.seed}")
    region = region_from_args(args)
    if args.log_dir is not None:
        flags.make_folder("--log-dir", args.log_dir)
    map_path = resolve_map(args.map)
    world_map = load_map(map_path)
    _check_region(region, world_map)
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise WallsimError("--plot", "needs matplotlib: pip install 'wallsim[plot]'") \
                from None
    return map_path, world_map, region


def _check_region(region, world_map) -> None:
    """A start region that misses the map entirely can only ever give the default pose."""
    if region is None:
        return
    xmin, ymin, xmax, ymax = world_map.bounds
    (x0, x1), (y0, y1) = region.x, region.y
    if x1 < xmin or x0 > xmax or y1 < ymin or y0 > ymax:
        raise WallsimError("--x-range/--y-range",
                           f"the region x {x0:g} .. {x1:g}, y {y0:g} .. {y1:g} lies outside "
                           f"the map {world_map.name!r} (x {xmin:g} .. {xmax:g}, "
                           f"y {ymin:g} .. {ymax:g})")


def run(args) -> int:
    map_path, world_map, region = _validate(args)
    description = with_sensor_noise(load_description(args.description), args.sensor_noise)
    require_senses(description, args.description)
    params = with_follow(load_params(args.params), args.follow)
    faults = _fault_texts(args.fault)
    specs = [EpisodeSpec(i, args.seed + i, args.duration, region, args.robots)
             for i in range(args.episodes)]
    progress = Progress(len(specs), enabled=not args.quiet and sys.stderr.isatty())
    if args.transport == "inproc":
        records = _run_inproc_all(specs, world_map, args, faults, progress)
    else:
        records = _run_zenoh_all(specs, map_path, args, faults, progress)
        for robots in records:  # the server does not report it; the same draws replay it
            placement = replay_placement(robots[0].spec, world_map, description)
            robots[0].start_fallback, robots[0].start_tries = placement.fallback, placement.tries
    progress.done()
    records = [record for robots in records for record in robots]  # episode, then robot
    limits = Limits.for_params(params, sonar_range(description))
    episodes = [_episode(record, world_map, limits, params.follow) for record in records]
    summary = summarize([metrics for _, metrics in episodes])
    summary["start_fallbacks"] = sum(bool(r.start_fallback) for r in records)
    if args.robots > 1:
        summary["robots_per_episode"] = args.robots
    print(format_table(episodes, summary, args.robots > 1))
    _warn_fallbacks(summary["start_fallbacks"], len(records), world_map)
    report = {"map": str(args.map), "transport": args.transport, "duration": args.duration,
              "follow": params.follow, "robots": args.robots,
              "episodes": [row for row, _ in episodes], "summary": summary}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    if args.csv:
        write_csv(Path(args.csv), [row for row, _ in episodes])
    if args.plot:
        from lab.plots import plot_trajectories

        plot_trajectories(Path(args.plot), world_map, records, episodes)
    return 0


def _episode(record: EpisodeRecord, world_map, limits: Limits, follow: str = "any"):
    t, xy, tracked = as_arrays(record)
    metrics = episode_metrics(Trajectory(t, xy, tracked, headings(record)), world_map, limits,
                              collisions=record.collisions,
                              tracking_losses=record.tracking_losses,
                              found_wall_at=record.found_wall_at, follow=follow)
    row = {"seed": record.spec.seed, "start": start_pose(record),
           "start_fallback": record.start_fallback, "start_tries": record.start_tries,
           "success": metrics.success,
           "collisions": metrics.collisions, "found_wall_at": metrics.found_wall_at,
           "wall": metrics.wall, "time_in_band": metrics.time_in_band,
           "time_in_limits": metrics.time_in_limits, "mean_abs_error": metrics.mean_abs_error,
           "tracking_losses": metrics.tracking_losses, "laps": metrics.laps,
           "distance_travelled": metrics.distance_travelled, "robot": record.robot,
           "wall_kind": metrics.wall_kind, "wall_side": metrics.wall_side,
           "on_obstacle": metrics.on_obstacle, "settled_at": metrics.settled_at,
           "as_asked": metrics.as_asked}
    return row, metrics


# ---------------------------------------------------------------------- transports
_worker_state: dict = {}


def _warn_fallbacks(count: int, total: int, world_map) -> None:
    if not count:
        return
    spawn = world_map.spawn
    where = f"the map's default pose ({spawn.x:g}, {spawn.y:g})"
    if count == total:
        print(f"warning: every start ({count} of {total}) fell back to {where}: the start "
              "region has no free place for the robot", file=sys.stderr)
    else:
        print(f"warning: {count} of {total} starts fell back to {where}", file=sys.stderr)


def _init_worker(world_map, description_path, params_path, faults: list[str],
                 follow: str | None = None, noise: dict | None = None) -> None:
    """A worker's state; ``world_map`` is the parent's WorldMap (pickled: the map is loaded
    once per eval) or a path to load."""
    if not isinstance(world_map, WorldMap):
        world_map = load_map(world_map)
    _worker_state.update(world_map=world_map,
                         description=with_sensor_noise(load_description(description_path),
                                                       noise or {}),
                         params=with_follow(load_params(params_path), follow),
                         faults=[parse_fault(f) for f in faults])


def _run_one_inproc(spec: EpisodeSpec) -> list[EpisodeRecord]:
    s = _worker_state
    return run_inproc_robots(spec, s["world_map"], s["description"], s["params"], s["faults"])


def _run_inproc_all(specs, world_map, args, faults, progress) -> list[list[EpisodeRecord]]:
    init = (world_map, args.description, args.params, faults, args.follow, args.sensor_noise)
    if args.jobs == 1:
        _init_worker(*init)
        records = []
        for spec in specs:
            records.append(_run_one_inproc(spec))
            progress.step()
        return records
    context = multiprocessing.get_context("spawn")  # never fork (Zenoh, threads)
    records = [None] * len(specs)
    with context.Pool(args.jobs, initializer=_init_worker, initargs=init) as pool:
        for robots in pool.imap_unordered(_run_one_inproc, specs):
            records[robots[0].spec.index] = robots
            progress.step()
    return records


def _run_zenoh_all(specs, map_path, args, faults, progress) -> list[list[EpisodeRecord]]:
    log_dir = Path(args.log_dir or tempfile.mkdtemp(prefix="wallsim-eval-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    description = Path(args.description) if args.description else None
    if args.sensor_noise:  # the robot processes read the noisy description from a file
        noisy = with_sensor_noise(load_description(args.description), args.sensor_noise)
        description = log_dir / "description.yaml"
        description.write_bytes(msgspec.yaml.encode(noisy))
    params = Path(args.params) if args.params else None
    records: list[list[EpisodeRecord] | None] = [None] * len(specs)
    errors: list[BaseException] = []
    lock = threading.Lock()
    pending = list(reversed(specs))

    def job(number: int) -> None:
        server = None
        try:
            server = LockstepServer(map_path, free_endpoint(),
                                    log_dir / f"server{number}.log", faults, description)
            while True:
                with lock:
                    if not pending or errors:
                        return
                    spec = pending.pop()
                record = run_zenoh_robots(spec, server, log_dir / f"robot{spec.index}.log",
                                          description, params, args.follow)
                with lock:
                    records[spec.index] = record
                progress.step()
        except BaseException as exc:  # reported once all jobs have stopped
            with lock:
                errors.append(exc)
        finally:
            if server is not None:
                server.close()

    threads = [threading.Thread(target=job, args=(n,)) for n in range(args.jobs)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if errors:
        error = errors[0]
        if isinstance(error, WallsimError):
            raise error
        raise WallsimError(log_dir, f"an episode failed: {error!r}")
    return records


# ---------------------------------------------------------------------- output
class Progress:
    """A one-line progress bar on stderr (only on a terminal)."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.count = total, enabled, 0
        self._lock = threading.Lock()
        self._draw()

    def step(self) -> None:
        with self._lock:
            self.count += 1
            self._draw()

    def _draw(self) -> None:
        if self.enabled:
            width = 30
            filled = int(width * self.count / max(1, self.total))
            sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] "
                             f"{self.count}/{self.total} episodes")
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def _fmt(value, spec: str = ".2f", scale: float = 1.0, unit: str = "") -> str:
    if value is None:
        return "-"
    return f"{value * scale:{spec}}{unit}"


def format_table(episodes, summary: dict, robots: bool = False) -> str:
    head = (f"{'seed':>5} {'robot':>7} " if robots else f"{'seed':>5} ") + (
            f"{'start':>7} {'ok':>3} {'bumps':>5} {'found':>7} {'wall':>7} "
            f"{'band':>7} {'limits':>7} {'err':>6} {'lost':>4} {'laps':>5} {'dist':>7}")
    lines = [head, "-" * len(head)]
    for row, _ in episodes:
        who = f"{row['seed']:>5} {row['robot']:>7}" if robots else f"{row['seed']:>5}"
        lines.append(
            f"{who} {_start_words(row):>7} {'yes' if row['success'] else 'NO':>3} "
            f"{row['collisions']:>5} "
            f"{_fmt(row['found_wall_at'], '.1f', unit='s'):>7} {row['wall'] or '-':>7} "
            f"{_fmt(row['time_in_band'], '.1f', 100, '%'):>7} "
            f"{_fmt(row['time_in_limits'], '.1f', 100, '%'):>7} "
            f"{_fmt(row['mean_abs_error'], '.2f'):>6} {row['tracking_losses']:>4} "
            f"{row['laps']:>5.1f} {row['distance_travelled']:>6.0f}m")
    lines.append("-" * len(head))
    s = summary
    lines.append(
        f"episodes {s['episodes']}, success rate {_fmt(s['success_rate'], '.1f', 100, '%')}, "
        f"collisions {s['collisions']}, tracking losses {s['tracking_losses']}, "
        f"start fallbacks {s.get('start_fallbacks', 0)}; medians: "
        f"found at {_fmt(s['median_found_wall_at'], '.1f', unit=' s')}, "
        f"in band {_fmt(s['median_time_in_band'], '.1f', 100, '%')}, "
        f"in limits {_fmt(s['median_time_in_limits'], '.1f', 100, '%')}, "
        f"error {_fmt(s['median_mean_abs_error'], '.2f', unit=' m')}, "
        f"laps {_fmt(s['median_laps'], '.1f')}, "
        f"distance {_fmt(s['median_distance_travelled'], '.0f', unit=' m')}")
    extra = []
    if robots:
        extra.append(f"{s['robots_per_episode']} robots an episode: the {s['episodes']} "
                     "'episodes' above are robot runs, every robot counted")
    if s.get("on_obstacle"):
        extra.append(f"{s['on_obstacle']} following an obstacle")
    if s.get("as_asked_rate") is not None:
        extra.append(f"followed the wall asked for {_fmt(s['as_asked_rate'], '.1f', 100, '%')}")
    if s.get("median_settled_at") is not None:
        extra.append(f"median settled at {_fmt(s['median_settled_at'], '.1f', unit=' s')}, "
                     f"never settled {s['never_settled']}")
    if extra:
        lines.append("; ".join(extra))
    return "\n".join(lines)


def _start_words(row: dict) -> str:
    """How the start was found: "try N" (the Nth random try was free) or "DEFAULT" (none
    was: the map's default pose)."""
    if row.get("start_fallback"):
        return "DEFAULT"
    tries = row.get("start_tries")
    return "-" if not tries else f"try {tries}"


def write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as out:
        writer = csv.writer(out)
        header = [k for k in EPISODE_KEYS if k != "start"]
        writer.writerow(header[:1] + ["start_x", "start_y", "start_theta"] + header[1:])
        for row in rows:
            start = row["start"]
            writer.writerow([row["seed"], start["x"], start["y"], start["theta"]]
                            + [row[k] for k in header[1:]])
