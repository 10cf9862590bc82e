"""A flood of hostile cmd_vel against a real server while a `wallsim robot` follows the wall:
COUNT puts (congestion control BLOCK: none dropped), a mix of 1 KB depth bombs, 5 KB
oversized payloads, malformed bytes and NaN commands. Prints the put rate, the real-time
factor over the flood (from P/clock), the follower's reading rate, and whether the server
counted every one of them (under its reason, or as ``overflow`` past 65,536 waiting).

    .venv/bin/python benchmarks/flood.py --count 200000
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import msgpack  # noqa: E402
import zenoh  # noqa: E402

from common import keys  # noqa: E402
from common.messages import Clock, RobotState, Twist, decode, encode  # noqa: E402
from support import Inbox, running_server, status, stop_process, wallsim  # noqa: E402

P, FOLLOWER = keys.DEFAULT_PREFIX, "follower"
BOMB = (b"\x83" + msgpack.packb("linear") + msgpack.packb(0.1) + msgpack.packb("angular")
        + msgpack.packb(0.0) + msgpack.packb("x") + b"\x91" * 991 + b"\xc0")
MIX = [(BOMB, "too_deep"), (msgpack.packb({"linear": 0, "angular": 0, "p": "x" * 5000}),
                            "too_large"),
       (b"\xff\x00garbage", "malformed"), (encode(Twist(math.nan, 0.0)), "non_finite")]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=200_000)
    args = parser.parse_args()
    logs = Path(tempfile.mkdtemp(prefix="wallsim-flood-"))
    with running_server(logs, "dd.yaml", realtime_factor=1.0) as (endpoint, server, session):
        states = Inbox(session, keys.state_key(P, FOLLOWER), RobotState)
        robot = wallsim("robot", "--id", FOLLOWER, "-e", endpoint, "--seed", "3",
                        log=logs / "robot.log")
        clocks, readings = [], []
        try:
            states.until(lambda s: s.mode == "following", timeout=60)
            before = status(session).rejected
            clock = session.declare_subscriber(keys.clock_key(P), lambda s: clocks.append(
                (time.monotonic(), decode(s.payload.to_bytes(), Clock).sim_time)))
            sonar = session.declare_subscriber(keys.sonar_key(P, FOLLOWER, "*"),
                                               lambda s: readings.append(time.monotonic()))
            publisher = session.declare_publisher(keys.cmd_vel_key(P, "victim"),
                                                  congestion_control=zenoh.CongestionControl.BLOCK)
            started = time.monotonic()
            for i in range(args.count):
                publisher.put(MIX[i % len(MIX)][0])
            sent = time.monotonic()
            expected = {reason: args.count // len(MIX) + (i < args.count % len(MIX))
                        for i, (_, reason) in enumerate(MIX)}
            deadline = time.monotonic() + 120
            while True:  # the server works through its queue: ask until it has counted all
                after = status(session).rejected
                counted = {r: after.get(r, 0) - before.get(r, 0) for r in expected}
                overflow = after.get("overflow", 0) - before.get("overflow", 0)
                if sum(counted.values()) + overflow >= args.count \
                        or time.monotonic() > deadline:
                    break
                time.sleep(0.2)
            done = time.monotonic()
            clock.undeclare()
            sonar.undeclare()
            window = [(t, s) for t, s in clocks if started <= t <= done]
            rtf = (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0])
            rate = len([t for t in readings if started <= t <= done]) / (done - started)
            _, state = states.until(lambda s: True, timeout=10)
            print(f"{args.count} hostile cmd_vel put in {sent - started:.1f} s "
                  f"({args.count / (sent - started):,.0f}/s), all counted after "
                  f"{done - started:.1f} s: {counted == expected} ({counted}, overflow "
                  f"{overflow}); real-time "
                  f"factor {rtf:.3f} meanwhile; follower readings {rate:.1f}/s; the follower "
                  f"is {state.mode}; server alive: {server.poll() is None}")
        finally:
            stop_process(robot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
