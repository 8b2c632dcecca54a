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

.PHONY: venv demo test bench eval clean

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

bench: $(STAMP)
	$(VPY) benchmarks/bench_planner.py --out docs/benchmarks.json --md docs/BENCHMARKS.md
	$(VPY) benchmarks/bench_ros.py --out docs/benchmarks.json

# Regenerates docs/results (see docs/RESULTS.md; the learned methods need --checkpoint-dir).
eval: $(STAMP)
	$(VENV)/bin/nnod-eval --setting id --methods game,neural_nod --trials 100 --batch 10 --duration 10 --seed 0 --json docs/results/eval_id_100.json
	$(VENV)/bin/nnod-indecision --out docs/results/indecision.png
	$(VENV)/bin/nnod-endurance --track thunderhill --method neural_nod --json docs/results/endurance_thunderhill_neural_nod.json
	$(VENV)/bin/nnod-endurance --track thunderhill --method game --json docs/results/endurance_thunderhill_game.json

clean:
	rm -rf $(VENV) .cache
