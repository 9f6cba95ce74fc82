# mk/fidelity.mk: the fidelity study (docs/FIDELITY.md) as Make targets, for anyone to rerun (hours on
# 2 cores; never in CI). Included by the top-level Makefile, which defines PY, DRUMSIM and STAMP.
#
#   make fidelity          # every sweep of the study (-j 2 each; reruns skip finished points), then
#                          # the tables and figures into results/fidelity/<sweep>/
#   make fidelity-tables   # only the tables and figures, from whatever points have finished
#   make large             # N = 2,000 grains in D = 11.3 cm, one rotation (configs/large-n2000.toml)
#   make paper-dt          # the paper's protocol at the paper's δt = 2e-5 s (19 g/cm², configs/paper-dt.toml)
#   make restitution       # the restitution table against the density (seconds)
#   make restitution-wall  # grain–wall restitution, today's wall (40 beams) against the paper's (2)
#   make transition        # the transition study's sweeps (docs/FIDELITY.md §4; ~1.5 h of both cores)
#   make transition-tables # its tables and Figs. 7 and 9 from finished points
#   make disks-study       # the disks' angle against μ, damping, geometry (docs/FIDELITY.md §5; ~40 min, plus
#                          # about an hour for the D = 8 cm points of disks-geometry)
#   make friction-study    # the frictional law's ablation (docs/FIDELITY.md §6; ~1 h of both cores)
#   make friction-tables   # its tables and figures from finished points

FIDELITY_SWEEPS := density protocol n500 sigma-gamma sigma-wall sigma-fill
FIDELITY_JOBS ?= 2

.PHONY: fidelity fidelity-runs fidelity-tables large paper-dt restitution restitution-wall transition transition-tables disks-study friction-study friction-tables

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

restitution-wall: $(STAMP)
	NUMBA_NUM_THREADS=1 $(PY) scripts/stability_study.py --skip gear density free collisions bed \
	  --wall-per-link 40 2 --out results/restitution-wall.md

# The transition study (docs/FIDELITY.md §4): the wall in the 4 cm drum, and N = 500 in D = 8 cm
TRANSITION_SWEEPS := transition-wall transition-n500 transition-low

transition: $(STAMP)
	for s in $(TRANSITION_SWEEPS); do $(DRUMSIM) sweep configs/sweeps/$$s.toml -j $(FIDELITY_JOBS) || exit $$?; done
	$(MAKE) transition-tables

transition-tables: $(STAMP)
	$(PY) scripts/transition_study.py results/sweeps/transition-wall --group drum.wall_per_link --reanalyze \
	  --out results/transition/wall
	$(PY) scripts/transition_study.py results/sweeps/transition-n500 --group drum.diameter --reanalyze \
	  --out results/transition/n500
	$(PY) scripts/transition_study.py results/sweeps/transition-low --group drum.wall_per_link --reanalyze \
	  --out results/transition/low

# The frictional contact law (docs/FIDELITY.md §6): μ and the damping in D = 4 cm, two cases in D = 8 cm
FRICTION_SWEEPS := friction-ablation friction-large

friction-study: $(STAMP)
	for s in $(FRICTION_SWEEPS); do $(DRUMSIM) sweep configs/sweeps/$$s.toml -j $(FIDELITY_JOBS) || exit $$?; done
	$(MAKE) friction-tables

friction-tables: $(STAMP)
	$(PY) scripts/friction_study.py --sweeps results/sweeps

DISKS_SWEEPS := disks-mu disks-damping disks-geometry

disks-study: $(STAMP)
	for s in $(DISKS_SWEEPS); do NUMBA_NUM_THREADS=1 $(DRUMSIM) sweep configs/sweeps/$$s.toml -j $(FIDELITY_JOBS) || exit $$?; done
	$(PY) scripts/disks_study.py

# The three models over seeds 1–3 (seed 1 is `make compare`; the squares' seeds 2–3 are the protocol
# sweep's), and the per-stage order disks < compound < squares over all of them.
COMPARE_SEED_RUNS := $(foreach s,2 3,$(foreach m,disks compound,results/compare-seeds/$(m)-seed$(s)/analysis/summary.json))

results/compare-seeds/%/analysis/summary.json: | $(STAMP)
	m=$$(echo $* | sed 's/-seed.*//'); s=$$(echo $* | sed 's/.*-seed//'); \
	NUMBA_NUM_THREADS=1 $(DRUMSIM) run configs/compare/$$m.toml -o results/compare-seeds/$* --set seed=$$s --quiet \
	  || NUMBA_NUM_THREADS=1 $(DRUMSIM) run -o results/compare-seeds/$* --resume --quiet; \
	$(DRUMSIM) analyze results/compare-seeds/$* --no-figures

.PHONY: compare-seeds
compare-seeds: compare $(COMPARE_SEED_RUNS)
	$(DRUMSIM) sweep configs/sweeps/protocol.toml -j 2
	$(PY) scripts/compare.py --out results/compare \
	  $(foreach s,2 3,--seeds disks=results/compare-seeds/disks-seed$(s) compound=results/compare-seeds/compound-seed$(s)) \
	  --seeds $(foreach d,$(wildcard results/sweeps/protocol/points/seed=2-*) $(wildcard results/sweeps/protocol/points/seed=3-*),squares=$(d))
