#!/usr/bin/env python3
"""Generate the grid clouds of the settle8k and dilute135k cases.

A rectangular grid of nx x ny x nz nodes, spacing 0.036 m (2.4 R), footprint
nx*spacing x ny*spacing (periodic in x and y), lowest centres at z = 0.14 m. Each
node is shifted by a uniform random amount in +-0.1*(spacing-2R)/2 per axis and
given a velocity with each component uniform in +-0.05 m/s. numpy's PCG64 with a
fixed seed makes it deterministic: same seed, same file, bit for bit.

Writes CASE.data (LIGGGHTS read_data, atom_style sphere) and CASE.h5 (positions,
radii, velocities for frazil-engine) into cache/ (or --out).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from common import CACHE, RADIUS, SEED, SPACING, Z_LOWEST, write_data_file, write_h5

CLOUDS = {
    "settle8k": (20, 20, 20),
    "dilute135k": (75, 75, 24),
}


def make_cloud(nx: int, ny: int, nz: int, seed: int = SEED):
    rng = np.random.default_rng(seed)
    # node order: x fastest, then y, then z (atom id 1 is the lowest corner)
    iz, iy, ix = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    nodes = np.stack([(ix.ravel() + 0.5) * SPACING,
                      (iy.ravel() + 0.5) * SPACING,
                      Z_LOWEST + iz.ravel() * SPACING], axis=1)
    amp = 0.1 * (SPACING - 2.0 * RADIUS) / 2.0
    shift = rng.uniform(-amp, amp, size=nodes.shape)
    vel = rng.uniform(-0.05, 0.05, size=nodes.shape)
    pos = nodes + shift
    radii = np.full(len(pos), RADIUS)
    lx, ly = round(nx * SPACING, 12), round(ny * SPACING, 12)
    ztop = Z_LOWEST + (nz - 1) * SPACING
    # box top well above the cloud; z is a fixed boundary, the ground plane is a wall
    box = (0.0, lx, 0.0, ly, 0.0, round(ztop + 0.2, 6))
    return pos, vel, radii, box


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case", choices=sorted(CLOUDS))
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--out", type=Path, default=CACHE)
    a = ap.parse_args()
    nx, ny, nz = CLOUDS[a.case]
    pos, vel, radii, box = make_cloud(nx, ny, nz, a.seed)
    a.out.mkdir(parents=True, exist_ok=True)
    title = f"{a.case} grid cloud {nx}x{ny}x{nz}, spacing {SPACING}, seed {a.seed}"
    write_data_file(a.out / f"{a.case}.data", pos, vel, radii, box, title)
    write_h5(a.out / f"{a.case}.h5", pos, vel, radii, box, case=a.case, seed=a.seed,
             grid=np.array([nx, ny, nz]), spacing=SPACING, description=title,
             order="atom id i+1 of the LIGGGHTS data file is row i")
    print(f"wrote {a.out / (a.case + '.data')} and .h5: {len(pos)} spheres, box {box}")


if __name__ == "__main__":
    main()
