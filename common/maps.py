"""Load a map of either kind (wallsim vector YAML or ROS map_server image) into a WorldMap.

The kind is chosen by content: a YAML mapping with an ``image`` key is a map_server map,
anything else a vector map. Both formats are described in maps/README.md. Every bad input
raises ``WallsimError(path, "field: what is wrong")`` with a one-line message.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import msgspec
import msgspec.inspect
import numpy as np
import shapely
from msgspec import Meta, Struct
from PIL import Image

from common.errors import WallsimError
from common.messages import Pose, Region

SPAWN_CLEARANCE = 0.5  # m; the default spawn of an image map keeps this far from walls
ARC_STEP = math.radians(5.0)  # default arc resolution: one vertex every 5 degrees
IMAGE_MODES = ("trinary", "scale", "raw")

PositiveFloat = Annotated[float, Meta(gt=0)]
Fraction = Annotated[float, Meta(ge=0, le=1)]
Point = tuple[float, float]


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


# --- file formats ------------------------------------------------------------------------


class PoseSpec(Struct, forbid_unknown_fields=True):
    x: float
    y: float
    theta: float = 0.0


class RegionSpec(Struct, forbid_unknown_fields=True):
    x: tuple[float, float]
    y: tuple[float, float]


class ArenaSpec(Struct, forbid_unknown_fields=True):
    xmin: float
    ymin: float
    xmax: float
    ymax: float


class ArcSpec(Struct, forbid_unknown_fields=True):
    """An arc from angle ``start`` to ``end`` (radians; counter-clockwise if end > start)."""

    center: Point
    radius: PositiveFloat
    start: float
    end: float
    segments: Annotated[int, Meta(ge=1, le=100_000)] | None = None  # None: every 5 degrees


class WallSpec(Struct, forbid_unknown_fields=True):
    """One wall: exactly one of a closed polygon, an open polyline or an arc."""

    polygon: list[Point] | None = None
    polyline: list[Point] | None = None
    arc: ArcSpec | None = None


class VectorMapSpec(Struct, forbid_unknown_fields=True):  # strict: a typo must not vanish
    name: str
    arena: ArenaSpec
    spawn: PoseSpec
    walls: list[WallSpec] = []
    start_region: RegionSpec | None = None


class ImageMapSpec(Struct):  # map_server ignores unknown keys, so wallsim does too
    image: str
    resolution: PositiveFloat
    origin: tuple[float, float, float]
    negate: bool | Annotated[int, Meta(ge=0, le=1)]
    occupied_thresh: Fraction
    free_thresh: Fraction
    mode: str = "trinary"
    name: str | None = None
    spawn: PoseSpec | None = None
    start_region: RegionSpec | None = None


# What a field expects, in words, where msgspec would only name the type.
IMAGE_FIELD_WORDS = {
    "resolution": "a positive number",
    "negate": "0 or 1",
    "occupied_thresh": "a number from 0 to 1",
    "free_thresh": "a number from 0 to 1",
}


# --- entry point -------------------------------------------------------------------------


def load_map(path: str | Path) -> WorldMap:
    """Load a vector or map_server map; raise WallsimError naming the bad field."""
    path = Path(path)
    data = _read_bytes(path)
    document = _parse_yaml(path, data)
    if "image" in document:
        spec = _decode(path, data, document, ImageMapSpec, IMAGE_FIELD_WORDS)
        return _image_map(path, spec)
    spec = _decode(path, data, document, VectorMapSpec)
    return _vector_map(path, spec)


# --- reading and decoding ----------------------------------------------------------------


def _read_bytes(path: Path) -> bytes:
    if not path.exists():
        raise WallsimError(path, "file not found")
    if not path.is_file():
        raise WallsimError(path, "not a file")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise WallsimError(path, f"cannot read: {exc.strerror or exc}") from None


def _parse_yaml(path: Path, data: bytes) -> dict:
    try:
        document = msgspec.yaml.decode(data)
    except (msgspec.DecodeError, ValueError) as exc:
        where = re.sub(r'\s*in "<(unicode|byte) string>",', " at", str(exc))
        raise WallsimError(path, f"invalid YAML: {where}") from None
    if not isinstance(document, dict):
        got = "an empty file" if document is None else _describe_value(document)
        raise WallsimError(path, f"expected a mapping of map fields at the top level, got {got}")
    return document


def _decode(path: Path, data: bytes, document: dict, kind: type, words: dict | None = None):
    try:
        spec = msgspec.yaml.decode(data, type=kind)
    except msgspec.ValidationError as exc:
        raise WallsimError(
            path, _describe_validation_error(str(exc), document, kind, words or {})
        ) from None
    _check_finite(path, spec)
    return spec


def _describe_validation_error(
    message: str, document: Any, kind: type, words: dict[str, str]
) -> str:
    """Turn msgspec's ``Expected `float`, got `str` - at `$.resolution``` into
    ``resolution: expected a number, got 'abc'``."""
    text, _, where = message.partition(" - at `")
    path = where.rstrip("`").removeprefix("$").removeprefix(".")
    if match := re.fullmatch(r"Object missing required field `(.+)`", text):
        return f"{_join(path, match[1])}: missing required field"
    if match := re.fullmatch(r"Object contains unknown field `(.+)`", text):
        allowed = _field_names(kind, path)
        return f"{_join(path, match[1])}: unknown field (known fields: {', '.join(allowed)})"
    if match := re.fullmatch(r"Expected (.+?)(, got `(\w+)`)?", text):
        expected = words.get(path) or _type_words(match[1])
        if ", got " in expected:  # msgspec already said what it got ("of length 2, got 3")
            return f"{path}: expected {expected}"
        found = _lookup(document, path)
        if found is not _MISSING:
            return f"{path}: expected {expected}, got {_describe_value(found)}"
        return f"{path}: expected {expected}" + (
            f", got {_type_words(f'`{match[3]}`')}" if match[3] else ""
        )
    return f"{path or 'top level'}: {text[:1].lower()}{text[1:]}"


_TYPE_WORDS = {
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "true or false",
    "object": "a mapping",
    "array": "a list",
    "null": "nothing",
}


def _type_words(expected: str) -> str:
    expected = expected.replace(" | null", "")  # "optional" is implied by the field being there
    expected = expected.replace("`float` > 0.0", "a positive number")
    return re.sub(
        r"`([^`]+)`",
        lambda m: " or ".join(_TYPE_WORDS.get(t, t) for t in m[1].split(" | ")),
        expected,
    )


def _field_names(kind: type, path: str) -> list[str]:
    """The field names of the Struct found at ``path`` inside ``kind`` (a top-level Struct)."""
    info = msgspec.inspect.type_info(kind)
    for key, _index in re.findall(r"([^.\[\]]+)|\[(\d+)\]", path):
        info = _without_none(info)
        if key:
            info = next((f.type for f in info.fields if f.encode_name == key), None)
        else:
            info = info.item_type
    info = _without_none(info)
    return (
        [f.encode_name for f in info.fields]
        if isinstance(info, msgspec.inspect.StructType)
        else []
    )


def _without_none(info: Any) -> Any:
    """``X | None`` -> ``X``."""
    if isinstance(info, msgspec.inspect.UnionType):
        rest = [t for t in info.types if not isinstance(t, msgspec.inspect.NoneType)]
        return rest[0] if len(rest) == 1 else info
    return info


_MISSING = object()


def _lookup(document: Any, path: str) -> Any:
    """The raw YAML value at a msgspec path like ``walls[0].polygon``, or _MISSING."""
    value = document
    for key, index in re.findall(r"([^.\[\]]+)|\[(\d+)\]", path):
        try:
            value = value[int(index)] if index else value[key]
        except (KeyError, IndexError, TypeError):
            return _MISSING
    return value


def _describe_value(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return str(value).lower()
    return repr(value)


def _join(path: str, field: str) -> str:
    return f"{path}.{field}" if path else field


def _check_finite(path: Path, spec: Struct) -> None:
    found = _first_non_finite(spec, "")
    if found:
        where, value = found
        raise WallsimError(path, f"{where}: expected a finite number, got {value}")


def _first_non_finite(value: Any, where: str) -> tuple[str, float] | None:
    if isinstance(value, float):
        return None if math.isfinite(value) else (where, value)
    if isinstance(value, Struct):
        children = ((_join(where, f), getattr(value, f)) for f in value.__struct_fields__)
    elif isinstance(value, (list, tuple)):
        children = ((f"{where}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for child_where, child in children:
        if found := _first_non_finite(child, child_where):
            return found
    return None


# --- vector maps -------------------------------------------------------------------------


def _vector_map(path: Path, spec: VectorMapSpec) -> WorldMap:
    if not spec.name.strip():
        raise WallsimError(path, "name: expected a non-empty string")
    bounds = _arena_bounds(path, spec.arena)
    chains = [_arena_chain(bounds)] + [_wall_chain(path, i, w) for i, w in enumerate(spec.walls)]
    pieces = [_chain_segments(points, closed) for points, closed in chains]
    segments = np.vstack(pieces)
    # The arena is wall 0, walls[i] is wall i + 1: one wall per entry, in file order.
    ids = np.repeat(np.arange(len(pieces)), [len(p) for p in pieces])
    names = ("arena",) + tuple(f"wall{i}" for i in range(len(spec.walls)))
    return _world_map(
        path, spec.name, bounds, segments, spec.spawn, spec.start_region, "arena", (ids, names)
    )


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


def _arc_points(arc: ArcSpec) -> np.ndarray:
    count = arc.segments or max(1, math.ceil(abs(arc.end - arc.start) / ARC_STEP - 1e-9))
    angles = np.linspace(arc.start, arc.end, count + 1)
    cx, cy = arc.center
    return np.column_stack([cx + arc.radius * np.cos(angles), cy + arc.radius * np.sin(angles)])


def _chain_segments(points: np.ndarray, closed: bool) -> np.ndarray:
    ends = np.roll(points, -1, axis=0) if closed else points[1:]
    starts = points if closed else points[:-1]
    segments = np.hstack([starts, ends])
    keep = np.any(segments[:, :2] != segments[:, 2:], axis=1)  # a repeated closing vertex
    return segments[keep]


# --- map_server image maps ---------------------------------------------------------------


def _image_map(path: Path, spec: ImageMapSpec) -> WorldMap:
    _check_image_spec(path, spec)
    grey, alpha = _read_image(path, spec.image)
    occupied, free = _classify(grey, alpha, spec)
    height, width = occupied.shape
    ox, oy, _ = spec.origin
    res = spec.resolution
    bounds = (ox, oy, ox + width * res, oy + height * res)
    segments, cells = _occupancy_segments(occupied, (ox, oy), res)
    ids = _number_walls(segments, _occupied_blobs(occupied)[cells])
    spawn = spec.spawn or _default_spawn(path, occupied, free, (ox, oy), res)
    name = spec.name if spec.name is not None else path.stem
    return _world_map(
        path, name, bounds, segments, spawn, spec.start_region, "image extent", (ids, ())
    )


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
    labels[flat] = _components(int(number.max()) + 1, np.concatenate(u), np.concatenate(v))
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


# --- wall identities ---------------------------------------------------------------------


def connected_walls(segments: np.ndarray, tolerance: float = 1e-6) -> np.ndarray:
    """A wall id for each segment: segments that share an endpoint (within ``tolerance``
    metres, by rounding the endpoints to that grid) are one wall, and so are chains of them.

    Only shared endpoints join: a segment ending in the middle of another stays separate.
    Walls are numbered as by _number_walls (the largest bounding box first). Union-find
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
    labels = _components(int(node.max()) + 1, node[0::2], node[1::2])
    return _number_walls(segments, labels[node[0::2]])


def _components(count: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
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


def _number_walls(segments: np.ndarray, labels: np.ndarray) -> np.ndarray:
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


def _world_map(
    path: Path,
    name: str,
    bounds: tuple[float, float, float, float],
    segments: np.ndarray,
    spawn: PoseSpec | Pose,
    region: RegionSpec | None,
    extent: str,
    identities: tuple[np.ndarray, tuple[str, ...]],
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
    )


def _spawn_pose(path: Path, spawn: PoseSpec | Pose, bounds: tuple, extent: str) -> Pose:
    xmin, ymin, xmax, ymax = bounds
    if not (xmin <= spawn.x <= xmax and ymin <= spawn.y <= ymax):
        raise WallsimError(
            path, f"spawn: ({spawn.x}, {spawn.y}) is outside the {extent} {_show(bounds)}"
        )
    return Pose(x=float(spawn.x), y=float(spawn.y), theta=float(spawn.theta))


def _start_region(
    path: Path, region: RegionSpec | None, bounds: tuple, extent: str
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
