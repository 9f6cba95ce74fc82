"""The squares step's rate against the near list's margin m (engine.NEAR_MARGIN; docs/PERFORMANCE.md,
2026-12-25), in one process: a run directory's last checkpoint (or a bench case's state) is
restored before each timing, so every margin runs the same steps, and the near list changes no bit
of them (checked after every timing). Rounds take the margins in turn; the figure is the
same-round ratio to the first margin (this VM's speed swings between processes and minutes).

    python scripts/near_margin.py --run RUN [--case n250] --margins 0.005 0.002 0.0015 [--steps 3000] [--rounds 5]

Margins in cm (prm[P_NEAR]; the default is NEAR_MARGIN × grains.size_min). One thread.
"""

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", help="a run directory: its last checkpoint")
    ap.add_argument("--case", help="a case of scripts/bench.py instead")
    ap.add_argument("--margins", type=float, nargs="+", required=True, help="cm")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    if (args.run is None) == (args.case is None):
        ap.error("give --run or --case")
    if any(not m > 0 for m in args.margins):
        ap.error(f"--margins {' '.join(map(str, args.margins))}: every margin must be > 0 (cm)")
    if args.steps < 1 or args.rounds < 1:
        ap.error(f"--steps {args.steps}, --rounds {args.rounds}: both must be >= 1")
    from drumsim.models.common import constants as K
    from drumsim.simulation import Simulation

    if args.run:
        sim = Simulation.from_run(args.run, threads=1)
    else:
        sys.path.insert(0, str(Path(__file__).parent))
        from bench import case_simulation
        sim, _ = case_simulation(args.case, 1)
    st = sim.stepper
    sim.advance(200)
    snap = {k: np.array(v, copy=True) for k, v in sim.checkpoint_arrays().items()}
    step0 = sim.step
    rates = {m: [] for m in args.margins}
    made = {}
    ref = None
    for r in range(args.rounds):
        for m in args.margins:
            sim.restore({k: v.copy() for k, v in snap.items()}, step0)
            st.prm[K.P_NEAR] = m
            n0 = int(st.near_int[0])
            t0 = time.perf_counter()
            sim.advance(args.steps)
            rates[m].append(args.steps / (time.perf_counter() - t0))
            made.setdefault(m, (int(st.near_int[0]) - n0, int(st.near_int[1])))
            if ref is None:
                ref = st.gear.copy()
            if st.gear.tobytes() != ref.tobytes():
                sys.exit(f"margin {m} cm changed the state: the near list must change no bit")
    print(f"{args.run or args.case}: {sim.n} bodies, {args.steps} steps from t = {step0 * st.dt:.4f} s, "
          f"{args.rounds} rounds, one thread; the same bits at every margin")
    for m in args.margins:
        ratio = np.median(np.array(rates[m]) / np.array(rates[args.margins[0]]))
        print(f"m = {m:g} cm: near list made {made[m][0]} times ({args.steps / max(made[m][0], 1):.1f} steps "
              f"apart), {made[m][1]} pairs in the last; best {max(rates[m]):,.0f}, median "
              f"{np.median(rates[m]):,.0f} steps/s; ÷ m = {args.margins[0]:g}, same-round median {ratio:.3f}")


if __name__ == "__main__":
    main()
