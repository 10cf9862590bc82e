"""Eval speed: simulated seconds per wall second of the wall follower's episodes, in one
process and over Zenoh lockstep, and in-process episodes over --jobs 1 and 2. Medians of
repeats, measured side by side in one run (the machine is shared: compare ratios).

    .venv/bin/python benchmarks/eval_speed.py            # 5 x 120 s; lockstep 30 s vs 120 s;
                                                         # 24 x 600 s over --jobs 1 and 2
    .venv/bin/python benchmarks/eval_speed.py --quick    # a smoke run, seconds

``measure()`` returns the figures as a dict (for ``wallsim bench eval``); ``main(argv)``
prints them as a table.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.description import load_description  # noqa: E402
from common.maps import load_map  # noqa: E402
from common.processes import free_endpoint  # noqa: E402
from lab.episodes import EpisodeSpec, LockstepServer, run_inproc, run_zenoh  # noqa: E402
from lab.eval import _init_worker, _run_one_inproc  # noqa: E402  (what `wallsim eval` runs)
from robot.controller import load_params  # noqa: E402

MAP = ROOT / "maps" / "dd.yaml"


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def inproc(duration: float, repeats: int) -> dict:
    """One robot, engine and controller in this process: the median of ``repeats``
    episodes (seeds 0, 1, ...), after one untimed episode that loads the kernels."""
    world_map, description, params = load_map(MAP), load_description(), load_params()

    def episode(seed: int) -> float:
        return _timed(lambda: run_inproc(EpisodeSpec(0, seed, duration), world_map,
                                         description, params))

    episode(0)
    times = [episode(seed) for seed in range(repeats)]
    return {"duration_s": duration, "repeats": repeats, "wall_s": times,
            "rate": duration / statistics.median(times)}


def lockstep(short: float, long: float, repeats: int) -> dict:
    """One robot over Zenoh: a ``wallsim server --lockstep`` and a ``wallsim robot``
    process per episode. The steady rate is the marginal one between a short and a long
    episode (it cancels the robot process's start-up); the whole-episode rate keeps it."""
    logs = Path(tempfile.mkdtemp(prefix="wallsim-bench-eval-"))
    server = LockstepServer(MAP, free_endpoint(), logs / "server.log", [], None)
    try:
        def episode(duration: float, seed: int) -> float:
            return _timed(lambda: run_zenoh(EpisodeSpec(0, seed, duration), server,
                                            logs / "robot.log", None, None))

        shorts, longs = [], []
        for seed in range(repeats):  # alternate, so the load falls on both alike
            shorts.append(episode(short, seed))
            longs.append(episode(long, seed))
    except BaseException:
        print(f"eval_speed: the lockstep logs are in {logs}", file=sys.stderr)
        raise
    finally:
        server.close()
    shutil.rmtree(logs, ignore_errors=True)
    extra = statistics.median(longs) - statistics.median(shorts)
    steady = (long - short) / extra if extra > 0 else math.nan
    return {"short_s": short, "long_s": long, "repeats": repeats, "short_wall_s": shorts,
            "long_wall_s": longs, "steady_rate": steady,
            "whole_rate": long / statistics.median(longs),
            "startup_s": statistics.median(shorts) - short / steady if steady > 0 else math.nan}


def jobs(jobs: int, episodes: int, duration: float) -> dict:
    """``episodes`` in-process episodes as ``wallsim eval --jobs`` runs them (a spawn pool
    over the same worker functions), wall time including the pool's start-up."""
    specs = [EpisodeSpec(i, i, duration) for i in range(episodes)]
    init = (str(MAP), None, None, [])
    start = time.perf_counter()
    if jobs == 1:
        _init_worker(*init)
        for spec in specs:
            _run_one_inproc(spec)
    else:
        with multiprocessing.get_context("spawn").Pool(jobs, _init_worker, init) as pool:
            list(pool.imap_unordered(_run_one_inproc, specs))
    wall = time.perf_counter() - start
    return {"jobs": jobs, "episodes": episodes, "duration_s": duration, "wall_s": wall,
            "rate": episodes * duration / wall}


def pool_startup(jobs: int) -> float:
    """Wall s to start a spawn pool of ``jobs`` workers (each imports the engine and loads
    the map) and run one 0.1 s episode in each: the fixed cost of --jobs > 1."""
    init = (str(MAP), None, None, [])
    start = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(jobs, _init_worker, init) as pool:
        list(pool.imap_unordered(_run_one_inproc, [EpisodeSpec(i, i, 0.1) for i in range(jobs)]))
    return time.perf_counter() - start


def machine() -> dict:
    return {"cpus": os.cpu_count(), "load_1_5_15": [round(x, 2) for x in os.getloadavg()],
            "uptime": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()}


def measure(duration: float = 120.0, repeats: int = 5, short: float = 30.0,
            job_episodes: int = 24, job_duration: float = 600.0, progress=None) -> dict:
    """Every eval-speed figure, as a dict."""
    say = progress or (lambda message: None)
    figures = {"machine_before": machine()}
    say(f"inproc: {repeats} x {duration:g} s")
    figures["inproc"] = inproc(duration, repeats)
    say(f"lockstep: {repeats} x ({short:g} s, {duration:g} s)")
    figures["lockstep"] = lockstep(short, duration, repeats)
    say(f"jobs: {job_episodes} x {job_duration:g} s, --jobs 1 then 2")
    figures["jobs1"] = jobs(1, job_episodes, job_duration)
    figures["jobs2"] = jobs(2, job_episodes, job_duration)
    figures["jobs_speedup"] = figures["jobs2"]["rate"] / figures["jobs1"]["rate"]
    figures["pool_startup_s"] = pool_startup(2)
    figures["machine_after"] = machine()
    return figures


def _x(rate: float) -> str:
    return f"{rate:,.0f}x" if math.isfinite(rate) else "n/a (noise above the difference)"


def table(f: dict) -> str:
    i, z, j1, j2 = f["inproc"], f["lockstep"], f["jobs1"], f["jobs2"]
    return "\n".join([
        "| measure | simulated s per wall s |",
        "|---|---|",
        f"| inproc, 1 robot, median of {i['repeats']} x {i['duration_s']:g} s | "
        f"{i['rate']:,.0f}x |",
        f"| zenoh lockstep, 1 robot, steady (marginal {z['long_s']:g} s - {z['short_s']:g} s, "
        f"medians of {z['repeats']}) | {_x(z['steady_rate'])} |",
        f"| zenoh lockstep, 1 robot, whole {z['long_s']:g} s episode incl. start-up "
        f"({z['startup_s']:.1f} s) | {_x(z['whole_rate'])} |",
        f"| inproc, {j1['episodes']} episodes x {j1['duration_s']:g} s, --jobs 1 | "
        f"{j1['rate']:,.0f}x |",
        f"| inproc, {j2['episodes']} episodes x {j2['duration_s']:g} s, --jobs 2 | "
        f"{j2['rate']:,.0f}x ({f['jobs_speedup']:.2f} times --jobs 1; the pool's start-up "
        f"alone: {f['pool_startup_s']:.1f} s) |",
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=120.0, help="simulated s")
    parser.add_argument("--short", type=float, default=30.0,
                        help="the short lockstep episode, simulated s")
    parser.add_argument("--job-episodes", type=int, default=24)
    parser.add_argument("--job-duration", type=float, default=600.0,
                        help="simulated s per --jobs episode (the paper's 600 s)")
    parser.add_argument("--quick", action="store_true", help="a smoke run of a few seconds")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    if args.quick:
        args.repeats, args.duration, args.short = 1, 6.0, 2.0
        args.job_episodes, args.job_duration = 2, 10.0
    figures = measure(args.duration, args.repeats, args.short, args.job_episodes,
                      args.job_duration,
                      progress=lambda m: print(f"[eval_speed] {m}", file=sys.stderr, flush=True))
    print(f"machine: {figures['machine_before']['uptime']}")
    print(table(figures))
    print(f"machine after: {figures['machine_after']['uptime']}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
