"""Map images made up for the tests and benchmarks/maps_load.py, like the ones users bring.

Each returns a uint8 grey image (row 0 at the top; 0 black, 254 free white, 205 unknown
grey) and ``write_map`` saves one with its map_server YAML. Drawing is done at ``SUPER``
times the resolution and averaged down, so edges are anti-aliased like scanned or exported
maps (grey levels between black and white along every diagonal).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

FREE, UNKNOWN, WALL = 254, 205, 0
SUPER = 4  # supersampling factor of the anti-aliased drawings


def write_map(folder: Path, pixels: np.ndarray, *, res: float, name: str = "map",
              origin=(0.0, 0.0), extra: str = "") -> Path:
    """Save ``pixels`` as NAME.png and NAME.yaml (map_server keys + ``extra``)."""
    Image.fromarray(pixels).save(folder / f"{name}.png")
    path = folder / f"{name}.yaml"
    path.write_text(f"image: {name}.png\nresolution: {res}\n"
                    f"origin: [{origin[0]}, {origin[1]}, 0.0]\n"
                    "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n" + extra)
    return path


def _canvas(width: int, height: int, fill: int) -> tuple[Image.Image, ImageDraw.ImageDraw]:
    image = Image.new("L", (width * SUPER, height * SUPER), fill)
    return image, ImageDraw.Draw(image)


def _down(image: Image.Image) -> np.ndarray:
    return np.array(image.reduce(SUPER))  # the mean of each SUPER x SUPER block


def mines_like(size: int = 1000, seed: int = 0, tunnel_px: float = 30.0,
               wall_px: float = 3.0, specks: int = 200) -> np.ndarray:
    """Tunnels at every angle through unknown rock (like STDR's mines): a random network of
    straight free tunnels ``tunnel_px`` wide lined with ``wall_px`` black walls, grey
    (unknown) outside them, anti-aliased, plus ``specks`` stray black pixels in the tunnels."""
    rng = np.random.default_rng(seed)
    image, draw = _canvas(size, size, UNKNOWN)
    s = SUPER
    # a chain of junctions, each joined to the previous and sometimes to an older one
    points = [(size / 2, size / 2)]
    while len(points) < 14:
        x, y = points[-1] if rng.random() < 0.7 else points[rng.integers(len(points))]
        angle = rng.uniform(0, 2 * math.pi)
        length = rng.uniform(0.15, 0.35) * size
        nx, ny = x + length * math.cos(angle), y + length * math.sin(angle)
        margin = tunnel_px + 4 * wall_px
        if margin <= nx <= size - margin and margin <= ny <= size - margin:
            points.append((nx, ny))
    lines = [(points[i - 1], points[i]) for i in range(1, len(points))]
    lines += [(points[i], points[i - 5]) for i in range(5, len(points), 4)]
    for width, colour in ((tunnel_px + 2 * wall_px, WALL), (tunnel_px, FREE)):
        for (x0, y0), (x1, y1) in lines:
            draw.line([(x0 * s, y0 * s), (x1 * s, y1 * s)], fill=colour, width=round(width * s))
        for x, y in points:
            r = width / 2 * s
            draw.ellipse([x * s - r, y * s - r, x * s + r, y * s + r], fill=colour)
    pixels = _down(image)
    free_rows, free_cols = np.nonzero(pixels == FREE)
    pick = rng.choice(len(free_rows), size=min(specks, len(free_rows)), replace=False)
    pixels[free_rows[pick], free_cols[pick]] = WALL
    return pixels


def rooms(width: int = 300, height: int = 200, border: int = 15, seed: int = 0) -> np.ndarray:
    """A building like STDR's simple_rooms: a thick black border (``border`` px), inner walls
    with doors, and a grey (unknown) block inside one room, drawn sharp."""
    pixels = np.full((height, width), FREE, dtype=np.uint8)
    pixels[:border], pixels[-border:] = WALL, WALL
    pixels[:, :border], pixels[:, -border:] = WALL, WALL
    mid = width // 2
    pixels[:, mid - 2 : mid + 2] = WALL
    pixels[height // 2 - 15 : height // 2 + 15, mid - 2 : mid + 2] = FREE  # a door
    pixels[border + 20 : border + 60, mid + 30 : mid + 90] = UNKNOWN  # unmapped
    return pixels


def open_field(width: int = 200, height: int = 200) -> np.ndarray:
    """Free floor to the image's edge (no outer wall) with a few blocks, like
    ``simple_rooms_no_walls``."""
    pixels = np.full((height, width), FREE, dtype=np.uint8)
    pixels[40:60, 40:160] = WALL
    pixels[120:180, 90:100] = WALL
    return pixels


def course_d(size: int = 2000, res: float = 0.005, line_m: float = 0.05) -> np.ndarray:
    """A course map: a square frame, an outer D and an inner D that holds the image's
    centre (so the free point nearest the centre is inside the inner D), anti-aliased
    lines ``line_m`` wide, ``size`` px square at ``res`` m/px."""
    image, draw = _canvas(size, size, FREE)
    s = SUPER
    metres = size * res
    line = max(1, round(line_m / res * s))

    def d_shape(left: float, radius: float) -> list[tuple[float, float]]:
        """A D in fractions of the map: straight side at x = left, centred on y = 0.5."""
        angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
        arc = [(left + radius * math.cos(a), 0.5 + radius * math.sin(a)) for a in angles]
        return arc + [(left, 0.5 - radius), arc[0]]

    def px(points):
        return [(x * metres / res * s, (1 - y) * metres / res * s) for x, y in points]

    frame = [(0.01, 0.01), (0.99, 0.01), (0.99, 0.99), (0.01, 0.99), (0.01, 0.01)]
    for shape in (frame, d_shape(0.25, 0.45), d_shape(0.4, 0.15)):
        draw.line(px(shape), fill=WALL, width=line, joint="curve")
    return _down(image)
