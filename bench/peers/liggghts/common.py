"""Shared constants and file writers for the LIGGGHTS peer benchmark.

Material and geometry follow shared/docs/physics.md sections 1, 5 and 6 (the seed
paper's ice). Units are SI throughout.
"""
from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CACHE = HERE / "cache"
REFERENCE = HERE / "reference"

RHO = 917.0          # kg/m3
E_YOUNG = 8.98e9     # Pa
NU = 0.31
RADIUS = 0.015       # m, mono-sized
SPACING = 0.036      # m, 2.4 R
Z_LOWEST = 0.14      # m, lowest grid centres
SEED = 20240517      # deterministic cloud seed


def open_text(path: Path, mode: str = "rt"):
    """Open a text file, transparently gzipped if the name ends in .gz."""
    if str(path).endswith(".gz"):
        return gzip.open(path, mode)
    return open(path, mode)


def write_data_file(path: Path, pos: np.ndarray, vel: np.ndarray, radii: np.ndarray,
                    box: tuple[float, float, float, float, float, float],
                    title: str) -> None:
    """Write a LIGGGHTS `read_data` file for `atom_style sphere`.

    Atoms lines are `id type diameter density x y z`; Velocities lines are
    `id vx vy vz wx wy wz` (angular velocities zero). Atom id i+1 is row i of the
    arrays, the same order as the HDF5 file.
    """
    n = len(pos)
    xlo, xhi, ylo, yhi, zlo, zhi = box
    with open_text(path, "wt") as f:
        f.write(f"LIGGGHTS data file: {title}\n\n")
        f.write(f"{n} atoms\n1 atom types\n\n")
        f.write(f"{xlo:.17g} {xhi:.17g} xlo xhi\n")
        f.write(f"{ylo:.17g} {yhi:.17g} ylo yhi\n")
        f.write(f"{zlo:.17g} {zhi:.17g} zlo zhi\n\n")
        f.write("Atoms\n\n")
        ids = np.arange(1, n + 1)
        for i in range(n):
            x, y, z = pos[i]
            f.write(f"{ids[i]} 1 {2.0 * radii[i]:.17g} {RHO:.17g} {x:.17g} {y:.17g} {z:.17g}\n")
        f.write("\nVelocities\n\n")
        for i in range(n):
            vx, vy, vz = vel[i]
            f.write(f"{ids[i]} {vx:.17g} {vy:.17g} {vz:.17g} 0 0 0\n")


def write_h5(path: Path, pos: np.ndarray, vel: np.ndarray, radii: np.ndarray,
             box: tuple[float, float, float, float, float, float], **attrs) -> None:
    """HDF5 for our engine: `positions` (N x 3, m), `radii` (N, m),
    `velocities` (N x 3, m/s); box and provenance as file attributes."""
    import h5py

    with h5py.File(path, "w") as f:
        kw = dict(compression="gzip", compression_opts=4, shuffle=True)
        f.create_dataset("positions", data=np.asarray(pos, dtype=np.float64), **kw)
        f.create_dataset("radii", data=np.asarray(radii, dtype=np.float64), **kw)
        f.create_dataset("velocities", data=np.asarray(vel, dtype=np.float64), **kw)
        f.attrs["box"] = np.asarray(box, dtype=np.float64)
        f.attrs["box_layout"] = "xlo xhi ylo yhi zlo zhi; x and y periodic, ground plane z = 0"
        f.attrs["density"] = RHO
        f.attrs["youngs_modulus"] = E_YOUNG
        f.attrs["poisson_ratio"] = NU
        f.attrs["units"] = "SI"
        for k, v in attrs.items():
            f.attrs[k] = v
