#!/bin/bash
# does the smooth a_lat term (converged solves, 5x faster) still cost passes at 0.2 s steps + the
# lane gate? dev seed 11, 40 paired id trials (as solo_kink/lane_gate_id11.json, alat_dev 0).
cd /work/dflt
export PYTHONPATH=/work/dflt/src/nnod_planner:/work/dflt/src/race_sim:/work/dflt/src/nnod_msgs_py
for a in 1 1,0; do f=runs/alat/alat${a/,/_}_id11.json; [ -f $f ] && continue
/work/main/.venv/bin/nnod-eval --setting id --methods game,expert --trials 40 --seed 11 --duration 20 --batch 10 \
  --alat-dev $a --no-progress --json $f > $f.log 2>&1; done
