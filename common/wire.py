"""Decoding limits at the boundary, and echoes of input cut short.

Every payload a node receives goes through ``decode(data, kind, limits)``: first its size,
then a cheap iterative scan of the raw MessagePack that counts nesting depth and container
lengths, and only then msgspec. So a 1 KB payload of 991 nested arrays never reaches a
recursive decoder, and a huge array is refused before anything is allocated for it. A
payload over a limit raises ``PayloadRefused`` whose ``reason`` (``too_large``,
``too_deep``, ``too_long``) is the counter it goes under; one that is merely malformed
raises msgspec's ``DecodeError`` as before.

The limits are documented in docs/protocol.md ("Decoding limits"); the server's sizes can be
changed with ``wallsim server --max-payload``.
"""

from __future__ import annotations

from dataclasses import dataclass

from common import messages

MAX_DEPTH = 16        # nested arrays/maps: the deepest message (a spawn request) needs 5
ECHO_CHARS = 100      # input echoed in an error reply or a log line is cut to this


class PayloadRefused(ValueError):
    """A payload over a decoding limit; ``reason`` names the counter."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Limits:
    """What one key accepts: bytes in all, nesting depth, items in any one array or map."""

    max_bytes: int
    max_depth: int = MAX_DEPTH
    max_length: int = 256


KIB = 1024
MIB = 1024 * KIB

# What the server accepts, by key (its last chunk). ``--max-payload`` changes the sizes.
SERVER_LIMITS: dict[str, Limits] = {
    "cmd_vel": Limits(4 * KIB),
    "commands": Limits(1 * MIB, max_length=10_000),  # a fleet's batch: up to 10,000 robots
    "spawn": Limits(64 * KIB, max_length=1024),
    "delete": Limits(4 * KIB),
    "move": Limits(4 * KIB),
    "reset": Limits(4 * KIB),
    "map": Limits(4 * KIB),           # these three take no payload: it is ignored, but
    "status": Limits(4 * KIB),        # it is still held to a size
    "stats": Limits(4 * KIB),
    "description": Limits(4 * KIB),
    "faults": Limits(4 * KIB, max_length=64),  # at most 64 faults in one request
}

# What the robot client and the viewer accept from the server, by message type.
CLIENT_LIMITS: dict[type, Limits] = {
    messages.Range: Limits(4 * KIB),
    messages.SonarScan: Limits(16 * KIB, max_length=64),  # at most 64 sensors a robot
    messages.LaserScan: Limits(32 * KIB, max_length=messages.MAX_LASER_RAYS),  # 9 B a ray
    messages.Odometry: Limits(4 * KIB),
    messages.Collision: Limits(4 * KIB),
    messages.Clock: Limits(4 * KIB),
    messages.RobotState: Limits(4 * KIB),
    messages.Spawned: Limits(4 * KIB),
    messages.DeleteRequest: Limits(4 * KIB),
    messages.Error: Limits(4 * KIB),
    messages.RobotDescription: Limits(64 * KIB, max_length=1024),
    # a status lists every robot and a map every wall: big worlds are big
    messages.ServerStatus: Limits(16 * MIB, max_length=1_000_000),
    messages.ServerStats: Limits(64 * KIB),
    messages.MapInfo: Limits(64 * MIB, max_length=4_000_000),
}


def decode(data: bytes, kind: type, limits: Limits):
    """``check`` then decode and validate: raises PayloadRefused or msgspec.DecodeError."""
    check(data, limits)
    try:
        return messages.decode(data, kind)
    except RecursionError:  # cannot happen after the scan; kept as a second line
        raise PayloadRefused("too_deep", "nested too deeply") from None


def client_decode(data: bytes, kind: type):
    """``decode`` with the client's limits for that message type."""
    return decode(data, kind, CLIENT_LIMITS[kind])


def check(data: bytes, limits: Limits) -> None:
    """Refuse a payload over its size, depth or length limit (PayloadRefused)."""
    if len(data) > limits.max_bytes:
        raise PayloadRefused("too_large", f"payload of {len(data)} bytes, more than "
                             f"{limits.max_bytes}")
    _scan(data, limits.max_depth, limits.max_length)


