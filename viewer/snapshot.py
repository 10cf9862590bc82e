"""``wallsim view --snapshot OUT.png``: one picture of the simulation, without a browser.

Connects like the live viewer, waits (at most ``--snapshot-timeout``, 5 s by default) until
the map and every robot of the status list are known, then draws walls, robots (footprint,
heading, sonar cones out to their readings), ids and the simulated time with matplotlib.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import zenoh

from common.errors import WallsimError
from common.messages import MODES
from viewer.link import ZenohLink
from viewer.scene import Scene

READINGS_GRACE = 0.5   # s more, at most, for the sonars' first readings
# the page's colours (viewer/static/render.js), by the controller's own mode
COLOURS = {"searching": "#3d7fe0", "following": "#1f9d55", "unknown": "#8c96a3",
           "tracked": "#e08a1e", "cone": "#7f7f7f", "wall": "#202020"}


def take_snapshot(config: zenoh.Config, prefix: str, out: str | Path, timeout: float,
                  endpoints: str) -> int:
    out = Path(out)
    if not out.parent.is_dir():
        raise WallsimError(out, "no such directory")
    scene = Scene(prefix)
    link = ZenohLink(config, scene, prefix, status_period=0.25)
    link.start()
    deadline = time.monotonic() + timeout
    try:
        _wait(scene, scene.complete, deadline)
        _wait(scene, scene.readings_complete, min(deadline, time.monotonic() + READINGS_GRACE))
    finally:
        link.shutdown()
    if scene.status_ok_at is None or scene.map is None:
        raise WallsimError("--snapshot", f"no simulator answered on {endpoints} "
                           f"within {timeout:g} s")
    frame = scene.frame()
    render(scene.map, frame, out)
    print(f"wallsim view: wrote {out} ({frame['robot_count']} robots, "
          f"sim time {frame['sim_time']:.1f} s)", file=sys.stderr)
    return 0


def _wait(scene: Scene, done, deadline: float) -> None:
    while not done():
        left = deadline - time.monotonic()
        if left <= 0:
            return
        scene.changed.wait(min(left, 0.1))
        scene.changed.clear()


def render(world_map: dict, frame: dict, out: Path) -> None:
    """Draw the map and a FRAME into a PNG file (no display, no pyplot state)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Wedge

    xmin, ymin, xmax, ymax = world_map["bounds"]
    width, height = max(xmax - xmin, 1e-6), max(ymax - ymin, 1e-6)
    scale = 9.0 / max(width, height)
    fig = Figure(figsize=(max(4.0, width * scale + 1.5), max(4.0, height * scale + 1.0)))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    segments = [((s[0], s[1]), (s[2], s[3])) for s in world_map["segments"]]
    ax.add_collection(LineCollection(segments, colors=COLOURS["wall"], linewidths=1.5))
    many = len(frame["robots"]) > 50
    cones, cone_colours, bodies, body_colours, headings = [], [], [], [], []
    for robot in frame["robots"]:
        x, y, theta, radius = robot["x"], robot["y"], robot["theta"], robot["radius"]
        colour = COLOURS[robot["mode"] if robot["mode"] in MODES else "unknown"]
        for sonar in robot["sonars"]:
            mx, my, mt = sonar["mount"]
            cx = x + mx * math.cos(theta) - my * math.sin(theta)
            cy = y + mx * math.sin(theta) + my * math.cos(theta)
            heading = math.degrees(theta + mt)
            half = math.degrees(sonar["fov"]) / 2
            if sonar["hit"]:
                reach, alpha = sonar["range"], 0.35
            elif sonar["too_close"]:
                reach, alpha = sonar["min_range"], 0.5
            else:
                reach, alpha = sonar["max_range"], 0.08
            tracked = sonar["name"] == robot["tracked_sonar"]
            cones.append(Wedge((cx, cy), reach, heading - half, heading + half))
            base = COLOURS["tracked"] if tracked else COLOURS["cone"]
            cone_colours.append(matplotlib.colors.to_rgba(base, alpha))
        bodies.append(Circle((x, y), radius))
        body_colours.append(colour)
        headings.append(((x, y), (x + radius * math.cos(theta), y + radius * math.sin(theta))))
        if not many:
            ax.annotate(robot["id"], (x, y + radius), textcoords="offset points",
                        xytext=(0, 3), ha="center", fontsize=7)
    if cones:
        ax.add_collection(PatchCollection(cones, facecolors=cone_colours, edgecolors="none"))
    if bodies:
        ax.add_collection(PatchCollection(bodies, facecolors=body_colours,
                                          edgecolors="black", linewidths=0.6, alpha=0.9))
        ax.add_collection(LineCollection(headings, colors="white", linewidths=1.2))
    state = "" if frame["server"] else " (simulator not answering)"
    ax.set_title(f"{world_map['name']}: sim time {frame['sim_time']:.1f} s, "
                 f"{frame['robot_count']} robots, {frame['collisions']} collisions{state}",
                 fontsize=10)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    try:
        fig.savefig(out, format="png", dpi=110)
    except OSError as exc:
        raise WallsimError(out, f"cannot write the snapshot: {exc.strerror or exc}") from None
