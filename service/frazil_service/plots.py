"""PNG plots with matplotlib (Agg, no pyplot: each figure is its own object, thread-safe).

Per job: kinetic energy (log y), mean speed, packing fraction (max and p99 heights) over
time, the restitution profile e(v0) the job used, and the impact statistics at first
touch (impacts.py). Per study the same four with every
member overlaid: the founding paper's Figure 1 in one request.
"""
from __future__ import annotations

import io
import threading
from typing import Iterable, Optional

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from frazil_proto import diagnostics  # noqa: E402
from frazil_proto import impacts as impact_bins  # noqa: E402

from .impacts import phases  # noqa: E402

TITLES = {
    "kinetic_energy": ("kinetic energy", "J"),
    "mean_speed": ("mean speed", "m/s"),
    "packing_fraction": ("packing fraction", "1"),
    "cor_profile": ("coefficient of restitution e(v0)", "1"),
}

def series_title(name: str) -> tuple[str, str]:
    """(what, unit) of a series: the paper's four as before, the rest from proto/diagnostics.json."""
    if name in TITLES:
        return TITLES[name]
    s = diagnostics.series().get(name)
    return (s.description, s.unit) if s else (name.replace("_", " "), "?")


_lock = threading.Lock()  # font cache and mathtext are shared state


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def _new(title: str) -> tuple[Figure, object]:
    fig = Figure(figsize=(7.0, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _positive(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, float).copy()
    y[~(y > 0)] = np.nan
    return y


def series_plot(name: str, members: Iterable[tuple[str, dict]], title: Optional[str] = None) -> bytes:
    """members: (label, series dict) or (label, series dict, line style kwargs) tuples; one
    line per member (two for packing fraction of a single job: max height and p99)."""
    members = [(m[0], m[1], m[2] if len(m) > 2 else {}) for m in members]
    what, unit = series_title(name)
    with _lock:
        fig, ax = _new(title or what)
        single = len(members) == 1
        drawn = 0
        for label, s, style in members:
            t = s.get("time")
            if t is None or len(t) == 0:
                continue
            if name.startswith("kinetic_energy"):
                ax.plot(t, _positive(s.get(name, np.full_like(t, np.nan))), label=label, **style)
            elif name == "mean_speed":
                ax.plot(t, s.get("mean_speed", np.full_like(t, np.nan)), label=label, **style)
            elif name == "packing_fraction":
                line, = ax.plot(t, s.get("packing_fraction", np.full_like(t, np.nan)),
                                label=f"{label}: max height" if single else label, **style)
                if "packing_fraction_p99" in s:
                    ax.plot(t, s["packing_fraction_p99"], linestyle="--", color=line.get_color(),
                            label=f"{label}: p99 height" if single else None)
            else:
                ax.plot(t, s.get(name, np.full_like(t, np.nan)), label=label, **style)
            drawn += 1
        if name.startswith("kinetic_energy"):
            ax.set_yscale("log")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{what} ({unit})")
        if not drawn:
            ax.text(0.5, 0.5, "no series yet", transform=ax.transAxes, ha="center", va="center")
        elif len(members) <= 16:
            ax.legend(fontsize="small")
        return _png(fig)


def cor_plot(members: Iterable[tuple[str, dict, Optional[dict]]], title: Optional[str] = None) -> bytes:
    """members: (label, the pairs' profile, the walls' or None if the same); a profile is the
    engine's {"model", "label", "speeds", "e"} (jobdoc.py, "restitution profile"): e(v0) is
    drawn as the engine sampled it, never recomputed here (issue 30)."""
    with _lock:
        fig, ax = _new(title or TITLES["cor_profile"][0])
        seen = set()
        for label, pair, wall in members:
            key = (pair["label"], tuple(pair["e"]))
            if key in seen and wall is None:
                continue  # study members differing only in friction share one profile
            seen.add(key)
            line, = ax.plot(pair["speeds"], pair["e"], label=label or pair["label"])
            if wall is not None and wall != pair:
                ax.plot(wall["speeds"], wall["e"], linestyle="--", color=line.get_color(),
                        label=f"{label} (wall)" if label else f"wall: {wall['label']}")
        ax.set_xscale("log")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("normal impact speed v0 (m/s)")
        ax.set_ylabel("e")
        ax.legend(fontsize="small")
        return _png(fig)


def impacts_plot(data: impact_bins.Impacts, title: Optional[str] = None) -> bytes:
    """2 x 2: impact speed (log x) and e chosen, pair and wall contacts, one line per third
    of the run (the share of that third's new contacts in each bin; the under- and
    overflow counts in the legend, as they have no width on a log axis)."""
    se, re_ = impact_bins.speed_edges(), impact_bins.restitution_edges()
    with _lock:
        fig = Figure(figsize=(10.0, 7.0), layout="constrained")
        axes = fig.subplots(2, 2)
        if title:
            fig.suptitle(title)
        drawn = 0
        for col, kind in enumerate(impact_bins.KINDS):
            ax_s, ax_e = axes[0][col], axes[1][col]
            for name, lo, hi, mask in phases(data.time):
                speed = data.counts(kind, "speed")[mask].sum(axis=0).astype(float)
                rest = data.counts(kind, "restitution")[mask].sum(axis=0).astype(float)
                n = speed.sum()
                if n <= 0:
                    continue
                under, over = int(speed[0]), int(speed[-1])
                label = f"{name}: t in ({lo:.3g}, {hi:.3g}] s, {int(n)} contacts"
                if under or over:
                    label += f" ({under} < {se[0]:g}, {over} >= {se[-1]:g} m/s)"
                step = ax_s.stairs(speed[1:-1] / n, se, label=label)
                ax_e.stairs(rest / max(rest.sum(), 1.0), re_, label=name, color=step.get_edgecolor())
                drawn += 1
            ax_s.set_xscale("log")
            ax_s.set_xlabel("normal approach speed |v_n| at first touch (m/s)")
            ax_s.set_title(f"{kind} contacts: impact speed")
            ax_e.set_xlim(0, 1)
            ax_e.set_xlabel("e chosen at first touch")
            ax_e.set_title(f"{kind} contacts: restitution")
            for ax in (ax_s, ax_e):
                ax.set_ylabel("share of new contacts")
                ax.grid(True, alpha=0.3)
                if ax.get_legend_handles_labels()[0]:
                    ax.legend(fontsize="x-small")
        if not drawn:
            axes[0][0].text(0.5, 0.5, "no contacts yet", transform=axes[0][0].transAxes, ha="center", va="center")
        return _png(fig)
