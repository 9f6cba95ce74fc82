# drumsim — `make run` sets up the environment and runs the demo; `make test` runs the tests.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
DRUMSIM := $(VENV)/bin/drumsim
STAMP := $(VENV)/.installed
RUN_STAMP := $(VENV)/.installed-run

.PHONY: run test lint config-docs sdist bench roofline peers-venv install paper paper-quick compare clean help
.DELETE_ON_ERROR:

help:
	@echo "make run | test | lint | config-docs | sdist | bench | paper | paper-quick | compare | fidelity | transition | large | paper-dt | sweep SWEEP=... | clean"

# `make run` needs drumsim alone; `make test` and the rest add the test, lint and dask extras
$(RUN_STAMP): pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e .
	touch $@

$(STAMP): $(RUN_STAMP)
	$(PY) -m pip install -q -e ".[test,lint,dask]"
	touch $@

install: $(STAMP)

# run-or-resume CONFIG RUNDIR [--set ...]: a fresh run, or --resume when RUNDIR has a checkpoint
run_or_resume = if [ -f $(2)/checkpoint.h5 ]; then $(DRUMSIM) run $(1) -o $(2) --resume; \
                else $(DRUMSIM) run $(1) -o $(2) $(3); fi

run: $(RUN_STAMP)
	$(call run_or_resume,configs/demo.toml,runs/demo)
	$(DRUMSIM) analyze runs/demo

test: $(STAMP)
	$(PY) -m pytest -q

# ruff with the rules of pyproject.toml [tool.ruff]; CI (.ci/run) runs it before the tests
lint: $(STAMP)
	$(VENV)/bin/ruff check .

# docs/CONFIG.md is generated from the schema (drumsim/config.py); tests/test_configs.py checks it
config-docs: $(STAMP)
	$(DRUMSIM) config --format md > docs/CONFIG.md.tmp && mv docs/CONFIG.md.tmp docs/CONFIG.md

# the source distribution (dist/drumsim-VERSION.tar.gz), with configs/, docs/, tests/ and scripts/
sdist: $(STAMP)
	$(PY) -c "from setuptools import build_meta; print(build_meta.build_sdist('dist'))"

# Peer benchmarks (../shared/peers) need LAMMPS in a virtualenv outside the repo.
PEERS_VENV ?= $(HOME)/.cache/drumsim/peers-venv

$(PEERS_VENV)/bin/python:
	$(PYTHON) -m venv $(PEERS_VENV)
	$(PEERS_VENV)/bin/pip install -q "lammps[mpi]" numpy pymunk

peers-venv: $(PEERS_VENV)/bin/python

bench: $(STAMP)
	$(MAKE) peers-venv || echo "peer environment unavailable: benchmarking drumsim alone"
	PEER_PYTHON=$(PEERS_VENV)/bin/python $(PY) scripts/bench.py

# each squares kernel against this machine's measured peaks (docs/PERFORMANCE.md); CASE=n250|n1000|n2000
CASE ?= n250
roofline: $(STAMP)
	$(PY) scripts/roofline.py --case $(CASE) --cpu-time

# The paper's protocol end to end (about 10^7 steps); resumable: stop it and run `make paper` again.
paper: $(STAMP)
	$(call run_or_resume,configs/paper.toml,results/paper)
	$(DRUMSIM) analyze results/paper

# Same physics, shorter stages (under 30 minutes on 2 cores).
paper-quick: $(STAMP)
	$(call run_or_resume,configs/paper.toml,results/paper-quick,--set schedule.stage_time=1.0 --set schedule.relax_time=0.5)
	$(DRUMSIM) analyze results/paper-quick

clean:
	rm -rf runs results/sweeps

include mk/sweep.mk
include mk/compare.mk
include mk/fidelity.mk
