#!/usr/bin/env python3
"""Replay a run from its checkpoint with overrides, printing what went wrong in a failed run.

    python scripts/replay_checkpoint.py RUN [--set KEY=VALUE ...] [--steps 50000] [--every 2500]

Restores RUN/checkpoint.h5 into a Simulation built from RUN/config.toml plus the overrides (the body
count must not change), advances, and prints per interval: the largest overlap depth over size, the
kinetic energy (erg), the largest elastic energy of a wall link (erg) and the fastest spin of a free
wall triangle (rad/s). Used for docs/STABILITY.md ("The wall elements").
"""

import argparse

import numpy as np

from drumsim.config import config_from_text, parse_set
from drumsim.models.common.constants import SPECIES_WALL_FREE
from drumsim.io.checkpoint import read_checkpoint
from drumsim.simulation import Simulation


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--steps", type=int, default=50000)
    ap.add_argument("--every", type=int, default=2500)
    a = ap.parse_args()
    cfg = config_from_text(open(f"{a.run}/config.toml").read()).with_overrides(parse_set(a.sets))
    sim = Simulation(cfg, threads=1, parallel=False)
    arrays, attrs = read_checkpoint(f"{a.run}/checkpoint.h5")
    sim.restore(arrays, int(attrs["step"]))
    bodies = sim.bodies
    wall_links = np.nonzero(bodies.grain[sim.scenario.link_ij[:, 0]] < 0)[0]
    free_wall = bodies.species == SPECIES_WALL_FREE
    for _ in range(a.steps // a.every):
        sim.advance(a.every)
        v, _ = sim.measure()
        spin = np.abs(sim.state.angular_velocity[free_wall]).max()
        link_energy = sim.stepper.evaluate(force_build=False).link_out[:, 4]  # erg per link
        print(f"t {sim.time:.3f} s  max overlap {v['max_overlap']:.3f}  KE {v['kinetic_energy']:.1f} erg  "
              f"wall link energy max {link_energy[wall_links].max():.2f} erg  wall spin max {spin:.1f} rad/s")


if __name__ == "__main__":
    main()
