"""The in-memory map every part of wallsim reads: ``WorldMap``, and which wall is which.

A WorldMap is walls as segments (and as shapely lines), the arena's bounds, a default spawn
pose and an optional start region; ``wall_ids`` says which segments make one wall (see
maps/README.md, "Wall identities"). An image map also carries its occupancy grid, which
placement consults (``start_is_free``, ``sample_free``). ``build_world_map`` is the one door
through which both file formats make one, checking the spawn and start region against the
bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely

from common.errors import WallsimError
from common.messages import Pose, Region

if TYPE_CHECKING:
    from common.maps.grid import OccupancyGrid


@dataclass(frozen=True, eq=False)  # eq=False: an ndarray field has no usable == or hash
class WorldMap:
    name: str
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax in metres
    segments: np.ndarray  # float64 (N, 4): x1, y1, x2, y2; read-only
    walls: shapely.MultiLineString  # the same segments as shapely geometry
    spawn: Pose  # the default spawn pose
    start_region: Region | None  # the default start region, if the map names one
    source: str  # the path it was loaded from
    # Which wall each segment belongs to (int, shape (N,), read-only) and the walls' names
    # (index = wall id). Left out, wall_ids is worked out by connected_walls and the names
    # default to "wall0", "wall1", ... (see maps/README.md, "Wall identities").
    wall_ids: np.ndarray = field(default=None)  # type: ignore[assignment]
    wall_names: tuple[str, ...] = ()
    # Image maps: where a robot may stand (free cells); None for vector maps.
    grid: OccupancyGrid | None = None

    def __post_init__(self) -> None:
        count = len(self.segments)
        if self.wall_ids is None:
            ids = connected_walls(self.segments)
        else:
            ids = np.array(self.wall_ids, dtype=np.intp).reshape(-1)
            if ids.shape != (count,):
                raise ValueError(f"wall_ids: expected {count} ids, one a segment, got {ids.size}")
            if count and ids.min() < 0:
                raise ValueError("wall_ids: expected ids >= 0")
        walls = int(ids.max()) + 1 if count else 0
        names = tuple(self.wall_names) or tuple(f"wall{i}" for i in range(walls))
        if len(names) < walls:
            raise ValueError(f"wall_names: expected at least {walls} names, got {len(names)}")
        if len(set(names)) != len(names):
            raise ValueError(f"wall_names: expected distinct names, got {names}")
        ids.setflags(write=False)
        object.__setattr__(self, "wall_ids", ids)
        object.__setattr__(self, "wall_names", names)

    # --- placement (server/engine.py asks these) -----------------------------------------

    def start_is_free(self, xy: np.ndarray, radius) -> np.ndarray:
        """For each point (K, 2), whether a robot of ``radius`` may start there as far as
        the map's cells go: on an image map, its disc lies on free cells, farther than
        ``radius`` from every occupied or unknown cell; on a vector map always True (walls
        and bounds are the engine's own check)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.grid is None:
            return np.ones(len(xy), dtype=bool)
        return self.grid.is_free(xy, radius)

    def sample_free(self, region: Region, radius: float, rng: np.random.Generator):
        """A random start position (x, y) in ``region`` for one placement try, or None when
        the region has no free cell a robot of ``radius`` fits on. A vector map draws
        x then y uniformly in the region (the paper's draws); an image map draws among the
        free cells in the region whose centre clears every occupied and unknown cell by
        ``radius``, so a region mostly inside walls still gives starts."""
        if self.grid is not None:
            return self.grid.sample(region, radius, rng)
        (x0, x1), (y0, y1) = sorted(region.x), sorted(region.y)
        return rng.uniform(x0, x1), rng.uniform(y0, y1)


# --- wall identities ---------------------------------------------------------------------


def connected_walls(segments: np.ndarray, tolerance: float = 1e-6) -> np.ndarray:
    """A wall id for each segment: segments that share an endpoint (within ``tolerance``
    metres, by rounding the endpoints to that grid) are one wall, and so are chains of them.

    Only shared endpoints join: a segment ending in the middle of another stays separate.
    Walls are numbered as by number_walls (the largest bounding box first). Union-find
    over the endpoints, vectorised: tens of thousands of segments take milliseconds.
    """
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    if len(segments) == 0:
        return np.zeros(0, dtype=np.intp)
    keys = np.round(segments.reshape(-1, 2) / tolerance).astype(np.int64)
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    fresh = np.ones(len(keys), dtype=bool)
    fresh[1:] = np.any(keys[order][1:] != keys[order][:-1], axis=1)
    node = np.empty(len(keys), dtype=np.intp)
    node[order] = np.cumsum(fresh) - 1  # the same id for the same rounded point
    labels = components(int(node.max()) + 1, node[0::2], node[1::2])
    return number_walls(segments, labels[node[0::2]])


def components(count: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The connected components of ``count`` nodes joined by the edges u[k]-v[k]: each
    node's label is the smallest node in its component.

    Hook and compress: every tree's root (its smallest node) hooks onto the smallest root it
    has an edge to, then paths are halved until every node points at its root.
    """
    parent = np.arange(count, dtype=np.intp)
    u = np.asarray(u, dtype=np.intp)
    v = np.asarray(v, dtype=np.intp)
    while True:
        ru, rv = parent[u], parent[v]
        apart = ru != rv
        if not apart.any():
            return parent
        u, v, ru, rv = u[apart], v[apart], ru[apart], rv[apart]  # joined edges stay joined
        np.minimum.at(parent, np.maximum(ru, rv), np.minimum(ru, rv))
        while True:
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand


def number_walls(segments: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Renumber arbitrary per-segment labels 0, 1, ...: the wall with the largest bounding
    box first (so an enclosing frame comes before what it encloses), ties by the larger
    width + height, then the lower xmin, ymin, then the earlier first segment."""
    if len(labels) == 0:
        return np.zeros(0, dtype=np.intp)
    _, label = np.unique(labels, return_inverse=True)
    count = int(label.max()) + 1
    xs, ys = segments[:, [0, 2]], segments[:, [1, 3]]
    xmin, ymin = np.full(count, np.inf), np.full(count, np.inf)
    xmax, ymax = np.full(count, -np.inf), np.full(count, -np.inf)
    first = np.full(count, len(labels), dtype=np.intp)
    np.minimum.at(xmin, label, xs.min(axis=1))
    np.minimum.at(ymin, label, ys.min(axis=1))
    np.maximum.at(xmax, label, xs.max(axis=1))
    np.maximum.at(ymax, label, ys.max(axis=1))
    np.minimum.at(first, label, np.arange(len(labels)))
    width, height = xmax - xmin, ymax - ymin
    order = np.lexsort((first, ymin, xmin, -(width + height), -(width * height)))
    rank = np.empty(count, dtype=np.intp)
    rank[order] = np.arange(count)
    return rank[label]


# --- both kinds --------------------------------------------------------------------------


def build_world_map(
    path: Path,
    name: str,
    bounds: tuple[float, float, float, float],
    segments: np.ndarray,
    spawn,
    region,
    extent: str,
    identities: tuple[np.ndarray, tuple[str, ...]],
    grid: OccupancyGrid | None = None,
) -> WorldMap:
    """``identities``: the wall id of each segment and the walls' names (() for wall0, ...)."""
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    segments.setflags(write=False)
    walls = shapely.multilinestrings(shapely.linestrings(segments.reshape(-1, 2, 2)))
    return WorldMap(
        name=name,
        bounds=tuple(float(v) for v in bounds),
        segments=segments,
        walls=walls,
        spawn=_spawn_pose(path, spawn, bounds, extent),
        start_region=_start_region(path, region, bounds, extent),
        source=str(path),
        wall_ids=identities[0],
        wall_names=identities[1],
        grid=grid,
    )


def _spawn_pose(path: Path, spawn, bounds: tuple, extent: str) -> Pose:
    xmin, ymin, xmax, ymax = bounds
    if not (xmin <= spawn.x <= xmax and ymin <= spawn.y <= ymax):
        raise WallsimError(
            path, f"spawn: ({spawn.x}, {spawn.y}) is outside the {extent} {_show(bounds)}"
        )
    return Pose(x=float(spawn.x), y=float(spawn.y), theta=float(spawn.theta))


def _start_region(
    path: Path, region, bounds: tuple, extent: str
) -> Region | None:
    if region is None:
        return None
    xmin, ymin, xmax, ymax = bounds
    for axis, (lo, hi), (low_limit, high_limit) in (
        ("x", region.x, (xmin, xmax)),
        ("y", region.y, (ymin, ymax)),
    ):
        if not lo < hi:
            raise WallsimError(
                path, f"start_region.{axis}: expected [min, max] with min < max, got [{lo}, {hi}]"
            )
        if lo < low_limit or hi > high_limit:
            raise WallsimError(
                path,
                f"start_region.{axis}: [{lo}, {hi}] reaches outside the {extent} {_show(bounds)}",
            )
    return Region(x=tuple(region.x), y=tuple(region.y))


def _show(bounds: tuple) -> str:
    return "[" + ", ".join(f"{v:g}" for v in bounds) + "]"
