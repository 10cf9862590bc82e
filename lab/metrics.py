"""Per-episode metrics of a wall-following run, from the TRUE trajectory and the map geometry.

Plain NumPy (no Zenoh, no engine; distances from server/geometry.py, the thresholds from
robot/controller.py): the evaluation harness records the robot's true pose at a fixed rate
and the controller's own counters, and this module turns them into numbers:

* which wall the robot followed: the wall nearest to it most often once it had found one
  (``WorldMap.wall_ids`` / ``wall_names`` say which segments make up each wall);
* how well it kept to the paper's distances from THAT wall: the fraction of samples within the
  band [minRange, maxRange] and within the limits [minLimit, maxLimit] (both ends included),
  and the mean absolute error from the band's middle;
* how far it went round it (laps: net angle swept about the wall's centroid / 2 pi), how far
  it travelled, and whether the episode succeeded;
* beyond the paper: whether that wall is ``outer`` (it encloses the robot) or ``inner`` (the
  robot goes round it), on the robot's ``left`` or ``right``, an obstacle (a wall named
  ``obstacle...``: following one is a failure, the paper's "stuck at some obstacle"), and
  when the robot settled on it (``settled_at``).

Distances are from the robot's centre (its true position) to the nearest point of the wall's
segments, not the sonar readings the controller acts on. Time fractions are fractions of
samples: the harness samples at a fixed rate, so they are fractions of time.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import shapely

from robot.controller import ControllerParams, Thresholds
from server.geometry import point_segment_distances

CHUNK_ELEMENTS = 1 << 20  # points x segments per distance block (a few 8 MB arrays)
OBSTACLE_PREFIX = "obstacle"  # walls named obstacle... are obstacles: never the one to follow
SETTLE_WINDOW = 60.0  # s: settled means within the limits from then on (95 %), this long at least


@dataclass(frozen=True)
class Limits:
    """The wall follower's distance thresholds, in metres."""

    min_limit: float
    min_range: float
    max_range: float
    max_limit: float

    def __post_init__(self) -> None:
        values = (self.min_limit, self.min_range, self.max_range, self.max_limit)
        if not all(math.isfinite(v) for v in values) or not (
            0 <= self.min_limit <= self.min_range <= self.max_range <= self.max_limit
        ):
            raise ValueError(
                "Limits: expected 0 <= min_limit <= min_range <= max_range <= max_limit,"
                f" got {values}"
            )

    @classmethod
    def for_params(cls, params: ControllerParams, max_range: float) -> Limits:
        """The controller's own thresholds (robot/controller.py ``Thresholds``) in metres,
        for a sonar of range ``max_range``: the paper's R/8, R/4, R/2, 7R/8 by default."""
        t = Thresholds.for_range(float(max_range), params)
        return cls(t.min_limit, t.min_range, t.max_range, t.max_limit)

    @classmethod
    def for_range(cls, max_range: float) -> Limits:
        """The paper's thresholds (the controller's defaults) for a sonar of range R."""
        return cls.for_params(ControllerParams(), max_range)

    @property
    def target(self) -> float:
        """The middle of the band, (min_range + max_range) / 2."""
        return (self.min_range + self.max_range) / 2


@dataclass(frozen=True)
class Trajectory:
    """An episode's true positions, sampled at a fixed rate."""

    t: np.ndarray  # (K,) simulated seconds from the episode's start, non-decreasing
    xy: np.ndarray  # (K, 2) true positions in the map frame
    tracked: np.ndarray | None = None  # (K,) bool: the controller was following a wall
    heading: np.ndarray | None = None  # (K,) true headings (rad), for the wall's side

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        xy = np.asarray(self.xy, dtype=np.float64)
        if xy.size == 0:
            xy = xy.reshape(0, 2)
        if xy.shape != (len(t), 2):
            raise ValueError(f"xy: expected shape ({len(t)}, 2), got {xy.shape}")
        if np.any(np.diff(t) < 0):
            raise ValueError("t: expected non-decreasing times")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "xy", xy)
        if self.tracked is not None:
            tracked = np.asarray(self.tracked, dtype=bool).reshape(-1)
            if tracked.shape != t.shape:
                raise ValueError(f"tracked: expected {len(t)} flags, got {tracked.size}")
            object.__setattr__(self, "tracked", tracked)
        if self.heading is not None:
            heading = np.asarray(self.heading, dtype=np.float64).reshape(-1)
            if heading.shape != t.shape:
                raise ValueError(f"heading: expected {len(t)} angles, got {heading.size}")
            object.__setattr__(self, "heading", heading)


