#!/usr/bin/env python3
"""Plot the settle8k reference series (seed Fig. 1 style): kinetic energy, mean speed
and packing fraction against time, frictional and frictionless.
Writes reference/settle8k_series.png."""
from __future__ import annotations

import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from common import REFERENCE  # noqa: E402


def load(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def main() -> None:
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    for name, style in (("settle8k", "-"), ("settle8k-frictionless", "--")):
        s = load(REFERENCE / f"{name}_series.csv")
        t = s["time_s"]
        ax[0].semilogy(t, [max(v, 1e-12) for v in s["ke_trans_J"]], style, label=name)
        ax[1].semilogy(t, s["mean_speed_m_s"], style, label=name)
        ax[2].plot(t, s["packing_fraction"], style, label=name)
    ax[0].set_ylabel("translational kinetic energy (J)")
    ax[1].set_ylabel("mean speed (m/s)")
    ax[2].set_ylabel("packing fraction, height max(z+R)")
    for a in ax:
        a.set_xlabel("time (s)")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("LIGGGHTS 3.8.0, 8,000 ice spheres, e = 0.5, mu = 0.3 / 0, dt = 5e-6 s")
    fig.tight_layout()
    fig.savefig(REFERENCE / "settle8k_series.png", dpi=90)


if __name__ == "__main__":
    main()
