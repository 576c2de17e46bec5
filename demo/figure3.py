"""Figure 3 (ours, not the paper's): how fast contacts begin, and the restitution the model
chose for them, before, during and after the bed forms, every case on one plot.

From result.h5 /impacts (layout: proto/impacts.json, docs/engine.md): per diagnostics
window the new contacts' normal approach speeds in log bins and the e chosen for them.
The phases come from each case's kinetic energy, so that they mean the same thing in
every case:
  before  the cloud falls, and the first layers meet the ground: up to the peak of the
          kinetic energy (gravity still feeds more than the impacts take);
  during  from that peak until the kinetic energy falls below a tenth of it;
  after   the rest (if the energy never falls that far, the last quarter of the run).
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from frazil_proto import impacts as impact_bins  # noqa: E402

PHASES = ("before", "during", "after")
KINDS = ("pair", "wall")


@dataclass
class CaseImpacts:
    label: str
    frictional: bool
    bounds: tuple[float, float]             # t_peak, t_settled
    speed: dict[str, dict[str, np.ndarray]]  # phase -> kind -> counts (with under/overflow)
    restitution: dict[str, dict[str, np.ndarray]]


def phase_bounds(time: np.ndarray, ke: np.ndarray) -> tuple[float, float]:
    k = int(np.argmax(ke))
    t_peak = float(time[k])
    low = np.nonzero(ke[k:] < 0.1 * ke[k])[0]
    t_settled = float(time[k + low[0]]) if len(low) else float(time[0] + 0.75 * (time[-1] - time[0]))
    return t_peak, max(t_peak, t_settled)


def phase_of(t: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    return np.where(t <= bounds[0], 0, np.where(t <= bounds[1], 1, 2))


def load(label: str, frictional: bool, result: pathlib.Path) -> CaseImpacts | None:
    with h5py.File(result, "r") as f:
        if "impacts" not in f:
            return None
        g = f["impacts"]
        tw = g["time"][:]
        bounds = phase_bounds(f["series"]["time"][:], f["series"]["kinetic_energy"][:])
        ph = phase_of(tw, bounds)
        speed = {p: {k: g[k]["speed"][:][ph == i].sum(axis=0) for k in KINDS} for i, p in enumerate(PHASES)}
        rest = {p: {k: g[k]["restitution"][:][ph == i].sum(axis=0) for k in KINDS} for i, p in enumerate(PHASES)}
    return CaseImpacts(label, frictional, bounds, speed, rest)


def share_below(counts: np.ndarray, v: float) -> float:
    """Share of the counted contacts with approach speed below v (v on a bin edge)."""
    edges = impact_bins.speed_edges()
    total = counts.sum()
    if total == 0:
        return float("nan")
    k = int(np.searchsorted(edges, v * (1 + 1e-9)))  # bins [0, k) of the inner ones lie below v
    return float((counts[0] + counts[1:1 + k - 1].sum()) / total) if k > 0 else float(counts[0] / total)


def _style(c: CaseImpacts, i: int) -> dict:
    return {"color": plt.cm.viridis(i / 5.0), "linestyle": "-" if c.frictional else "--"}


def figure3(cases: list[CaseImpacts], out_dir: pathlib.Path) -> list[pathlib.Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    edges = impact_bins.speed_edges()
    centres = np.sqrt(edges[:-1] * edges[1:])
    e_edges = impact_bins.restitution_edges()
    e_centres = 0.5 * (e_edges[:-1] + e_edges[1:])
    models = list(dict.fromkeys(c.label.split(", friction")[0] for c in cases))  # in the study's order
    written = []

    fig, axes = plt.subplots(len(KINDS), len(PHASES), figsize=(13, 7), sharex=True, constrained_layout=True,
                             squeeze=False)
    for r, kind in enumerate(KINDS):
        for col, phase in enumerate(PHASES):
            ax = axes[r][col]
            for c in cases:
                n = c.speed[phase][kind]
                total = n.sum()
                if total == 0:
                    continue
                i = models.index(c.label.split(", friction")[0])
                ax.step(centres, n[1:-1] / total, where="mid", label=f"{c.label} ({int(total):,})", **_style(c, i))
            ax.axvline(1.0, color="grey", lw=0.8, ls=":")
            ax.set_xscale("log")
            ax.set(title=f"{kind} contacts, {phase} the bed forms" if phase != "during" else f"{kind} contacts, while the bed forms",
                   ylabel="share of new contacts per bin" if col == 0 else None)
            if r == len(KINDS) - 1:
                ax.set_xlabel("normal approach speed at first touch (m/s)")
    axes[0][0].legend(fontsize=6, ncol=1, loc="upper left")
    fig.suptitle("Figure 3a: impact speeds of new contacts (solid: frictional, dashed: frictionless; "
                 "dotted line: 1 m/s; legend: contacts counted)")
    p = out_dir / "figure3_impact_speed.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    written.append(p)

    fig, axes = plt.subplots(1, len(PHASES), figsize=(13, 4), sharey=True, constrained_layout=True)
    for col, phase in enumerate(PHASES):
        ax = axes[col]
        for c in cases:
            n = c.restitution[phase]["pair"] + c.restitution[phase]["wall"]
            total = n.sum()
            if total == 0:
                continue
            i = models.index(c.label.split(", friction")[0])
            ax.step(e_centres, n / total, where="mid", label=c.label, **_style(c, i))
        ax.set(title=f"{phase} the bed forms" if phase != "during" else "while the bed forms",
               xlabel="restitution e chosen at first touch", ylabel="share of new contacts" if col == 0 else None,
               xlim=(0, 1))
    axes[0].legend(fontsize=6)
    fig.suptitle("Figure 3b: the restitution applied, all contacts (particle-particle and wall)")
    p = out_dir / "figure3_restitution.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    written.append(p)
    return written
