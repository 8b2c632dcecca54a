#!/bin/bash
# The smooth lateral-acceleration term (costs.CostParams.alat_dev) on the 20 validation races of
# seed 7 (not the evaluation's seed 0), 20 s, the shipped checkpoints: off (the default), on for
# every planner, on for the ego's planners only, on for the rival's only. Results beside this
# script (alat_dev_val20_<w>.json); summary in alat_dev.txt.
set -e
cd "$(dirname "$0")/../../.."
for w in 0 1 1,0 0,1; do
  nnod-eval --setting id --methods game,expert,neural_nod,mlp_ig --trials 20 --batch 10 --duration 20 --seed 7 \
    --no-progress --alat-dev "$w" --json "docs/results/experiments/alat_dev_val20_${w/,/_}.json"
done
