#!/bin/sh
# Diagnostic after dev13.sh (not part of its rule): the toll for the ego's planners only (the game ego, the expert),
# the rival without it, on the same trials. Run from the repository root.
set -e
D=docs/results/experiments/lane_toll/dev13
E=".venv/bin/nnod-eval --no-progress --batch 10 --seed 13 --lane-toll ego"
$E --setting id --methods game,expert --trials 50 --duration 20 --json $D/id50_ego.json > $D/id50_ego.log 2>&1
$E --setting id --start settled --track thunderhill --methods game,expert --trials 30 --duration 30 \
   --json $D/settled_thunderhill30_ego.json > $D/settled_thunderhill30_ego.log 2>&1
