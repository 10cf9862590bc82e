"""Flags that several commands take, and the one check for each type of flag value.

Every number, prefix, id, endpoint and output path given on a command line goes through one
of the argparse types below, so a bad value is argparse's usage error: one line,
``error: wallsim CMD: argument --flag: expected ...``, exit 2, before anything starts.
Checks that need the parsed values (``region_from_args``) raise ``WallsimError(flag, ...)``,
which the CLI prints as one line and exit 2 too. The ranges are documented in each flag's
help and in docs/deployment.md ("What the server promises under hostile input").
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from common import keys
from common.errors import WallsimError
from common.messages import Region
from common.processes import PROJECT_ROOT
from common.wire import echo

SEED_MAX = 2**63 - 1          # seeds are in [0, 2^63)
MAX_COORDINATE = 1e6          # m: a start region's limits on the command line
MAX_ENDPOINT = 1024           # characters in a Zenoh endpoint
PATH_MAX, NAME_MAX = 4096, 255  # bytes in a path, and in each of its names (Linux)


def _show(value: str) -> str:
    return echo(value, 40)


def number(lo: float, hi: float, *, lo_open: bool = False, zero: bool = False,
           unit: str = ""):
    """An argparse type: a finite float in [lo, hi] (or (lo, hi] with ``lo_open``), or 0
    with ``zero`` (a switch-off value below a meaningful least one)."""
    span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]{' ' + unit if unit else ''}"
    if zero:
        span = f"0 or {span}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and ((value > lo if lo_open else value >= lo)
                                          or (zero and value == 0)) and value <= hi):
            raise argparse.ArgumentTypeError(f"expected a number in {span}, got {_show(text)}")
        return value

    parse.__name__ = "number"
    return parse


def integer(lo: int, hi: int):
    """An argparse type: an integer in [lo, hi] (decimal digits, an optional sign)."""
    def parse(text: str) -> int:
        stripped = text.strip()
        digits = stripped[1:] if stripped[:1] in "+-" else stripped
        value = int(stripped) if digits.isdigit() and len(digits) <= 30 else None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got "
                                             f"{_show(text)}")
        return value

    parse.__name__ = "integer"
    return parse


seed = integer(0, SEED_MAX)
coordinate = number(-MAX_COORDINATE, MAX_COORDINATE, unit="m")


def prefix(text: str) -> str:
    """An argparse type: a key prefix (see keys.valid_prefix)."""
    if not keys.valid_prefix(text):
        raise argparse.ArgumentTypeError(
            f"expected a key prefix of chunks of letters, digits, '_', '-', '.' joined by "
            f"'/' (no wildcards, no '$', at most {keys.MAX_PREFIX} characters), got "
            f"{_show(text)}")
    return text


def robot_id(text: str) -> str:
    """An argparse type: a robot id (see keys.valid_robot_id)."""
    if not keys.valid_robot_id(text):
        raise argparse.ArgumentTypeError(
            f"expected a robot id (1 to 64 of letters, digits, '_', '-', '.', not starting "
            f"with '.' or '-', not spawn/delete/move), got {_show(text)}")
    return text


def endpoint(text: str) -> str:
    """An argparse type: a Zenoh endpoint's shape, ``PROTOCOL/ADDRESS`` (Zenoh checks the
    rest when the session opens, and a refusal there is one line too)."""
    proto, sep, address = text.partition("/")
    if (not sep or not address or not proto.replace("-", "").isalnum()
            or not proto.isascii() or len(text) > MAX_ENDPOINT
            or not text.isprintable() or any(c.isspace() for c in text)):
        raise argparse.ArgumentTypeError(f"expected a Zenoh endpoint PROTOCOL/ADDRESS such as "
                                         f"tcp/127.0.0.1:7447, got {_show(text)}")
    return text


def _path_fits(text: str) -> bool:
    """Non-empty, no NUL, and within the system's limits on a path and on each name."""
    try:
        encoded = os.fsencode(text)
    except UnicodeError:
        return False
    return (0 < len(encoded) <= PATH_MAX and b"\0" not in encoded
            and all(len(part) <= NAME_MAX for part in encoded.split(b"/")))


def input_file(text: str) -> str:
    """An argparse type: a path to read (its contents are checked by whoever reads it)."""
    if not _path_fits(text):
        raise argparse.ArgumentTypeError(f"expected a file name, got {_show(text)}")
    return text


def output_file(text: str) -> str:
    """An argparse type: a file to write, whose folder exists (checked before the run, not
    after it)."""
    path = Path(text)
    if not _path_fits(text) or text.endswith("/") or path.is_dir():
        raise argparse.ArgumentTypeError(f"expected a file name to write, got {_show(text)}")
    if not path.resolve().parent.is_dir():
        raise argparse.ArgumentTypeError(f"no folder {_show(str(path.parent))} to write "
                                         f"{_show(path.name)} in")
    return text


def make_folder(flag: str, path: str) -> None:
    """Make the folder a flag names (and its parents), or say why not in one line."""
    try:
        Path(path).mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as exc:
        raise WallsimError(flag, f"cannot make the folder: "
                           f"{getattr(exc, 'strerror', None) or exc}") from None


def add_region_arguments(parser) -> None:
    """``--x-range MIN MAX --y-range MIN MAX``: a start region (the paper's X/Y limits)."""
    parser.add_argument("--x-range", nargs=2, type=coordinate, default=None,
                        metavar=("MIN", "MAX"), help="start x limits in metres (with "
                        f"--y-range), each in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}]")
    parser.add_argument("--y-range", nargs=2, type=coordinate, default=None,
                        metavar=("MIN", "MAX"), help="start y limits in metres (with --x-range)")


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
    try:
        if given.exists() or given.is_absolute():
            return given
        shipped = PROJECT_ROOT / given
        return shipped if shipped.exists() else given
    except (OSError, ValueError):  # a name too long, or with a NUL: load_map says so
        return given
