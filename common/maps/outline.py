"""The outline of an image's occupied cells: directed runs, chains, simplification.

Coordinates here are lattice points of the image, in pixels, with y up: vertex (x, y) is
the corner x pixels from the left and y pixels from the bottom. Every boundary edge
between an occupied and a not-occupied cell (outside the image counts as not occupied) is
directed so that the occupied cell is on its left, and collinear edges with the same
direction are merged into maximal straight runs. Runs then link into chains:

* where one run ends and exactly one run starts (most vertices), the chain goes on;
* where two occupied cells touch only at a corner (a "checkerboard" vertex), two runs
  arrive and two leave; chains stop and start there, so that vertex is kept exactly;
* a chain with no such vertex is a closed loop.

``simplify`` runs Douglas-Peucker on every chain at once (vectorised, level by level):
a chain's end points (checkerboard vertices) and its vertices on the image's border never
move, so simplified chains still meet each other and the image edge where they did, and
no wall opens a gap.
"""

from __future__ import annotations

import math

import numpy as np

from common.maps.raster import column_runs, row_runs


class Runs:
    """Directed boundary runs: ``start``/``end`` (N, 2) int lattice points, and ``cell``
    (N,) the flat image-order index of the occupied cell on the left of each run's first
    edge."""

    def __init__(self, start: np.ndarray, end: np.ndarray, cell: np.ndarray):
        self.start, self.end, self.cell = start, end, cell

    def __len__(self) -> int:
        return len(self.cell)


def boundary_runs(occupied: np.ndarray) -> Runs:
    """Maximal straight runs of boundary edges, directed with the occupied cell on the left
    (outer outlines counter-clockwise, holes clockwise). ``occupied`` is image-ordered."""
    height, width = occupied.shape
    grid = np.ascontiguousarray(occupied[::-1], dtype=bool)  # grid[j, i]: row j from the bottom
    starts, ends, cells = [], [], []

    # Horizontal edges at y = j lie between rows j - 1 (below) and j (above).
    padded = np.pad(grid, ((1, 1), (0, 0)))
    above, below = padded[1:], padded[:-1]
    level, first, last = row_runs(np.greater(above, below))  # occupied above: heading +x
    starts.append(np.column_stack([first, level]))
    ends.append(np.column_stack([last, level]))
    cells.append(_flat(height, width, level, first))
    level, first, last = row_runs(np.greater(below, above))  # occupied below: heading -x
    starts.append(np.column_stack([last, level]))
    ends.append(np.column_stack([first, level]))
    cells.append(_flat(height, width, level - 1, last - 1))
    del padded, above, below

    # Vertical edges at x = i lie between columns i - 1 (left) and i (right).
    padded = np.pad(grid, ((0, 0), (1, 1)))
    right, left = padded[:, 1:], padded[:, :-1]
    level, first, last = column_runs(np.greater(left, right))  # occupied left: heading +y
    starts.append(np.column_stack([level, first]))
    ends.append(np.column_stack([level, last]))
    cells.append(_flat(height, width, first, level - 1))
    level, first, last = column_runs(np.greater(right, left))  # occupied right: heading -y
    starts.append(np.column_stack([level, last]))
    ends.append(np.column_stack([level, first]))
    cells.append(_flat(height, width, last - 1, level))

    return Runs(
        np.vstack(starts).astype(np.int64),
        np.vstack(ends).astype(np.int64),
        np.concatenate(cells).astype(np.intp),
    )


def _flat(height: int, width: int, row_from_bottom: np.ndarray, column: np.ndarray):
    return (height - 1 - row_from_bottom) * width + column


class Chains:
    """Runs in chain order: ``order`` indexes the runs, ``chain`` (same length) is each
    ordered run's chain number, chains numbered in order; ``closed`` per chain."""

    def __init__(self, order: np.ndarray, chain: np.ndarray, closed: np.ndarray):
        self.order, self.chain, self.closed = order, chain, closed


def link_chains(runs: Runs, width: int) -> Chains:
    """Link runs end to start into chains (see the module docstring), vectorised: each run's
    successor by a binary search on start vertices, closed loops cut at their lowest run,
    then list ranking by pointer doubling."""
    count = len(runs)
    if count == 0:
        empty = np.zeros(0, dtype=np.intp)
        return Chains(empty, empty, np.zeros(0, dtype=bool))
    stride = np.int64(width + 1)
    start_key = runs.start[:, 1] * stride + runs.start[:, 0]
    end_key = runs.end[:, 1] * stride + runs.end[:, 0]
    by_start = np.argsort(start_key, kind="stable")
    sorted_keys = start_key[by_start]
    low = np.searchsorted(sorted_keys, end_key, side="left")
    high = np.searchsorted(sorted_keys, end_key, side="right")
    # exactly one run leaves the end vertex: it follows; two leave a checkerboard vertex
    successor = np.where(high - low == 1, by_start[np.minimum(low, count - 1)], -1)

    # Closed loops (no checkerboard vertex on them): cut each before its lowest run.
    steps = int(math.ceil(math.log2(count + 1))) + 1
    sentinel = count
    jump = np.append(np.where(successor >= 0, successor, sentinel), sentinel)
    lowest = np.append(np.arange(count), count)
    for _ in range(steps):
        lowest = np.minimum(lowest, lowest[jump])
        jump = jump[jump]
    looped = jump[:count] != sentinel  # never reaches a chain's end: on a loop
    heads = np.flatnonzero(looped & (lowest[:count] == np.arange(count)))
    predecessor = np.full(count, -1, dtype=np.intp)
    linked = np.flatnonzero(successor >= 0)
    predecessor[successor[linked]] = linked
    successor = successor.copy()
    successor[predecessor[heads]] = -1

    # List ranking: each run's distance to its chain's last run, and that run.
    ahead = np.where(successor >= 0, successor, np.arange(count))
    distance = (successor >= 0).astype(np.int64)
    for _ in range(steps):
        distance = distance + distance[ahead]
        ahead = ahead[ahead]
    order = np.lexsort((-distance, ahead))
    tail = ahead[order]
    fresh = np.ones(count, dtype=bool)
    fresh[1:] = tail[1:] != tail[:-1]
    chain = np.cumsum(fresh) - 1
    closed = looped[order[fresh]]
    return Chains(order, chain, closed)