@dataclass(frozen=True)
class EpisodeMetrics:
    found_wall_at: float | None  # s: when the controller first followed a wall
    wall: str | None  # the name of the wall it followed
    time_in_band: float | None  # fraction of samples after found within [min_range, max_range]
    time_in_limits: float | None  # ... within [min_limit, max_limit]
    mean_abs_error: float | None  # m: mean |distance - (min_range + max_range) / 2| after found
    tracking_losses: int  # the controller's count, passed through
    laps: float  # |net angle swept about the followed wall's centroid| / 2 pi, after found
    distance_travelled: float  # m, over the whole trajectory
    collisions: int  # passed through
    success: bool  # found a wall (not an obstacle), no collisions, time_in_limits >= threshold
    wall_kind: str | None = None  # "outer": the followed wall encloses the robot; "inner"
    wall_side: str | None = None  # "left" / "right": where the wall was, most of the time
    on_obstacle: bool = False  # the followed wall is an obstacle
    settled_at: float | None = None  # s: from then on within the limits of the wall (95 %)
    as_asked: bool | None = None  # the wall is the kind asked for (None: any wall would do)


# --- geometry ----------------------------------------------------------------------------


def distances_to_walls(xy: np.ndarray, world_map) -> np.ndarray:
    """(K, W): the distance from each point to each wall of ``world_map`` (the minimum over
    that wall's segments; inf for a wall without segments). Vectorised in blocks of points
    so memory stays bounded whatever K and the segment count."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    segments = np.asarray(world_map.segments, dtype=np.float64).reshape(-1, 4)
    ids = np.asarray(world_map.wall_ids)
    out = np.full((len(xy), len(world_map.wall_names)), np.inf)
    if len(segments) == 0 or len(xy) == 0:
        return out
    order = np.argsort(ids, kind="stable")  # each wall's segments side by side
    segments, ids = segments[order], ids[order]
    present = np.unique(ids)
    starts = np.searchsorted(ids, present)
    rows = max(1, CHUNK_ELEMENTS // len(segments))
    for lo in range(0, len(xy), rows):
        block = point_segment_distances(xy[lo : lo + rows], segments)
        out[lo : lo + rows, present] = np.minimum.reduceat(block, starts, axis=1)
    return out


def followed_wall(dist_kw: np.ndarray, after_mask: np.ndarray) -> int | None:
    """The wall nearest to the robot in the most samples where ``after_mask`` holds (ties:
    the lower wall id); None when no sample qualifies or the map has no walls."""
    dist_kw = np.asarray(dist_kw, dtype=np.float64)
    after = np.asarray(after_mask, dtype=bool).reshape(-1)
    if dist_kw.ndim != 2 or dist_kw.shape[0] != after.size:
        raise ValueError(f"after_mask: expected {dist_kw.shape[0]} flags, got {after.size}")
    if dist_kw.shape[1] == 0 or not after.any():
        return None
    nearest = np.argmin(dist_kw[after], axis=1)
    return int(np.argmax(np.bincount(nearest, minlength=dist_kw.shape[1])))


def laps_about(xy: np.ndarray, centre) -> float:
    """|net angle swept about ``centre``| / 2 pi, the bearing unwrapped sample to sample
    (so samples must be dense enough that the bearing moves less than pi between two).
    A back-and-forth nets out; fewer than two points give 0."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 2:
        return 0.0
    cx, cy = centre
    bearing = np.unwrap(np.arctan2(xy[:, 1] - cy, xy[:, 0] - cx))
    return float(abs(bearing[-1] - bearing[0]) / (2 * math.pi))


