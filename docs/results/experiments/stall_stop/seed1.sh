#!/bin/bash
cd /work/stall
export NNOD_AOT=0 NNOD_STALL_STOP=1 PYTHONPATH=/work/stall/src/nnod_planner:/work/stall/src/race_sim
/work/main/.venv/bin/nnod-eval --setting id --methods neural_nod,mlp_ig,game --trials 100 --batch 10 --duration 20 --seed 1 --no-progress \
  --json runs/id100_seed1_ss1.json > runs/id100_seed1_ss1.log 2>&1
echo "seed1 rc=$?" >> runs/val_done.txt
