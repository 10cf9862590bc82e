"""Map loading (vector and map_server image), the shipped D maps and ``wallsim map``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml
from PIL import Image

from common.errors import WallsimError
from common.maps import load_map, occupancy_segments

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "maps"
ROBOT_RADIUS = 0.2
MIN_LIMIT = 0.375  # the controller's closest allowed distance to a wall
RESOLUTION, THICKNESS = 0.05, 0.1  # what the shipped images were rendered with

IMAGE_HEADER = """\
resolution: {res}
origin: [{ox}, {oy}, 0.0]
negate: {negate}
occupied_thresh: 0.65
free_thresh: 0.196
"""

VALID_VECTOR = """\
name: t
arena: {xmin: 0, ymin: 0, xmax: 10, ymax: 10}
spawn: {x: 5, y: 5, theta: 0}
walls:
  - polygon: [[1, 1], [2, 1], [2, 2]]
  - polyline: [[6, 6], [7, 7], [8, 6]]
"""


def wallsim(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "lab.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
    )


def write_image_map(folder: Path, pixels: np.ndarray, *, res=1.0, origin=(0.0, 0.0), negate=0,
                    name="img.png", extra="", mode=None) -> Path:  # fmt: skip
    """An image (any Pillow mode) plus its map_server YAML; returns the YAML path."""
    Image.fromarray(pixels, mode=mode).save(folder / name)
    yaml_path = folder / (Path(name).stem + ".yaml")
    header = IMAGE_HEADER.format(res=res, ox=origin[0], oy=origin[1], negate=negate)
    yaml_path.write_text(f"image: {name}\n{header}{extra}")
    return yaml_path


def white(height: int, width: int) -> np.ndarray:
    return np.full((height, width), 254, dtype=np.uint8)


def outline(world) -> np.ndarray:
    """An image map's traced walls: its segments without the image edge's."""
    names = np.array(world.wall_names + ("",))
    return world.segments[names[world.wall_ids] != "image_edge"]


def bounds_of(segments: np.ndarray) -> tuple[float, float, float, float]:
    xs, ys = segments[:, [0, 2]], segments[:, [1, 3]]
    return (xs.min(), ys.min(), xs.max(), ys.max())


def sorted_segments(segments: np.ndarray) -> list[tuple[float, ...]]:
    """Segments with their ends in a canonical order, for comparing as sets."""
    canonical = [
        tuple(s) if tuple(s[:2]) <= tuple(s[2:]) else (*s[2:], *s[:2]) for s in segments.tolist()
    ]
    return sorted(canonical)


# --- shipped maps ------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["d", "dd", "d_small"])
def test_shipped_vector_map_loads_with_a_clear_spawn_and_start_region(name):
    world = load_map(MAPS / f"{name}.yaml")
    assert world.name == name
    assert world.segments.dtype == np.float64 and world.segments.shape[1] == 4
    assert not world.segments.flags.writeable
    assert len(world.walls.geoms) == len(world.segments)
    xmin, ymin, xmax, ymax = world.bounds
    assert xmin < xmax and ymin < ymax
    spawn = shapely.Point(world.spawn.x, world.spawn.y)
    assert world.walls.distance(spawn) > ROBOT_RADIUS + MIN_LIMIT
    region = world.start_region
    box = shapely.box(region.x[0], region.y[0], region.x[1], region.y[1])
    assert world.walls.distance(box) >= 1.0  # a robot anywhere in it starts well clear
    assert shapely.box(*world.bounds).contains(box)


def test_d_map_leaves_four_metres_between_the_d_and_the_arena():
    world = load_map(MAPS / "d.yaml")
    arena = shapely.box(*world.bounds).exterior
    the_d = shapely.MultiLineString(
        [s.reshape(2, 2) for s in world.segments[4:]]
    )  # after the arena's 4
    assert arena.distance(the_d) >= 4.0


@pytest.mark.parametrize("name", ["dd", "d_small"])
def test_ring_corridor_is_at_least_3_5_m_wide(name):
    outer, inner = (shapely.Polygon(p) for p in _polygons(MAPS / f"{name}.yaml"))
    assert outer.contains(inner)
    assert 3.5 <= outer.exterior.distance(inner.exterior) <= 4.0


def _polygons(path: Path) -> list[list[list[float]]]:
    return [wall["polygon"] for wall in yaml.safe_load(path.read_text())["walls"]]


@pytest.mark.parametrize("name", ["d", "dd"])
def test_image_version_has_nearly_the_same_walls(name):
    vector = load_map(MAPS / f"{name}.yaml")
    image = load_map(MAPS / f"{name}_image.yaml")
    assert (image.name, image.spawn, image.start_region) == (
        vector.name,
        vector.spawn,
        vector.start_region,
    )
    assert np.allclose(image.bounds, vector.bounds, atol=THICKNESS)
    distance = shapely.hausdorff_distance(vector.walls, image.walls, densify=0.05)
    assert distance < 2 * RESOLUTION + THICKNESS / 2


@pytest.mark.parametrize("name", ["d", "dd"])
def test_image_edges_are_merged_into_runs(name):
    occupied = np.asarray(Image.open(MAPS / f"{name}.pgm")) < 128
    runs = occupancy_segments(occupied, (0.0, 0.0), RESOLUTION)  # no simplification
    padded = np.pad(occupied, 1)
    pixel_edges = np.count_nonzero(np.diff(padded, axis=0)) + np.count_nonzero(
        np.diff(padded, axis=1)
    )
    assert len(runs) < pixel_edges / 4
    lengths = np.hypot(runs[:, 2] - runs[:, 0], runs[:, 3] - runs[:, 1])
    assert lengths.sum() == pytest.approx(pixel_edges * RESOLUTION)  # the same boundary, merged
    image = load_map(MAPS / f"{name}_image.yaml")
    assert len(image.segments) < len(runs) / 2  # the staircases along the curves, simplified
    assert "image_edge" not in image.wall_names  # the frame covers the image's edge


# --- map_server images -------------------------------------------------------------------


def test_filled_rectangle_gives_exactly_four_segments(tmp_path):
    pixels = white(20, 30)
    pixels[5:15, 3:23] = 0  # rows 5..14, columns 3..22
    world = load_map(write_image_map(tmp_path, pixels, res=0.5))
    assert len(outline(world)) == 4
    # rows 5..14 of 20 are y = (20 - 15) * 0.5 .. (20 - 5) * 0.5
    assert bounds_of(outline(world)) == pytest.approx((1.5, 2.5, 11.5, 7.5))


def test_single_pixel_lands_where_the_row_flip_and_origin_say(tmp_path):
    pixels = white(10, 8)
    pixels[2, 5] = 0  # row 2 from the top, column 5
    world = load_map(write_image_map(tmp_path, pixels, res=0.5, origin=(-1.0, 2.0)))
    x0, y0 = -1.0 + 5 * 0.5, 2.0 + (10 - 2 - 1) * 0.5  # (1.5, 5.5)
    x1, y1 = x0 + 0.5, y0 + 0.5
    expected = [(x0, y0, x1, y0), (x0, y1, x1, y1), (x0, y0, x0, y1), (x1, y0, x1, y1)]
    assert np.allclose(sorted_segments(outline(world)), sorted(expected))
    assert world.bounds == pytest.approx((-1.0, 2.0, 3.0, 7.0))


def test_negate_swaps_black_and_white(tmp_path):
    pixels = white(10, 10)
    pixels[3:6, 4] = 0
    plain = load_map(write_image_map(tmp_path, pixels, name="plain.pgm"))
    negated = load_map(write_image_map(tmp_path, 255 - pixels, negate=1, name="negated.pgm"))
    assert len(outline(plain)) == 4
    assert sorted_segments(negated.segments) == sorted_segments(plain.segments)


def test_rgb_png_uses_luminance(tmp_path):
    rgb = np.full((6, 6, 3), 255, dtype=np.uint8)
    rgb[1, 1] = (0, 0, 0)  # black: occupied
    rgb[4, 4] = (0, 0, 255)  # pure blue is dark (luminance 29): occupied
    rgb[1, 4] = (255, 255, 0)  # yellow is light (luminance 226): free
    world = load_map(write_image_map(tmp_path, rgb, name="rgb.png"))
    assert len(outline(world)) == 8  # two separate squares


def test_rgba_png_transparent_pixels_are_not_walls(tmp_path):
    rgba = np.full((6, 6, 4), 255, dtype=np.uint8)
    rgba[1, 1] = (0, 0, 0, 255)  # opaque black: occupied
    rgba[4, 4] = (0, 0, 0, 0)  # fully transparent black: unknown, not a wall
    world = load_map(write_image_map(tmp_path, rgba, name="rgba.png"))
    assert sorted_segments(outline(world)) == sorted_segments(
        np.array([(1, 4, 2, 4), (2, 4, 2, 5), (2, 5, 1, 5), (1, 5, 1, 4)], dtype=float))


def test_ascii_p2_pgm(tmp_path):
    rows = ["255 255 255 255", "255 0 0 255", "255 255 255 255"]
    (tmp_path / "plain.pgm").write_text("P2\n# a comment\n4 3\n255\n" + "\n".join(rows) + "\n")
    yaml_path = tmp_path / "plain.yaml"
    yaml_path.write_text(
        "image: plain.pgm\n" + IMAGE_HEADER.format(res=1.0, ox=0.0, oy=0.0, negate=0)
    )
    world = load_map(yaml_path)
    assert len(outline(world)) == 4
    assert bounds_of(outline(world)) == pytest.approx((1.0, 1.0, 3.0, 2.0))
    assert world.name == "plain"  # no name key: the YAML file's stem


def test_raw_mode_reads_percentages(tmp_path):
    pixels = np.zeros((5, 5), dtype=np.uint8)  # 0 %: free
    pixels[2, 2] = 100  # 100 %: occupied
    pixels[0, 0] = 255  # unknown
    world = load_map(write_image_map(tmp_path, pixels, extra="mode: raw\n", name="raw.pgm"))
    assert bounds_of(outline(world)) == pytest.approx((2.0, 2.0, 3.0, 3.0))
    assert world.start_is_free([[0.5, 4.5], [4.5, 4.5]], 0.1).tolist() == [False, True]


def test_default_spawn_is_free_and_half_a_metre_from_walls(tmp_path):
    pixels = white(100, 100)  # 5 x 5 m at 0.05 m/px, a wall block over the centre
    pixels[:, [0, -1]] = pixels[[0, -1], :] = 0
    pixels[40:60, 40:60] = 0
    world = load_map(write_image_map(tmp_path, pixels, res=0.05, name="room.pgm"))
    spawn = shapely.Point(world.spawn.x, world.spawn.y)
    assert world.walls.distance(spawn) >= 0.5 - 1e-9
    assert world.walls.distance(spawn) < 0.6  # the nearest clear cell hugs the block
    assert not shapely.box(2.0, 2.0, 3.0, 3.0).contains(spawn)


# --- vector maps -------------------------------------------------------------------------


def test_vector_segments_include_the_arena_and_close_polygons(tmp_path):
    path = tmp_path / "v.yaml"
    path.write_text(VALID_VECTOR)
    world = load_map(path)
    assert len(world.segments) == 4 + 3 + 2  # arena, triangle (closed), polyline (open)
    assert world.bounds == (0.0, 0.0, 10.0, 10.0)
    assert world.start_region is None
    assert world.source == str(path)


def test_arc_wall(tmp_path):
    path = tmp_path / "arc.yaml"
    arc = "  - arc: {center: [5, 5], radius: 2, start: 0, end: 3.141592653589793, segments: 12}\n"
    path.write_text(VALID_VECTOR + arc)
    world = load_map(path)
    arc_segments = world.segments[-12:]
    radii = np.hypot(arc_segments[:, [0, 2]] - 5, arc_segments[:, [1, 3]] - 5)
    assert len(world.segments) == 4 + 3 + 2 + 12
    assert radii == pytest.approx(2.0)


def test_load_map_raises_wallsim_error(tmp_path):
    with pytest.raises(WallsimError) as caught:
        load_map(tmp_path / "absent.yaml")
    assert str(caught.value) == f"{tmp_path / 'absent.yaml'}: file not found"


# --- bad files through the CLI -----------------------------------------------------------


def _vector(old: str, new: str) -> dict[str, str | bytes]:
    assert old in VALID_VECTOR
    return {"bad.yaml": VALID_VECTOR.replace(old, new)}


def _image(
    extra: str = "", header: str | None = None, image: bytes | None = None
) -> dict[str, str | bytes]:
    files: dict[str, str | bytes] = {
        "bad.pgm": b"P5\n2 2\n255\n\x00\xff\xff\xff" if image is None else image
    }
    header = (header or IMAGE_HEADER).format(res=0.1, ox=0, oy=0, negate=0)
    files["bad.yaml"] = f"image: bad.pgm\n{header}{extra}"
    return files


BAD_FILES = {
    "missing file": ({}, "file not found"),
    "bad YAML": ({"bad.yaml": "name: [t\narena: {"}, "invalid YAML"),
    "top level not a mapping": ({"bad.yaml": "- 1\n- 2\n"}, "top level, got a list of 2"),
    "empty file": ({"bad.yaml": ""}, "top level, got an empty file"),
    "missing field": (
        _vector("spawn: {x: 5, y: 5, theta: 0}\n", ""),
        "spawn: missing required field",
    ),
    "wrongly typed field": (
        _vector("xmin: 0", "xmin: abc"),
        "arena.xmin: expected a number, got 'abc'",
    ),
    "unknown field": (
        _vector("- polyline:", "- points:"),
        "walls[1].points: unknown field (known fields: polygon, polyline, arc, name)",
    ),
    "both kinds in one wall": (
        _vector(
            "- polyline: [[6, 6], [7, 7], [8, 6]]",
            "- {polygon: [[6, 6], [7, 7], [8, 6]], polyline: [[1, 1], [2, 2]]}",
        ),
        "walls[1]: expected exactly one of polygon, polyline or arc, got polygon and polyline",
    ),
    "neither kind in a wall": (
        _vector("- polyline: [[6, 6], [7, 7], [8, 6]]", "- {}"),
        "walls[1]: expected exactly one",
    ),
    "polygon of 2 points": (
        _vector("[[1, 1], [2, 1], [2, 2]]", "[[1, 1], [2, 1]]"),
        "walls[0].polygon: expected at least 3 points, got 2",
    ),
    "polyline of 1 point": (
        _vector("[[6, 6], [7, 7], [8, 6]]", "[[6, 6]]"),
        "walls[1].polyline: expected at least 2 points, got 1",
    ),
    "point of 3 numbers": (
        _vector("[2, 1]", "[2, 1, 0]"),
        "walls[0].polygon[1]: expected a list of length 2, got 3",
    ),
    "non-finite number": (
        _vector("x: 5,", "x: .inf,"),
        "spawn.x: expected a finite number, got inf",
    ),
    "NaN in a wall": (
        _vector("[7, 7]", "[7, .nan]"),
        "walls[1].polyline[1][1]: expected a finite number, got nan",
    ),
    "arena xmin >= xmax": (
        _vector("xmax: 10", "xmax: 0"),
        "arena: expected xmin < xmax, got xmin=0.0 xmax=0.0",
    ),
    "spawn outside the arena": (
        _vector("x: 5,", "x: 50,"),
        "spawn: (50.0, 5.0) is outside the arena",
    ),
    "image file missing": ({"bad.yaml": _image()["bad.yaml"]}, "image: file not found"),
    "image corrupt": (_image(image=b"P5\nthis is not an image"), "image: cannot read"),
    "resolution not a number": (
        _image(header=IMAGE_HEADER.replace("{res}", "abc")),
        "resolution: expected a positive number, got 'abc'",
    ),
    "resolution negative": (
        _image(header=IMAGE_HEADER.replace("{res}", "-0.05")),
        "resolution: expected a positive number, got -0.05",
    ),
    "resolution missing": (
        _image(header=IMAGE_HEADER.replace("resolution: {res}\n", "")),
        "resolution: missing required field",
    ),
    "threshold above 1": (
        _image(header=IMAGE_HEADER.replace("0.65", "1.5")),
        "occupied_thresh: expected a number from 0 to 1, got 1.5",
    ),
    "thresholds crossed": (
        _image(header=IMAGE_HEADER.replace("0.196", "0.7")),
        "free_thresh: expected less than occupied_thresh",
    ),
    "negate not 0 or 1": (
        _image(header=IMAGE_HEADER.replace("{negate}", "2")),
        "negate: expected 0 or 1, got 2",
    ),
    "rotated origin": (
        _image(header=IMAGE_HEADER.replace("0.0]", "0.5]")),
        "origin[2]: a rotated map",
    ),
    "unknown mode": (
        _image(extra="mode: fancy\n"),
        "mode: expected one of trinary, scale, raw, got 'fancy'",
    ),
}


@pytest.mark.system
@pytest.mark.parametrize("case", BAD_FILES, ids=list(BAD_FILES))
def test_bad_file_gives_one_line_error_naming_file_and_field(tmp_path, case):
    files, expected = BAD_FILES[case]
    for name, content in files.items():
        target = tmp_path / name
        target.write_bytes(content) if isinstance(content, bytes) else target.write_text(content)
    path = tmp_path / "bad.yaml"
    result = wallsim("map", "check", str(path))
    assert result.returncode == 2, result.stdout
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    assert result.stderr.endswith("\n") and result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith(f"error: {path}: "), result.stderr
    assert expected in result.stderr


@pytest.mark.system
def test_a_folder_is_not_a_map(tmp_path):
    result = wallsim("map", "check", str(tmp_path))
    assert result.returncode == 2
    assert result.stderr == f"error: {tmp_path}: not a file\n"


# --- the CLI -----------------------------------------------------------------------------


@pytest.mark.system
def test_check_json_prints_one_object():
    result = wallsim("map", "check", "maps/dd.yaml", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert set(summary) == {"name", "bounds", "segments"}
    assert summary["name"] == "dd"
    assert len(summary["bounds"]) == 4 and all(isinstance(v, float) for v in summary["bounds"])
    assert isinstance(summary["segments"], int) and summary["segments"] == len(
        load_map(MAPS / "dd.yaml").segments
    )


@pytest.mark.system
def test_check_prints_a_summary():
    result = wallsim("map", "check", "maps/d_image.yaml")
    assert result.returncode == 0, result.stderr
    assert "'d'" in result.stdout and "segments:" in result.stdout and "bounds:" in result.stdout


@pytest.mark.system
def test_render_writes_a_map_server_map(tmp_path):
    out = tmp_path / "small.yaml"
    result = wallsim(
        "map", "render", "maps/d_small.yaml", str(out), "--resolution", "0.1", "--thickness", "0.2"
    )
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "small.pgm").read_bytes().startswith(b"P5\n")
    vector, image = load_map(MAPS / "d_small.yaml"), load_map(out)
    assert (image.name, image.spawn, image.start_region) == (
        vector.name,
        vector.spawn,
        vector.start_region,
    )
    assert shapely.hausdorff_distance(vector.walls, image.walls, densify=0.05) < 2 * 0.1 + 0.2 / 2


@pytest.mark.system
def test_render_rejects_a_bad_resolution(tmp_path):
    result = wallsim("map", "render", "maps/d.yaml", str(tmp_path / "x.yaml"), "--resolution", "0")
    assert result.returncode == 2
    assert result.stderr.startswith("error: maps/d.yaml: --resolution: expected a positive number")
    assert not (tmp_path / "x.pgm").exists()
