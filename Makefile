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

# Two phases: the tests without ROS processes, then the ROS integration tests (their nodes and
# DDS discovery do not compete with the CPU-bound first phase). Each phase runs on TEST_WORKERS
# pytest-xdist workers, whole files per worker, longest first (tests/conftest.py); every worker
# has its own ROS domain. The slowest tests of each phase are listed at the end.
TEST_WORKERS ?= 2
test: $(STAMP)
	$(VPY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "not ros" --durations=15 tests
	$(VPY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m ros --durations=10 tests

# The fast tier (tests/conftest.py): pure-core tests, no ROS processes, no long races or training.
test-fast: $(STAMP)
	$(VPY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "not ros and not slow" tests

bench: $(STAMP)
	$(VPY) benchmarks/bench_planner.py --out docs/benchmarks.json --md docs/BENCHMARKS.md
	$(VPY) benchmarks/bench_ros.py --out docs/benchmarks.json
	$(VPY) benchmarks/bench_train.py
	$(VPY) benchmarks/bench_eval.py

# Regenerates docs/results (docs/RESULTS.md) with the shipped checkpoints. 20 s races (docs/RESULTS.md,
# protocol); every method races the same 100 seeded starts per setting; resumable per batch.
EVAL := $(VENV)/bin/nnod-eval --trials 100 --batch 10 --duration 20 --seed 0 --no-progress
eval: $(STAMP)
	$(EVAL) --setting id --methods neural_nod,expert,game,nod_prior,neural_nod_unguarded,mlp_ig,e2e_bc --json docs/results/eval_id_100.json
	$(EVAL) --setting id --methods option_search --json docs/results/option_search/eval_id_100.json  # ours only: beside the id table
	$(EVAL) --setting ood --methods neural_nod,mlp_ig,e2e_bc,game,expert --json docs/results/eval_ood_100.json
	$(EVAL) --setting ood --methods option_search --json docs/results/option_search/eval_ood_100.json
	$(EVAL) --setting bc_rival --methods neural_nod,mlp_ig,e2e_bc,game --json docs/results/eval_bc_rival_100.json
	$(EVAL) --setting noisy_data --methods neural_nod,mlp_ig,e2e_bc --json docs/results/eval_noisy_data_100.json
	for s in 1 2; do \
	  for m in neural_nod mlp_ig e2e_bc; do mkdir -p runs/seedsets/seed$$s; ln -sfn ../../models/expert/$$m/seed$$s runs/seedsets/seed$$s/$$m; done; \
	  $(EVAL) --setting id --methods neural_nod,mlp_ig --checkpoint-dir runs/seedsets/seed$$s --json docs/results/seeds/eval_id_100_seed$$s.json || exit 1; \
	  $(EVAL) --setting id --methods e2e_bc --checkpoint-dir runs/seedsets/seed$$s --json docs/results/seeds/eval_id_100_seed$${s}_e2e_bc.json || exit 1; \
	done  # training seeds 1, 2 (`make models`) on the same trials: the seed table (E2E-BC in its own file)
	for s in 1 2; do \
	  for m in neural_nod mlp_ig e2e_bc; do mkdir -p runs/seedsets_noisy/seed$$s/noisy; ln -sfn ../../../models/noisy/$$m/seed$$s runs/seedsets_noisy/seed$$s/noisy/$$m; done; \
	  $(EVAL) --setting noisy_data --methods neural_nod,mlp_ig --checkpoint-dir runs/seedsets_noisy/seed$$s --json docs/results/seeds/eval_noisy_data_100_seed$$s.json || exit 1; \
	  $(EVAL) --setting noisy_data --methods e2e_bc --checkpoint-dir runs/seedsets_noisy/seed$$s --json docs/results/seeds/eval_noisy_data_100_seed$${s}_e2e_bc.json || exit 1; \
	done  # the same for the noisy-partial models
	for t in default thunderhill; do \
	  $(VENV)/bin/nnod-eval --setting id --start settled --track $$t --methods neural_nod,mlp_ig,e2e_bc,game,expert \
	    --trials 50 --batch 10 --duration 30 --seed 0 --no-progress --json docs/results/settled/eval_settled_$$t.json || exit 1; \
	done  # passing from following: the id rivals, the ego settled 10 m behind (the settled table)
	$(VENV)/bin/nnod-eval --setting id --methods neural_nod,mlp_ig,game,expert,e2e_bc --trials 100 --batch 10 --duration 20 --seed 1 \
	  --no-progress --json docs/results/heldout/eval_id_100_trialseed1.json
	$(VENV)/bin/nnod-eval --setting id --methods neural_nod,mlp_ig,e2e_bc,game --trials 50 --batch 10 --duration 20 --seed 0 \
	  --track random:101 --no-progress --json docs/results/heldout/eval_id_50_random101.json  # held out: other starts, an unseen circuit
	for t in Monza Spa; do \
	  $(VENV)/bin/nnod-eval --setting id --methods neural_nod,mlp_ig,e2e_bc,game --trials 50 --batch 10 --duration 20 --seed 0 \
	    --track $$t --no-progress --json docs/results/heldout/eval_id_50_$$(echo $$t | tr A-Z a-z).json || exit 1; \
	done  # held out: two real circuits no model was trained or selected on
	$(VENV)/bin/nnod-eval --setting id --methods option_search --trials 50 --batch 10 --duration 20 --seed 0 --track Monza \
	  --no-progress --json docs/results/option_search/eval_id_50_monza.json
	$(VENV)/bin/nnod-indecision --out docs/results/indecision.png
	$(VPY) -m nnod_planner.evaluation.lap_table --methods game --scales 0.7,1.0 --random 20 --json docs/results/laps_game.json --no-progress  # resumable
	$(VPY) -m nnod_planner.evaluation.lap_table --methods neural_nod,mlp_ig,e2e_bc --scales 0.7 --random 0 --json docs/results/laps_learned.json --no-progress
	for m in game neural_nod mlp_ig e2e_bc; do \
	  $(VENV)/bin/nnod-endurance --track thunderhill --method $$m --json docs/results/endurance_thunderhill_$$m.json --out-dir docs/results || exit 1; \
	done
	$(VENV)/bin/nnod-endurance --track thunderhill --method option_search \
	  --json docs/results/option_search/endurance_thunderhill_option_search.json --out-dir docs/results/option_search
	for m in game neural_nod mlp_ig e2e_bc; do for k in 0 1 2; do \
	  $(VENV)/bin/nnod-endurance --track thunderhill --method $$m --rival-draw $$k --out-dir docs/results/endurance_drawn \
	    --json docs/results/endurance_drawn/endurance_thunderhill_$${m}_draw$$k.json || exit 1; \
	done; done  # rivals drawn as the id evaluation's (three draw seeds)
	$(VPY) -m nnod_planner.evaluation.figures --out-dir docs/results
	$(VPY) -m nnod_planner.evaluation.report --results docs/results --doc docs/RESULTS.md

# Regenerates the shipped checkpoints (docs/LEARNING.md): two datasets of 100 expert races of 20 s
# (expert, seed 0; noisy-partial, seed 1), then every model with training seeds 0, 1, 2 into
# runs/models/<dataset>/<model>/seed<k> (each selected on closed-loop validation races, the
# untrained prior a candidate); seed 0 is shipped (models/<m>, models/noisy/<m>), named in
# its sidecar, whatever it scores; and the bc_rival setting's rival (models/bc_rival, seed 0).
# Seeded and resumable (collection per race, training per epoch). PLAN_DT=S (default: nnod-collect's,
# defaults.PLAN_DT = 0.2 s) collects both datasets with plan steps of S s; training and selection then
# play that step (start from empty bags/expert, bags/noisy and runs/models: a resumed run does not mix steps).
MODELS := src/nnod_planner/nnod_planner/models
PLAN_DT ?=
COLLECT_TIMING := $(if $(PLAN_DT),--plan-dt $(PLAN_DT))
SEEDS ?= 0 1 2
GAME_TRAIN := --epochs 8 --patience 3 --batch 16 --lr 1e-3 --window 10 --horizon 21 --stride 10 --hidden 256x5 --devices 1
BC_TRAIN := --epochs 30 --patience 5 --batch 16 --lr 1e-3 --window 10 --stride 2 --hidden 256x5 --devices 1 --weight-decay 1e-4 --dagger-rounds 2 --dagger-races 20 --dagger-epochs 10
# the bc_rival setting's rival: E2E-BC on the expert data (no DAgger: the expert relabels the ego), selected as a rival
BC_RIVAL_TRAIN := --epochs 30 --patience 5 --batch 16 --lr 1e-3 --window 10 --stride 2 --hidden 256x5 --devices 1 --weight-decay 1e-4 --select-role rival
models: $(STAMP)
	$(VENV)/bin/nnod-collect --races 100 --out bags/expert --seed 0 --duration 20 --workers 2 $(COLLECT_TIMING)
	$(VENV)/bin/nnod-collect --races 100 --out bags/noisy --seed 1 --duration 20 --noisy --workers 2 $(COLLECT_TIMING)
	for d in expert noisy; do for s in $(SEEDS); do \
	  for m in neural_nod mlp_ig; do \
	    $(VENV)/bin/nnod-train --model $$m --data bags/$$d --out runs/models/$$d/$$m/seed$$s $(GAME_TRAIN) --seed $$s --resume || exit 1; \
	  done; \
	  $(VENV)/bin/nnod-train --model e2e_bc --data bags/$$d --out runs/models/$$d/e2e_bc/seed$$s $(BC_TRAIN) --seed $$s --resume || exit 1; \
	done; done
	$(VENV)/bin/nnod-train --model e2e_bc --data bags/expert --out runs/models/expert/bc_rival/seed0 $(BC_RIVAL_TRAIN) --seed 0 --resume
	mkdir -p $(MODELS)/bc_rival
	cp runs/models/expert/bc_rival/seed0/model.* runs/models/expert/bc_rival/seed0/curves.png runs/models/expert/bc_rival/seed0/history.json $(MODELS)/bc_rival/
	for m in neural_nod mlp_ig e2e_bc; do \
	  mkdir -p $(MODELS)/$$m $(MODELS)/noisy/$$m; \
	  cp runs/models/expert/$$m/seed0/model.* runs/models/expert/$$m/seed0/curves.png runs/models/expert/$$m/seed0/history.json $(MODELS)/$$m/; \
	  cp runs/models/noisy/$$m/seed0/model.* runs/models/noisy/$$m/seed0/curves.png runs/models/noisy/$$m/seed0/history.json $(MODELS)/noisy/$$m/; \
	done

clean:
	rm -rf $(VENV) .cache
