#!/bin/sh
# Choosing the ego's stall stop K on fresh dev races (trial seed 12, never raced before; the
# tables use seeds 0 and 1, the first look used 11), id and ood, 50 trials each, the shipped
# checkpoints. Rule fixed before the runs (README.txt, "Stop 37"). Resumable: nnod-eval keeps
# OUT.json.partial after every batch.
set -e
cd "$(dirname "$0")/../../../.."
for K in 0 1 2 3; do for S in id ood; do
  out=docs/results/experiments/stall_stop/dev12/${S}_ss$K.json
  [ -f "$out" ] || .venv/bin/nnod-eval --setting $S --methods neural_nod,mlp_ig,game --trials 50 --batch 10 \
    --duration 20 --seed 12 --stall-stop $K --no-progress --json "$out"
done; done
