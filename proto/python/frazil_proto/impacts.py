"""Impact statistics per contact at first touch (proto/impacts.json): bins, labels, reading.

The engine counts every new contact once, its normal approach speed |v_n| and the e its
restitution model chose, particle-particle ("pair") and particle-wall ("wall") apart, one
histogram row per diagnostics row. result.h5 holds them under /impacts (docs/engine.md),
the Statistics wire message carries each row (codec.Stats.impacts).

    from frazil_proto import impacts
    edges = impacts.speed_edges()            # 51 edges, m/s
    rows = impacts.read("result.h5")         # time, pair_speed [W, 52], ...
"""
from __future__ import annotations

import functools
import json
import pathlib
from dataclasses import dataclass
from typing import Optional

import numpy as np

PATH = pathlib.Path(__file__).resolve().parents[2] / "impacts.json"

KINDS = ("pair", "wall")
QUANTITIES = ("speed", "restitution")
GROUP = "impacts"
# The four count arrays, as named in codec.Stats.impacts and in read()'s result.
FIELDS = tuple(f"{k}_{q}" for k in KINDS for q in QUANTITIES)


@functools.lru_cache(maxsize=1)
def definition() -> dict:
    """proto/impacts.json as a dict."""
    return json.loads(PATH.read_text())


def speed_edges() -> np.ndarray:
    """The speed bin edges, m/s: 10**(exponent_min + k / per_decade) (51 of them). The
    same double values as the engine's (both are the libm pow of the same argument)."""
    s = definition()["speed"]
    lo, hi, per = int(s["exponent_min"]), int(s["exponent_max"]), int(s["per_decade"])
    return np.array([10 ** (lo + k / per) for k in range((hi - lo) * per + 1)], dtype=np.float64)


def restitution_edges() -> np.ndarray:
    """The restitution bin edges: min + (max - min) * k / bins (21 of them)."""
    r = definition()["restitution"]
    lo, hi, n = float(r["min"]), float(r["max"]), int(r["bins"])
    return np.array([lo + (hi - lo) * k / n for k in range(n + 1)], dtype=np.float64)


def speed_columns() -> int:
    """Columns of a speed row: underflow, the bins, overflow (52)."""
    return int(definition()["speed"]["columns"])


def restitution_columns() -> int:
    return int(definition()["restitution"]["columns"])


def columns(quantity: str) -> int:
    return speed_columns() if quantity == "speed" else restitution_columns()


def _g(x: float) -> str:
    return f"{x:.3g}"


def speed_labels() -> list[str]:
    """One label per speed column: '<1e-04', '[1e-04, 0.000126)', ..., '>=10'."""
    e = speed_edges()
    return ([f"<{_g(e[0])}"] + [f"[{_g(a)}, {_g(b)})" for a, b in zip(e[:-1], e[1:])] + [f">={_g(e[-1])}"])


def restitution_labels() -> list[str]:
    e = restitution_edges()
    labels = [f"[{_g(a)}, {_g(b)})" for a, b in zip(e[:-1], e[1:])]
    labels[-1] = f"[{_g(e[-2])}, {_g(e[-1])}]"   # e == max counts in the last bin
    return labels


def speed_column(v: float) -> int:
    """The column a speed counts in (the engine's rule: NaN counts as underflow)."""
    if not v >= 0:
        return 0
    return int(np.searchsorted(speed_edges(), v, side="right"))


def restitution_bin(e: float) -> int:
    """The bin an e counts in (the engine's rule: clamped to the bins, NaN in the first)."""
    if not e >= 0:
        return 0
    n = restitution_columns()
    return int(min(max(np.searchsorted(restitution_edges(), e, side="right") - 1, 0), n - 1))


@dataclass
class Impacts:
    """The /impacts rows of a result or checkpoint file (W windows)."""
    time: np.ndarray               # (W,) float64, s: each window's end
    pair_speed: np.ndarray         # (W, 52) uint64
    pair_restitution: np.ndarray   # (W, 20) uint64
    wall_speed: np.ndarray         # (W, 52) uint64
    wall_restitution: np.ndarray   # (W, 20) uint64

    def counts(self, kind: str, quantity: str) -> np.ndarray:
        return getattr(self, f"{kind}_{quantity}")

    @property
    def windows(self) -> int:
        return int(self.time.shape[0])


def read(path, group: Optional[object] = None) -> Optional[Impacts]:
    """The /impacts rows of result.h5 (or checkpoint.h5); None if the file has none (an
    engine from before impact statistics). `group`: an open h5py group instead."""
    import h5py

    def from_group(g) -> Impacts:
        return Impacts(time=np.asarray(g["time"][:], np.float64),
                       **{f"{k}_{q}": np.asarray(g[f"{k}/{q}"][:], np.uint64) for k in KINDS for q in QUANTITIES})

    if group is not None:
        return from_group(group)
    with h5py.File(path, "r") as f:
        if GROUP not in f:
            return None
        return from_group(f[GROUP])
