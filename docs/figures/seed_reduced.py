"""Plot the reduced seed run (8,000 ice spheres, e = 0.5, mu = 0.3, 0.5 s) against the
LIGGGHTS 3.8 reference of the same case (bench/peers/liggghts/reference/settle8k_series.csv).

    frazil-engine run proto/examples/valid/seed_reduced_e05_frictional.json --out /tmp/seed
    .venv/bin/python docs/figures/seed_reduced.py /tmp/seed/result.h5 docs/figures/seed_reduced.png
"""
import csv
import sys
from pathlib import Path

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PEER = ROOT / "bench/peers/liggghts/reference/settle8k_series.csv"


def main(result: str, out: str) -> None:
    with h5py.File(result, "r") as f:
        s = {k: f["series"][k][:] for k in f["series"]}
    with open(PEER) as fh:
        rows = list(csv.DictReader(fh))
    peer = {k: [float(r[k]) for r in rows] for k in rows[0]}
    peer_ke = [a + b for a, b in zip(peer["ke_trans_J"], peer["ke_rot_J"])]

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    ax[0].semilogy(s["time"], s["kinetic_energy"], label="Frazil")
    ax[0].semilogy(peer["time_s"], peer_ke, "--", label="LIGGGHTS 3.8")
    ax[0].set(xlabel="t (s)", ylabel="kinetic energy (J)", title="kinetic energy")
    ax[1].plot(s["time"], s["mean_speed"], label="Frazil")
    ax[1].plot(peer["time_s"], peer["mean_speed_m_s"], "--", label="LIGGGHTS 3.8")
    ax[1].set(xlabel="t (s)", ylabel="mean speed (m/s)", title="mean particle speed")
    ax[2].plot(s["time"], s["packing_fraction"], label="Frazil, height max(z+R)")
    ax[2].plot(s["time"], s["packing_fraction_p99"], ":", label="Frazil, height p99(z+R)")
    ax[2].plot(peer["time_s"], peer["packing_fraction"], "--", label="LIGGGHTS 3.8, max(z+R)")
    ax[2].set(xlabel="t (s)", ylabel="packing fraction", title="packing fraction")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("8,000 ice spheres settling, e = 0.5, mu = 0.3 (seed case, reduced)")
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
