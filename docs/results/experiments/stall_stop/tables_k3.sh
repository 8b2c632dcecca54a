#!/bin/sh
# Step 4 of the stop-37 rule: the chosen K = 3 raced once on the tables' trials (seed 0, 100 each),
# to be paired against docs/results/eval_{id,ood}_100.json (K = 0). Resumable.
set -e
cd "$(dirname "$0")/../../../.."
mkdir -p docs/results/experiments/stall_stop/tables_k3
for S in id ood; do
  out=docs/results/experiments/stall_stop/tables_k3/eval_${S}_100_ss3.json
  [ -f "$out" ] || .venv/bin/nnod-eval --setting $S --methods neural_nod,mlp_ig,game --trials 100 --batch 10 \
    --duration 20 --seed 0 --stall-stop 3 --no-progress --json "$out"
done
