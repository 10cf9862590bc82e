"""``wallsim bench engine``: the world engine alone, robots seeing each other, measured here.

What it runs (all in this process, one core; the default robot, two sonars at 10 Hz):

* **scale**: N = 1, 10, 100, 1,000 robots on ``maps/dd.yaml`` and N = 1 ... 10,000 on
  ``maps/field.yaml``, placed anywhere on the floor, each stepped tick by tick as the server
  does (``World.step(tick)``) and driven by a vectorised bumper-car wanderer (forward, away
  from the nearer sonar, turning in place when close or blocked), timed apart from the
  engine. Per tick and per simulated second: medians of several windows, wall and CPU time.
* **spawn**: 10,000 spawns on the field (placement included), then 10,000 deletes.
* **memory**: what the engine holds per robot (tracemalloc) beyond an empty world.
* **cost per robot**: the marginal engine time of a robot, with the same robots per dd
  arena, on ``dd``, on dd tiled 5 x 4 (70 x 96 m, 1,484 segments), and on dd and dd tiled
  7 x 4 drawn as map_server images at 0.1 m/px (the tiles: 982 x 962 px), run in turns:
  the ratio to dd says whether the map's size matters.

The machine is shared and noisy (2 cores, other agents): the load is printed with the
figures; compare ratios measured side by side, and CPU time rather than wall time.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import statistics
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from common import args as flags
from common.description import load_description
from common.maps import load_map
from common.messages import Region
from lab.field_map import DD_CELL, cell_floors, field_yaml
from server import kernels
from server.engine import World

ROOT = Path(__file__).resolve().parent.parent
MAPS = ROOT / "maps"
KERNELS = ("sense", "move_bodies", "cmd_timeout", "finish_readings")
GOALS = {
    "field_10000_rtf": 1.0,       # >= 1x real time, 10,000 robots on maps/field.yaml
    "dd_1000_rtf": 20.0,          # >= 20x real time, 1,000 robots on dd
    "spawn_10000_s": 10.0,        # 10,000 spawns in under 10 s, placement included
    "memory_per_robot_kb": 10.0,  # under 10 kB a robot beyond the fixed cost
    "cost_ratio": 1.5,            # cost per robot within 1.5 x dd's
}


# ---------------------------------------------------------------------- driving
class Wanderer:
    """A bumper car for many robots at once: the readings' arrays in, ``command_rows`` out."""

    def __init__(self, robots: int):
        self.latest = np.full((robots, 2), np.inf)  # the two sonars' latest ranges
        self.linear = np.zeros(robots)               # what it asked for last

    def __call__(self, world: World, readings) -> None:
        if not len(readings):
            return
        near_value = np.where(readings.range == -np.inf, 0.0, readings.range)
        self.latest[readings.robot, np.minimum(readings.slot, 1)] = near_value
        rows = np.unique(readings.robot)
        left, right = self.latest[rows, 0], self.latest[rows, 1]
        near = np.minimum(left, right)
        away = np.where(left < right, -1.0, 1.0)
        # asked to drive, and not moving: blocked by a wall or a body the sonars miss
        blocked = (self.linear[rows] > 0.0) & (world.velocities()[rows, 0] == 0.0)
        linear = np.where((near < 0.6) | blocked, 0.0, np.where(near < 1.5, 0.3, 0.5))
        angular = np.where(near < 1.5, 1.5 * away, np.where(blocked, 1.5, 0.0))
        world.command_rows(rows, linear, angular)
        self.linear[rows] = linear


# ---------------------------------------------------------------------- measuring
def populate(world: World, robots: int, regions: list[Region], seed: int) -> tuple[int, float]:
    """Spawn up to ``robots`` default robots, in turn in each region; (placed, seconds)."""
    description = load_description()
    placed = 0
    start = time.perf_counter()
    for i in range(robots):
        try:
            world.spawn(f"r{i}", description, region=regions[i % len(regions)], seed=seed + i)
            placed += 1
        except ValueError:  # a full floor: the spawn pose is taken
            pass
    return placed, time.perf_counter() - start


class KernelClock:
    """CPU seconds spent in each of the engine's kernels while it is on."""

    def __init__(self):
        self.seconds = dict.fromkeys(KERNELS, 0.0)
        self._saved = {}

    def __enter__(self):
        for name in KERNELS:
            original = self._saved[name] = getattr(kernels, name)

            def timed(*args, _original=original, _name=name):
                start = time.process_time()
                try:
                    return _original(*args)
                finally:
                    self.seconds[_name] += time.process_time() - start

            setattr(kernels, name, timed)
        return self

    def __exit__(self, *exc):
        for name, original in self._saved.items():
            setattr(kernels, name, original)