def wall_centroid(world_map, wall: int) -> tuple[float, float]:
    """The centroid of wall ``wall`` as a set of lines: its segments' midpoints weighted by
    length (shapely's centroid of the same lines); the mean endpoint if all are points."""
    segments = np.asarray(world_map.segments, dtype=np.float64).reshape(-1, 4)
    mine = segments[np.asarray(world_map.wall_ids) == wall]
    if len(mine) == 0:
        raise ValueError(f"wall {wall} has no segments")
    lengths = np.hypot(mine[:, 2] - mine[:, 0], mine[:, 3] - mine[:, 1])
    mid = (mine[:, :2] + mine[:, 2:]) / 2
    if lengths.sum() > 0:
        cx, cy = (mid * lengths[:, None]).sum(axis=0) / lengths.sum()
    else:
        cx, cy = mid.mean(axis=0)
    return float(cx), float(cy)


def is_obstacle(name: str | None) -> bool:
    return name is not None and name.startswith(OBSTACLE_PREFIX)


def wall_regions(world_map) -> list:
    """Each wall's enclosed area (shapely; empty for a wall that encloses nothing): the
    faces its segments close, filled. Cached on the map."""
    cached = getattr(world_map, "_wall_regions", None)
    if cached is not None:
        return cached
    segments = np.asarray(world_map.segments, dtype=np.float64).reshape(-1, 4)
    ids = np.asarray(world_map.wall_ids)
    regions = []
    for wall in range(len(world_map.wall_names)):
        mine = segments[ids == wall]
        lines = shapely.linestrings(mine.reshape(-1, 2, 2)) if len(mine) else []
        faces = shapely.get_parts(shapely.polygonize(list(lines))) if len(mine) else []
        filled = [shapely.Polygon(face.exterior) for face in faces]
        regions.append(shapely.union_all(filled) if filled else shapely.Polygon())
    object.__setattr__(world_map, "_wall_regions", regions)
    return regions


def wall_kind_of(world_map, wall: int, xy: np.ndarray) -> str:
    """``outer`` if the wall encloses the robot in most of these samples, else ``inner``."""
    region = wall_regions(world_map)[wall]
    if region.is_empty or len(xy) == 0:
        return "inner"
    inside = shapely.contains_xy(region, xy[:, 0], xy[:, 1])
    return "outer" if np.count_nonzero(inside) * 2 > len(xy) else "inner"


