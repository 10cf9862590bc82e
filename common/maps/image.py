"""ROS map_server maps: an image and its YAML traced into wall segments.

Occupancy follows map_server's rules (negate, thresholds, trinary/scale/raw, alpha); the
boundary between occupied and other cells becomes straight runs, linked into chains and
simplified within ``simplify`` pixels (common/maps/outline.py); blobs of touching occupied
cells are one wall each, and the image's edge is a wall of its own (``image_edge``) unless
the map is ``open``. The free cells become the map's OccupancyGrid (placement).
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
from PIL import Image

from common.errors import WallsimError
from common.maps.grid import OccupancyGrid
from common.maps.limits import MapLimits, over_limit
from common.maps.outline import boundary_runs, link_chains, simplify
from common.maps.raster import row_runs, run_components
from common.maps.schema import ImageMapSpec
from common.maps.world_map import WorldMap, build_world_map, number_walls
from common.messages import Pose

SPAWN_CLEARANCE = 0.5  # m: the default spawn's room, the shipped robot's 0.2 m radius + 0.3 m
EDGE_WALL = "image_edge"  # the name of the wall along the image's edge
IMAGE_MODES = ("trinary", "scale", "raw")


def image_map(path: Path, spec: ImageMapSpec, limits: MapLimits,
              min_speck: int | None = None) -> WorldMap:
    _check_image_spec(path, spec)
    grey, alpha = _read_image(path, spec.image, limits)
    occupied, free = _classify(grey, alpha, spec)
    del grey, alpha
    height, width = occupied.shape
    ox, oy, _ = spec.origin
    res = spec.resolution
    bounds = (ox, oy, ox + width * res, oy + height * res)
    blobs = _Blobs(occupied)
    speck = spec.min_speck if min_speck is None else min_speck
    if speck > 1:
        blobs.drop_smaller(speck, occupied, free)
    lattice, blob = _outline(occupied, blobs, spec.simplify)
    edge = np.zeros((0, 4)) if spec.open else _edge_segments(occupied)
    count = len(lattice) + len(edge)
    if count > limits.segments:
        raise WallsimError(path, over_limit("segments", f"the outline has {count:,} segments",
                                            limits.segments))
    walls = number_walls(lattice, blob) if len(blob) else np.zeros(0, dtype=np.intp)
    blob_walls = int(walls.max()) + 1 if len(walls) else 0
    ids = np.concatenate([walls, np.full(len(edge), blob_walls, dtype=np.intp)])
    names = _wall_names(path, spec, blob_walls) + ((EDGE_WALL,) if len(edge) else ())
    segments = np.vstack([lattice, edge]) * res + np.array([ox, oy, ox, oy])
    grid = OccupancyGrid(free, (ox, oy), res, open=spec.open)
    spawn = spec.spawn or _default_spawn(path, grid)
    name = spec.name if spec.name is not None else path.stem
    return build_world_map(
        path, name, bounds, segments, spawn, spec.start_region, "image extent", (ids, names),
        grid,
    )


def _wall_names(path: Path, spec: ImageMapSpec, walls: int) -> tuple[str, ...]:
    """The blobs' walls' names: ``wall_names`` (wallsim's own key), one per wall in wall
    order (the image edge not counted: it is always ``image_edge``), else wall0, wall1, ..."""
    if spec.wall_names is None:
        return tuple(f"wall{i}" for i in range(walls))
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


def _read_image(path: Path, image: str, limits: MapLimits
                ) -> tuple[np.ndarray, np.ndarray | None]:
    """Grey levels (uint8, row 0 at the top) and the alpha channel if the image has one.
    The size is checked from the header, before any pixel is decoded."""
    image_path = path.parent / image
    if not image_path.is_file():
        raise WallsimError(path, f"image: file not found: {image_path}")
    try:
        with _own_size_check(), Image.open(image_path) as img:
            width, height = img.size
            if width * height > limits.pixels:
                raise WallsimError(path, over_limit(
                    "pixels", f"image: {image_path.name} is {width:,} x {height:,} px",
                    limits.pixels))
            img.load()
            return _grey_and_alpha(path, img)
    except WallsimError:
        raise
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        raise WallsimError(path, f"image: cannot read {image_path}: {exc}") from None


@contextlib.contextmanager
def _own_size_check():
    """Pillow's decompression-bomb check off while opening: the pixels limit replaces it
    (Pillow would warn from 89 Mpx and refuse from 179 Mpx, whatever the limit says)."""
    saved = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None
    try:
        yield
    finally:
        Image.MAX_IMAGE_PIXELS = saved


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
    """Occupied and free cells, by map_server's rules; the rest is unknown. The rules are
    applied to the 256 grey levels once, then looked up per pixel."""
    value = np.arange(256, dtype=np.float64)
    if spec.mode == "raw":  # the pixel value is the occupancy in percent; 101..255 unknown
        occupied = (value >= spec.occupied_thresh * 100) & (value <= 100)
        free = value <= spec.free_thresh * 100
    else:
        shade = value / 255.0
        p = shade if spec.negate else 1.0 - shade
        occupied = p > spec.occupied_thresh
        free = p < spec.free_thresh
    occupied, free = occupied[grey], free[grey]
    if alpha is not None:  # a fully transparent pixel is unknown, whatever its colour
        transparent = alpha == 0
        occupied &= ~transparent
        free &= ~transparent
    return occupied, free


def occupancy_segments(
    occupied: np.ndarray, origin: tuple[float, float], resolution: float,
    tolerance: float = 0.0,
) -> np.ndarray:
    """The boundary between occupied and other cells as (N, 4) segments in metres.

    ``occupied`` is image-ordered (row 0 at the top); outside the image counts as not
    occupied. Collinear cell edges are merged into maximal runs; with ``tolerance`` > 0
    (pixels) the outline is simplified as image maps are (see ``simplify``).
    """
    lattice, _ = _outline(occupied, _Blobs(occupied), tolerance)
    ox, oy = origin
    return lattice * resolution + np.array([ox, oy, ox, oy])


class _Blobs:
    """Blobs of occupied cells touching sideways or diagonally (8-connectivity), as row
    runs: a thick wall drawn in an image is one blob whose boundary is two or more closed
    outlines (the outside and inside of a ring); labelling blobs makes it one wall."""

    def __init__(self, occupied: np.ndarray):
        self.width = occupied.shape[1]
        self.rows, self.starts, self.ends = row_runs(occupied)
        self.labels = run_components(self.rows, self.starts, self.ends, self.width,
                                     diagonal=True)

    def drop_smaller(self, pixels: int, occupied: np.ndarray, free: np.ndarray) -> None:
        """Blobs of fewer than ``pixels`` cells become free floor (specks)."""
        area = np.bincount(self.labels, weights=self.ends - self.starts)
        small = area[self.labels] < pixels
        if not small.any():
            return
        paint = np.zeros((occupied.shape[0], self.width + 1), dtype=np.int8)
        paint[self.rows[small], self.starts[small]] = 1
        paint[self.rows[small], self.ends[small]] = -1
        speck = np.cumsum(paint, axis=1, dtype=np.int8)[:, :-1].astype(bool)
        occupied &= ~speck
        free |= speck
        keep = ~small
        self.rows, self.starts = self.rows[keep], self.starts[keep]
        self.ends, self.labels = self.ends[keep], self.labels[keep]

    def label_of(self, cells: np.ndarray) -> np.ndarray:
        """The blob label of occupied cells given by flat image-order index."""
        stride = np.int64(self.width + 2)
        keys = self.rows.astype(np.int64) * stride + self.starts
        row, column = np.divmod(cells.astype(np.int64), self.width)
        return self.labels[np.searchsorted(keys, row * stride + column, side="right") - 1]


def _outline(occupied: np.ndarray, blobs: _Blobs, tolerance: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Outline segments in lattice units (pixels, y up) and each one's blob label."""
    height, width = occupied.shape
    runs = boundary_runs(occupied)
    chains = link_chains(runs, width)
    lattice, chain = simplify(runs, chains, tolerance, (width, height))
    if len(chain) == 0:
        return lattice.reshape(0, 4), np.zeros(0, dtype=np.intp)
    heads = chains.order[np.r_[True, chains.chain[1:] != chains.chain[:-1]]]
    blob = blobs.label_of(runs.cell[heads])[chain]
    # Degenerate loops (a speck or a thin line simplified to and fro) repeat a segment.
    swap = (lattice[:, 0] > lattice[:, 2]) | (
        (lattice[:, 0] == lattice[:, 2]) & (lattice[:, 1] > lattice[:, 3]))
    canonical = np.where(swap[:, None], lattice[:, [2, 3, 0, 1]], lattice)
    _, first = np.unique(canonical, axis=0, return_index=True)
    first.sort()
    return lattice[first], blob[first]


def _edge_segments(occupied: np.ndarray) -> np.ndarray:
    """The image's edge, in lattice units, where the cells along it are not occupied (where
    they are, the outline already runs along the edge)."""
    height, width = occupied.shape
    pieces = []
    for line, fixed, along_x in ((occupied[0], height, True), (occupied[-1], 0, True),
                                 (occupied[::-1, 0], 0, False),
                                 (occupied[::-1, -1], width, False)):
        _, starts, ends = row_runs(~line[np.newaxis, :])
        level = np.full(len(starts), fixed)
        if along_x:
            pieces.append(np.column_stack([starts, level, ends, level]))
        else:
            pieces.append(np.column_stack([level, starts, level, ends]))
    return np.vstack(pieces).astype(np.float64)


def _default_spawn(path: Path, grid: OccupancyGrid) -> Pose:
    """See OccupancyGrid.default_spawn, with SPAWN_CLEARANCE; facing +x."""
    found = grid.default_spawn(SPAWN_CLEARANCE)
    if found is None:
        raise WallsimError(
            path, f"spawn: no free cell is {SPAWN_CLEARANCE} m from every occupied or unknown"
            " cell and the image edge; add a spawn key"
        )
    return Pose(x=found[0], y=found[1], theta=0.0)
