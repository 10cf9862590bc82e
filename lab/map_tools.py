"""``wallsim map ...``: inspect a map (``check``), draw one as a map_server image (``render``)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import shapely

from common import args as flags
from common.errors import WallsimError
from common.maps import MapLimits, WorldMap, load_map
from common.maps.image import EDGE_WALL
from common.maps.limits import ENVIRONMENT

FREE_PIXEL = 254  # map_server's conventional grey levels: white free, black occupied
WALL_PIXEL = 0
MIN_METRES, MAX_METRES = 1e-6, 1000.0  # --resolution and --thickness
MAX_PIXELS = 100_000_000  # refuse to write an image this big: almost surely a wrong --resolution


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="map_command", required=True,
                                metavar="{check,render,obstacles}")

    check = sub.add_parser("check", help="load a map of either kind and summarise it")
    check.add_argument("path", type=flags.input_file, help="a vector map or a map_server YAML")
    check.add_argument(
        "--json", action="store_true", help="print one JSON object: name, bounds, segments"
    )
    check.add_argument(
        "--min-speck", type=int, default=None, metavar="N",
        help="image maps: drop occupied blobs of fewer than N pixels (the YAML's min_speck)",
    )
    defaults = MapLimits()
    for name in ("pixels", "segments", "wall_segments", "yaml_nodes"):
        check.add_argument(
            "--max-" + name.replace("_", "-"), type=int, default=None, metavar="N",
            dest=f"max_{name}",
            help=f"raise the limit on {name.replace('_', ' ')} (default "
            f"{getattr(defaults, name):,}, or {ENVIRONMENT})",
        )
    check.set_defaults(_map_run=run_check)

    render = sub.add_parser("render", help="draw a map's walls into a map_server YAML + PGM")
    render.add_argument("source", type=flags.input_file,
                        help="the map to draw (usually a vector map)")
    render.add_argument("out", type=flags.output_file, help="the map_server YAML to write")
    render.add_argument(
        "--resolution", type=float, default=0.05, help="metres per pixel (default 0.05)"
    )
    render.add_argument(
        "--thickness", type=float, default=0.1, help="wall thickness in metres (default 0.1)"
    )
    render.add_argument(
        "--image", help="PGM file name, relative to OUT's folder (default: OUT with .pgm)"
    )
    render.set_defaults(_map_run=run_render)

    obstacles = sub.add_parser("obstacles", help="add obstacles at random on the walls' paths")
    obstacles.add_argument("source", type=flags.input_file,
                           help="a vector map with a start_region")
    obstacles.add_argument("out", type=flags.output_file, help="the vector map to write")
    obstacles.add_argument("--count", type=flags.integer(1, MAX_OBSTACLES), default=6,
                           help=f"obstacles, in [1, {MAX_OBSTACLES}] (default 6)")
    obstacles.add_argument("--seed", type=flags.seed, default=0,
                           help="layout seed, in [0, 2^63) (default 0)")
    obstacles.set_defaults(_map_run=run_obstacles)


MAX_OBSTACLES = 100


def run(args: argparse.Namespace) -> int:
    return args._map_run(args)


# --- check -------------------------------------------------------------------------------


def run_check(args: argparse.Namespace) -> int:
    if args.min_speck is not None and args.min_speck < 0:
        raise WallsimError("--min-speck", f"expected 0 or more pixels, got {args.min_speck}")
    limits = MapLimits.from_environment().raised(
        pixels=args.max_pixels, segments=args.max_segments,
        wall_segments=args.max_wall_segments, yaml_nodes=args.max_yaml_nodes,
    )
    world = load_map(args.path, limits, min_speck=args.min_speck)
    if args.json:
        print(
            json.dumps(
                {"name": world.name, "bounds": list(world.bounds), "segments": len(world.segments)}
            )
        )
    else:
        print(describe(world))
    for warning in warnings(world):
        print(f"warning: {world.source}: {warning}", file=sys.stderr)
    return 0


def warnings(world: WorldMap) -> list[str]:
    """What a user should know about a map that loads."""
    grid = world.grid
    if grid is None:
        return []
    touching = grid.edge_free_cells()
    if not touching:
        return []
    if grid.open:
        return [f"{touching} free cells touch the image edge and the map is open: robots "
                "can drive to the edge, where sonars see nothing"]
    return [f"{touching} free cells touch the image edge: the edge is a wall there "
            f"({EDGE_WALL}); draw the wall, or set open: true for an open world"]


def describe(world: WorldMap) -> str:
    xmin, ymin, xmax, ymax = world.bounds
    spawn = world.spawn
    lines = [
        f"{world.source}: map {world.name!r}",
        f"  bounds:   x {xmin:g} .. {xmax:g} m, y {ymin:g} .. {ymax:g} m"
        f" ({xmax - xmin:g} x {ymax - ymin:g} m)",
        f"  segments: {len(world.segments)}",
        f"  walls:    {len(world.wall_names)} ({_names(world.wall_names)})",
        f"  spawn:    x {spawn.x:g} m, y {spawn.y:g} m, theta {spawn.theta:g} rad",
    ]
    if world.grid is not None:
        height, width = world.grid.shape
        lines.insert(2, f"  image:    {width} x {height} px at {world.grid.resolution:g} m/px,"
                        f" edge {'open' if world.grid.open else 'a wall'}")
    if world.start_region is not None:
        (x0, x1), (y0, y1) = world.start_region.x, world.start_region.y
        lines.append(f"  start region: x {x0:g} .. {x1:g} m, y {y0:g} .. {y1:g} m")
    return "\n".join(lines)


# --- obstacles ---------------------------------------------------------------------------


def run_obstacles(args: argparse.Namespace) -> int:
    from lab.obstacles import with_obstacles

    if args.count < 1:
        raise WallsimError("--count", f"expected at least 1, got {args.count}")
    _write_bytes(Path(args.out), with_obstacles(Path(args.source), args.count, args.seed))
    print(f"wrote {args.out} ({args.count} obstacles, seed {args.seed})")
    return 0


# --- render ------------------------------------------------------------------------------


def run_render(args: argparse.Namespace) -> int:
    for option in ("resolution", "thickness"):
        value = getattr(args, option)
        if not (math.isfinite(value) and MIN_METRES <= value <= MAX_METRES):
            raise WallsimError(
                args.source,
                f"--{option}: expected a positive number in [{MIN_METRES:g}, {MAX_METRES:g}] m,"
                f" got {value:g}",
            )
    world = load_map(args.source)
    out = Path(args.out)
    image_name = args.image or out.with_suffix(".pgm").name
    image_path = out.parent / image_name  # the YAML names it relative to itself
    if image_path.resolve() == out.resolve():
        raise WallsimError(out, "the image would overwrite the YAML; name it with --image")
    pixels, origin = rasterize(world, args.resolution, args.thickness)
    write_pgm(image_path, pixels)
    text = image_map_yaml(world, image_name, args.resolution, origin, args)
    _write_text(out, text)
    if _named(world):  # the image's walls take the names of the vector walls they draw
        names = image_wall_names(world, load_map(out))
        _write_text(out, text + f"wall_names: [{', '.join(json.dumps(n) for n in names)}]\n")
    height, width = pixels.shape
    print(f"wrote {out} and {image_path} ({width} x {height} px, {args.resolution:g} m/px)")
    return 0


def rasterize(
    world: WorldMap, resolution: float, thickness: float
) -> tuple[np.ndarray, tuple[float, float]]:
    """Draw the walls as lines ``thickness`` wide: a grey image (row 0 at the top) and its origin.

    The image covers the map's bounds plus half a wall, so the arena's walls are whole.
    A line is never thinner than a pixel's diagonal, so a drawn wall has no holes.
    """
    half_width = max(thickness / 2, resolution * math.sqrt(0.5))
    margin = math.ceil(half_width / resolution - 1e-9) * resolution
    xmin, ymin, xmax, ymax = world.bounds
    width = math.ceil((xmax - xmin + 2 * margin) / resolution - 1e-9)
    height = math.ceil((ymax - ymin + 2 * margin) / resolution - 1e-9)
    if width * height > MAX_PIXELS:
        raise WallsimError(
            world.source, f"--resolution: {resolution:g} m gives a {width} x {height} px image"
        )
    origin = (xmin - margin, ymin - margin)
    xs = origin[0] + (np.arange(width) + 0.5) * resolution  # pixel centres
    ys = origin[1] + (height - np.arange(height) - 0.5) * resolution  # row 0 is the top
    drawn = world.walls.buffer(half_width, quad_segs=4)
    shapely.prepare(drawn)
    wall = shapely.intersects_xy(drawn, xs[np.newaxis, :], ys[:, np.newaxis])
    return np.where(wall, WALL_PIXEL, FREE_PIXEL).astype(np.uint8), origin


def _named(world: WorldMap) -> bool:
    """Whether some wall has a name of its own (not arena, wall0, wall1, ...)."""
    defaults = {"arena"} | {f"wall{i}" for i in range(len(world.wall_names))}
    return any(name not in defaults for name in world.wall_names)


def image_wall_names(vector: WorldMap, image: WorldMap) -> list[str]:
    """For each wall of ``image`` (a drawing of ``vector``), the name of the vector wall
    nearest to most of its segments' midpoints; a second blob of one wall gets a suffix."""
    from lab.metrics import distances_to_walls

    segments = np.asarray(image.segments).reshape(-1, 4)
    middles = (segments[:, :2] + segments[:, 2:]) / 2
    nearest = np.argmin(distances_to_walls(middles, vector), axis=1)
    names, used = [], {}
    for wall in range(len(image.wall_names)):
        votes = np.bincount(nearest[np.asarray(image.wall_ids) == wall],
                            minlength=len(vector.wall_names))
        name = vector.wall_names[int(np.argmax(votes))]
        used[name] = used.get(name, 0) + 1
        names.append(name if used[name] == 1 else f"{name}_{used[name]}")
    return names


