#!/usr/bin/env bash
# Regenerates docs/results/: the paper's table for each shipped map, and its limitations.
# 100 episodes of 600 simulated seconds from random starts, in-process (same trajectories
# as over Zenoh, see tests/test_eval.py). Takes a few minutes per map with --jobs 2.
set -euo pipefail
cd "$(dirname "$0")/.."
W=.venv/bin/wallsim
OUT=docs/results
JOBS=${JOBS:-2}
for map in d dd d_image dd_image; do
  $W eval --map maps/$map.yaml --episodes 100 --duration 600 --seed 1 --jobs "$JOBS" --quiet \
    --json $OUT/$map.json --plot $OUT/$map.png > $OUT/$map.txt
done
# Limitation 1: a small inner D, robots starting beside it
$W eval --map maps/d_small.yaml --episodes 100 --duration 600 --seed 1 --jobs "$JOBS" --quiet \
  --x-range 4.8 5.4 --y-range 8.5 11.5 --json $OUT/d_small.json --plot $OUT/d_small.png \
  > $OUT/d_small.txt
# Limitation 2: the left sonar stops answering 30 s into each episode
$W eval --map maps/dd.yaml --episodes 100 --duration 600 --seed 1 --jobs "$JOBS" --quiet \
  --fault left:silent@30 --json $OUT/dd_silent_left.json --plot $OUT/dd_silent_left.png \
  > $OUT/dd_silent_left.txt
# Beyond the paper: the same D map with the guard layer (the untracked sonar may stop a bump)
$W eval --map maps/d.yaml --episodes 100 --duration 600 --seed 1 --jobs "$JOBS" --quiet \
  --params robot/params/wall_follower_guarded.yaml --json $OUT/d_guarded.json \
  --plot $OUT/d_guarded.png > $OUT/d_guarded.txt
$W eval --map maps/dd.yaml --episodes 100 --duration 600 --seed 1 --jobs "$JOBS" --quiet \
  --params robot/params/wall_follower_guarded.yaml --json $OUT/dd_guarded.json \
  --plot $OUT/dd_guarded.png > $OUT/dd_guarded.txt
