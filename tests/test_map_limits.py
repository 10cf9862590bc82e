"""What a map may cost (common/maps/limits.py) and files that are not map YAMLs: each is
refused at once with one line naming the limit or the fix, never a traceback or a hang."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from map_images import FREE, write_map
from PIL import Image

from common.errors import WallsimError
from common.maps import MapLimits, load_map

ROOT = Path(__file__).resolve().parents[1]
HEAD = "name: t\narena: {xmin: 0, ymin: 0, xmax: 10, ymax: 10}\nspawn: {x: 5, y: 5}\n"


def refusal(path: Path, limits: MapLimits | None = None) -> str:
    with pytest.raises(WallsimError) as caught:
        load_map(path, limits)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    return message


def test_an_arc_of_a_trillion_radians_is_refused_before_its_points_exist(tmp_path):
    path = tmp_path / "arc.yaml"
    path.write_text(HEAD + "walls:\n  - arc: {center: [5, 5], radius: 1, start: 0, "
                    "end: 1.0e+12}\n")
    assert len(path.read_bytes()) < 160  # the 154-byte file
    message = refusal(path)
    assert "walls[0].arc" in message and "wall segments" in message
    assert "--max-wall-segments" in message and "WALLSIM_MAP_LIMITS=wall_segments=N" in message
    path.write_text(HEAD + "walls:\n  - arc: {center: [5, 5], radius: 1, start: -1.0e+308, "
                    "end: 1.0e+308}\n")  # a span that overflows to inf
    assert "wall segments" in refusal(path)


def test_a_thousand_big_arcs_are_refused_by_the_segment_limit(tmp_path):
    path = tmp_path / "arcs.yaml"
    arc = "  - arc: {center: [5, 5], radius: 1, start: 0, end: 3, segments: 100000}\n"
    path.write_text(HEAD + "walls:\n" + arc * 1000)
    message = refusal(path)
    assert "segments, over the limit of 1,000,000 segments" in message
    assert "--max-segments" in message
    # one such arc is within the limits, and a raised per-wall limit lets a bigger one in
    path.write_text(HEAD + "walls:\n" + arc)
    assert len(load_map(path).segments) == 4 + 100_000
    path.write_text(HEAD + "walls:\n" + arc.replace("100000", "100001"))
    assert "wall segments" in refusal(path)
    assert len(load_map(path, MapLimits(wall_segments=100_001)).segments) == 4 + 100_001


def test_yaml_anchors_that_expand_beyond_the_node_budget_are_refused(tmp_path):
    points = ", ".join(f"[{i % 10}, {i // 10 % 10}]" for i in range(1000))
    expand = tmp_path / "expand.yaml"  # 1,000 walls of 100,000 points through anchors
    expand.write_text(
        HEAD + f"p1: &p1 [{points}]\n"
        + "p2: &p2 [" + ", ".join(["*p1"] * 100) + "]\n"
        + "walls:\n" + "  - polygon: *p2\n" * 1000)
    message = refusal(expand)
    assert "YAML expands to more than 1,000,000 nodes" in message
    assert "--max-yaml-nodes" in message
    laughs = tmp_path / "laughs.yaml"  # each level ten copies of the one before
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 12)]
    laughs.write_text("\n".join(lines) + "\n")
    assert len(laughs.read_bytes()) < 1000
    assert "YAML expands to more than" in refusal(laughs)
    merged = tmp_path / "merged.yaml"  # merge keys count as copies too
    lines = ["m0: &m0 {a: 1, b: 2}"]
    lines += [f"m{i}: &m{i} {{<<: [*m{i - 1}, *m{i - 1}], k{i}: {i}}}" for i in range(1, 30)]
    merged.write_text("\n".join(lines) + "\n")
    assert "YAML expands to more than" in refusal(merged)


def test_recursive_and_deep_yaml_is_refused(tmp_path):
    path = tmp_path / "loop.yaml"
    path.write_text("name: &n [1, *n]\n")
    assert "refers to a node that contains it" in refusal(path)
    path.write_text("name: " + "[" * 200 + "]" * 200 + "\n")
    assert "nested deeper than 100 levels" in refusal(path)
    path.write_text("name: " + "[" * 5000 + "]" * 5000 + "\n")  # libyaml's own limit
    assert "invalid YAML: " in refusal(path)


def test_a_huge_image_is_refused_from_its_header(tmp_path):
    (tmp_path / "huge.pgm").write_bytes(b"P5\n12000 12000\n255\n" + b"\xfe" * 1000)  # no body
    path = tmp_path / "huge.yaml"
    path.write_text("image: huge.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    message = refusal(path)
    assert "image: huge.pgm is 12,000 x 12,000 px, over the limit of 25,000,000 pixels" \
        in message
    assert "--max-pixels" in message
    (tmp_path / "huge.pgm").write_bytes(b"P5\n20000 20000\n255\n")  # past Pillow's own
    assert "20,000 x 20,000 px, over the limit" in refusal(path)


def test_limits_come_from_the_environment_and_can_be_raised(tmp_path):
    pixels = np.full((30, 40), FREE, dtype=np.uint8)
    path = write_map(tmp_path, pixels, res=0.05, extra="spawn: {x: 1, y: 1}\n")
    assert "pixels" in refusal(path, MapLimits(pixels=1000))
    limits = MapLimits.from_environment({"WALLSIM_MAP_LIMITS": "pixels=1000, segments=5"})
    assert (limits.pixels, limits.segments) == (1000, 5)
    assert limits.raised(pixels=2000, segments=None).pixels == 2000
    assert load_map(path, limits.raised(pixels=1200, segments=10)).grid.shape == (30, 40)
    assert "segments" in refusal(path, MapLimits(segments=3))  # the edge wall's 4
    for bad in ("pixels", "pixel=3", "pixels=-1", "pixels=lots"):
        with pytest.raises(WallsimError, match="WALLSIM_MAP_LIMITS"):
            MapLimits.from_environment({"WALLSIM_MAP_LIMITS": bad})


@pytest.mark.parametrize("kind, name", [("PNG", "map.png"), ("PGM/PPM", "map.pgm")])
def test_an_image_passed_instead_of_its_yaml_names_the_fix(tmp_path, kind, name):
    image = tmp_path / name
    Image.fromarray(np.full((8, 8), FREE, dtype=np.uint8)).save(image)
    message = refusal(image)
    assert f"this is a {kind} image, not a map: pass the map_server YAML that names it " \
           f"(image: {name})" in message


def wallsim(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lab.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60, env=env)


@pytest.mark.system
def test_limits_and_images_through_the_cli(tmp_path):
    """One line on stderr, exit 2; the flags raise a limit for ``wallsim map check``."""
    path = tmp_path / "arc.yaml"
    path.write_text(HEAD + "walls:\n  - arc: {center: [5, 5], radius: 1, start: 0, "
                    "end: 1.0e+12}\n")
    result = wallsim("map", "check", str(path))
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.count("\n") == 1 and "wall segments" in result.stderr
    path.write_text(HEAD + "walls:\n  - arc: {center: [5, 5], radius: 1, start: 0, "
                    "end: 3, segments: 200000}\n")
    assert wallsim("map", "check", str(path)).returncode == 2
    result = wallsim("map", "check", str(path), "--max-wall-segments", "200000", "--json")
    assert result.returncode == 0, result.stderr
    assert '"segments": 200004' in result.stdout
    Image.fromarray(np.full((8, 8), FREE, dtype=np.uint8)).save(tmp_path / "map.png")
    result = wallsim("map", "check", str(tmp_path / "map.png"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.startswith(f"error: {tmp_path / 'map.png'}: this is a PNG image")
    result = wallsim("map", "check", "maps/d.yaml", "--max-pixels", "0")
    assert result.returncode == 2 and result.stderr.startswith("error: --max-pixels: ")
