# mk/sweep.mk: parameter sweeps as Make targets (included by the top-level Makefile, which defines
# PY and DRUMSIM). Each point is a file target, so Make runs them in parallel and skips finished ones:
#
#   make -j2 sweep SWEEP=configs/sweeps/fill.toml    # 2 points at a time, then summary + figures
#   make -k -j4 sweep SWEEP=...                      # keep going past a failing point
#   make sweep-list SWEEP=...                        # the point ids
#
# A point target is $(SWEEP_OUT)/points/<id>/.sweep-done, written by `drumsim sweep --point <id>` only
# after the run and its analysis succeeded; an interrupted point resumes from its checkpoint on the
# next make. Each point gets NUMBA_NUM_THREADS = max(1, cores / jobs) (override with SWEEP_THREADS=n).

DRUMSIM ?= .venv/bin/drumsim
SWEEP ?= configs/sweeps/smoke.toml
SWEEP_OUT ?= results/sweeps/$(basename $(notdir $(SWEEP)))

.DELETE_ON_ERROR:

# -jN as Make sees it while running recipes ("" without -j, "-j" when unlimited)
_sweep_jflag = $(firstword $(filter -j%,$(MAKEFLAGS)))
_sweep_jobs = $(if $(_sweep_jflag),$(or $(patsubst -j%,%,$(_sweep_jflag)),0),1)
SWEEP_THREADS ?= $(shell n=$$(nproc 2>/dev/null || getconf _NPROCESSORS_ONLN 2>/dev/null || echo 1); \
  j=$(_sweep_jobs); if [ "$$j" -le 0 ]; then echo 1; else t=$$((n / j)); [ "$$t" -ge 1 ] || t=1; echo $$t; fi)

# The ids are only asked for when a sweep goal is being made (the fragment costs nothing otherwise).
ifneq ($(filter sweep sweep-points sweep-list,$(MAKECMDGOALS)),)
SWEEP_IDS := $(shell $(DRUMSIM) sweep $(SWEEP) --list -o $(SWEEP_OUT))
ifeq ($(strip $(SWEEP_IDS)),)
$(error no sweep points from $(SWEEP); see: $(DRUMSIM) sweep $(SWEEP) --list)
endif
endif
SWEEP_DONE = $(patsubst %,$(SWEEP_OUT)/points/%/.sweep-done,$(SWEEP_IDS))

.PHONY: sweep sweep-points sweep-list

# every point, then the aggregation (skips the done points; writes summary.csv and its sidecar
# summary.meta.json, stats.csv, figures/)
sweep: sweep-points
	$(DRUMSIM) sweep $(SWEEP) -o $(SWEEP_OUT)

sweep-points: $(SWEEP_DONE)

sweep-list:
	@printf '%s\n' $(SWEEP_IDS)

$(SWEEP_OUT)/points/%/.sweep-done:
	NUMBA_NUM_THREADS=$(SWEEP_THREADS) $(DRUMSIM) sweep $(SWEEP) -o $(SWEEP_OUT) --point $*
