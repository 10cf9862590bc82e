"""The map files' schemas (msgspec Structs) and the one-line error wording for both kinds.

Reading, YAML parsing and typed decoding; every failure is ``WallsimError(path, "field:
what is wrong")``, with msgspec's messages turned into words a user can act on.
"""

from __future__ import annotations

import datetime
import math
import re
from pathlib import Path
from typing import Annotated, Any

import msgspec
import msgspec.inspect
import yaml
from msgspec import Meta, Struct

from common.errors import WallsimError
from common.maps.limits import over_limit

PositiveFloat = Annotated[float, Meta(gt=0)]
Fraction = Annotated[float, Meta(ge=0, le=1)]
Point = tuple[float, float]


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
    segments: Annotated[int, Meta(ge=1)] | None = None  # None: every 5 degrees; see limits.py


class WallSpec(Struct, forbid_unknown_fields=True):
    """One wall: exactly one of a closed polygon, an open polyline or an arc; ``name``
    optional (default ``wall{i}``), e.g. ``outer``, ``inner``, ``obstacle_box1``."""

    polygon: list[Point] | None = None
    polyline: list[Point] | None = None
    arc: ArcSpec | None = None
    name: str | None = None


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
    # wallsim's own keys (see maps/README.md)
    open: bool = False  # the image's edge is not a wall for sonars
    simplify: Annotated[float, Meta(ge=0, le=1)] = 1.0  # outline tolerance, pixels (0: off)
    min_speck: Annotated[int, Meta(ge=0)] = 0  # drop occupied blobs of fewer pixels
    wall_names: list[str] | None = None  # one per wall, in wall order (maps/README.md)


# What a field expects, in words, where msgspec would only name the type.
IMAGE_FIELD_WORDS = {
    "resolution": "a positive number",
    "negate": "0 or 1",
    "occupied_thresh": "a number from 0 to 1",
    "free_thresh": "a number from 0 to 1",
    "simplify": "a number of pixels from 0 to 1",
    "min_speck": "a whole number of pixels, 0 or more",
}


# --- reading and decoding ----------------------------------------------------------------


def read_bytes(path: Path) -> bytes:
    if not path.exists():
        raise WallsimError(path, "file not found")
    if not path.is_file():
        raise WallsimError(path, "not a file")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise WallsimError(path, f"cannot read: {exc.strerror or exc}") from None


def parse_yaml(path: Path, data: bytes, max_nodes: int) -> dict:
    """The YAML document, refused before it is built if anchors and aliases would expand it
    beyond ``max_nodes`` nodes (or it is an image, not YAML)."""
    _refuse_image(path, data)
    _count_nodes(path, data, max_nodes)
    try:
        document = yaml.load(data, Loader=_LOADER)
    except (yaml.YAMLError, ValueError, LookupError, AttributeError) as exc:
        where = re.sub(r'\s*in "<(unicode|byte) string>",', " at", str(exc))
        raise WallsimError(path, f"invalid YAML: {where}") from None
    except RecursionError:
        raise WallsimError(path, "invalid YAML: nested too deeply") from None
    if not isinstance(document, dict):
        got = "an empty file" if document is None else describe_value(document)
        raise WallsimError(path, f"expected a mapping of map fields at the top level, got {got}")
    return document


def decode_spec(path: Path, document: dict, kind: type, words: dict | None = None):
    try:
        spec = msgspec.convert(document, type=kind, strict=True,
                               builtin_types=(datetime.datetime, datetime.date))
    except msgspec.ValidationError as exc:
        raise WallsimError(
            path, _describe_validation_error(str(exc), document, kind, words or {})
        ) from None
    _check_finite(path, spec)
    return spec


# --- what the YAML may cost --------------------------------------------------------------

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
MAX_DEPTH = 100  # nesting levels; a map needs five or six


def _count_nodes(path: Path, data: bytes, max_nodes: int) -> None:
    """Walk the parser's events, counting the nodes of the document as if every alias were
    a copy of its anchor's node, and stop at once past ``max_nodes``. Syntax errors are
    left to the loader, which reports them with their line."""
    sizes: dict[str, int] = {}  # anchor -> expanded node count
    open_anchors: set[str] = set()
    stack: list[list] = []  # open collections: [expanded count, anchor]
    total = 0
    try:
        for event in yaml.parse(data, Loader=_LOADER):
            if isinstance(event, yaml.AliasEvent):
                if event.anchor in open_anchors:
                    raise WallsimError(path, f"invalid YAML: the alias *{event.anchor} "
                                       "refers to a node that contains it")
                size = sizes.get(event.anchor)
                if size is None:
                    return  # undefined alias: the loader says so
            elif isinstance(event, yaml.ScalarEvent):
                size = 1
                if event.anchor is not None:
                    sizes[event.anchor] = 1
            elif isinstance(event, yaml.CollectionStartEvent):
                total += 1
                if stack:
                    stack[-1][0] += 1
                stack.append([0, event.anchor])
                if event.anchor is not None:
                    open_anchors.add(event.anchor)
                if len(stack) > MAX_DEPTH:
                    raise WallsimError(path, f"invalid YAML: nested deeper than {MAX_DEPTH} "
                                       "levels")
                size = 0
            elif isinstance(event, yaml.CollectionEndEvent):
                inside, anchor = stack.pop()
                if anchor is not None:
                    sizes[anchor] = inside + 1
                    open_anchors.discard(anchor)
                if stack:
                    stack[-1][0] += inside
                continue
            else:
                continue
            total += size
            if stack:
                stack[-1][0] += size
            if total > max_nodes:
                raise WallsimError(path, over_limit(
                    "yaml_nodes", f"the YAML expands to more than {max_nodes:,} nodes"
                    " (anchors and aliases count as copies)", max_nodes))
    except yaml.YAMLError:
        return


_IMAGE_SIGNATURES = (
    (re.compile(rb"\x89PNG\r\n\x1a\n"), "PNG"),
    (re.compile(rb"P[1-6]\s"), "PGM/PPM"),
    (re.compile(rb"\xff\xd8\xff"), "JPEG"),
    (re.compile(rb"GIF8[79]a"), "GIF"),
    (re.compile(rb"II\*\x00|MM\x00\*"), "TIFF"),
    (re.compile(rb"RIFF....WEBP", re.DOTALL), "WebP"),
    (re.compile(rb"BM....\x00\x00\x00\x00", re.DOTALL), "BMP"),
)


def _refuse_image(path: Path, data: bytes) -> None:
    for signature, kind in _IMAGE_SIGNATURES:
        if signature.match(data):
            raise WallsimError(
                path, f"this is a {kind} image, not a map: pass the map_server YAML that "
                f"names it (image: {path.name}); maps/README.md shows one"
            )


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
            return f"{path}: expected {expected}, got {describe_value(found)}"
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


def describe_value(value: Any) -> str:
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
