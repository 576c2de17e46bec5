#!/usr/bin/env python3
"""Compare a Frazil settle8k series with LIGGGHTS's, print the agreement figures and plot.

Both CSVs have the peer columns (run.py SERIES_HEADER): step, time_s, ke_trans_J,
ke_rot_J, mean_speed_m_s, max_speed_m_s, zmax_plus_R_m, packing_fraction, coordination.
`run.py settle8k --ranks 2 --vs-engine` writes ours to work/settle8k-frazil-t2/series.csv
and LIGGGHTS's to work/settle8k-np2/series.csv.

    python3 compare_settle.py FRAZIL.csv LIGGGHTS.csv [--plot OUT.png]

Prints, for the kinetic energy E(t) = translational + rotational:
  ke_rel_dev_max_fall   max |E_f / E_l - 1| while E_l > 10 % of its peak (fall and impact)
  ke_integral_ratio     integral of E_f dt over integral of E_l dt (whole run)
  ke_log_rms            rms of log10(E_f / E_l) over the whole run (decades)
and the final packing fraction and coordination of both.
"""
from __future__ import annotations

import argparse
import csv
import math


def read(path: str) -> dict[str, list[float]]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("frazil")
    ap.add_argument("liggghts")
    ap.add_argument("--plot", default=None)
    ap.add_argument("--label", default="Frazil")
    a = ap.parse_args()
    f, g = read(a.frazil), read(a.liggghts)
    ef = {round(t, 9): x + y for t, x, y in zip(f["time_s"], f["ke_trans_J"], f["ke_rot_J"])}
    eg = {round(t, 9): x + y for t, x, y in zip(g["time_s"], g["ke_trans_J"], g["ke_rot_J"])}
    times = sorted(set(ef) & set(eg))
    peak = max(eg[t] for t in times)
    fall = [abs(ef[t] / eg[t] - 1) for t in times if eg[t] > 0.1 * peak]
    dt = times[1] - times[0]
    integ = sum(ef[t] for t in times) * dt / (sum(eg[t] for t in times) * dt)
    logs = [math.log10(ef[t] / eg[t]) for t in times if ef[t] > 0 and eg[t] > 0]
    print(f"points {len(times)}  ke_peak_liggghts {peak:.6g} J")
    print(f"ke_rel_dev_max_fall {max(fall):.4f}")
    print(f"ke_integral_ratio {integ:.4f}")
    print(f"ke_log_rms {math.sqrt(sum(x * x for x in logs) / len(logs)):.4f}")
    print(f"packing_final frazil {f['packing_fraction'][-1]:.4f} liggghts {g['packing_fraction'][-1]:.4f} "
          f"diff {f['packing_fraction'][-1] - g['packing_fraction'][-1]:+.4f}")
    print(f"coordination_final frazil {f['coordination'][-1]:.3f} liggghts {g['coordination'][-1]:.3f}")
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
        ax[0].semilogy(f["time_s"], [x + y for x, y in zip(f["ke_trans_J"], f["ke_rot_J"])], label=a.label)
        ax[0].semilogy(g["time_s"], [x + y for x, y in zip(g["ke_trans_J"], g["ke_rot_J"])], "--", label="LIGGGHTS 3.8")
        ax[0].set(xlabel="t (s)", ylabel="kinetic energy (J)", title="kinetic energy")
        ax[1].plot(f["time_s"], f["packing_fraction"], label=a.label)
        ax[1].plot(g["time_s"], g["packing_fraction"], "--", label="LIGGGHTS 3.8")
        ax[1].set(xlabel="t (s)", ylabel="packing fraction (height max z+R)", title="packing fraction", ylim=(0, 0.65))
        ax[2].plot(f["time_s"], f["coordination"], label=a.label)
        ax[2].plot(g["time_s"], g["coordination"], "--", label="LIGGGHTS 3.8")
        ax[2].set(xlabel="t (s)", ylabel="contacts per sphere", title="coordination")
        for x in ax:
            x.legend()
        fig.suptitle("settle8k: 8,000 ice spheres, e = 0.5, mu = 0.3, same initial cloud, same contact model")
        fig.savefig(a.plot, dpi=110)
        print(f"wrote {a.plot}")


if __name__ == "__main__":
    main()
