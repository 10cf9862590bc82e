"""Map loading across resolutions, hostile files refused, one robot on a traced map.

Writes the maps it measures into a temporary folder (made-up maps like the ones users
bring: tests/map_images.py, and the shipped dd drawn at finer and finer resolutions), then
prints three markdown tables (maps/README.md quotes them):

1. load time and segment counts: ``load_map`` in this process (best of --repeats) and
   ``wallsim map check`` as a whole process (best of --repeats), segments as traced before
   simplification and as loaded;
2. how long ``wallsim map check`` takes to refuse each hostile file of issue 13;
3. one robot in-process (the wall follower, 120 simulated s), simulated s per wall s, on
   the mines-like map with and without simplification, and on the shipped maps.

    .venv/bin/python benchmarks/maps_load.py [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from map_images import course_d, mines_like, write_map  # noqa: E402

from common.description import load_description  # noqa: E402
from common.maps import load_map, occupancy_segments  # noqa: E402
from lab.episodes import EpisodeSpec, run_inproc  # noqa: E402
from lab.map_tools import rasterize, write_pgm  # noqa: E402
from robot.controller import load_params  # noqa: E402

THRESHOLD = 255 * (1 - 0.65)  # grey levels below this are occupied (the maps' thresholds)


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def check_process(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(ROOT / ".venv" / "bin" / "wallsim"), "map", "check", str(path)],
                          capture_output=True, text=True, cwd=ROOT)


def dd_drawn(folder: Path, res: float) -> Path:
    """maps/dd.yaml drawn as an image at ``res`` m/px (0.1 m walls), no spawn key."""
    pixels, origin = rasterize(load_map(ROOT / "maps" / "dd.yaml"), res, 0.1)
    name = f"dd_{res:g}".replace(".", "_")
    write_pgm(folder / f"{name}.pgm", pixels)
    path = folder / f"{name}.yaml"
    path.write_text(f"image: {name}.pgm\nresolution: {res}\norigin: [{origin[0]}, {origin[1]}, 0]"
                    "\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return path


def maps(folder: Path, quick: bool) -> list[tuple[str, Path]]:
    listed = [("dd drawn at 0.05 m/px", dd_drawn(folder, 0.05)),
              ("dd drawn at 0.02 m/px", dd_drawn(folder, 0.02)),
              ("dd drawn at 0.01 m/px", dd_drawn(folder, 0.01)),
              ("course D, 720 px at 0.05 m/px, 0.15 m lines",
               write_map(folder, course_d(720, 0.05, 0.15), res=0.05, name="course720")),
              ("mines-like, anti-aliased, 200 specks, 0.05 m/px",
               write_map(folder, mines_like(1000), res=0.05, name="mines")),
              ("course D, 2,000 px at 0.005 m/px", write_map(folder, course_d(2000, 0.005),
                                                             res=0.005, name="course2000"))]
    if not quick:
        listed += [("dd drawn at 0.005 m/px", dd_drawn(folder, 0.005)),
                   ("course D, 4,000 px at 0.0025 m/px",
                    write_map(folder, course_d(4000, 0.0025), res=0.0025, name="course4000")),
                   ("mines-like, 4,000 px at 0.0125 m/px",
                    write_map(folder, mines_like(4000, tunnel_px=120, wall_px=12),
                              res=0.0125, name="mines4000"))]
    return listed


def load_table(folder: Path, repeats: int, quick: bool) -> None:
    print("| map | image | traced segments | loaded segments | walls | load_map | "
          "`wallsim map check` |")
    print("|---|---|---|---|---|---|---|")
    for label, path in maps(folder, quick):
        world = load_map(path)
        height, width = world.grid.shape
        from PIL import Image

        grey = np.asarray(Image.open(path.parent / path.read_text().split()[1]).convert("L"))
        traced = len(occupancy_segments(grey < THRESHOLD, (0.0, 0.0), 1.0))
        inproc = best(lambda: load_map(path), repeats)
        process = best(lambda: check_process(path), repeats)
        print(f"| {label} | {width:,} x {height:,} px | {traced:,} | {len(world.segments):,} "
              f"({len(world.segments) / traced:.0%}) | {len(world.wall_names)} | "
              f"{inproc:.2f} s | {process:.2f} s |")


HEAD = "name: t\narena: {xmin: 0, ymin: 0, xmax: 10, ymax: 10}\nspawn: {x: 5, y: 5}\n"


def hostile(folder: Path) -> list[tuple[str, Path]]:
    files = []
    arc = folder / "arc.yaml"
    arc.write_text(HEAD + "walls:\n  - arc: {center: [5, 5], radius: 1, start: 0, "
                   "end: 1.0e+12}\n")
    files.append((f"a {len(arc.read_bytes())}-byte map, one arc with `end: 1.0e+12`", arc))
    arcs = folder / "arcs.yaml"
    arcs.write_text(HEAD + "walls:\n" + "  - arc: {center: [5, 5], radius: 1, start: 0, "
                    "end: 3, segments: 100000}\n" * 1000)
    files.append(("1,000 arcs of `segments: 100000`", arcs))
    points = ", ".join(f"[{i % 10}, {i // 10 % 10}]" for i in range(1000))
    anchors = folder / "anchors.yaml"
    anchors.write_text(HEAD + f"p1: &p1 [{points}]\np2: &p2 [" + ", ".join(["*p1"] * 100)
                       + "]\nwalls:\n" + "  - polygon: *p2\n" * 1000)
    files.append(("anchors expanding to 1,000 walls of 100,000 points "
                  f"({len(anchors.read_bytes()) // 1000} KB)", anchors))
    laughs = folder / "laughs.yaml"
    lines = ["a0: &a0 [" + ", ".join(["[1.5, 2.5]"] * 20) + "]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 20) + "]" for i in range(1, 9)]
    laughs.write_text(HEAD + "\n".join(lines * 60) + "\n")
    files.append((f"a {len(laughs.read_bytes()) // 1000} KB file of nested anchors", laughs))
    walls = folder / "walls2000.yaml"
    row = ", ".join(f"[{i * 0.004}, 1.0]" for i in range(2000))
    walls.write_text(HEAD + f"row: &row [{row}]\nwalls:\n" + "  - polyline: *row\n" * 2000)
    files.append(("anchors expanding to 2,000 walls of 2,000 points", walls))
    (folder / "huge.pgm").write_bytes(b"P5\n12000 12000\n255\n" + b"\xfe" * 12000)
    huge = folder / "huge.yaml"
    huge.write_text("image: huge.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    files.append(("a 12,000 x 12,000 px image", huge))
    return files


def refusal_table(folder: Path, repeats: int) -> None:
    print("| hostile file | refused in (whole process) | the error names |")
    print("|---|---|---|")
    for label, path in hostile(folder):
        result = check_process(path)
        seconds = best(lambda: check_process(path), repeats)
        words = result.stderr.strip()
        limit = words.split("over the limit of ")[-1].split(" (")[0] if "limit" in words \
            else words
        print(f"| {label} | {seconds:.2f} s (exit {result.returncode}) | {limit} |")


def speed_table(folder: Path, repeats: int) -> None:
    description, params = load_description(), load_params()
    mines = write_map(folder, mines_like(1000), res=0.05, name="mines_speed")
    raw = write_map(folder, mines_like(1000), res=0.05, name="mines_raw", extra="simplify: 0\n")
    clean = write_map(folder, mines_like(1000), res=0.05, name="mines_clean",
                      extra="min_speck: 3\n")
    print("| map | segments | simulated s per wall s (1 robot, inproc, best of "
          f"{repeats} x 120 s) |")
    print("|---|---|---|")
    for label, path in (("mines-like, simplified (default)", mines),
                        ("mines-like, `simplify: 0`", raw),
                        ("mines-like, simplified, `min_speck: 3`", clean),
                        ("maps/dd_image.yaml", ROOT / "maps" / "dd_image.yaml"),
                        ("maps/dd.yaml", ROOT / "maps" / "dd.yaml")):
        world = load_map(path)
        run_inproc(EpisodeSpec(0, 0, 1.0), world, description, params)  # compile, warm up
        seconds = best(lambda: run_inproc(EpisodeSpec(0, 1, 120.0), world, description, params),
                       repeats)
        print(f"| {label} | {len(world.segments):,} | {120.0 / seconds:.0f}x |")
    print(f"\n(load average while measuring: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="skip the largest images")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="wallsim-maps-") as tmp:
        folder = Path(tmp)
        load_table(folder, args.repeats, args.quick)
        print()
        refusal_table(folder, args.repeats)
        print()
        speed_table(folder, args.repeats)


if __name__ == "__main__":
    main()
