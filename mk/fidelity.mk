# mk/fidelity.mk: the fidelity study (docs/FIDELITY.md) as Make targets, for anyone to rerun (hours on
# 2 cores; never in CI). Included by the top-level Makefile, which defines PY, DRUMSIM and STAMP.
#
#   make fidelity          # every sweep of the study (-j 2 each; reruns skip finished points), then
#                          # the tables and figures into results/fidelity/<sweep>/
#   make fidelity-tables   # only the tables and figures, from whatever points have finished
#   make large             # N = 2,000 grains in D = 11.3 cm, one rotation (configs/large-n2000.toml)
#   make paper-dt          # the paper's protocol at the paper's δt = 2e-5 s (19 g/cm², configs/paper-dt.toml)
#   make restitution       # the restitution table against the density (seconds)

FIDELITY_SWEEPS := density protocol n500 sigma-gamma sigma-wall sigma-fill
FIDELITY_JOBS ?= 2

.PHONY: fidelity fidelity-runs fidelity-tables large paper-dt restitution

fidelity: fidelity-runs
	$(MAKE) fidelity-tables

fidelity-runs: $(STAMP)
	for s in $(FIDELITY_SWEEPS); do $(DRUMSIM) sweep configs/sweeps/$$s.toml -j $(FIDELITY_JOBS) || exit $$?; done

fidelity-tables: $(STAMP)
	$(PY) scripts/fidelity_study.py results/sweeps/density --group grains.density --converge 4 --out results/fidelity/density
	$(PY) scripts/fidelity_study.py results/sweeps/protocol --group seed --out results/fidelity/protocol
	$(PY) scripts/fidelity_study.py results/sweeps/n500 --group drum.diameter --out results/fidelity/n500
	$(PY) scripts/fidelity_study.py results/sweeps/sigma-gamma --group beams.gamma --out results/fidelity/sigma-gamma
	$(PY) scripts/fidelity_study.py results/sweeps/sigma-wall --group drum.wall_size --out results/fidelity/sigma-wall
	$(PY) scripts/fidelity_study.py results/sweeps/sigma-fill --group grains.fill --out results/fidelity/sigma-fill

large: $(STAMP)
	$(call run_or_resume,configs/large-n2000.toml,results/large-n2000)
	$(DRUMSIM) analyze results/large-n2000

paper-dt: $(STAMP)
	$(call run_or_resume,configs/paper-dt.toml,results/paper-dt)
	$(DRUMSIM) analyze results/paper-dt

restitution: $(STAMP)
	NUMBA_NUM_THREADS=1 $(PY) scripts/stability_study.py --skip gear density free collisions bed \
	  --restitution 2 4 6 12 25
