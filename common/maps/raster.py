"""Whole-image passes over boolean grids, in NumPy: runs, connected regions, clearance.

Each function does a fixed, small number of vectorised passes over the image (no loop per
row or per pixel), so a 4,000 x 4,000 px map costs the same few passes as a small one:

    row_runs          maximal runs of True cells along each row (column_runs: down columns)
    run_components    connected regions (4- or 8-connected) from those runs
    near_blocked      cells whose centre is closer than R cells to a blocked cell (exact)
"""

from __future__ import annotations

import math

import numpy as np

from common.maps.world_map import components


def row_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximal runs of True along each row of a 2-D mask: (row, first column, one past the
    last column), in row-major order. Only the places where a row changes are listed, so a
    mostly empty or mostly full image costs one comparison pass."""
    height, width = mask.shape
    change = np.empty((height, width + 1), dtype=bool)
    change[:, 0] = mask[:, 0]
    change[:, width] = mask[:, width - 1] if width else False
    np.not_equal(mask[:, 1:], mask[:, :-1], out=change[:, 1:width])
    where = np.flatnonzero(change)  # per row: start, end, start, end, ...
    rows, columns = np.divmod(where, width + 1)
    return rows[0::2], columns[0::2], columns[1::2]


def column_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximal runs of True down each column: (column, first row, one past the last row),
    in column-major order. Like row_runs, without transposing the image: the few places
    where a column changes are sorted by column instead."""
    height, width = mask.shape
    change = np.empty((height + 1, width), dtype=bool)
    change[0] = mask[0]
    change[height] = mask[height - 1] if height else False
    np.not_equal(mask[1:], mask[:-1], out=change[1:height])
    rows, columns = np.divmod(np.flatnonzero(change), width)
    order = np.lexsort((rows, columns))  # per column: start, end, start, end, ...
    rows, columns = rows[order], columns[order]
    return columns[0::2], rows[0::2], rows[1::2]


def run_components(
    rows: np.ndarray, starts: np.ndarray, ends: np.ndarray, width: int, diagonal: bool
) -> np.ndarray:
    """A label for each run (the smallest run index of its region): runs in neighbouring
    rows that overlap (``diagonal``: or touch at a corner) are one region.

    Runs must be row_runs' output. The runs of row r + 1 that overlap a run of row r are a
    contiguous range of the row-major order, found by two binary searches; union-find then
    works on runs, not pixels (a few per row, whatever the resolution).
    """
    count = len(rows)
    if count == 0:
        return np.zeros(0, dtype=np.intp)
    stride = np.int64(width + 2)
    row = rows.astype(np.int64)
    start_keys = row * stride + starts
    end_keys = row * stride + ends
    touch = 1 if diagonal else 0
    below = (row + 1) * stride
    low = np.searchsorted(end_keys, below + starts - touch, side="right")  # end > start - touch
    high = np.searchsorted(start_keys, below + ends + touch, side="left")  # start < end + touch
    counts = np.maximum(high - low, 0)
    total = int(counts.sum())
    u = np.repeat(np.arange(count), counts)
    offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    v = np.repeat(low, counts) + offsets
    return components(count, u, v)


def near_blocked(blocked: np.ndarray, reach: float) -> np.ndarray:
    """Cells whose centre is closer than ``reach`` (in cells) to some blocked cell, the
    distance measured to the nearest point of that cell's square (so a blocked cell itself
    is near for any reach > 0). Exact; a distance of exactly ``reach`` is not near.

    Separable, like a distance transform: first the vertical distance to the nearest
    blocked cell in each column (two running max/min passes), then, per row, each column's
    nearest blocked cell covers an interval of the row (how far it reaches sideways within
    ``reach``, from a small table); a cell is near if an interval covers it, which a running
    maximum of right ends from the left and a running minimum of left ends from the right
    decide. About ten passes over the image whatever ``reach`` is.
    """
    height, width = blocked.shape
    if reach <= 0 or not blocked.any():
        return np.zeros_like(blocked, dtype=bool)
    index = np.int32 if max(height, width) + reach < 2**30 else np.int64
    far = index(height + width + math.ceil(reach) + 2)
    # The vertical pass runs along the rows of the transposed image: NumPy accumulates
    # along the last axis several times faster than along the first.
    columns_first = np.ascontiguousarray(blocked.T)
    rows = np.arange(height, dtype=index)
    above = np.where(columns_first, rows, -far)
    np.maximum.accumulate(above, axis=1, out=above)
    below = np.where(columns_first, rows, 2 * far)[:, ::-1]
    below = np.minimum.accumulate(below, axis=1)[:, ::-1]
    gap = np.minimum(rows - above, below - rows)  # rows to the nearest blocked cell, 0 on one
    del above, below, columns_first
    # Sideways reach of a blocked cell `gap` rows away: the largest |dx| (whole cells) with
    # max(|dx| - 1/2, 0)^2 + max(gap - 1/2, 0)^2 < reach^2; -1 when none.
    limit = math.ceil(reach + 0.5) + 1
    table = np.full(limit + 1, -1, dtype=index)
    for g in range(limit + 1):
        dy = max(g - 0.5, 0.0)
        if dy < reach:
            table[g] = math.ceil(0.5 + math.sqrt(reach * reach - dy * dy)) - 1
    np.minimum(gap, limit, out=gap)
    sideways = np.ascontiguousarray(table[gap].T)
    del gap
    columns = np.arange(width, dtype=index)
    right_ends = np.maximum.accumulate(columns + sideways, axis=1)
    near = right_ends >= columns
    del right_ends
    left_ends = np.minimum.accumulate((columns - sideways)[:, ::-1], axis=1)[:, ::-1]
    near |= left_ends <= columns
    return near
