"""wallsim's vector map format (YAML: an arena, walls as polygons, polylines and arcs)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from common.errors import WallsimError
from common.maps.limits import MapLimits, over_limit
from common.maps.schema import ArcSpec, ArenaSpec, VectorMapSpec, WallSpec
from common.maps.world_map import WorldMap, build_world_map

ARC_STEP = math.radians(5.0)  # default arc resolution: one vertex every 5 degrees


def vector_map(path: Path, spec: VectorMapSpec, limits: MapLimits) -> WorldMap:
    if not spec.name.strip():
        raise WallsimError(path, "name: expected a non-empty string")
    bounds = _arena_bounds(path, spec.arena)
    _check_cost(path, spec, limits)  # before any point of an arc exists
    chains = [_arena_chain(bounds)] + [_wall_chain(path, i, w) for i, w in enumerate(spec.walls)]
    pieces = [_chain_segments(points, closed) for points, closed in chains]
    segments = np.vstack(pieces)
    # The arena is wall 0, walls[i] is wall i + 1: one wall per entry, in file order.
    ids = np.repeat(np.arange(len(pieces)), [len(p) for p in pieces])
    names = ("arena",) + wall_names(path, spec.walls)
    return build_world_map(
        path, spec.name, bounds, segments, spec.spawn, spec.start_region, "arena", (ids, names)
    )


def wall_names(path: Path, walls: list[WallSpec]) -> tuple[str, ...]:
    """Each wall's ``name`` or ``wall{i}``: distinct, and never ``arena`` (wall 0)."""
    names = tuple(w.name if w.name is not None else f"wall{i}" for i, w in enumerate(walls))
    seen = {"arena"}
    for i, name in enumerate(names):
        if not name.strip():
            raise WallsimError(path, f"walls[{i}].name: expected a non-empty string")
        if name in seen:
            raise WallsimError(path, f"walls[{i}].name: {name!r} is used twice (or is 'arena')")
        seen.add(name)
    return names


def _arena_bounds(path: Path, arena: ArenaSpec) -> tuple[float, float, float, float]:
    for low, high in (("xmin", "xmax"), ("ymin", "ymax")):
        lo, hi = getattr(arena, low), getattr(arena, high)
        if not lo < hi:
            raise WallsimError(path, f"arena: expected {low} < {high}, got {low}={lo} {high}={hi}")
    return (arena.xmin, arena.ymin, arena.xmax, arena.ymax)


def _arena_chain(bounds: tuple[float, float, float, float]) -> tuple[np.ndarray, bool]:
    xmin, ymin, xmax, ymax = bounds
    return np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]]), True


def _wall_chain(path: Path, index: int, wall: WallSpec) -> tuple[np.ndarray, bool]:
    """The wall's vertices and whether they close into a loop."""
    kinds = [k for k in ("polygon", "polyline", "arc") if getattr(wall, k) is not None]
    where = f"walls[{index}]"
    if len(kinds) != 1:
        got = " and ".join(kinds) if kinds else "none"
        raise WallsimError(
            path, f"{where}: expected exactly one of polygon, polyline or arc, got {got}"
        )
    kind = kinds[0]
    if kind == "arc":
        return _arc_points(wall.arc), False
    points = getattr(wall, kind)
    needed = 3 if kind == "polygon" else 2
    if len(points) < needed:
        raise WallsimError(
            path, f"{where}.{kind}: expected at least {needed} points, got {len(points)}"
        )
    return np.array(points, dtype=np.float64), kind == "polygon"


def _check_cost(path: Path, spec: VectorMapSpec, limits: MapLimits) -> None:
    total = 4  # the arena
    for index, wall in enumerate(spec.walls):
        pieces, what = _pieces(wall)
        if pieces > limits.wall_segments:
            raise WallsimError(path, over_limit(
                "wall_segments", f"walls[{index}]{what}: {pieces:,.0f} segments",
                limits.wall_segments))
        total += pieces
        if total > limits.segments:
            raise WallsimError(path, over_limit(
                "segments", f"walls[0..{index}]: {total:,.0f} segments", limits.segments))


def _pieces(wall: WallSpec) -> tuple[float, str]:
    """How many segments a wall will have (at most), and what decides it, in words."""
    if wall.arc is not None:
        if wall.arc.segments is not None:
            return wall.arc.segments, ".arc.segments"
        span = abs(wall.arc.end - wall.arc.start)
        return _arc_count(wall.arc), f".arc: one per 5 degrees over {span:g} rad"
    points = wall.polygon if wall.polygon is not None else wall.polyline
    return len(points or ()), ""


def _arc_count(arc: ArcSpec) -> float:
    """The default piece count (it may be astronomically large, even inf)."""
    steps = abs(arc.end - arc.start) / ARC_STEP
    return max(1, math.ceil(steps - 1e-9)) if math.isfinite(steps) else math.inf


def _arc_points(arc: ArcSpec) -> np.ndarray:
    count = arc.segments or int(_arc_count(arc))
    angles = np.linspace(arc.start, arc.end, count + 1)
    cx, cy = arc.center
    return np.column_stack([cx + arc.radius * np.cos(angles), cy + arc.radius * np.sin(angles)])


def _chain_segments(points: np.ndarray, closed: bool) -> np.ndarray:
    ends = np.roll(points, -1, axis=0) if closed else points[1:]
    starts = points if closed else points[:-1]
    segments = np.hstack([starts, ends])
    keep = np.any(segments[:, :2] != segments[:, 2:], axis=1)  # a repeated closing vertex
    return segments[keep]
