# One entry point for every job. `make demo` and `make test` work on a fresh clone:
# they create .venv, install pinned dependencies (requirements/constraints.txt) and the
# three packages in editable mode, then run.
PY       ?= python3
VENV     := .venv
VPY      := $(VENV)/bin/python
STAMP    := $(VENV)/.installed
PKGS     := src/nnod_msgs_py src/race_sim src/nnod_planner
export JAX_COMPILATION_CACHE_DIR ?= $(CURDIR)/.cache/jax
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)

.PHONY: venv demo test test-fast bench eval models clean

$(STAMP): requirements/requirements.in requirements/constraints.txt $(addsuffix /setup.py,$(PKGS))
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade "pip==26.3"
	$(VPY) -m pip install --quiet -c requirements/constraints.txt -r requirements/requirements.in
	$(VPY) -m pip install --quiet --no-deps $(addprefix -e ,$(PKGS))
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	mkdir -p bags
	$(VENV)/bin/nnod-race --ego neural_nod --rival game --track default --duration 20 --seed 0 --lockstep --record bags/demo.mcap --rerun bags/demo.rrd

test: $(STAMP)
	$(VPY) -m pytest -q tests

# The fast tier (tests/conftest.py): pure-core tests, no ROS processes, no long races or training.
test-fast: $(STAMP)
	$(VPY) -m pytest -q -m "not ros and not slow" tests

bench: $(STAMP)
	$(VPY) benchmarks/bench_planner.py --out docs/benchmarks.json --md docs/BENCHMARKS.md
	$(VPY) benchmarks/bench_ros.py --out docs/benchmarks.json
	$(VPY) benchmarks/bench_train.py
	$(VPY) benchmarks/bench_eval.py

# Regenerates docs/results (docs/RESULTS.md) with the shipped checkpoints.
EVAL := $(VENV)/bin/nnod-eval --trials 100 --batch 10 --duration 10 --seed 0 --no-progress
eval: $(STAMP)
	$(EVAL) --setting id --methods game,nod_prior,neural_nod,neural_nod_unguarded,mlp_ig,e2e_bc --json docs/results/eval_id_100.json
	$(EVAL) --setting ood --methods game,neural_nod,mlp_ig,e2e_bc --json docs/results/eval_ood_100.json
	$(EVAL) --setting bc_rival --methods neural_nod,mlp_ig,e2e_bc --json docs/results/eval_bc_rival_100.json
	$(EVAL) --setting noisy_data --methods neural_nod,mlp_ig,e2e_bc --json docs/results/eval_noisy_data_100.json
	$(VENV)/bin/nnod-indecision --out docs/results/indecision.png
	$(VPY) -m nnod_planner.evaluation.lap_table --methods game --scales 0.7,1.0 --random 20 --json docs/results/laps_game.json --no-progress  # resumable
	$(VPY) -m nnod_planner.evaluation.lap_table --methods neural_nod,mlp_ig,e2e_bc --scales 0.7 --random 0 --json docs/results/laps_learned.json --no-progress
	for m in game neural_nod mlp_ig e2e_bc; do \
	  $(VENV)/bin/nnod-endurance --track thunderhill --method $$m --json docs/results/endurance_thunderhill_$$m.json --out-dir docs/results || exit 1; \
	done
	$(VENV)/bin/nnod-collect --races 16 --out bags/expert --seed 0 --duration 15 --workers 2  # fig 4's recorded race (skipped if there)
	$(VPY) -m nnod_planner.evaluation.figures --out-dir docs/results
	$(VPY) -m nnod_planner.evaluation.report --results docs/results --doc docs/RESULTS.md

# Regenerates the shipped checkpoints (docs/LEARNING.md): datasets, then the three models on
# each (expert -> models/<m>, noisy-partial -> models/noisy/<m>). Seeded; resumable collection.
MODELS := src/nnod_planner/nnod_planner/models
GAME_TRAIN := --epochs 10 --patience 5 --batch 16 --lr 1e-3 --window 10 --horizon 21 --stride 10 --hidden 64x5 --seed 0 --devices 1
BC_TRAIN := --epochs 60 --patience 10 --batch 16 --lr 1e-3 --window 10 --stride 2 --hidden 64x5 --seed 0 --devices 1
models: $(STAMP)
	$(VENV)/bin/nnod-collect --races 16 --out bags/expert --seed 0 --duration 15 --workers 2
	$(VENV)/bin/nnod-collect --races 16 --out bags/noisy --seed 1 --duration 15 --noisy --workers 2
	for d in expert noisy; do \
	  out=$(MODELS)$$( [ $$d = noisy ] && echo /noisy ); \
	  for m in neural_nod mlp_ig; do \
	    $(VENV)/bin/nnod-train --model $$m --data bags/$$d --out $$out/$$m $(GAME_TRAIN) || exit 1; \
	  done; \
	  $(VENV)/bin/nnod-train --model e2e_bc --data bags/$$d --out $$out/e2e_bc $(BC_TRAIN) || exit 1; \
	done
	rm -f $(MODELS)/*/state.* $(MODELS)/noisy/*/state.*

clean:
	rm -rf $(VENV) .cache
