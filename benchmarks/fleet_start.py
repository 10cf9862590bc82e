"""How long one fleet process takes to start N robots: a `wallsim server` at real time on
`maps/field.yaml` and one `wallsim robot --count N`; prints when every body was made
(`P/server/status` lists them all) and when the server had sent every robot its first
sonar scan (its log line "first sonar scan of ... sent"), both from the fleet's start.

    .venv/bin/python benchmarks/fleet_start.py 1000
    .venv/bin/python benchmarks/fleet_start.py 500 1000 2000

The machine is shared and noisy: read the figures as orders of magnitude.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from support import running_server, status, stop_process, wallsim  # noqa: E402

TIMEOUT = 300.0  # wall s for every robot's first scan


def start(count: int) -> tuple[float, float | None]:
    logs = Path(tempfile.mkdtemp(prefix="wallsim-fleet-start-"))
    with running_server(logs, "field.yaml") as (endpoint, _, session):
        started = time.monotonic()
        fleet = wallsim("robot", "--count", str(count), "-e", endpoint, "--id-prefix", "f_",
                        log=logs / "fleet.log")
        try:
            while len(status(session).robots) < count:  # a status poll: nothing to await
                time.sleep(0.1)
            made = time.monotonic() - started
            while time.monotonic() - started < TIMEOUT:
                text = (logs / "server.log").read_text(encoding="utf-8", errors="replace")
                if text.count("first sonar scan of f_") >= count:
                    return made, time.monotonic() - started
                time.sleep(0.2)  # the log grows: poll it
            return made, None
        finally:
            stop_process(fleet)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("counts", type=int, nargs="*", default=[1000])
    args = parser.parse_args()
    for count in args.counts:
        made, scanned = start(count)
        print(f"{count} robots in one fleet: every body made {made:.1f} s after the fleet "
              f"started; every first scan sent "
              + (f"{scanned:.1f} s after" if scanned is not None else
                 f"not within {TIMEOUT:g} s"), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
