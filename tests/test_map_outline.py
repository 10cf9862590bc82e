"""Image outlines: simplification within a pixel without gaps, specks, and the image edge
as a wall (common/maps/outline.py, image.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from map_images import FREE, WALL, course_d, mines_like, open_field, write_map
from PIL import Image, ImageDraw

from common.maps import load_map, occupancy_segments
from server.geometry import cast_rays


def traced(pixels: np.ndarray, res: float) -> np.ndarray:
    """Today's outline before simplification: every merged run (the default thresholds)."""
    return occupancy_segments(pixels < 255 * (1 - 0.65), (0.0, 0.0), res)


def farthest(points: np.ndarray, segments: np.ndarray) -> float:
    """The largest distance from any of ``points`` (K, 2) to the nearest of ``segments``."""
    tree = shapely.STRtree(shapely.linestrings(segments.reshape(-1, 2, 2)))
    _, distance = tree.query_nearest(shapely.points(points), return_distance=True,
                                     all_matches=False)
    return float(distance.max())


def along(segments: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` (or closer) along each segment, ends included."""
    length = np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])
    pieces = np.maximum(1, np.ceil(length / step)).astype(int)
    which = np.repeat(np.arange(len(segments)), pieces + 1)
    t = np.concatenate([np.linspace(0, 1, n + 1) for n in pieces])[:, None]
    return segments[which, :2] * (1 - t) + segments[which, 2:] * t


def without_edge(world) -> np.ndarray:
    names = np.array(world.wall_names + ("",))
    return world.segments[names[world.wall_ids] != "image_edge"]


@pytest.mark.parametrize("specks", [0, 200])
def test_a_mines_like_map_needs_under_a_quarter_of_the_segments(tmp_path, specks):
    pixels = mines_like(1000, seed=1, specks=specks)  # anti-aliased tunnels at every angle
    world = load_map(write_map(tmp_path, pixels, res=0.05, extra="open: true\n"))
    assert len(world.segments) < len(traced(pixels, 0.05)) / 4


def test_a_simplified_outline_stays_within_a_pixel_of_the_traced_one(tmp_path):
    pixels = mines_like(600, seed=2, tunnel_px=24, wall_px=2)
    res = 0.05
    world = load_map(write_map(tmp_path, pixels, res=res, extra="open: true\n"))
    before, after = traced(pixels, res), world.segments
    assert farthest(along(after, res / 4), before) <= res + 1e-9
    assert farthest(along(before, res / 4), after) <= res + 1e-9


def test_ray_hits_move_by_at_most_a_pixel(tmp_path):
    """Every ray that stops on the simplified walls stops within one pixel of today's, and
    the other way round; sonar-like readings (the nearest of a 30-degree fan of rays) stay
    within a pixel for nearly all poses (more only where the fan's edge meets a wall at a
    grazing angle)."""
    res = 0.05
    pixels = mines_like(800, seed=3, tunnel_px=30, wall_px=3)
    world = load_map(write_map(tmp_path, pixels, res=res))
    today = np.vstack([traced(pixels, res), world.segments[world.wall_ids == world.wall_ids.max()]])
    grid = world.grid
    rng = np.random.default_rng(4)
    rows, cols = np.nonzero(grid.free)
    pick = rng.choice(len(rows), 3000)
    xy = np.column_stack([(cols[pick] + 0.5) * res, (grid.shape[0] - rows[pick] - 0.5) * res])
    xy = xy[grid.is_free(xy, 0.2)][:400]
    fan = np.radians(np.arange(-15, 16))
    angles = (rng.uniform(-math.pi, math.pi, len(xy))[:, None] + fan).ravel()
    origins = np.repeat(xy, len(fan), axis=0)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    old = cast_rays(origins, directions, today)
    new = cast_rays(origins, directions, world.segments)
    assert np.isfinite(old).all() and np.isfinite(new).all()  # the edge is a wall
    assert farthest(origins + directions * new[:, None], today) <= res + 1e-6
    assert farthest(origins + directions * old[:, None], world.segments) <= res + 1e-6
    sonar_old = old.reshape(-1, len(fan)).min(axis=1)
    sonar_new = new.reshape(-1, len(fan)).min(axis=1)
    assert np.mean(np.abs(sonar_new - sonar_old) <= res + 1e-9) > 0.9
    assert np.median(np.abs(new - old)) < res / 2


def closed_polygon(rng, width: int) -> tuple[np.ndarray, shapely.Polygon]:
    """A random star-shaped room drawn with lines ``width`` px wide (PIL: no anti-aliasing,
    so a 1 px line is 8-connected: its pixels may touch only at corners)."""
    image = Image.new("L", (200, 200), FREE)
    draw = ImageDraw.Draw(image)
    corners = int(rng.integers(3, 12))
    angles = np.arange(corners) * 2 * math.pi / corners + rng.uniform(0, 1.6 * math.pi / corners)
    radii = rng.uniform(30, 95, corners)
    points = [(100 + r * math.cos(a), 100 + r * math.sin(a)) for a, r in zip(angles, radii)]
    draw.line(points + [points[0]], fill=WALL, width=width)
    room = shapely.Polygon([(x, 200 - y) for x, y in points])  # y up
    return np.asarray(image), room


@pytest.mark.parametrize("width", [1, 2, 3])
def test_no_simplified_wall_opens_a_gap(tmp_path, width):
    """Rooms walled by thin lines at every angle: from inside, no ray gets out."""
    rng = np.random.default_rng(width)
    angles = np.linspace(-math.pi, math.pi, 2000, endpoint=False)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    rooms = 0
    for trial in range(25):
        pixels, room = closed_polygon(rng, width)
        inside = room.buffer(-4)
        if inside.is_empty or not inside.contains(shapely.Point(100, 100)):
            continue
        rooms += 1
        world = load_map(write_map(tmp_path, pixels, res=1.0, name=f"room{trial}",
                                   extra="open: true\nspawn: {x: 100, y: 100}\n"))
        ranges = cast_rays(np.full((len(angles), 2), 100.0), directions, world.segments)
        assert np.isfinite(ranges).all(), trial
        assert ranges.max() < 100, trial
    assert rooms >= 10


def test_thin_anti_aliased_rings_stay_closed(tmp_path):
    """The course map at 0.01 m/px: D's drawn 5 px wide, anti-aliased; rays from the
    corridor between the D's never leave it."""
    res = 0.01
    world = load_map(write_map(tmp_path, course_d(1000, res), res=res, extra="open: true\n"))
    angles = np.linspace(-math.pi, math.pi, 3000, endpoint=False)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    for origin in ((3.25, 5.0), (5.0, 8.0), (5.0, 2.0)):  # in the ring corridor
        ranges = cast_rays(np.tile(origin, (len(angles), 1)), directions, world.segments)
        assert np.isfinite(ranges).all() and ranges.max() < 9.0


@pytest.mark.parametrize("width", [1, 2, 4])
def test_an_outline_meets_the_image_edge_where_it_did(tmp_path, width):
    """Thin walls at shallow angles running off the image: each outline still meets the
    edge wall end to end, so they leave no way out."""
    image = Image.new("L", (300, 300), FREE)
    draw = ImageDraw.Draw(image)
    for a, b in (((-50, 120), (350, 180)), ((-30, 20), (330, 50)), ((20, -40), (60, 340))):
        draw.line([a, b], fill=WALL, width=width)
    world = load_map(write_map(tmp_path, np.asarray(image), res=1.0, name=f"w{width}",
                               extra="spawn: {x: 150, y: 90}\n"))
    outline = without_edge(world)
    edge = world.segments[world.wall_ids == world.wall_names.index("image_edge")]
    ends = {tuple(p) for p in outline.reshape(-1, 2).tolist()}
    corners = {(0.0, 0.0), (0.0, 300.0), (300.0, 0.0), (300.0, 300.0)}
    for point in map(tuple, edge.reshape(-1, 2).tolist()):
        assert point in ends or point in corners, point
    angles = np.linspace(-math.pi, math.pi, 4000, endpoint=False)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    for origin in ((150.0, 90.0), (150.0, 250.0), (10.0, 200.0)):
        ranges = cast_rays(np.tile(origin, (len(angles), 1)), directions, world.segments)
        assert np.isfinite(ranges).all()


def test_simplify_zero_keeps_every_run(tmp_path):
    pixels = mines_like(300, seed=5, tunnel_px=15, wall_px=2, specks=0)
    world = load_map(write_map(tmp_path, pixels, res=0.05, extra="simplify: 0\nopen: true\n"))
    assert len(world.segments) >= len(traced(pixels, 0.05))  # split where a run turns over


def test_min_speck_drops_small_blobs_and_frees_their_cells(tmp_path):
    pixels = np.full((100, 100), FREE, dtype=np.uint8)
    pixels[10, 10] = WALL  # 1 px
    pixels[20, 20:22] = WALL  # 2 px
    pixels[30, 30] = pixels[31, 31] = WALL  # 2 px touching at a corner: one blob
    pixels[50:53, 50] = WALL  # 3 px
    keep = load_map(write_map(tmp_path, pixels, res=0.05, name="all", extra="open: true\n"))
    drop = load_map(write_map(tmp_path, pixels, res=0.05, name="some",
                              extra="open: true\nmin_speck: 3\n"))
    assert len(keep.wall_names) == 4 and len(drop.wall_names) == 1
    assert drop.segments[:, [0, 2]].min() == pytest.approx(2.5)  # the 3 px bar is left
    speck = [[10.5 * 0.05, (100 - 10.5) * 0.05]]
    assert not keep.start_is_free(speck, 0.01)[0] and drop.start_is_free(speck, 0.01)[0]
    assert len(load_map(write_map(tmp_path, pixels, res=0.05, name="cli"), min_speck=4)
               .wall_names) == 1  # the override: the edge wall alone


def test_the_image_edge_is_a_wall_for_rays_unless_the_map_is_open(tmp_path):
    pixels = open_field()  # free floor to the edge, 10 x 10 m
    walled = load_map(write_map(tmp_path, pixels, res=0.05, name="walled"))
    opened = load_map(write_map(tmp_path, pixels, res=0.05, name="opened",
                                extra="open: true\n"))
    assert walled.wall_names[-1] == "image_edge" and "image_edge" not in opened.wall_names
    assert walled.grid.edge_free_cells() == 4 * 200 - 4
    origin, direction = np.array([[7.0, 1.0]]), np.array([[0.0, -1.0]])  # down to the edge
    assert cast_rays(origin, direction, walled.segments)[0] == pytest.approx(1.0)
    assert cast_rays(origin, direction, opened.segments)[0] == math.inf
    # the edge wall lies along the image edge, only where the cells there are not occupied
    blocked = pixels.copy()
    blocked[0, :100] = WALL  # the top row's left half is a wall of its own
    edge = load_map(write_map(tmp_path, blocked, res=0.05, name="half"))
    mine = edge.segments[edge.wall_ids == edge.wall_names.index("image_edge")]
    on_top = mine[(mine[:, 1] == 10.0) & (mine[:, 3] == 10.0)]
    assert sorted(on_top[:, [0, 2]].ravel().tolist()) == [5.0, 10.0]
    lengths = np.hypot(mine[:, 2] - mine[:, 0], mine[:, 3] - mine[:, 1])
    assert lengths.sum() == pytest.approx(40.0 - 5.0 - 0.05)  # the left edge's top cell too


@pytest.mark.system
def test_check_previews_dropping_specks(tmp_path):
    import json
    import subprocess
    import sys

    pixels = np.full((100, 100), FREE, dtype=np.uint8)
    pixels[10, 10] = pixels[20, 20:22] = WALL  # specks of 1 and 2 px
    pixels[50:53, 50] = WALL
    path = write_map(tmp_path, pixels, res=0.05, extra="open: true\n")

    def segments(*flags: str) -> int:
        result = subprocess.run([sys.executable, "-m", "lab.cli", "map", "check", str(path),
                                 "--json", *flags], capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        return json.loads(result.stdout)["segments"]

    assert (segments(), segments("--min-speck", "2"), segments("--min-speck", "3")) == (12, 8, 4)
