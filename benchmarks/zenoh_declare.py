"""What a Zenoh declaration costs as a session fills up: wall seconds per 1,000
declarations of one kind, in rounds, on one peer session (no other process). The server's
spawn reply no longer waits for a robot's publishers because of this (docs/deployment.md).

    .venv/bin/python benchmarks/zenoh_declare.py                    # publishers
    .venv/bin/python benchmarks/zenoh_declare.py --kind subscriber --rounds 5
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from common.session import make_config  # noqa: E402

KINDS = ("publisher", "subscriber", "queryable", "token", "keyexpr")


def declare(session: zenoh.Session, kind: str, key: str):
    if kind == "publisher":
        return session.declare_publisher(key)
    if kind == "subscriber":
        return session.declare_subscriber(key, lambda _: None)
    if kind == "queryable":
        return session.declare_queryable(key, lambda _: None)
    if kind == "token":
        return session.liveliness().declare_token(key)
    return session.declare_keyexpr(key)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kind", choices=KINDS, default="publisher")
    parser.add_argument("--rounds", type=int, default=8)
    args = parser.parse_args()
    session = zenoh.open(make_config("peer"))
    held, seconds = [], []
    try:
        for k in range(args.rounds):
            start = time.perf_counter()
            for i in range(1000):
                held.append(declare(session, args.kind, f"wallsim/robots/r{k}_{i}/sonars"))
            seconds.append(time.perf_counter() - start)
        print(f"{args.kind}: seconds per 1,000 declarations, round by round (1,000 more "
              f"entities each): " + ", ".join(f"{s:.3f}" for s in seconds))
    finally:
        for entity in held:
            undeclare = getattr(entity, "undeclare", None)
            if undeclare is not None:
                undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
