#!/bin/bash
# Edge weight 1000 + follow gap 10 m (the planner of every method; branch issue11-regen) on 20
# validation races (seed 7, not the evaluation's), game and expert. Run from a checkout of that
# branch; compare with edge100_val20.json and edge1000_val20.json (same races).
nnod-eval --setting id --methods game,expert --trials 20 --batch 10 --duration 20 --seed 7 --no-progress \
  --json docs/results/experiments/edge1000_gap10_val20.json
