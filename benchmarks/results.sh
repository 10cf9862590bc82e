#!/usr/bin/env bash
# Regenerates docs/results/ and docs/results.md: the paper's table for each shipped map, its
# limitations, and the controller beyond the paper, side by side (benchmarks/results_md.py
# lists every run: `.venv/bin/python benchmarks/results_md.py --list`). In-process evals
# (same trajectories as over Zenoh, see tests/test_eval.py), --jobs 2 (JOBS=N to change).
# Names as arguments run only those: bash benchmarks/results.sh dd d_small
set -euo pipefail
cd "$(dirname "$0")/.."
exec .venv/bin/python benchmarks/results_md.py --run "$@"
