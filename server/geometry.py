"""Array geometry over wall segments: ray casting and point-to-wall distances.

``cast_rays`` and ``point_segment_distance`` run the engine's own compiled kernels
(server/kernels.py; without numba the same loops run as plain Python, the one fallback), so
tools and tests measure exactly what the engine computes. ``point_segment_distances`` gives
the whole (points x segments) matrix in NumPy, for the metrics that need the distance to
each wall rather than to the nearest segment. The ray caster is tested against shapely.
"""

from __future__ import annotations

import numpy as np

from server import kernels


def cast_rays(origins: np.ndarray, directions: np.ndarray, segments: np.ndarray,
              max_distance: float | np.ndarray = np.inf) -> np.ndarray:
    """Distance along each ray to the nearest segment, +inf where nothing is hit within
    ``max_distance`` (a number, or one per ray).

    origins, directions: (K, 2), directions of unit length; segments: (M, 4) x1, y1, x2, y2.
    Solves O + t D = A + u (B - A) for t >= 0 and 0 <= u <= 1; parallel rays never hit.
    """
    origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 2)
    directions = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 2)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    limit = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (len(origins),))
    return kernels.cast_rays(origins, directions, segments, np.ascontiguousarray(limit))


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance from each point (K, 2) to its nearest segment (M, 4); +inf without segments."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    return kernels.point_distances(points, segments)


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
