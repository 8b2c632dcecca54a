#!/bin/sh
# The endurance lap (Thunderhill, the block-30 rival) with and without the lane toll, on this machine (README.txt).
set -e
D=docs/results/experiments/lane_toll/endurance
mkdir -p $D
for m in game neural_nod; do
  for t in off on; do
    f=""; [ $t = on ] && f="--lane-toll"
    [ -f $D/${m}_$t.json ] || .venv/bin/nnod-endurance --track thunderhill --method $m $f --json $D/${m}_$t.json > $D/${m}_$t.log 2>&1
  done
done