def run_windows(world: World, drive, windows: int, window: float, warmup: float) -> dict:
    """Step tick by tick for ``warmup`` then ``windows`` windows of ``window`` simulated
    seconds; medians of the engine's wall and CPU time per window, the driver's apart."""
    tick = world.tick_dt
    for _ in range(int(round(warmup / tick))):
        drive(world, world.step(tick).readings)
    ticks = int(round(window / tick))
    wall, cpu, driver, collisions = [], [], [], 0
    with KernelClock() as clock:
        for _ in range(windows):
            engine_wall = engine_cpu = drive_cpu = 0.0
            for _ in range(ticks):
                w0, c0 = time.perf_counter(), time.process_time()
                result = world.step(tick)
                w1, c1 = time.perf_counter(), time.process_time()
                drive(world, result.readings)
                engine_wall += w1 - w0
                engine_cpu += c1 - c0
                drive_cpu += time.process_time() - c1
                collisions += len(result.collisions)
            wall.append(engine_wall)
            cpu.append(engine_cpu)
            driver.append(drive_cpu)
    total_cpu = sum(cpu)
    shares = {name: seconds / total_cpu if total_cpu else 0.0
              for name, seconds in clock.seconds.items()}
    shares["python"] = max(0.0, 1.0 - sum(shares.values()))
    wall_s, cpu_s = statistics.median(wall), statistics.median(cpu)
    return {
        "ms_per_tick": 1e3 * wall_s / ticks, "cpu_ms_per_tick": 1e3 * cpu_s / ticks,
        "s_per_sim_s": wall_s / window, "cpu_s_per_sim_s": cpu_s / window,
        "rtf": window / wall_s, "rtf_cpu": window / cpu_s,
        "driver_cpu_s_per_sim_s": statistics.median(driver) / window,
        "collisions_per_sim_s": collisions / (windows * window),
        "shares": shares,
    }


def whole_floor(world_map) -> list[Region]:
    xmin, ymin, xmax, ymax = world_map.bounds
    return [Region(x=(xmin + 0.3, xmax - 0.3), y=(ymin + 0.3, ymax - 0.3))]


