#!/bin/sh
# The lane toll (costs.racing_cost's toll, `nnod-eval --lane-toll`) on fresh dev trials, paired against the game
# without it (README.txt here: the rule written down before these runs). Every planner of a race gets the same flag.
# Resumable (nnod-eval's .partial files). Run from the repository root: sh docs/results/experiments/lane_toll/dev13.sh
set -e
D=docs/results/experiments/lane_toll/dev13
mkdir -p $D
E=".venv/bin/nnod-eval --no-progress --batch 10 --seed 13"
for t in off on; do
  f=""; [ $t = on ] && f="--lane-toll"
  $E --setting id --methods game,expert,neural_nod,mlp_ig --trials 50 --duration 20 $f --json $D/id50_$t.json > $D/id50_$t.log 2>&1
  $E --setting id --start settled --track thunderhill --methods game,expert,neural_nod --trials 30 --duration 30 $f \
     --json $D/settled_thunderhill30_$t.json > $D/settled_thunderhill30_$t.log 2>&1
done
