"""ROS map_server maps: an image and its YAML traced into wall segments.

Occupancy follows map_server's rules (negate, thresholds, trinary/scale/raw, alpha); the
boundary between occupied and other cells becomes segments, collinear cell edges merged;
blobs of touching occupied cells are one wall each.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image

from common.errors import WallsimError
from common.maps.schema import ImageMapSpec
from common.maps.world_map import WorldMap, components, number_walls, build_world_map
from common.messages import Pose

SPAWN_CLEARANCE = 0.5  # m; the default spawn of an image map keeps this far from walls
IMAGE_MODES = ("trinary", "scale", "raw")


def image_map(path: Path, spec: ImageMapSpec) -> WorldMap:
    _check_image_spec(path, spec)
    grey, alpha = _read_image(path, spec.image)
    occupied, free = _classify(grey, alpha, spec)
    height, width = occupied.shape
    ox, oy, _ = spec.origin
    res = spec.resolution
    bounds = (ox, oy, ox + width * res, oy + height * res)
    segments, cells = _occupancy_segments(occupied, (ox, oy), res)
    ids = number_walls(segments, _occupied_blobs(occupied)[cells])
    spawn = spec.spawn or _default_spawn(path, occupied, free, (ox, oy), res)
    name = spec.name if spec.name is not None else path.stem
    names = _wall_names(path, spec, int(ids.max()) + 1 if len(ids) else 0)
    return build_world_map(
        path, name, bounds, segments, spawn, spec.start_region, "image extent", (ids, names)
    )


def _wall_names(path: Path, spec: ImageMapSpec, walls: int) -> tuple[str, ...]:
    """``wall_names`` (wallsim's own key), one per wall in wall order; () for wall0, ..."""
    if spec.wall_names is None:
        return ()
    if len(spec.wall_names) != walls:
        raise WallsimError(path, f"wall_names: expected {walls} names (one per wall), got "
                           f"{len(spec.wall_names)}")
    if len(set(spec.wall_names)) != walls or not all(n.strip() for n in spec.wall_names):
        raise WallsimError(path, "wall_names: expected distinct, non-empty names")
    return tuple(spec.wall_names)


def _check_image_spec(path: Path, spec: ImageMapSpec) -> None:
    if spec.origin[2] != 0:
        raise WallsimError(
            path, f"origin[2]: a rotated map (yaw {spec.origin[2]}) is not supported, expected 0"
        )
    if not spec.free_thresh < spec.occupied_thresh:
        raise WallsimError(
            path,
            f"free_thresh: expected less than occupied_thresh ({spec.occupied_thresh}),"
            f" got {spec.free_thresh}",
        )
    if spec.mode not in IMAGE_MODES:
        raise WallsimError(
            path, f"mode: expected one of {', '.join(IMAGE_MODES)}, got {spec.mode!r}"
        )
    if spec.name is not None and not spec.name.strip():
        raise WallsimError(path, "name: expected a non-empty string")


def _read_image(path: Path, image: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Grey levels (uint8, row 0 at the top) and the alpha channel if the image has one."""
    image_path = path.parent / image
    if not image_path.is_file():
        raise WallsimError(path, f"image: file not found: {image_path}")
    try:
        with Image.open(image_path) as img:
            img.load()
            return _grey_and_alpha(path, img)
    except WallsimError:
        raise
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        raise WallsimError(path, f"image: cannot read {image_path}: {exc}") from None


def _grey_and_alpha(path: Path, img: Image.Image) -> tuple[np.ndarray, np.ndarray | None]:
    if img.mode not in ("1", "L", "LA", "P", "PA", "RGB", "RGBA"):
        raise WallsimError(
            path, f"image: unsupported image mode {img.mode} (use 8-bit grey, RGB or RGBA)"
        )
    has_alpha = img.mode in ("LA", "PA", "RGBA") or "transparency" in img.info
    if not has_alpha:
        return np.asarray(img.convert("L")), None
    rgba = img.convert("RGBA")
    return np.asarray(rgba.convert("L")), np.asarray(rgba)[:, :, 3]  # luminance ignores alpha


def _classify(
    grey: np.ndarray, alpha: np.ndarray | None, spec: ImageMapSpec
) -> tuple[np.ndarray, np.ndarray]:
    """Occupied and free cells, by map_server's rules; the rest is unknown."""
    if spec.mode == "raw":  # the pixel value is the occupancy in percent; 101..255 unknown
        value = grey.astype(np.float64)
        occupied = (value >= spec.occupied_thresh * 100) & (value <= 100)
        free = value <= spec.free_thresh * 100
    else:
        shade = grey.astype(np.float64) / 255.0
        p = shade if spec.negate else 1.0 - shade
        occupied = p > spec.occupied_thresh
        free = p < spec.free_thresh
    if alpha is not None:  # a fully transparent pixel is unknown, whatever its colour
        transparent = alpha == 0
        occupied &= ~transparent
        free &= ~transparent
    return occupied, free


def occupancy_segments(
    occupied: np.ndarray, origin: tuple[float, float], resolution: float
) -> np.ndarray:
    """The boundary between occupied and other cells as (N, 4) segments in metres.

    ``occupied`` is image-ordered (row 0 at the top). Collinear cell edges are merged into
    maximal runs; outside the image counts as not occupied.
    """
    return _occupancy_segments(occupied, origin, resolution)[0]


def _occupancy_segments(
    occupied: np.ndarray, origin: tuple[float, float], resolution: float
) -> tuple[np.ndarray, np.ndarray]:
    """occupancy_segments, plus for each segment the flat index into ``occupied`` (image
    order) of an occupied cell it bounds (the one beside its first cell edge)."""
    height, width = occupied.shape
    grid = np.ascontiguousarray(occupied[::-1], dtype=bool)  # grid[j, i]: row j from the bottom
    ox, oy = origin
    level, start, end = _edge_runs(grid)  # horizontal edges at y = level
    horizontal = np.column_stack([start, level, end, level])
    below = level - 1  # the edge at level j lies between rows j - 1 and j
    row = np.where((below >= 0) & grid[np.maximum(below, 0), start], below, level)
    horizontal_cells = (height - 1 - row) * width + start
    level, start, end = _edge_runs(grid.T)  # vertical edges at x = level
    vertical = np.column_stack([level, start, level, end])
    left = level - 1
    column = np.where((left >= 0) & grid[start, np.maximum(left, 0)], left, level)
    vertical_cells = (height - 1 - start) * width + column
    cells = np.vstack([horizontal, vertical]).astype(np.float64)
    segments = cells * resolution + np.array([ox, oy, ox, oy])
    return segments, np.concatenate([horizontal_cells, vertical_cells]).astype(np.intp)


def _occupied_blobs(occupied: np.ndarray) -> np.ndarray:
    """A label for every cell (flat, image order): occupied cells that touch, sideways or
    diagonally (8-connectivity), share one; other cells are -1.

    A thick wall drawn in an image is one blob of cells whose boundary is two or more closed
    outlines (outside and inside of a ring); labelling the blobs makes it one wall.
    """
    height, width = occupied.shape
    flat = occupied.reshape(-1)
    number = np.full(flat.size, -1, dtype=np.intp)
    number[flat] = np.arange(np.count_nonzero(flat))
    grid = number.reshape(height, width)
    pairs = [
        (grid[:, :-1], grid[:, 1:]),  # right
        (grid[:-1, :], grid[1:, :]),  # down
        (grid[:-1, :-1], grid[1:, 1:]),  # down-right
        (grid[:-1, 1:], grid[1:, :-1]),  # down-left
    ]
    u, v = [], []
    for a, b in pairs:
        both = (a >= 0) & (b >= 0)
        u.append(a[both])
        v.append(b[both])
    labels = np.full(flat.size, -1, dtype=np.intp)
    labels[flat] = components(int(number.max()) + 1, np.concatenate(u), np.concatenate(v))
    return labels


def _edge_runs(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximal runs of cell edges between rows j-1 and j that separate occupied from not.

    Returns (level j, first column, one past the last column) of each run.
    """
    padded_rows = np.pad(grid, ((1, 1), (0, 0)))
    edges = padded_rows[1:] != padded_rows[:-1]  # (rows + 1, cols)
    padded = np.pad(edges, ((0, 0), (1, 1))).view(np.int8)
    steps = np.diff(padded, axis=1)  # +1 where a run starts, -1 one past where it ends
    level, start = np.nonzero(steps == 1)
    _, end = np.nonzero(steps == -1)  # row-major order pairs every start with its end
    return level, start, end


def _default_spawn(
    path: Path, occupied: np.ndarray, free: np.ndarray, origin: tuple[float, float], res: float
) -> Pose:
    """The free cell nearest the image centre with SPAWN_CLEARANCE to walls and image edges."""
    candidates = free & ~_near_occupied(occupied, SPAWN_CLEARANCE / res)
    margin = math.ceil(SPAWN_CLEARANCE / res - 0.5)  # cells whose centre is that close to the edge
    if margin > 0:
        candidates[:margin] = candidates[-margin:] = False
        candidates[:, :margin] = candidates[:, -margin:] = False
    rows, cols = np.nonzero(candidates)
    if rows.size == 0:
        raise WallsimError(
            path, f"spawn: no free cell is {SPAWN_CLEARANCE} m from every wall; add a spawn key"
        )
    height, width = occupied.shape
    nearest = np.argmin((rows - (height - 1) / 2) ** 2 + (cols - (width - 1) / 2) ** 2)
    ox, oy = origin
    return Pose(
        x=ox + (cols[nearest] + 0.5) * res, y=oy + (height - rows[nearest] - 0.5) * res, theta=0.0
    )


def _near_occupied(occupied: np.ndarray, radius: float) -> np.ndarray:
    """Cells whose centre is closer than ``radius`` (in cells) to some occupied cell."""
    height, width = occupied.shape
    near = np.zeros_like(occupied)
    column_sums = np.pad(np.cumsum(occupied, axis=1, dtype=np.int64), ((0, 0), (1, 0)))
    columns = np.arange(width)
    reach = math.ceil(radius + 0.5)
    for dy in range(-reach, reach + 1):
        gap_y = max(
            abs(dy) - 0.5, 0.0
        )  # from a cell centre to the nearest point of a cell dy rows away
        if gap_y >= radius or abs(dy) >= height:
            continue
        half = math.ceil(math.sqrt(radius**2 - gap_y**2) + 0.5) - 1  # widest dx still closer
        lo, hi = np.clip(columns - half, 0, width), np.clip(columns + half + 1, 0, width)
        band = (
            column_sums[:, hi] - column_sums[:, lo]
        ) > 0  # any occupied in columns c-half..c+half
        if dy >= 0:
            near[: height - dy] |= band[dy:]
        else:
            near[-dy:] |= band[: height + dy]
    return near
