"""What the ROS 2 face costs: sonar readings a server publishes per wall second, flat out
(``--realtime-factor 0``), with ``--ros2`` off, on with nobody listening, and on with a
ROS-format listener subscribed to every topic (the face encodes only what is listened to).
The three runs alternate, ``--repeats`` times each, and the medians are compared.

    .venv/bin/python benchmarks/ros2_cost.py --robots 50 --seconds 8 --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common import keys  # noqa: E402
from common.messages import Clock, decode  # noqa: E402
from common.processes import free_endpoint, start_wallsim, stop  # noqa: E402
from common.session import make_config, open_session, wait_for_status  # noqa: E402

MAP = Path(__file__).resolve().parent.parent / "maps" / "dd.yaml"


def readings_per_second(robots: int, seconds: float, ros2: bool, listen: bool) -> float:
    endpoint = free_endpoint()
    argv = ["server", "--map", str(MAP), "-l", endpoint, "--realtime-factor", "0",
            "--cmd-timeout", "0"]
    argv += [flag for i in range(robots) for flag in ("--spawn", f"r{i}")]
    if ros2:
        argv.append("--ros2")
    server = start_wallsim(argv)
    session = None
    try:
        session = open_session(make_config("client", connect=[endpoint]), retry_for=30)
        wait_for_status(session, timeout=60)
        if listen:  # any subscriber on the ROS keys makes the face encode and send
            listener = session.declare_subscriber("0/**", lambda sample: None)
        clocks: list[tuple[float, float]] = []
        lock = threading.Lock()

        def on_clock(sample):
            with lock:
                clocks.append((time.monotonic(), decode(sample.payload.to_bytes(), Clock).sim_time))

        clock = session.declare_subscriber(keys.clock_key(keys.DEFAULT_PREFIX), on_clock)
        time.sleep(seconds + 1.0)  # a benchmark's measuring window, not a wait for an event
        clock.undeclare()
        if listen:
            listener.undeclare()
        with lock:
            window = [(w, s) for w, s in clocks if w >= clocks[0][0] + 1.0]  # skip warm-up
        (w0, s0), (w1, s1) = window[0], window[-1]
        sonars = 2
        return (s1 - s0) / (w1 - w0) * robots * sonars * 10.0  # 10 Hz sonars
    finally:
        if session is not None:
            session.close()
        stop(server)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cases = {"off": (False, False), "on, nobody listening": (True, False),
             "on, a ROS listener on every topic": (True, True)}
    rates: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeats):
        for name, (ros2, listen) in cases.items():
            rates[name].append(readings_per_second(args.robots, args.seconds, ros2, listen))
    base = statistics.median(rates["off"])
    print(f"| --ros2 ({args.robots} robots, flat out) | sonar readings per wall second "
          f"(median of {args.repeats}) | vs off |")
    print("|---|---|---|")
    for name, values in rates.items():
        median = statistics.median(values)
        print(f"| {name} | {median:,.0f} | {median / base:.2f} |")


if __name__ == "__main__":
    main()
