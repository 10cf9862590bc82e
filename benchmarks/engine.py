"""The engine bench (lab/bench_engine.py), as a script: the same as ``wallsim bench engine``.

    .venv/bin/python benchmarks/engine.py [--json OUT] [--quick]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lab import bench_engine  # noqa: E402

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=bench_engine.__doc__.splitlines()[0])
    bench_engine.add_arguments(parser)
    sys.exit(bench_engine.run(parser.parse_args()))
