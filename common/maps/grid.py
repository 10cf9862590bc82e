"""Where a robot may stand on an image map: its free cells, and placement on them.

A start is free when the robot's disc lies on the image and touches no cell that is not
free (occupied, or unknown: between the thresholds, transparent, or above 100 in raw
mode). ``OccupancyGrid`` answers that exactly, draws random starts among free cells, and
finds the default spawn. It pickles small (the mask packed to bits), so a map loaded once
can be handed to worker processes.
"""

from __future__ import annotations

import math

import numpy as np

from common.maps.raster import near_blocked, row_runs, run_components

CANDIDATE_CACHE = 16  # (region, radius) pairs whose candidate cells are kept
SPAWN_BLOCKS = 10  # the default spawn is found on blocks of at most clearance / 10


class OccupancyGrid:
    """The free cells of an image map (``free``: bool, image order, row 0 at the top),
    where the image's lower-left corner is ``origin`` and a cell is ``resolution`` m wide.
    ``open``: the map says its edge is not a wall (the YAML key ``open``)."""

    def __init__(self, free: np.ndarray, origin: tuple[float, float], resolution: float,
                 open: bool = False):  # noqa: A002 - the YAML key's name
        free = np.ascontiguousarray(free, dtype=bool)
        free.setflags(write=False)
        self.free = free
        self.origin = (float(origin[0]), float(origin[1]))
        self.resolution = float(resolution)
        self.open = bool(open)
        self._candidates: dict = {}

    def __reduce__(self):
        packed = np.packbits(self.free, axis=None)
        return (_unpack, (packed, self.free.shape, self.origin, self.resolution, self.open))

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    def edge_free_cells(self) -> int:
        """How many free cells lie on the image's outer ring of cells."""
        free = self.free
        if free.shape[0] <= 2 or free.shape[1] <= 2:
            return int(free.sum())
        return int(free[0].sum() + free[-1].sum() + free[1:-1, 0].sum() + free[1:-1, -1].sum())

    # --- one pose ----------------------------------------------------------------------

    def is_free(self, xy: np.ndarray, radius) -> np.ndarray:
        """For each point (K, 2): whether a disc of ``radius`` (one, or one per point)
        there lies on the image and is farther than ``radius`` from every cell that is not
        free (the distance to the nearest point of the cell's square)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(xy),))
        return np.array([self._disc_free(x, y, r) for (x, y), r in zip(xy.tolist(), radii)],
                        dtype=bool)

    def _disc_free(self, x: float, y: float, r: float) -> bool:
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(r)):
            return False
        height, width = self.free.shape
        ox, oy = self.origin
        res = self.resolution
        c0, c1 = math.floor((x - r - ox) / res), math.floor((x + r - ox) / res)
        b0, b1 = math.floor((y - r - oy) / res), math.floor((y + r - oy) / res)  # from the bottom
        if c0 < 0 or b0 < 0 or x + r > ox + width * res or y + r > oy + height * res:
            return False
        c1, b1 = min(c1, width - 1), min(b1, height - 1)
        window = self.free[height - 1 - b1 : height - b0, c0 : c1 + 1]
        rows, cols = np.nonzero(~window)
        if rows.size == 0:
            return True
        left = ox + (c0 + cols) * res
        bottom = oy + (b1 - rows) * res
        dx = np.maximum(np.maximum(left - x, x - left - res), 0.0)
        dy = np.maximum(np.maximum(bottom - y, y - bottom - res), 0.0)
        return bool(np.min(dx * dx + dy * dy) > r * r)

    # --- random starts -----------------------------------------------------------------

    def sample(self, region, radius: float, rng: np.random.Generator):
        """A random point on a free cell inside ``region`` (x, y in metres) whose centre is
        at least ``radius`` from every cell that is not free: a cell drawn uniformly among
        those, then a point uniformly in it (clipped to the region). None if there is no
        such cell. Where every cell the region covers qualifies, x then y uniform in the
        region instead: the same points, drawn as on a vector map."""
        (x0, x1), (y0, y1) = sorted(region.x), sorted(region.y)
        cells = self._cells_in(x0, x1, y0, y1, float(radius))
        if cells is None:
            return None
        rows, cols, whole = cells
        if whole:
            return rng.uniform(x0, x1), rng.uniform(y0, y1)
        k = int(rng.integers(len(rows)))
        ox, oy = self.origin
        res = self.resolution
        left, bottom = ox + cols[k] * res, oy + (self.free.shape[0] - 1 - rows[k]) * res
        x = rng.uniform(max(left, x0), min(left + res, x1))
        y = rng.uniform(max(bottom, y0), min(bottom + res, y1))
        return float(x), float(y)

    def _cells_in(self, x0, x1, y0, y1, radius):
        key = (x0, x1, y0, y1, radius)
        if key not in self._candidates:
            if len(self._candidates) >= CANDIDATE_CACHE:
                self._candidates.pop(next(iter(self._candidates)))
            self._candidates[key] = self._find_cells(x0, x1, y0, y1, radius)
        return self._candidates[key]

    def _find_cells(self, x0, x1, y0, y1, radius):
        """Free cells with their centre in the region, clear by ``radius``: the clearance
        is worked out on the region's window only, padded by the radius."""
        height, width = self.free.shape
        ox, oy = self.origin
        res = self.resolution
        c0 = max(0, math.ceil((x0 - ox) / res - 0.5))  # first column whose centre is >= x0
        c1 = min(width - 1, math.floor((x1 - ox) / res - 0.5))
        b0 = max(0, math.ceil((y0 - oy) / res - 0.5))
        b1 = min(height - 1, math.floor((y1 - oy) / res - 0.5))
        if c0 > c1 or b0 > b1:
            return None
        reach = max(radius, 0.0) / res
        pad = math.ceil(reach) + 1
        r0, r1 = height - 1 - b1, height - 1 - b0  # image rows, top to bottom
        window = np.ones((r1 - r0 + 1 + 2 * pad, c1 - c0 + 1 + 2 * pad), dtype=bool)  # blocked
        top, left = r0 - pad, c0 - pad  # the window's image row/column of its [0, 0]
        sr0, sr1 = max(top, 0), min(r1 + pad, height - 1)
        sc0, sc1 = max(left, 0), min(c1 + pad, width - 1)
        window[sr0 - top : sr1 - top + 1, sc0 - left : sc1 - left + 1] = \
            ~self.free[sr0 : sr1 + 1, sc0 : sc1 + 1]
        clear = ~window & ~near_blocked(window, reach)
        rows, cols = np.nonzero(clear[pad:-pad, pad:-pad])
        if rows.size == 0:
            return None
        # every cell the region touches (not only those whose centre it holds) qualifies?
        t0, t1 = math.floor((x0 - ox) / res), math.ceil((x1 - ox) / res) - 1
        u0, u1 = math.floor((y0 - oy) / res), math.ceil((y1 - oy) / res) - 1  # from the bottom
        whole = (0 <= t0 and t1 < width and 0 <= u0 and u1 < height
                 and t0 >= left and t1 <= c1 + pad and height - 1 - u1 >= top
                 and height - 1 - u0 <= r1 + pad
                 and bool(clear[height - 1 - u1 - top : height - u0 - top,
                                t0 - left : t1 + 1 - left].all()))
        return rows + r0, cols + c0, whole

    # --- the default spawn -------------------------------------------------------------

    def default_spawn(self, clearance: float) -> tuple[float, float] | None:
        """A point of the largest region where a robot may go, nearest the image centre.

        The region: points at least ``clearance`` from every cell that is not free and from
        the image edge, 4-connected (so a small room, like the inside of an inner D, loses
        to the floor around it). Worked out on blocks of cells no wider than
        clearance / SPAWN_BLOCKS (a block is blocked if any of its cells is not free): the
        answer is a block's centre, at least ``clearance`` from every cell that is not
        free, and a fine image costs no more than a coarse one. None if no block qualifies.
        """
        height, width = self.free.shape
        block = max(1, math.floor(clearance / (SPAWN_BLOCKS * self.resolution)))
        reach = clearance / (block * self.resolution)
        pad = math.ceil(reach) + 1
        coarse_h, coarse_w = -(-height // block), -(-width // block)
        blocked = np.ones((coarse_h * block, coarse_w * block), dtype=bool)  # outside blocks
        blocked[:height, :width] = ~self.free
        if block > 1:
            blocked = blocked.reshape(coarse_h, block, coarse_w, block).any(axis=(1, 3))
        blocked = np.pad(blocked, pad, constant_values=True)  # the edge blocks too
        clear = ~blocked & ~near_blocked(blocked, reach)
        clear = clear[pad:-pad, pad:-pad]
        del blocked
        rows, starts, ends = row_runs(clear)
        if rows.size == 0:
            return None
        labels = run_components(rows, starts, ends, coarse_w, diagonal=False)
        area = np.bincount(labels, weights=ends - starts)
        largest = int(np.argmax(area))  # ties: the region with the lowest first run
        mine = labels == largest
        rows, starts, ends = rows[mine], starts[mine], ends[mine]
        # block centres and the image centre, in cells from the top-left corner
        centre_y, centre_x = height / 2, width / 2
        cols = np.clip(np.round((centre_x - block / 2) / block), starts, ends - 1)
        ys, xs = (rows + 0.5) * block, (cols + 0.5) * block
        nearest = int(np.argmin((ys - centre_y) ** 2 + (xs - centre_x) ** 2))
        ox, oy = self.origin
        res = self.resolution
        return ox + xs[nearest] * res, oy + (height - ys[nearest]) * res


def _unpack(packed, shape, origin, resolution, open_edge) -> OccupancyGrid:
    count = int(shape[0]) * int(shape[1])
    free = np.unpackbits(packed, count=count).astype(bool).reshape(shape)
    return OccupancyGrid(free, origin, resolution, open_edge)
