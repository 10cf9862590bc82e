"""Ray casting of many rays against many wall segments, and point-to-wall distances.

Every ray is tested against every segment. With numba installed (it is a dependency) the
two kernels below are compiled loops with no temporaries; without it, the same sums run as
NumPy expressions over (rays x segments), in chunks so that memory stays bounded when
thousands of robots sense in the same tick. Both paths are tested against shapely.
"""

from __future__ import annotations

import numpy as np


_CHUNK_CELLS = 2_000_000  # rays * segments per chunk: about 16 MB of float64 per temporary


def cast_rays(origins: np.ndarray, directions: np.ndarray, segments: np.ndarray,
              max_distance: float | np.ndarray = np.inf) -> np.ndarray:
    """Distance along each ray to the nearest segment, +inf where nothing is hit (see
    ``cast_rays_numpy``)."""
    if _compiled is None:
        return cast_rays_numpy(origins, directions, segments, max_distance)
    origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 2)
    directions = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 2)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    limit = np.broadcast_to(np.asarray(max_distance, dtype=np.float64), (len(origins),))
    return _compiled["cast"](origins, directions, segments, np.ascontiguousarray(limit))


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance from each point (K, 2) to its nearest segment (M, 4); +inf without segments."""
    if _compiled is None:
        return point_segment_distance_numpy(points, segments)
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    return _compiled["distance"](points, segments)


def cast_rays_numpy(origins: np.ndarray, directions: np.ndarray, segments: np.ndarray,
                    max_distance: float | np.ndarray = np.inf) -> np.ndarray:
    """Distance along each ray to the nearest segment, +inf where nothing is hit.

    origins, directions: (K, 2), directions of unit length; segments: (M, 4) x1, y1, x2, y2.
    Solves O + t D = A + u (B - A) for t >= 0 and 0 <= u <= 1; parallel rays never hit.
    """
    origins = np.asarray(origins, dtype=float)
    directions = np.asarray(directions, dtype=float)
    count = len(origins)
    result = np.full(count, np.inf)
    if count == 0 or len(segments) == 0:
        return result
    start = segments[:, 0:2]
    edge = segments[:, 2:4] - start
    step = max(1, _CHUNK_CELLS // len(segments))
    for lo in range(0, count, step):
        hi = min(count, lo + step)
        o = origins[lo:hi, None, :]
        d = directions[lo:hi, None, :]
        to_start = start[None, :, :] - o
        denom = d[..., 0] * edge[None, :, 1] - d[..., 1] * edge[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (to_start[..., 0] * edge[None, :, 1] - to_start[..., 1] * edge[None, :, 0]) / denom
            u = (to_start[..., 0] * d[..., 1] - to_start[..., 1] * d[..., 0]) / denom
        hit = (denom != 0) & (t >= 0) & (u >= 0) & (u <= 1)
        t = np.where(hit, t, np.inf)
        result[lo:hi] = t.min(axis=1)
    if np.ndim(max_distance) == 0:
        result[result > max_distance] = np.inf
    else:
        result[result > np.asarray(max_distance)] = np.inf
    return result


def point_segment_distance_numpy(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance from each point (K, 2) to its nearest segment (M, 4); +inf without segments."""
    points = np.asarray(points, dtype=float)
    count = len(points)
    result = np.full(count, np.inf)
    if count == 0 or len(segments) == 0:
        return result
    start = segments[:, 0:2]
    edge = segments[:, 2:4] - start
    length_sq = np.einsum("ij,ij->i", edge, edge)
    length_sq = np.where(length_sq == 0, 1.0, length_sq)  # degenerate segments act as points
    step = max(1, _CHUNK_CELLS // len(segments))
    for lo in range(0, count, step):
        hi = min(count, lo + step)
        rel = points[lo:hi, None, :] - start[None, :, :]
        s = np.clip((rel[..., 0] * edge[:, 0] + rel[..., 1] * edge[:, 1]) / length_sq, 0.0, 1.0)
        dx = rel[..., 0] - s * edge[:, 0]
        dy = rel[..., 1] - s * edge[:, 1]
        result[lo:hi] = np.sqrt((dx * dx + dy * dy).min(axis=1))
    return result



def _compile():
    from server import kernels

    if not kernels.COMPILED:
        return None
    return {"cast": kernels.cast_rays, "distance": kernels.point_distances}


_compiled = _compile()
