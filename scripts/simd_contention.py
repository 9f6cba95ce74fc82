#!/usr/bin/env python3
"""Do the cores share their vector units? The SIMD contact kernel alone, then two copies at once.

Runs forces.contacts.contact_forces_soa over one block of 500 random pairs for a fixed number of
calls in one process, then in two processes started together, and prints the wall times and the
slow-down of each of the two. Near 1.0: independent cores; near 2.0: the two share one core's
vector units (hyper-threads, or a host that schedules them so), and a second Numba thread cannot
speed up SIMD-bound kernels. (README, "Speed".)

    python scripts/simd_contention.py [--calls 20000]
"""

import argparse
import subprocess
import sys

CHILD = """
import sys, time
import numpy as np
from numba import njit
from drumsim.models.squares.contact import OUT_ROWS, SOA_STRIDE, X_ROWS, contact_forces_soa
X = np.random.default_rng(0).normal(size=X_ROWS * SOA_STRIDE) * 0.1
R = np.zeros(OUT_ROWS * SOA_STRIDE)
@njit
def rep(k, X, R):
    for _ in range(k):
        contact_forces_soa(500, X, 2e7, R)
rep(1, X, R)
print("READY", flush=True)
sys.stdin.readline()                      # start together
t0 = time.perf_counter()
rep(int(sys.argv[1]), X, R)
print(time.perf_counter() - t0, flush=True)
"""


def run(n_proc, calls):
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, str(calls)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True) for _ in range(n_proc)]
    for p in procs:
        assert p.stdout.readline().strip() == "READY"
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    return [float(p.communicate()[0].strip()) for p in procs]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    a = ap.parse_args()
    if a.calls < 1:
        ap.error(f"--calls {a.calls}: must be at least 1")
    alone = min(run(1, a.calls)[0] for _ in range(3))
    together = run(2, a.calls)
    print(f"alone: {alone:.3f} s; two at once: {together[0]:.3f} s and {together[1]:.3f} s "
          f"(slow-down {together[0] / alone:.2f}× and {together[1] / alone:.2f}×)")


if __name__ == "__main__":
    main()
