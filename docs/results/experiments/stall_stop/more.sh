#!/bin/bash
cd /work/stall
while ! grep -q "^ss2" runs/val_done.txt 2>/dev/null; do sleep 15; done
export NNOD_AOT=0 NNOD_STALL_STOP=1 PYTHONPATH=/work/stall/src/nnod_planner:/work/stall/src/race_sim
V=/work/main/.venv/bin
for t in thunderhill default Monza random:3; do
  $V/nnod-lap --track $t --method game --speed 0.7 --no-figure --json runs/lap_ss1_$t.json > runs/lap_ss1_$t.log 2>&1
  echo "lap $t rc=$?" >> runs/val_done.txt
done
$V/nnod-eval --setting id --methods neural_nod,mlp_ig,game --trials 100 --batch 10 --duration 20 --seed 0 --no-progress \
  --json runs/id100_ss1.json > runs/id100_ss1.log 2>&1
echo "id100 rc=$?" >> runs/val_done.txt
