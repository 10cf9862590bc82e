"""``wallsim eval``: the paper's claim as numbers, over many random starts.

Each episode draws a random start in the region (the map's default start region when none
is given) and a random heading from its own seed (``--seed K``: episodes K, K+1, ...), runs
for ``--duration`` simulated seconds, and is judged from the true pose and the map's
geometry. ``--transport inproc`` steps the engine and the controller in this process;
``zenoh`` runs real ``wallsim server --lockstep`` and ``wallsim robot`` processes. Both give
the same trajectories for the same seed (with ``--robots 1``: over Zenoh, more robots join
the world as their processes come up).

Beyond the paper: ``--robots K`` puts K robots in each episode's world (robot k from its own
start; metrics per robot, the summary over every robot), ``--follow`` asks for a wall
(``any``, the paper's, ``outer``, ``inner``, ``left``, ``right``: the controller's ``follow``
parameter) and reports whether the robot followed that one.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing
import sys
import tempfile
import threading
from pathlib import Path

import msgspec

from common.args import add_region_arguments, region_from_args, resolve_map
from common.description import load_description
from common.errors import WallsimError
from common.maps import load_map
from common.processes import free_endpoint
from lab.episodes import (
    EpisodeRecord,
    EpisodeSpec,
    LockstepServer,
    as_arrays,
    headings,
    run_inproc_robots,
    run_zenoh_robots,
    start_pose,
)
from lab.metrics import Limits, Trajectory, episode_metrics, summarize
from robot.controller import FOLLOW_CHOICES, load_params, with_follow
from server.faults import parse_fault

EPISODE_KEYS = ("seed", "start", "success", "collisions", "found_wall_at", "wall",
                "time_in_band", "time_in_limits", "mean_abs_error", "tracking_losses", "laps",
                "distance_travelled", "robot", "wall_kind", "wall_side", "on_obstacle",
                "settled_at", "as_asked")


def add_arguments(parser) -> None:
    parser.add_argument("--map", required=True, metavar="PATH")
    parser.add_argument("--description", default=None, metavar="FILE",
                        help="robot description (default: the shipped robot)")
    parser.add_argument("--params", default=None, metavar="FILE",
                        help="wall follower parameters (default: the shipped ones)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--duration", type=float, default=300.0, metavar="SIM_S")
    parser.add_argument("--seed", type=int, default=0, metavar="K")
    add_region_arguments(parser)
    parser.add_argument("--transport", choices=["inproc", "zenoh"], default="inproc")
    parser.add_argument("--jobs", type=int, default=1, metavar="J",
                        help="episodes run side by side (processes; servers for zenoh)")
    parser.add_argument("--fault", action="append", default=[], metavar="SENSOR:KIND@T[:ARG]",
                        help="a sensor fault from T simulated seconds into each episode: "
                        "silent, stuck, noisy@T:STD, dropout@T:P (ROBOT:SENSOR:KIND@T[:ARG] "
                        "also accepted); repeatable")
    parser.add_argument("--sensor-noise", default=None, metavar="FIELD=VALUE,...",
                        help="range noise on every sensor of the description: noise_std, "
                        "noise_proportional, dropout_probability, outlier_probability "
                        "(e.g. noise_std=0.02,dropout_probability=0.05)")
    parser.add_argument("--robots", type=int, default=1, metavar="K",
                        help="robots in each episode's world, each from its own start")
    parser.add_argument("--follow", choices=FOLLOW_CHOICES, default=None,
                        help="the wall to follow (default: the params file's, 'any' as the "
                        "paper: the first one met)")
    parser.add_argument("--json", default=None, metavar="OUT")
    parser.add_argument("--csv", default=None, metavar="OUT")
    parser.add_argument("--plot", default=None, metavar="OUT.png")
    parser.add_argument("--log-dir", default=None, help="zenoh transport: process logs")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _fault_texts(faults: list[str]) -> list[str]:
    texts = [f if f.split("@", 1)[0].count(":") >= 2 else f"*:{f}" for f in faults]
    for text in texts:
        parse_fault(text)  # a bad fault fails now, with its one-line error
    return texts


NOISE_FIELDS = ("noise_std", "noise_proportional", "dropout_probability", "outlier_probability")


def sensor_noise(text: str | None) -> dict[str, float]:
    """``--sensor-noise noise_std=0.02,dropout_probability=0.05`` as a dict (checked)."""
    if not text:
        return {}
    noise = {}
    for item in text.split(","):
        name, _, value = item.partition("=")
        name = name.strip()
        if name not in NOISE_FIELDS:
            raise WallsimError("--sensor-noise", f"unknown field {name!r} (known: "
                               f"{', '.join(NOISE_FIELDS)})")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not (math.isfinite(number) and number >= 0 and (name == "noise_std" or number <= 1)):
            raise WallsimError("--sensor-noise", f"{name}: expected a number >= 0"
                               f"{'' if name == 'noise_std' else ' and <= 1'}, got {value!r}")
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
    if args.robots < 1:
        raise WallsimError("--robots", f"expected at least 1, got {args.robots}")
    if args.seed < 0:
        raise WallsimError("--seed", f"expected a non-negative integer, got {args.seed}")
    region = region_from_args(args)
    map_path = resolve_map(args.map)
    world_map = load_map(map_path)
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise WallsimError("--plot", "needs matplotlib: pip install 'wallsim[plot]'") \
                from None
    return map_path, world_map, region


def run(args) -> int:
    map_path, world_map, region = _validate(args)
    noise = sensor_noise(args.sensor_noise)
    description = with_sensor_noise(load_description(args.description), noise)
    params = with_follow(load_params(args.params), args.follow)
    faults = _fault_texts(args.fault)
    specs = [EpisodeSpec(i, args.seed + i, args.duration, region, args.robots)
             for i in range(args.episodes)]
    progress = Progress(len(specs), enabled=not args.quiet and sys.stderr.isatty())
    if args.transport == "inproc":
        records = _run_inproc_all(specs, map_path, args, faults, progress)
    else:
        records = _run_zenoh_all(specs, map_path, args, faults, progress)
    progress.done()
    records = [record for robots in records for record in robots]  # episode, then robot
    limits = Limits.for_params(params, min(s.max_range for s in description.sensors))
    episodes = [_episode(record, world_map, limits, params.follow) for record in records]
    summary = summarize([metrics for _, metrics in episodes])
    summary["robots_per_episode"] = args.robots
    print(format_table(episodes, summary, args.robots > 1))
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
    row = {"seed": record.spec.seed, "start": start_pose(record), "success": metrics.success,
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


def _init_worker(map_path: str, description_path, params_path, faults: list[str],
                 follow: str | None = None, noise: dict | None = None) -> None:
    _worker_state.update(world_map=load_map(map_path),
                         description=with_sensor_noise(load_description(description_path),
                                                       noise or {}),
                         params=with_follow(load_params(params_path), follow),
                         faults=[parse_fault(f) for f in faults])


def _run_one_inproc(spec: EpisodeSpec) -> list[EpisodeRecord]:
    s = _worker_state
    return run_inproc_robots(spec, s["world_map"], s["description"], s["params"], s["faults"])


def _run_inproc_all(specs, map_path, args, faults, progress) -> list[list[EpisodeRecord]]:
    init = (str(map_path), args.description, args.params, faults, args.follow,
            sensor_noise(args.sensor_noise))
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
    noise = sensor_noise(args.sensor_noise)
    if noise:  # the robot processes read the noisy description from a file
        noisy = with_sensor_noise(load_description(args.description), noise)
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
            f"{'ok':>3} {'bumps':>5} {'found':>7} {'wall':>7} {'band':>7} "
            f"{'limits':>7} {'err':>6} {'lost':>4} {'laps':>5} {'dist':>7}")
    lines = [head, "-" * len(head)]
    for row, _ in episodes:
        who = f"{row['seed']:>5} {row['robot']:>7}" if robots else f"{row['seed']:>5}"
        lines.append(
            f"{who} {'yes' if row['success'] else 'NO':>3} {row['collisions']:>5} "
            f"{_fmt(row['found_wall_at'], '.1f', unit='s'):>7} {row['wall'] or '-':>7} "
            f"{_fmt(row['time_in_band'], '.1f', 100, '%'):>7} "
            f"{_fmt(row['time_in_limits'], '.1f', 100, '%'):>7} "
            f"{_fmt(row['mean_abs_error'], '.2f'):>6} {row['tracking_losses']:>4} "
            f"{row['laps']:>5.1f} {row['distance_travelled']:>6.0f}m")
    lines.append("-" * len(head))
    s = summary
    lines.append(
        f"episodes {s['episodes']}, success rate {_fmt(s['success_rate'], '.1f', 100, '%')}, "
        f"collisions {s['collisions']}, tracking losses {s['tracking_losses']}; medians: "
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


def write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as out:
        writer = csv.writer(out)
        header = [k for k in EPISODE_KEYS if k != "start"]
        writer.writerow(header[:1] + ["start_x", "start_y", "start_theta"] + header[1:])
        for row in rows:
            start = row["start"]
            writer.writerow([row["seed"], start["x"], start["y"], start["theta"]]
                            + [row[k] for k in header[1:]])
