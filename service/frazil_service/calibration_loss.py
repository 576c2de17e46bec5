"""A calibration's loss (issue 31; the rules are proto/calibration.json's "loss", explained in
docs/calibration.md): L = sum_k w_k r_k^2 over the targets, each residual normalised by its
uncertainty, from a run's series (result.h5, or the statistics stream's record while it
runs: results.series_source) and its impact statistics (impacts.py).

    point    r = (s(t) - m) / sigma             s linearly interpolated between rows
    curve    r^2 = (1/N) sum_i ((s(t_i) - m_i) / sigma)^2    on the measured times only
    impacts  r = (q(t) - m) / sigma             q over the windows ending at or before t
    log space: ln s and ln m in place of s and m (sigma then relative).

The intermediate loss of a running trial (`upto` = its latest row's time) is the loss
foreseen from what has happened by then: the point and impact targets whose time has passed,
and each curve's mean r^2 over its points at or before `upto`. It reaches the final loss once
the last target time has passed. It estimates the final loss rather than bounding it, as
Optuna's median pruner needs: that pruner stops a trial whose best intermediate value so far
is worse than the finished trials' median at the same engine step, so a value that only grows
(a partial sum) would never be pruned.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from frazil_proto import impacts as impact_bins

TINY = 1e-300  # ln of a non-positive simulated value: a very large residual, not a NaN


class LossError(ValueError):
    """The run lacks what a target needs (no series, a time past its end)."""


def _speed_values() -> np.ndarray:
    e = impact_bins.speed_edges()
    return np.concatenate([[e[0]], np.sqrt(e[:-1] * e[1:]), [e[-1]]])


def _median_speed(counts: np.ndarray) -> Optional[float]:
    n = float(counts.sum())
    if n <= 0:
        return None
    e = impact_bins.speed_edges()
    cum = np.cumsum(counts)
    k = int(np.searchsorted(cum, n / 2.0))
    if k == 0:
        return float(e[0])
    if k >= len(counts) - 1:
        return float(e[-1])
    before = float(cum[k - 1])
    frac = (n / 2.0 - before) / float(counts[k])
    lo, hi = math.log(e[k - 1]), math.log(e[k])
    return float(math.exp(lo + frac * (hi - lo)))


def impact_statistic(name: str, data: impact_bins.Impacts, upto: float) -> Optional[float]:
    """One statistic of proto/calibration.json "impact_statistics" over the windows that end
    at or before `upto`; None where no contact was counted (a mean of nothing)."""
    kind, _, what = name.partition("_")
    rows = data.time <= upto + 1e-12
    if what == "impacts":
        return float(data.counts(kind, "speed")[rows].sum())
    if what.startswith("speed"):
        counts = data.counts(kind, "speed")[rows].sum(axis=0).astype(np.float64)
        if what == "speed_median":
            return _median_speed(counts)
        n = counts.sum()
        return float((counts * _speed_values()).sum() / n) if n > 0 else None
    counts = data.counts(kind, "restitution")[rows].sum(axis=0).astype(np.float64)
    e = impact_bins.restitution_edges()
    n = counts.sum()
    return float((counts * 0.5 * (e[:-1] + e[1:])).sum() / n) if n > 0 else None


def _r(sim: float, meas: float, sigma: float, log: bool) -> float:
    if log:
        return (math.log(max(sim, TINY)) - math.log(meas)) / sigma
    return (sim - meas) / sigma


def evaluate(targets: list[dict], series: dict[str, np.ndarray], impacts: Optional[impact_bins.Impacts],
             duration: float, upto: Optional[float] = None) -> tuple[float, list[dict]]:
    """(loss, one value per target) of a run. `upto` None: the whole run (every target must be
    there, else LossError); a time: the intermediate loss by then (module docstring)."""
    time = series.get("time")
    if time is None or time.size == 0:
        raise LossError("the run has no series rows")
    last = float(time[-1])
    final = upto is None
    upto = last if final else upto
    total, out = 0.0, []
    for k, t in enumerate(targets):
        log = t.get("space") == "log"
        sigma, weight = float(t["sigma"]), float(t.get("weight", 1.0))
        name = t["name"]  # calibration_spec.check names every target
        row = {"name": name, "sigma": sigma, "weight": weight, "simulated": None, "residual_squared": None,
               "within_sigma": None}
        if "impacts" in t:
            when = float(t.get("time", duration))
            row.update(kind="impacts", measured=float(t["value"]), time=when)
            if when > upto + 1e-12:
                if final:
                    raise LossError(f"target {name}: the run ends at {last:g} s, before {when:g} s")
                out.append(row)
                continue
            if impacts is None:
                raise LossError(f"target {name}: the run has no impact statistics")
            q = impact_statistic(t["impacts"], impacts, when)
            row["simulated"] = q
            r2 = _r(q, float(t["value"]), sigma, log) ** 2 if q is not None else (1.0 / TINY if final else None)
        elif "curve" in t:
            ct, cv = np.asarray(t["curve"]["time"], float), np.asarray(t["curve"]["value"], float)
            values = series.get(t["series"])
            if values is None:
                raise LossError(f"target {name}: the run has no series {t['series']!r}")
            seen = ct <= upto + 1e-12
            if final and ct[-1] > last + 1e-9:
                raise LossError(f"target {name}: the run ends at {last:g} s, before the curve's {ct[-1]:g} s")
            sim = np.interp(ct[seen], time, values)
            row.update(kind="curve", measured=cv.tolist(), time=ct.tolist(),
                       simulated=[float(x) for x in sim] + [None] * int((~seen).sum()))
            # Intermediate: the mean over the points seen so far (module docstring).
            r2 = (sum(_r(float(s), float(m), sigma, log) ** 2 for s, m in zip(sim, cv[seen])) / int(seen.sum())
                  if seen.any() else None)
        else:
            when = float(t["time"])
            values = series.get(t["series"])
            if values is None:
                raise LossError(f"target {name}: the run has no series {t['series']!r}")
            row.update(kind="point", measured=float(t["value"]), time=when)
            if when > upto + 1e-9:
                if final:
                    raise LossError(f"target {name}: the run ends at {last:g} s, before {when:g} s")
                out.append(row)
                continue
            s = float(np.interp(when, time, values))
            row["simulated"] = s
            r2 = _r(s, float(t["value"]), sigma, log) ** 2
        if r2 is not None:
            row["residual_squared"] = r2
            row["within_sigma"] = bool(r2 <= 1.0)
            total += weight * r2
        out.append(row)
    return total, out