def write_pgm(path: Path, pixels: np.ndarray) -> None:
    """A binary (P5) 8-bit PGM."""
    height, width = pixels.shape
    _write_bytes(
        path, f"P5\n{width} {height}\n255\n".encode("ascii") + pixels.astype(np.uint8).tobytes()
    )


def image_map_yaml(
    world: WorldMap, image_name: str, resolution: float, origin: tuple[float, float], args
) -> str:
    spawn = world.spawn
    lines = [
        f"# Rendered by: wallsim map render {args.source} {args.out}"
        f" --resolution {resolution:g} --thickness {args.thickness:g}"
        + (f" --image {args.image}" if args.image else ""),
        f"image: {image_name}",
        f"resolution: {_num(resolution)}",
        f"origin: [{_num(origin[0])}, {_num(origin[1])}, 0.0]",
        "negate: 0",
        "occupied_thresh: 0.65",
        "free_thresh: 0.196",
        "mode: trinary",
        "# wallsim's own keys (map_server ignores them)",
        f"name: {json.dumps(world.name)}",
        f"spawn: {{x: {_num(spawn.x)}, y: {_num(spawn.y)}, theta: {_num(spawn.theta)}}}",
    ]
    if world.start_region is not None:
        (x0, x1), (y0, y1) = world.start_region.x, world.start_region.y
        lines.append(f"start_region: {{x: [{_num(x0)}, {_num(x1)}], y: [{_num(y0)}, {_num(y1)}]}}")
    return "\n".join(lines) + "\n"


def _names(names: tuple[str, ...]) -> str:
    return ", ".join(names) if len(names) <= 4 else f"{names[0]}, {names[1]}, ..., {names[-1]}"


def _num(value: float) -> str:
    """A float as YAML, without binary noise like 0.30000000000000004."""
    return repr(round(float(value), 9) + 0.0)  # + 0.0 turns -0.0 into 0.0


def _write_text(path: Path, text: str) -> None:
    _write_bytes(path, text.encode("utf-8"))


def _write_bytes(path: Path, data: bytes) -> None:
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise WallsimError(path, f"cannot write: {exc.strerror or exc}") from None
