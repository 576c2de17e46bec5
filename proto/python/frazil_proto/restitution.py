"""The restitution profile e(v0) of a job's `restitution` model (proto/job.schema.json).

The same models as the engine (engine/src/contact/restitution.cpp), evaluated in numpy for
plots and recordings (the service and the viewer both use this module):

- constant: e;
- higa (Higa et al. 1998): e = e_max for v0 <= v_c, else e_max (v0/v_c)^(-log10(v0/v_c));
- table: monotone cubic (PCHIP, Fritsch-Butland slopes, limited one-sided ends) in log v
  through the measured (v, e) points, clamped to the end values outside them;

then v0 is floored at v_min and e clamped to [e_min, 1]. The engine's own implementation
is the reference; tests/viewer/test_cor_colormap.py checks this one against closed forms and the engine.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

E_MIN_DEFAULT = 0.01
V_MIN_DEFAULT = 1e-4


def higa(v: np.ndarray, e_max: float, v_c: float) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    ratio = np.maximum(v, np.finfo(float).tiny) / v_c
    l = np.log10(ratio)
    return np.where(v <= v_c, e_max, e_max * np.power(10.0, -l * l))


def pchip_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Slopes of the shape-preserving piecewise cubic Hermite interpolant (Moler, NCM ch. 3)."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n = x.shape[0]
    h = np.diff(x)
    delta = np.diff(y) / h
    m = np.zeros(n)
    if n == 2:
        m[:] = delta[0]
        return m
    for k in range(1, n - 1):
        if delta[k - 1] * delta[k] <= 0:
            m[k] = 0.0
        else:  # weighted harmonic mean keeps the interpolant monotone
            w1 = 2 * h[k] + h[k - 1]
            w2 = h[k] + 2 * h[k - 1]
            m[k] = (w1 + w2) / (w1 / delta[k - 1] + w2 / delta[k])

    def end(h0, h1, d0, d1):
        s = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
        if s * d0 <= 0:
            return 0.0
        if d0 * d1 <= 0 and abs(s) > abs(3 * d0):
            return 3 * d0
        return s

    m[0] = end(h[0], h[1], delta[0], delta[1])
    m[-1] = end(h[-1], h[-2], delta[-1], delta[-2])
    return m


def pchip_eval(x: np.ndarray, y: np.ndarray, m: np.ndarray, t: np.ndarray) -> np.ndarray:
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    t = np.asarray(t, float)
    k = np.clip(np.searchsorted(x, t, side="right") - 1, 0, x.shape[0] - 2)
    h = x[k + 1] - x[k]
    s = (t - x[k]) / h
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s * s * (3 - 2 * s)
    h11 = s * s * (s - 1)
    out = h00 * y[k] + h10 * h * m[k] + h01 * y[k + 1] + h11 * h * m[k + 1]
    out = np.where(t <= x[0], y[0], out)
    return np.where(t >= x[-1], y[-1], out)


def restitution(model: Mapping, v0) -> np.ndarray:
    """e(v0) for one `restitution` object of a job document; v0 in m/s (array-like)."""
    kind = model.get("model", "constant")
    v = np.maximum(np.asarray(v0, dtype=float), float(model.get("v_min", V_MIN_DEFAULT)))
    if kind == "constant":
        e = np.full_like(v, float(model["e"]))
    elif kind == "higa":
        e = higa(v, float(model["e_max"]), float(model["v_c"]))
    elif kind == "table":
        pts = np.asarray(model["points"], dtype=float)
        lx = np.log(pts[:, 0])
        e = pchip_eval(lx, pts[:, 1], pchip_slopes(lx, pts[:, 1]), np.log(v))
    else:
        raise ValueError(f"unknown restitution model {kind!r}")
    return np.clip(e, float(model.get("e_min", E_MIN_DEFAULT)), 1.0)


def speed_grid(model: Mapping, v_max: float = 3.0, n: int = 301) -> np.ndarray:
    """The v0 samples a profile is drawn at: 0..v_max m/s, widened to show a table's last point."""
    top = v_max
    if model.get("model") == "higa":
        top = max(top, 4.0 * float(model["v_c"]))
    elif model.get("model") == "table":
        top = max(top, 1.1 * float(np.asarray(model["points"], float)[-1, 0]))
    return np.linspace(0.0, top, n)


def describe(model: Mapping) -> str:
    """One line naming the model and its parameters, for labels."""
    kind = model.get("model", "constant")
    if kind == "constant":
        return f"constant e {model['e']:g}"
    if kind == "higa":
        return f"Higa e_max {model['e_max']:g}, v_c {model['v_c']:g} m/s"
    return f"table of {len(model['points'])} points (PCHIP in log v)"