def nearest_points(xy: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(K, 2): the nearest point of these segments to each point."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    out = np.empty_like(xy)
    best = np.full(len(xy), np.inf)
    for x1, y1, x2, y2 in segments:
        a, ab = np.array([x1, y1]), np.array([x2 - x1, y2 - y1])
        length2 = float(ab @ ab)
        u = np.clip(((xy - a) @ ab) / length2, 0.0, 1.0) if length2 > 0 else np.zeros(len(xy))
        p = a + u[:, None] * ab
        d = np.hypot(*(xy - p).T)
        closer = d < best
        best[closer], out[closer] = d[closer], p[closer]
    return out


def wall_side_of(world_map, wall: int, xy: np.ndarray, heading: np.ndarray) -> str | None:
    """``left`` or ``right``: the side of the robot's heading the wall's nearest point was
    on in most samples (None without samples)."""
    if len(xy) == 0:
        return None
    mine = np.asarray(world_map.segments).reshape(-1, 4)[np.asarray(world_map.wall_ids) == wall]
    to_wall = nearest_points(xy, mine) - xy
    cross = np.cos(heading) * to_wall[:, 1] - np.sin(heading) * to_wall[:, 0]
    return "left" if np.count_nonzero(cross > 0) * 2 > len(xy) else "right"


def settle_time(t: np.ndarray, within: np.ndarray, threshold: float = 0.95,
                window: float = SETTLE_WINDOW) -> float | None:
    """The first time, among ``t``, from which the samples are within the limits at least
    ``threshold`` of the time, and at that sample too, with ``window`` s left at least (or
    half of what is left after the first sample, for short episodes); None if never."""
    if len(t) == 0:
        return None
    within = np.asarray(within, dtype=bool)
    left = np.cumsum(within[::-1])[::-1]
    count = np.arange(len(t), 0, -1)
    window = min(window, 0.5 * (t[-1] - t[0]))
    ok = within & (left >= threshold * count) & (t <= t[-1] - window + 1e-9)
    return float(t[np.argmax(ok)]) if ok.any() else None


def as_asked(follow: str, kind: str | None, side: str | None) -> bool | None:
    if follow == "any":
        return None
    return (kind if follow in ("outer", "inner") else side) == follow


# --- one episode, many episodes ----------------------------------------------------------


def episode_metrics(
    traj: Trajectory,
    world_map,
    limits: Limits,
    *,
    collisions: int,
    tracking_losses: int,
    found_wall_at: float | None = None,
    success_threshold: float = 0.95,
    follow: str = "any",
) -> EpisodeMetrics:
    """The metrics of one episode.

    The wall counts as found at ``found_wall_at`` when given (the controller's own time,
    relative to the episode start like ``traj.t``), else at the first sample where
    ``traj.tracked`` is true, else never. Everything "after found" uses the samples with
    t >= found; if there are none, the wall and the fractions are None and laps 0.
    """
    t, xy = traj.t, traj.xy
    steps = np.diff(xy, axis=0)
    travelled = float(np.hypot(steps[:, 0], steps[:, 1]).sum()) if len(xy) > 1 else 0.0
    found = found_wall_at
    if found is None and traj.tracked is not None and traj.tracked.any():
        found = float(t[np.argmax(traj.tracked)])
    wall = band = within = error = kind = side = settled = None
    laps = 0.0
    if found is not None:
        found = float(found)
        after = t >= found
        if after.any():
            dist = distances_to_walls(xy[after], world_map)
            index = followed_wall(dist, np.ones(len(dist), dtype=bool))
            if index is not None and np.isfinite(dist[:, index]).all():
                d = dist[:, index]
                wall = world_map.wall_names[index]
                band = _fraction((d >= limits.min_range) & (d <= limits.max_range))
                within = _fraction((d >= limits.min_limit) & (d <= limits.max_limit))
                error = float(np.mean(np.abs(d - limits.target)))
                laps = laps_about(xy[after], wall_centroid(world_map, index))
                inside = (d >= limits.min_limit) & (d <= limits.max_limit)
                settled = settle_time(t[after], inside, success_threshold)
                kind = wall_kind_of(world_map, index, xy[after])
                if traj.heading is not None:
                    side = wall_side_of(world_map, index, xy[after], traj.heading[after])
    obstacle = is_obstacle(wall)
    success = (
        found is not None
        and collisions == 0
        and within is not None
        and within >= success_threshold
        and not obstacle
    )
    return EpisodeMetrics(
        found_wall_at=found,
        wall=wall,
        time_in_band=band,
        time_in_limits=within,
        mean_abs_error=error,
        tracking_losses=int(tracking_losses),
        laps=laps,
        distance_travelled=travelled,
        collisions=int(collisions),
        success=bool(success),
        wall_kind=kind,
        wall_side=side,
        on_obstacle=obstacle,
        settled_at=settled,
        as_asked=as_asked(follow, kind, side) if wall is not None else
        (None if follow == "any" else False),
    )


def _fraction(flags: np.ndarray) -> float:
    return float(np.count_nonzero(flags) / flags.size)


def summarize(episodes: Sequence[EpisodeMetrics]) -> dict:
    """Totals and medians over episodes; a median is over the episodes where the metric is
    defined (None if it is defined in none), success_rate None for no episodes."""
    episodes = list(episodes)
    count = len(episodes)

    def median(name: str) -> float | None:
        values = [getattr(e, name) for e in episodes if getattr(e, name) is not None]
        return float(np.median(values)) if values else None

    walls = Counter(e.wall for e in episodes if e.wall is not None)
    asked = [e.as_asked for e in episodes if e.as_asked is not None]
    return {
        "episodes": count,
        "success_rate": sum(e.success for e in episodes) / count if count else None,
        "collisions": sum(e.collisions for e in episodes),
        "median_found_wall_at": median("found_wall_at"),
        "median_time_in_band": median("time_in_band"),
        "median_time_in_limits": median("time_in_limits"),
        "median_mean_abs_error": median("mean_abs_error"),
        "tracking_losses": sum(e.tracking_losses for e in episodes),
        "median_laps": median("laps"),
        "median_distance_travelled": median("distance_travelled"),
        "walls": dict(sorted(walls.items())),
        "wall_kinds": dict(sorted(Counter(e.wall_kind for e in episodes
                                          if e.wall_kind is not None).items())),
        "on_obstacle": sum(e.on_obstacle for e in episodes),
        "median_settled_at": median("settled_at"),
        "never_settled": sum(e.settled_at is None for e in episodes),
        "as_asked_rate": sum(asked) / len(asked) if asked else None,
    }
