"""Simulated seconds per wall second: one robot in-process, one robot over Zenoh lockstep,
and in-process episodes spread over --jobs. Medians of repeated runs, measured side by side
in one run of this script (the machine is shared and noisy: compare ratios, not absolutes).

    .venv/bin/python benchmarks/speed.py --repeats 5
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lab.demo import free_port  # noqa: E402
from common.description import load_description  # noqa: E402
from lab.eval import _init_worker, _run_one_inproc  # noqa: E402
from lab.episodes import EpisodeSpec, LockstepServer, run_inproc, run_zenoh  # noqa: E402
from common.maps import load_map  # noqa: E402
from robot.controller import load_params  # noqa: E402

MAP = Path(__file__).resolve().parent.parent / "maps" / "dd.yaml"


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def inproc_rate(duration: float, repeats: int) -> float:
    world_map, description, params = load_map(MAP), load_description(), load_params()
    times = [timed(lambda s=seed: run_inproc(EpisodeSpec(0, s, duration), world_map,
                                             description, params))
             for seed in range(repeats)]
    return duration / statistics.median(times)


def zenoh_rate(short: float, long: float, repeats: int) -> tuple[float, float]:
    """(steady rate, whole-episode rate): the marginal rate between a short and a long
    episode cancels the robot process's start-up."""
    logs = Path(tempfile.mkdtemp(prefix="wallsim-bench-"))
    server = LockstepServer(MAP, f"tcp/127.0.0.1:{free_port()}", logs / "server.log", [], None)
    try:
        def episode(duration, seed):
            return timed(lambda: run_zenoh(EpisodeSpec(0, seed, duration), server,
                                           logs / "robot.log", None, None))
        shorts = [episode(short, seed) for seed in range(repeats)]
        longs = [episode(long, seed) for seed in range(repeats)]
    finally:
        server.close()
    steady = (long - short) / (statistics.median(longs) - statistics.median(shorts))
    return steady, long / statistics.median(longs)


def jobs_rate(jobs: int, episodes: int, duration: float) -> float:
    import multiprocessing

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
    return episodes * duration / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=120.0)
    args = parser.parse_args()
    one = inproc_rate(args.duration, args.repeats)
    steady, whole = zenoh_rate(30.0, args.duration, args.repeats)
    j1 = jobs_rate(1, 12, 300.0)
    j2 = jobs_rate(2, 12, 300.0)
    print("| measure | simulated s per wall s |")
    print("|---|---|")
    print(f"| inproc, 1 robot, median of {args.repeats} x {args.duration:g} s | {one:.0f}x |")
    print(f"| zenoh lockstep, 1 robot, steady (marginal {args.duration:g} s - 30 s) | "
          f"{steady:.0f}x |")
    print(f"| zenoh lockstep, 1 robot, whole {args.duration:g} s episode incl. start-up | "
          f"{whole:.0f}x |")
    print(f"| inproc, 12 episodes x 300 s, --jobs 1 | {j1:.0f}x |")
    print(f"| inproc, 12 episodes x 300 s, --jobs 2 | {j2:.0f}x ({j2 / j1:.2f} times --jobs 1) |")


if __name__ == "__main__":
    main()
