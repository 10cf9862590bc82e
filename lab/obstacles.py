"""Obstacle layouts drawn at random (seeded) on a map's wall-following paths.

``place_obstacles`` puts boxes and pillars about ``offset`` metres (centre) from the walls a
robot follows, on the robots' side of every wall (the side the map's start region is on),
clear of the other walls and of each other, and returns the vector map's text with them
added as walls named ``obstacle_...``. ``wallsim map obstacles`` writes such a map; the
tests and docs/results.md use layouts that the controller was never tuned on.
"""

from __future__ import annotations

import math
from pathlib import Path

import msgspec
import numpy as np
import shapely

from common.errors import WallsimError
from common.maps import MapLimits, WorldMap, load_map
from common.maps.schema import VectorMapSpec, decode_spec, parse_yaml, read_bytes
from lab.metrics import wall_regions

BOX, PILLAR = 0.6, 0.3  # m: a box's side, a pillar's radius


def _box(cx: float, cy: float, side: float, angle: float) -> list[list[float]]:
    c, s, h = math.cos(angle), math.sin(angle), side / 2
    corners = ((-h, -h), (h, -h), (h, h), (-h, h))
    return [[round(cx + c * x - s * y, 4), round(cy + s * x + c * y, 4)] for x, y in corners]


def _pillar(cx: float, cy: float, radius: float, sides: int = 16) -> list[list[float]]:
    return [[round(cx + radius * math.cos(2 * math.pi * k / sides), 4),
             round(cy + radius * math.sin(2 * math.pi * k / sides), 4)] for k in range(sides)]


def place_obstacles(world: WorldMap, count: int, seed: int, offset: float = 1.0,
                    spacing: float = 2.5, tries: int = 10_000) -> list[tuple[str, list]]:
    """``count`` obstacles as (name, polygon points); raises WallsimError if they do not fit.

    Each is centred ``offset`` m from a point drawn uniformly along the walls (the arena's
    too), on the start region's side of every wall, at least ``offset`` m from every
    other wall and ``spacing`` m from the other obstacles.
    """
    if world.start_region is None:
        raise WallsimError(world.source, "placing obstacles needs a start_region")
    rng = np.random.default_rng(seed)
    segments = np.asarray(world.segments, dtype=float).reshape(-1, 4)
    lengths = np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])
    (x0, x1), (y0, y1) = world.start_region.x, world.start_region.y
    start = ((x0 + x1) / 2, (y0 + y1) / 2)
    regions = wall_regions(world)
    side = [not r.is_empty and r.contains(shapely.Point(start)) for r in regions]
    lines = world.walls
    placed: list[tuple[float, float]] = []
    out: list[tuple[str, list]] = []
    for _ in range(tries):
        if len(out) == count:
            return out
        k = rng.choice(len(segments), p=lengths / lengths.sum())
        u = rng.uniform()
        ax, ay, bx, by = segments[k]
        px, py = ax + u * (bx - ax), ay + u * (by - ay)
        nx, ny = -(by - ay) / lengths[k], (bx - ax) / lengths[k]
        sign = rng.choice((-1.0, 1.0))
        cx, cy = float(px + sign * offset * nx), float(py + sign * offset * ny)
        point = shapely.Point(cx, cy)
        if any((not r.is_empty and r.contains(point)) != inside
               for r, inside in zip(regions, side)):
            continue  # not on the robots' side of every wall
        if lines.distance(point) < offset - 1e-6:
            continue  # too near another wall
        if any(math.dist((cx, cy), q) < spacing for q in placed):
            continue
        placed.append((cx, cy))
        if rng.uniform() < 0.5:
            out.append((f"obstacle_box{len(out)}", _box(cx, cy, BOX, float(rng.uniform(0, math.pi)))))
        else:
            out.append((f"obstacle_pillar{len(out)}", _pillar(cx, cy, PILLAR)))
    raise WallsimError(world.source, f"could not place {count} obstacles (placed {len(out)})")


def with_obstacles(source: Path, count: int, seed: int) -> bytes:
    """The vector map at ``source`` (YAML) with ``count`` obstacles added to its walls."""
    source = Path(source)
    document = parse_yaml(source, read_bytes(source), MapLimits.from_environment().yaml_nodes)
    if "image" in document:
        raise WallsimError(source, "obstacles are added to vector maps (render it after)")
    world = load_map(source)
    spec = msgspec.to_builtins(decode_spec(source, document, VectorMapSpec))
    spec["walls"] = [{k: v for k, v in wall.items() if v is not None} for wall in spec["walls"]]
    spec["walls"] += [{"name": name, "polygon": points}
                      for name, points in place_obstacles(world, count, seed)]
    spec = {k: v for k, v in spec.items() if v is not None}
    head = (f"# {source} with {count} obstacles, drawn by: wallsim map obstacles {source} OUT "
            f"--count {count} --seed {seed}\n")
    return head.encode() + msgspec.yaml.encode(spec)
