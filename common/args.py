"""Flags that several commands take, and the checks every number from a flag goes through.

Each check raises ``WallsimError(flag, ...)``, which the CLI prints as one line and exit 2.
"""

from __future__ import annotations

import math
from pathlib import Path

from common.errors import WallsimError
from common.messages import Region
from common.processes import PROJECT_ROOT


def add_region_arguments(parser) -> None:
    """``--x-range MIN MAX --y-range MIN MAX``: a start region (the paper's X/Y limits)."""
    parser.add_argument("--x-range", nargs=2, type=float, default=None, metavar=("MIN", "MAX"),
                        help="start x limits in metres (with --y-range)")
    parser.add_argument("--y-range", nargs=2, type=float, default=None, metavar=("MIN", "MAX"),
                        help="start y limits in metres (with --x-range)")


def region_from_args(args) -> Region | None:
    if args.x_range is None and args.y_range is None:
        return None
    if args.x_range is None or args.y_range is None:
        raise WallsimError("--x-range/--y-range", "give both X and Y limits, or neither")
    for flag, (lo, hi) in (("--x-range", args.x_range), ("--y-range", args.y_range)):
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise WallsimError(flag, f"expected finite MIN <= MAX, got {lo} {hi}")
    return Region(tuple(args.x_range), tuple(args.y_range))


def check_positive(value: float, flag: str, allow_zero: bool = False) -> float:
    """A finite number > 0 (>= 0 with ``allow_zero``), or a one-line error naming the flag."""
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise WallsimError(flag, f"expected a {'non-negative' if allow_zero else 'positive'} "
                           f"number, got {value}")
    return value


def resolve_map(path: str) -> Path:
    """A map path as given, or relative to the project (so the default works anywhere)."""
    given = Path(path)
    if given.exists() or given.is_absolute():
        return given
    shipped = PROJECT_ROOT / given
    return shipped if shipped.exists() else given
