"""Every Zenoh key expression of the protocol, built in one place.

``prefix`` (default ``wallsim``) lets several simulations share one Zenoh network.
"""

from __future__ import annotations

import re

DEFAULT_PREFIX = "wallsim"

# Robot ids become one key chunk: no '/', no wildcards, no '$'; and not a queryable's name.
_ID_PATTERN = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,63}$")
RESERVED_IDS = frozenset({"spawn", "delete", "move"})
# A prefix is one or more such chunks joined by '/': no empty chunk, no wildcard, no '$'.
_PREFIX_PATTERN = re.compile(r"^[A-Za-z0-9_.\-]+(?:/[A-Za-z0-9_.\-]+)*$")
MAX_PREFIX = 200
# The world-changing requests that also have a key per robot (P/robots/<id>/<request>).
ROBOT_REQUESTS = ("spawn", "delete", "move")


def valid_robot_id(robot_id: str) -> bool:
    return (isinstance(robot_id, str) and bool(_ID_PATTERN.fullmatch(robot_id))
            and robot_id not in RESERVED_IDS)


def valid_prefix(prefix: str) -> bool:
    return (isinstance(prefix, str) and len(prefix) <= MAX_PREFIX
            and bool(_PREFIX_PATTERN.fullmatch(prefix)))


def map_key(prefix: str) -> str:
    return f"{prefix}/map"


def clock_key(prefix: str) -> str:
    return f"{prefix}/clock"


def status_key(prefix: str) -> str:
    return f"{prefix}/server/status"


def reset_key(prefix: str) -> str:
    return f"{prefix}/server/reset"


def stats_key(prefix: str) -> str:
    """Queryable: the server's loop counters and command latencies (``ServerStats``)."""
    return f"{prefix}/server/stats"


def spawn_key(prefix: str) -> str:
    return f"{prefix}/robots/spawn"


def delete_key(prefix: str) -> str:
    return f"{prefix}/robots/delete"


def move_key(prefix: str) -> str:
    return f"{prefix}/robots/move"


def robot_spawn_key(prefix: str, robot_id: str) -> str:
    """Spawn the body ``robot_id`` (an ACL can allow each robot its own key)."""
    return f"{robot_key(prefix, robot_id)}/spawn"


def robot_delete_key(prefix: str, robot_id: str) -> str:
    return f"{robot_key(prefix, robot_id)}/delete"


def robot_move_key(prefix: str, robot_id: str) -> str:
    return f"{robot_key(prefix, robot_id)}/move"


def robot_key(prefix: str, robot_id: str) -> str:
    return f"{prefix}/robots/{robot_id}"


def cmd_vel_key(prefix: str, robot_id: str) -> str:
    return f"{robot_key(prefix, robot_id)}/cmd_vel"


def odom_key(prefix: str, robot_id: str) -> str:
    return f"{robot_key(prefix, robot_id)}/odom"


def collision_key(prefix: str, robot_id: str) -> str:
    return f"{robot_key(prefix, robot_id)}/collision"


def state_key(prefix: str, robot_id: str) -> str:
    return f"{robot_key(prefix, robot_id)}/state"


def description_key(prefix: str, robot_id: str) -> str:
    """Queryable: the robot's description (footprint, sensor mounts), for viewers."""
    return f"{robot_key(prefix, robot_id)}/description"


def faults_key(prefix: str, robot_id: str) -> str:
    """Queryable: the robot's sensor faults, read, set and cleared at run time."""
    return f"{robot_key(prefix, robot_id)}/faults"


def sonar_key(prefix: str, robot_id: str, sensor: str) -> str:
    return f"{robot_key(prefix, robot_id)}/sonar/{sensor}"


def sonars_key(prefix: str, robot_id: str) -> str:
    """Every sonar reading of one robot's sensor tick in one message (``SonarScan``)."""
    return f"{robot_key(prefix, robot_id)}/sonars"


def scan_key(prefix: str, robot_id: str, laser: str) -> str:
    """One laser's scans (``LaserScan``)."""
    return f"{robot_key(prefix, robot_id)}/scan/{laser}"


def alive_key(prefix: str, robot_id: str) -> str:
    return f"{prefix}/alive/robots/{robot_id}"


# Wildcards for nodes that listen to every robot.
def any_robot(prefix: str, leaf: str) -> str:
    """``P/robots/*/<leaf>``, e.g. leaf ``cmd_vel`` or ``sonar/*``."""
    return f"{prefix}/robots/*/{leaf}"


def fleet_commands_key(prefix: str, fleet: str) -> str:
    """``P/fleets/<fleet>/commands``: a CommandBatch from one fleet client."""
    return f"{prefix}/fleets/{fleet}/commands"


def any_fleet_commands(prefix: str) -> str:
    return f"{prefix}/fleets/*/commands"


def any_alive(prefix: str) -> str:
    return f"{prefix}/alive/robots/*"


def request_id_of(key: str, prefix: str, request: str) -> str | None:
    """The id in the exact key ``P/robots/<id>/<request>`` (a valid id), else None."""
    head, tail = f"{prefix}/robots/", f"/{request}"
    if not (key.startswith(head) and key.endswith(tail)):
        return None
    robot_id = key[len(head):len(key) - len(tail)]
    return robot_id if valid_robot_id(robot_id) else None


def robot_id_of(key: str, prefix: str) -> str | None:
    """The robot id in ``P/robots/<id>/...`` or ``P/alive/robots/<id>``, else None."""
    for head in (f"{prefix}/robots/", f"{prefix}/alive/robots/"):
        if key.startswith(head):
            return key[len(head):].split("/", 1)[0] or None
    return None
