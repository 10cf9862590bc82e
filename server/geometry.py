"""Array geometry over wall segments: ray casting and point-to-wall distances.

``SegmentGrid`` puts the segments in a uniform grid (a CSR table of the segments touching
each cell) that the compiled kernels of server/kernels.py walk: a ray crosses the cells on
its way, nearest first, and a point's nearest wall is searched in rings of cells around it,
so that each costs what is near it, not the size of the map. ``cast_rays`` and
``point_segment_distance`` build one and run the engine's own kernels (without numba the
same loops run as plain Python, the one fallback), so tools and tests measure exactly what
the engine computes; the brute-force loops they replace are kept as ``brute_*`` (the
reference: the same formulas, so the same minima, bit for bit). ``point_segment_distances``
gives the whole (points x segments) matrix in NumPy, for the metrics that need the distance
to each wall rather than to the nearest segment. The ray caster is tested against shapely.
"""

from __future__ import annotations

import math

import numpy as np

from server import kernels

MAX_CELLS = 1 << 22  # a bigger grid would cost more memory than it saves time
CELLS_PER_SEGMENT = 2.0  # the cell size gives about this many cells a segment...
MIN_CELL_FRACTION = 1e-4  # ...but no cell smaller than this fraction of the extent


class SegmentGrid:
    """Segments (M, 4) in a uniform grid covering ``bounds`` (xmin, ymin, xmax, ymax) and
    every segment. ``cell``: the cell size in metres (None: from the segments' density)."""

    def __init__(self, segments: np.ndarray, bounds=None, cell: float | None = None):
        segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
        if not np.isfinite(segments).all():
            raise ValueError("segments: coordinates must be finite")
        self.segments = segments
        xs, ys = segments[:, 0::2], segments[:, 1::2]
        lo = [xs.min(initial=math.inf), ys.min(initial=math.inf)]
        hi = [xs.max(initial=-math.inf), ys.max(initial=-math.inf)]
        if bounds is not None:
            lo = [min(lo[0], bounds[0]), min(lo[1], bounds[1])]
            hi = [max(hi[0], bounds[2]), max(hi[1], bounds[3])]
        if not all(map(math.isfinite, lo + hi)):
            lo, hi = [0.0, 0.0], [1.0, 1.0]  # no segments and no bounds
        width, height = hi[0] - lo[0], hi[1] - lo[1]
        if not (math.isfinite(width) and math.isfinite(height)):
            raise ValueError(f"the map's extent ({width:g} x {height:g} m) is too large")
        width, height = max(width, 1e-9), max(height, 1e-9)
        self.cell = self._cell_size(cell, width, height, len(segments))
        nx = max(1, math.ceil(width / self.cell))
        ny = max(1, math.ceil(height / self.cell))
        self.shape = (nx, ny)
        self.params = np.array([lo[0], lo[1], self.cell, nx, ny], dtype=np.float64)
        pad = 1e-6 * self.cell
        start = np.zeros(nx * ny + 1, dtype=np.int64)
        kernels.grid_fill(segments, self.params, pad, start, np.zeros(0, np.int64), False)
        np.cumsum(start, out=start)
        items = np.empty(int(start[-1]), dtype=np.int64)
        kernels.grid_fill(segments, self.params, pad, start, items, True)
        self.cell_start, self.cell_items = start, items

    @staticmethod
    def _cell_size(cell, width: float, height: float, count: int) -> float:
        if cell is not None:
            if not (math.isfinite(cell) and cell > 0):
                raise ValueError(f"cell size: expected a positive number, got {cell!r}")
        else:  # about CELLS_PER_SEGMENT cells a segment, spread over the area
            cell = math.sqrt(width * height / (CELLS_PER_SEGMENT * max(count, 1)))
        cell = max(cell, MIN_CELL_FRACTION * max(width, height))
        while math.ceil(width / cell) * math.ceil(height / cell) > MAX_CELLS:
            cell *= 1.25
        return float(cell)

    @property
    def arrays(self) -> tuple:
        """What the kernels take: segments, params, cell_start, cell_items."""
        return self.segments, self.params, self.cell_start, self.cell_items

    def cast_rays(self, origins, directions, max_distance=np.inf) -> np.ndarray:
        origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 2)
        directions = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 2)
        limit = np.ascontiguousarray(np.broadcast_to(
            np.asarray(max_distance, dtype=np.float64), (len(origins),)))
        return kernels.cast_rays(origins, directions, limit, *self.arrays)

    def distances(self, points) -> np.ndarray:
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return kernels.point_distances(points, *self.arrays)


def cast_rays(origins: np.ndarray, directions: np.ndarray, segments: np.ndarray,
              max_distance: float | np.ndarray = np.inf) -> np.ndarray:
    """Distance along each ray to the nearest segment, +inf where nothing is hit within
    ``max_distance`` (a number, or one per ray).

    origins, directions: (K, 2), directions of unit length; segments: (M, 4) x1, y1, x2, y2.
    Solves O + t D = A + u (B - A) for t >= 0 and 0 <= u <= 1; parallel rays never hit.
    """
    return SegmentGrid(segments).cast_rays(origins, directions, max_distance)


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance from each point (K, 2) to its nearest segment (M, 4); +inf without segments."""
    return SegmentGrid(segments).distances(points)


def brute_cast_rays(origins, directions, segments, max_distance=np.inf) -> np.ndarray:
    """``cast_rays`` by testing every segment (the reference for the grid)."""
    origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 2)
    directions = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 2)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    limit = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (len(origins),))
    return kernels.brute_cast_rays(origins, directions, segments, np.ascontiguousarray(limit))


def brute_point_segment_distance(points, segments) -> np.ndarray:
    """``point_segment_distance`` by testing every segment (the reference for the grid)."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    return kernels.brute_point_distances(points, segments)


def point_segment_distances(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(K, N): the distance from each point to each segment (a zero-length one is a point)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    a, ab = segments[:, :2], segments[:, 2:] - segments[:, :2]
    length2 = np.einsum("ij,ij->i", ab, ab)
    ap = points[:, None, :] - a[None, :, :]  # (K, N, 2)
    along = np.einsum("knj,nj->kn", ap, ab)
    t = np.divide(along, length2, out=np.zeros_like(along), where=length2 > 0)
    np.clip(t, 0.0, 1.0, out=t)
    off = ap - t[..., None] * ab
    return np.hypot(off[..., 0], off[..., 1])
