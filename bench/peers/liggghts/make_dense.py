#!/usr/bin/env python3
"""Build the dense135k bed: the settled settle8k bed tiled periodically.

Settling 130k spheres costs hours here; settling 8,000 costs minutes. The settle8k
box is periodic in x and y, so tiling its final state nx x ny times gives a bed that
is periodic in the big box with exactly the same contacts and overlaps (a contact
across the small box's boundary becomes one between neighbouring tiles): no gap and
no relaxation are needed. Velocities and spins are set to zero; tangential contact
history is not carried (LIGGGHTS data files cannot hold it), so a frictional run
starts with fresh springs.

Source: reference/settle8k_final.txt.gz (LIGGGHTS dump of the frictional settle8k
run after 0.5 s, committed; the bed is at rest there: mean speed 3e-3 m/s). The
frictionless settle8k bed is not used: without friction anywhere (wall included) its
free surface keeps flowing (mean speed 0.04 m/s at 0.5 s, still 0.02 m/s after a
further 0.25 s with a viscous drag), so it never gets to a settled state cheaply. Default 4 x 4 tiles = 128,000
spheres on a 2.88 m x 2.88 m footprint. Writes cache/dense135k.data and .h5.

`--source` may also be an engine bed file (.h5: positions, radii, velocities, box), and
`--keep-velocities` carries the velocities into the tiles: that is the moving bed,
`dense135k-moving` (bench/data/settle8k_moving_0.3s.h5, the engine's settle8k at 0.3 s,
the same state that `frazil-engine bench dense135k-moving` tiles). Spins are not in that
file, so both codes start it with zero spin.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from common import CACHE, REFERENCE, open_text, write_data_file, write_h5


def read_dump(path: Path):
    with open_text(path) as f:
        lines = f.read().splitlines()
    n = int(lines[3])
    bounds = [tuple(map(float, lines[5 + k].split()[:2])) for k in range(3)]
    cols = lines[8].split()[2:]
    arr = np.loadtxt(lines[9:9 + n])
    arr = arr[np.argsort(arr[:, cols.index("id")])]
    c = {name: arr[:, i] for i, name in enumerate(cols)}
    pos = np.stack([c["x"], c["y"], c["z"]], axis=1)
    vel = np.stack([c["vx"], c["vy"], c["vz"]], axis=1)
    return pos, vel, c["radius"], bounds


def read_bed_h5(path: Path):
    import h5py

    with h5py.File(path, "r") as f:
        pos = np.array(f["positions"], dtype=np.float64)
        radii = np.array(f["radii"], dtype=np.float64)
        vel = np.array(f["velocities"], dtype=np.float64) if "velocities" in f else np.zeros_like(pos)
        b = np.array(f.attrs["box"], dtype=np.float64)
    return pos, vel, radii, [(b[0], b[1]), (b[2], b[3]), (b[4], b[5])]


def contacts(pos: np.ndarray, radii: np.ndarray, lx: float, ly: float, chunk: int = 1000):
    """Particle-particle contacts (overlap > 0, minimum image in x, y) and wall contacts."""
    n = len(pos)
    npairs = 0
    per = np.zeros(n, dtype=int)
    max_ov = 0.0
    for s in range(0, n, chunk):
        d = pos[s:s + chunk, None, :] - pos[None, :, :]
        d[..., 0] -= lx * np.round(d[..., 0] / lx)
        d[..., 1] -= ly * np.round(d[..., 1] / ly)
        dist = np.sqrt((d * d).sum(-1))
        ov = radii[s:s + chunk, None] + radii[None, :] - dist
        idx = np.arange(s, min(s + chunk, n))
        ov[np.arange(len(idx)), idx] = -1.0
        touch = ov > 0
        per[idx] += touch.sum(1)
        npairs += int(touch.sum())
        if touch.any():
            max_ov = max(max_ov, float(ov[touch].max()))
    wall = pos[:, 2] < radii
    return per, npairs // 2, int(wall.sum()), max_ov


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--source", type=Path, default=REFERENCE / "settle8k_final.txt.gz")
    ap.add_argument("--tiles", type=int, nargs=2, default=[4, 4], metavar=("NX", "NY"))
    ap.add_argument("--out", type=Path, default=CACHE)
    ap.add_argument("--name", default="dense135k")
    ap.add_argument("--keep-velocities", action="store_true", help="tile the velocities too (a moving bed)")
    a = ap.parse_args()

    pos, vel, radii, bounds = read_bed_h5(a.source) if a.source.suffix == ".h5" else read_dump(a.source)
    (xlo, xhi), (ylo, yhi), _ = bounds
    lx, ly = xhi - xlo, yhi - ylo
    pos[:, 0] = xlo + np.mod(pos[:, 0] - xlo, lx)
    pos[:, 1] = ylo + np.mod(pos[:, 1] - ylo, ly)
    per, npairs, nwall, max_ov = contacts(pos, radii, lx, ly)
    rattlers = int((per + (pos[:, 2] < radii) == 0).sum())
    z_pp = 2.0 * npairs / len(pos)
    nonratt = per[(per + (pos[:, 2] < radii)) > 0]
    print(f"source bed: {len(pos)} spheres, mean contacts/sphere {z_pp:.3f} (particle-particle), "
          f"{(per[per > 0]).mean():.3f} without rattlers, {nwall} wall contacts, {rattlers} rattlers, "
          f"max overlap {max_ov:.3e} m, max speed {np.linalg.norm(vel, axis=1).max():.3e} m/s")

    nx, ny = a.tiles
    tiles = [pos + np.array([i * lx, j * ly, 0.0]) for j in range(ny) for i in range(nx)]
    big = np.concatenate(tiles)
    r_big = np.tile(radii, nx * ny)
    v_big = np.tile(vel, (nx * ny, 1)) if a.keep_velocities else np.zeros_like(big)
    ztop = float((big[:, 2] + r_big).max())
    box = (xlo, xlo + nx * lx, ylo, ylo + ny * ly, 0.0, round(ztop + 0.1, 6))
    vsolid = float(np.sum(4.0 / 3.0 * np.pi * r_big ** 3))
    phi = vsolid / ((box[1] - box[0]) * (box[3] - box[2]) * ztop)
    a.out.mkdir(parents=True, exist_ok=True)
    title = f"{a.name}: {a.source.name} tiled {nx}x{ny}, " + (
        "with its velocities" if a.keep_velocities else "velocities zeroed")
    write_data_file(a.out / f"{a.name}.data", big, v_big, r_big, box, title)
    write_h5(a.out / f"{a.name}.h5", big, v_big, r_big, box, case=a.name, description=title,
             tiles=np.array([nx, ny]), coordination_pp=z_pp, packing_fraction_maxz=phi,
             order="atom id i+1 of the LIGGGHTS data file is row i; tile-major, x fastest")
    print(f"wrote {a.out / (a.name + '.data')} and .h5: {len(big)} spheres, box {box}, "
          f"packing fraction (max z+R) {phi:.4f}")


if __name__ == "__main__":
    main()