# MessagePack headers: bytes to skip after the header byte for fixed-size scalars (floats,
# ints, fixext), or None for the kinds the scanner reads (containers, strings, bin, ext).
_FIXED: list[int | None] = [None] * 256
for _b in (*range(0x00, 0x80), *range(0xE0, 0x100), 0xC0, 0xC2, 0xC3):
    _FIXED[_b] = 0                                   # fixints, nil, false, true
for _b, _size in ((0xCA, 4), (0xCB, 8), (0xCC, 1), (0xCD, 2), (0xCE, 4), (0xCF, 8),
                  (0xD0, 1), (0xD1, 2), (0xD2, 4), (0xD3, 8),
                  (0xD4, 2), (0xD5, 3), (0xD6, 5), (0xD7, 9), (0xD8, 17)):
    _FIXED[_b] = _size                               # floats, ints, fixext (type + data)
for _b in range(0xA0, 0xC0):
    _FIXED[_b] = _b & 0x1F                           # fixstr
# variable-size kinds: header byte -> (bytes of the length, extra bytes after it)
_SIZED = {0xC4: (1, 0), 0xC5: (2, 0), 0xC6: (4, 0),  # bin
          0xC7: (1, 1), 0xC8: (2, 1), 0xC9: (4, 1),  # ext (its type byte)
          0xD9: (1, 0), 0xDA: (2, 0), 0xDB: (4, 0)}  # str
# containers: header byte -> (bytes of the count, items per count)
_CONTAINERS = {0xDC: (2, 1), 0xDD: (4, 1), 0xDE: (2, 2), 0xDF: (4, 2)}


def _scan(data: bytes, max_depth: int, max_length: int) -> None:
    """Walk the first MessagePack object without building it: one loop, no recursion.

    Stops quietly at anything malformed (truncated, 0xc1): msgspec then says what is wrong.
    """
    end = len(data)
    fixed, sized, containers = _FIXED, _SIZED, _CONTAINERS
    from_bytes = int.from_bytes
    stack: list[int] = []  # items left in each enclosing container
    left = 1               # items left at the current level (the top: one object)
    i = 0
    container = False
    while i < end:
        b = data[i]
        i += 1
        skip = fixed[b]
        if skip is not None:
            i += skip
        elif 0x80 <= b <= 0x9F:                       # fixmap, fixarray
            length = b & 0x0F
            count = length * (2 if b < 0x90 else 1)
            container = True
        elif b in containers:
            width, per = containers[b]
            if i + width > end:
                return
            length = from_bytes(data[i:i + width], "big")
            count = length * per
            i += width
            container = True
        elif b in sized:
            width, extra = sized[b]
            if i + width > end:
                return
            i += width + extra + from_bytes(data[i:i + width], "big")
        else:                                         # 0xc1: never used; msgspec refuses it
            return
        left -= 1
        if container:  # an array or map (even an empty one) one level below this one
            container = False
            if len(stack) >= max_depth:
                raise PayloadRefused("too_deep", f"nested more than {max_depth} deep")
            if length > max_length:
                raise PayloadRefused("too_long", f"an array or map of {length} items, more "
                                     f"than {max_length}")
            if count:
                stack.append(left)
                left = count
                continue
        while left == 0:
            if not stack:
                return
            left = stack.pop()


def echo(value, limit: int = ECHO_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters: what error replies and logs may repeat."""
    if isinstance(value, (str, bytes)) and len(value) > limit:  # no repr of 10 MB
        return f"{value[:limit]!r}... ({len(value)} chars)"
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} chars)"


def clip(text: str, limit: int = 3 * ECHO_CHARS) -> str:
    """A whole message (which may quote input) cut to ``limit`` characters."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} chars)"


__all__ = ["Limits", "PayloadRefused", "SERVER_LIMITS", "CLIENT_LIMITS", "MAX_DEPTH",
           "decode", "client_decode", "check", "echo", "clip"]
