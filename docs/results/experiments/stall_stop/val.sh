#!/bin/bash
cd /work/stall
for ss in 1000 1 2; do
  NNOD_AOT=0 NNOD_STALL_STOP=$ss PYTHONPATH=/work/stall/src/nnod_planner:/work/stall/src/race_sim /work/main/.venv/bin/nnod-eval --setting id \
    --methods game,neural_nod,mlp_ig --trials 20 --batch 10 --duration 20 --seed 7 --no-progress --json runs/val_ss$ss.json > runs/val_ss$ss.log 2>&1
  echo "ss$ss rc=$?" >> runs/val_done.txt
done