def scale(counts: dict[str, list[int]], windows: int, window: float, log) -> list[dict]:
    rows = []
    for name, robot_counts in counts.items():
        world_map = load_map(MAPS / f"{name}.yaml")
        for n in robot_counts:
            world = World(world_map, seed=1)
            placed, _ = populate(world, n, whole_floor(world_map), seed=1)
            short = max(1, windows if n <= 1000 else windows // 2)
            figures = run_windows(world, Wanderer(len(world)), short, window, 0.5)
            rows.append({"map": name, "robots": n, "placed": placed, **figures})
            log(f"  {name:6s} {n:6d} robots ({placed} placed): {figures['ms_per_tick']:8.3f} "
                f"ms/tick, {figures['rtf']:8.1f}x real time ({figures['rtf_cpu']:.1f}x by CPU)")
    return rows


def spawn_and_delete(robots: int, log) -> dict:
    world_map = load_map(MAPS / "field.yaml")
    world = World(world_map, seed=2)
    placed, spawn_s = populate(world, robots, [world_map.start_region], seed=2)
    order = np.random.default_rng(2).permutation(world.robot_ids)
    start = time.perf_counter()
    for robot_id in order:
        world.remove(str(robot_id))
    delete_s = time.perf_counter() - start
    log(f"  {placed} spawns in {spawn_s:.2f} s, {placed} deletes in {delete_s:.2f} s")
    return {"map": "field", "robots": placed, "spawn_s": spawn_s, "delete_s": delete_s,
            "spawn_us_each": 1e6 * spawn_s / max(placed, 1),
            "delete_us_each": 1e6 * delete_s / max(placed, 1)}


def memory(robots: int, log) -> dict:
    """Bytes the engine holds per robot beyond an empty world (the default robot)."""
    world_map = load_map(MAPS / "field.yaml")
    description = load_description()
    tracemalloc.start()
    world = World(world_map, seed=3)
    empty = tracemalloc.get_traced_memory()[0]
    region = world_map.start_region
    for i in range(robots):
        world.spawn(f"r{i}", description, region=region, seed=i)
    world.step(world.tick_dt)  # scratch that stepping allocates counts too
    full = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    per_robot = (full - empty) / robots
    log(f"  {robots} robots: {per_robot / 1024:.2f} kB a robot (empty world "
        f"{empty / 2**20:.1f} MiB)")
    return {"robots": robots, "bytes_per_robot": per_robot, "empty_world_bytes": empty,
            "capacity_rows": int(len(world._pose))}


def _render(source: Path, out: Path, resolution: float) -> None:
    from lab.map_tools import run_render

    with contextlib.redirect_stdout(io.StringIO()):
        run_render(argparse.Namespace(source=str(source), out=str(out), resolution=resolution,
                                      thickness=0.1, image=None))


def cost_maps(folder: Path) -> dict:
    """dd; dd tiled 5 x 4 (1,484 segments); dd and dd tiled 7 x 4 drawn at 0.1 m/px (the
    latter 982 x 962 px): name -> (WorldMap, cell floors)."""
    pitch, offset = DD_CELL
    paths = {}
    for name, (columns, rows) in (("dd_5x4", (5, 4)), ("dd_7x4", (7, 4))):
        paths[name] = folder / f"{name}.yaml"
        paths[name].write_text(field_yaml(columns, rows, pitch, name, "wallsim bench engine",
                                          offset), encoding="utf-8")
    _render(MAPS / "dd.yaml", folder / "dd_image_01.yaml", 0.1)
    _render(paths["dd_7x4"], folder / "dd_7x4_image.yaml", 0.1)
    return {
        "dd": (load_map(MAPS / "dd.yaml"), cell_floors(1, 1)),
        "dd_5x4": (load_map(paths["dd_5x4"]), cell_floors(5, 4)),
        "dd_image_01": (load_map(folder / "dd_image_01.yaml"), cell_floors(1, 1)),
        "dd_7x4_image": (load_map(folder / "dd_7x4_image.yaml"), cell_floors(7, 4)),
    }


def cost_per_robot(per_cell: int, rounds: int, window: float, log) -> list[dict]:
    """The marginal engine CPU time a robot per simulated second on each map of
    ``cost_maps``, with the same robots per dd cell (so the same surroundings): minus a
    one-robot world's (the fixed cost of a tick), over the others; maps in turns."""
    folder = Path(tempfile.mkdtemp(prefix="wallsim-bench-"))
    setups = cost_maps(folder)
    worlds = {}
    for name, (world_map, floors) in setups.items():
        pair = []
        for robots in (1, per_cell * len(floors)):
            world = World(world_map, seed=4)
            populate(world, robots, floors, seed=4)
            drive = Wanderer(len(world))
            run_windows(world, drive, 1, 0.2, 0.5)  # warm up
            pair.append((world, drive))
        worlds[name] = pair
    samples = {name: [] for name in setups}
    for _ in range(rounds):  # in turns, so that the machine's moods fall on all alike
        for name, ((one, one_drive), (many, many_drive)) in worlds.items():
            alone = run_windows(one, one_drive, 1, window, 0.0)["cpu_s_per_sim_s"]
            crowd = run_windows(many, many_drive, 1, window, 0.0)["cpu_s_per_sim_s"]
            samples[name].append((crowd - alone) / (len(many) - 1))
    rows = []
    base = statistics.median(samples["dd"])
    base_image = statistics.median(samples["dd_image_01"])
    for name, (world_map, floors) in setups.items():
        cost = statistics.median(samples[name])
        robots = len(worlds[name][1][0])
        row = {"map": name, "segments": len(world_map.segments), "cells": len(floors),
               "robots": robots, "cpu_us_per_robot_per_sim_s": 1e6 * cost,
               "ratio_to_dd": cost / base, "ratio_to_dd_image_01": cost / base_image}
        if world_map.source.endswith("_image.yaml") or "image" in name:
            xmin, ymin, xmax, ymax = world_map.bounds
            row["pixels"] = [round((xmax - xmin) / 0.1), round((ymax - ymin) / 0.1)]
        rows.append(row)
        log(f"  {name:13s} {len(world_map.segments):6d} segments {robots:5d} robots: "
            f"{1e6 * cost:6.1f} us CPU a robot per simulated s ({cost / base:.2f} x dd, "
            f"{cost / base_image:.2f} x dd_image_01)")
    return rows


def environment() -> dict:
    import numba

    return {"cpus": os.cpu_count(), "load_average": list(os.getloadavg()),
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "machine": platform.machine(),
            "compiled": kernels.COMPILED}


def goals(report: dict) -> list[dict]:
    scale_rows = {(r["map"], r["robots"]): r for r in report["scale"]}
    checks = []

    def check(goal, figure, met, unit=""):
        checks.append({"goal": goal, "figure": figure, "unit": unit, "met": bool(met)})

    if ("field", 10000) in scale_rows:
        r = scale_rows[("field", 10000)]
        check(">= 1x real time, 10,000 robots on field (wall)", r["rtf"],
              r["rtf"] >= GOALS["field_10000_rtf"], "x")
        check(">= 1x real time, 10,000 robots on field (CPU)", r["rtf_cpu"],
              r["rtf_cpu"] >= GOALS["field_10000_rtf"], "x")
    if ("dd", 1000) in scale_rows:
        r = scale_rows[("dd", 1000)]
        check(">= 20x real time, 1,000 robots on dd (wall)", r["rtf"],
              r["rtf"] >= GOALS["dd_1000_rtf"], "x")
        check(">= 20x real time, 1,000 robots on dd (CPU)", r["rtf_cpu"],
              r["rtf_cpu"] >= GOALS["dd_1000_rtf"], "x")
    if "spawn" in report:
        s = report["spawn"]
        check(f"{s['robots']} spawns < 10 s", s["spawn_s"],
              s["spawn_s"] < GOALS["spawn_10000_s"] and s["robots"] >= 10000, "s")
    if "memory" in report:
        kb = report["memory"]["bytes_per_robot"] / 1024
        check("memory < 10 kB a robot", kb, kb < GOALS["memory_per_robot_kb"], "kB")
    for r in report.get("cost_per_robot", []):
        if r["map"] in ("dd_5x4", "dd_7x4_image"):
            check(f"cost a robot on {r['map']} ({r['segments']} segments) within 1.5x dd",
                  r["ratio_to_dd"], r["ratio_to_dd"] <= GOALS["cost_ratio"], "x")
    if report.get("quick"):
        for c in checks:
            c["met"] = None  # small counts: the goals are not measured
    return checks


def bench(quick: bool = False, log=print) -> dict:
    report = {"environment": environment(), "quick": quick}
    log(f"wallsim bench engine: {report['environment']['cpus']} CPUs, load "
        f"{' '.join(f'{v:.2f}' for v in report['environment']['load_average'])}")
    log("scale (robots seeing each other, stepped tick by tick):")
    if quick:
        report["scale"] = scale({"dd": [1, 10], "field": [1, 100]}, 3, 0.2, log)
        log("spawn and delete:")
        report["spawn"] = spawn_and_delete(500, log)
        log("memory:")
        report["memory"] = memory(500, log)
        log("cost per robot:")
        report["cost_per_robot"] = cost_per_robot(3, 2, 0.2, log)
    else:
        report["scale"] = scale({"dd": [1, 10, 100, 1000],
                                 "field": [1, 10, 100, 1000, 10000]}, 5, 1.0, log)
        log("spawn and delete:")
        report["spawn"] = spawn_and_delete(10000, log)
        log("memory:")
        report["memory"] = memory(10000, log)
        log("cost per robot (CPU, in turns):")
        report["cost_per_robot"] = cost_per_robot(40, 7, 1.0, log)
    report["environment"]["load_average_after"] = list(os.getloadavg())
    report["goals"] = goals(report)
    return report


def print_tables(report: dict, out=print) -> None:
    out("")
    out("| map | robots | placed | ms a tick | CPU ms a tick | real-time factor | by CPU "
        "| sense | move | python |")
    out("|---|---|---|---|---|---|---|---|---|---|")
    for r in report["scale"]:
        s = r["shares"]
        out(f"| {r['map']} | {r['robots']} | {r['placed']} | {r['ms_per_tick']:.3f} | "
            f"{r['cpu_ms_per_tick']:.3f} | {r['rtf']:.1f}x | {r['rtf_cpu']:.1f}x | "
            f"{s['sense']:.0%} | {s['move_bodies']:.0%} | {s['python']:.0%} |")
    out("")
    out("| goal | figure | met |")
    out("|---|---|---|")
    for g in report["goals"]:
        met = {True: "yes", False: "no", None: "not measured (--quick)"}[g["met"]]
        out(f"| {g['goal']} | {g['figure']:.2f} {g['unit']} | {met} |")


def add_arguments(parser) -> None:
    parser.add_argument("--json", type=flags.output_file, metavar="OUT",
                        help="also write every figure as JSON")
    parser.add_argument("--quick", action="store_true",
                        help="a few seconds: small counts (checks the bench, not the goals)")


def run(args) -> int:
    report = bench(quick=args.quick)
    print_tables(report)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return 0
