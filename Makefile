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

.PHONY: venv demo test bench clean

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

clean:
	rm -rf $(VENV) .cache
