"""What a map may cost to load: pixels, segments, segments per wall, YAML nodes.

Each limit is checked before the work it bounds (the image header before decoding, an
arc's piece count before its points exist, YAML nodes while parsing), so a file over a
limit is refused at once with a one-line error naming the limit and how to raise it.
The defaults are far above the maps wallsim is meant for; raise them with the
``WALLSIM_MAP_LIMITS`` environment variable (every command that loads a map reads it),
e.g. ``WALLSIM_MAP_LIMITS="pixels=64000000,segments=2000000"``, or with the flags of
``wallsim map check`` (``--max-pixels`` ...).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace

from common.errors import WallsimError

ENVIRONMENT = "WALLSIM_MAP_LIMITS"


@dataclass(frozen=True)
class MapLimits:
    pixels: int = 25_000_000  # image width x height (5,000 x 5,000 px)
    segments: int = 1_000_000  # wall segments in the whole map
    wall_segments: int = 100_000  # segments of one vector wall (an arc's pieces)
    yaml_nodes: int = 1_000_000  # YAML nodes once anchors/aliases are expanded

    @classmethod
    def from_environment(cls, environ=os.environ) -> MapLimits:
        text = environ.get(ENVIRONMENT, "").strip()
        limits = cls()
        if not text:
            return limits
        known = [f.name for f in fields(cls)]
        for item in text.split(","):
            name, sep, value = item.partition("=")
            name = name.strip()
            if name not in known or not sep:
                raise WallsimError(ENVIRONMENT, f"expected NAME=N,... with NAME one of "
                                   f"{', '.join(known)}, got {item.strip()!r}")
            limits = replace(limits, **{name: _count(f"{ENVIRONMENT}: {name}", value)})
        return limits

    def raised(self, **values: int | None) -> MapLimits:
        """These limits with the given ones replaced (None: unchanged)."""
        given = {k: v for k, v in values.items() if v is not None}
        for name, value in given.items():
            if value < 1:
                raise WallsimError(_flag(name), f"expected a positive integer, got {value}")
        return replace(self, **given)


def _count(where: str, value: str) -> int:
    try:
        number = int(value.strip().replace("_", ""))
    except ValueError:
        raise WallsimError(where, f"expected a positive integer, got {value.strip()!r}") \
            from None
    if number < 1:
        raise WallsimError(where, f"expected a positive integer, got {number}")
    return number


def _flag(name: str) -> str:
    return "--max-" + name.replace("_", "-")


def over_limit(name: str, what: str, limit: int) -> str:
    """The words of an error for a map over limit ``name``."""
    return (f"{what}, over the limit of {limit:,} {name.replace('_', ' ')} "
            f"(raise it: {_flag(name)} N, or {ENVIRONMENT}={name}=N)")
