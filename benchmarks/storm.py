"""A storm of world changes against a real server: COUNT spawn queries fired at once while a
`wallsim robot` follows the wall, then COUNT deletes. Prints, for each storm, the replies'
latencies (p50, p99, last), the real-time factor over the storm (from P/clock), the
follower's readings (rate and largest gap) and how long a status query sent right after the
storm waited. The storm is tests/test_storm.py's; there only events are asserted.

    .venv/bin/python benchmarks/storm.py                 # 2000 default robots
    .venv/bin/python benchmarks/storm.py --bare          # bodies without sonars
    .venv/bin/python benchmarks/storm.py --described     # each spawn carries the default
                                                         # description in full
    .venv/bin/python benchmarks/storm.py --shared-key    # P/robots/spawn, ids in the payload
    .venv/bin/python benchmarks/storm.py --count 500

The machine is shared and noisy: read the figures as orders of magnitude.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from common import keys  # noqa: E402
from common.description import load_description  # noqa: E402
from common.messages import RobotDescription, RobotState, SpawnRequest, encode  # noqa: E402
from support import Inbox, running_server, stop_process, wallsim  # noqa: E402
from test_storm import FOLLOWER, P, deletes, report, run_storm, spawns  # noqa: E402


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def storm_spawns(args) -> list[tuple[str, bytes]]:
    """The storm's spawn queries: test_storm's, or with the description in full, or on the
    shared key."""
    if not (args.described or args.shared_key):
        return spawns(args.count, args.bare)
    description = (RobotDescription(name="bare") if args.bare
                   else load_description() if args.described else None)
    if args.shared_key:
        return [(keys.spawn_key(P), encode(SpawnRequest(id=f"storm{i}",
                                                        description=description)))
                for i in range(args.count)]
    body = encode(SpawnRequest(description=description))
    return [(keys.robot_spawn_key(P, f"storm{i}"), body) for i in range(args.count)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2000)
    kind = parser.add_mutually_exclusive_group()
    kind.add_argument("--bare", action="store_true", help="storm bodies have no sonars")
    kind.add_argument("--described", action="store_true",
                      help="each spawn carries the default description in full")
    parser.add_argument("--shared-key", action="store_true",
                        help="spawn on P/robots/spawn with the id in the payload")
    parser.add_argument("--realtime-factor", type=float, default=1.0)
    args = parser.parse_args()
    logs = Path(tempfile.mkdtemp(prefix="wallsim-storm-"))
    with running_server(logs, "dd.yaml", "--orphan-grace", "0", "--ghost-robots",
                        realtime_factor=args.realtime_factor) as (endpoint, server, session):
        states = Inbox(session, keys.state_key(P, FOLLOWER), RobotState)
        robot = wallsim("robot", "--id", FOLLOWER, "-e", endpoint, "--seed", "3",
                        log=logs / "robot.log")
        try:
            states.until(lambda s: s.mode == "following", timeout=60)
            print(f"server RSS before: {rss_kib(server.pid) / 1024:.1f} MiB")
            for name, requests in (("spawn", storm_spawns(args)),
                                   ("delete", deletes(args.count))):
                storm = run_storm(session, requests, FOLLOWER, timeout=600)
                what = ("bare" if args.bare else "described" if args.described else "default")
                where = ", shared key" if args.shared_key and name == "spawn" else ""
                print(f"{name} storm ({what} robots{where}, rtf "
                      f"{args.realtime_factor:g}): {report(storm)}", flush=True)
                print(f"server RSS after the {name}s: {rss_kib(server.pid) / 1024:.1f} MiB")
        finally:
            stop_process(robot)
    print(f"logs in {logs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