def simplify(
    runs: Runs, chains: Chains, tolerance: float, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Douglas-Peucker on every chain: (segments (M, 4) in lattice units, chain of each).

    ``tolerance`` in pixels (0 keeps every run as it is). Every vertex dropped lies within
    ``tolerance`` of the simplified chain. Chains' ends and vertices on the image's border
    (``size``: width, height) are kept, so an outline meets the image edge exactly where
    it did; a loop of four runs or fewer is kept whole (a rectangle stays a rectangle); a
    closed loop is also split at the vertex farthest from its first one.
    """
    order, chain = chains.order, chains.chain
    if len(order) == 0:
        return np.zeros((0, 4)), np.zeros(0, dtype=np.intp)
    # Each chain's vertices: its runs' starts, then the last run's end.
    last = np.ones(len(order), dtype=bool)
    last[:-1] = chain[1:] != chain[:-1]
    vertex_count = len(order) + int(last.sum())
    slot = np.arange(len(order)) + np.cumsum(last) - last  # where each run's start goes
    points = np.empty((vertex_count, 2), dtype=np.float64)
    points[slot] = runs.start[order]
    points[slot[last] + 1] = runs.end[order[last]]
    owner = np.empty(vertex_count, dtype=np.intp)
    owner[slot] = chain
    owner[slot[last] + 1] = chain[last]
    first_vertex = slot[np.r_[True, last[:-1]]]
    last_vertex = slot[last] + 1
    if tolerance > 0:
        width, height = size
        keep = ((points[:, 0] == 0) | (points[:, 0] == width)
                | (points[:, 1] == 0) | (points[:, 1] == height))
        keep[first_vertex] = keep[last_vertex] = True
        # A loop of at most four runs (a rectangle of cells, a single pixel) stays whole.
        runs_in_chain = last_vertex - first_vertex
        small = (runs_in_chain <= 4) & np.all(points[first_vertex] == points[last_vertex], axis=1)
        keep[np.isin(owner, np.flatnonzero(small))] = True
        _douglas_peucker(points, owner, first_vertex, last_vertex, chains.closed, keep,
                         tolerance)
    else:
        keep = np.ones(vertex_count, dtype=bool)
    kept = np.flatnonzero(keep)
    pair = owner[kept[1:]] == owner[kept[:-1]]
    a, b = kept[:-1][pair], kept[1:][pair]
    return np.hstack([points[a], points[b]]), owner[a]


def _douglas_peucker(points, owner, first, last, closed, keep, tolerance) -> None:
    """Mark in ``keep`` (which holds the fixed vertices) the vertices Douglas-Peucker
    keeps, all chains at once, one level of the recursion per pass."""
    # A loop whose only fixed vertex is its first (= last) one: also fix the farthest.
    fixed_count = np.bincount(owner[keep], minlength=len(first))
    lone = closed & (fixed_count <= 2)
    if lone.any():
        far = _farthest(points, first[lone], last[lone], points[first[lone]],
                        points[first[lone]])
        keep[far] = True
    anchors = np.flatnonzero(keep)
    same = owner[anchors[1:]] == owner[anchors[:-1]]
    low, high = anchors[:-1][same], anchors[1:][same]
    while len(low):
        inside = high - low > 1
        low, high = low[inside], high[inside]
        if not len(low):
            break
        far, distance = _farthest(points, low, high, points[low], points[high], True)
        split = distance > tolerance
        keep[far[split]] = True
        low, high = (np.concatenate([low[split], far[split]]),
                     np.concatenate([far[split], high[split]]))


def _farthest(points, low, high, a, b, with_distance=False):
    """For each interval low..high (exclusive ends, high - low > 1), the interior vertex
    farthest from the segment a-b (the first of equals), and optionally that distance."""
    inner = high - low - 1
    total = int(inner.sum())
    interval = np.repeat(np.arange(len(low)), inner)
    index = np.arange(total) - np.repeat(np.cumsum(inner) - inner, inner) + low[interval] + 1
    distance = _segment_distance(points[index], a[interval], b[interval])
    begins = np.cumsum(inner) - inner
    best = np.maximum.reduceat(distance, begins)
    hits = np.flatnonzero(distance == best[interval])
    first_hit = hits[np.r_[True, interval[hits[1:]] != interval[hits[:-1]]]]
    far = index[first_hit]
    return (far, best) if with_distance else far


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    length2 = np.einsum("ij,ij->i", ab, ab)
    along = np.einsum("ij,ij->i", p - a, ab)
    t = np.clip(np.divide(along, length2, out=np.zeros_like(along), where=length2 > 0), 0, 1)
    off = p - a - t[:, None] * ab
    return np.hypot(off[:, 0], off[:, 1])
