"""Reading a job's files: result.h5 (finished) or checkpoint.h5 (series so far).

Layout: docs/engine.md. Both files are written under a temporary name and renamed, so a
reader sees a complete file or none.
"""
from __future__ import annotations

import csv
import io
import json
import math
import pathlib
from typing import Optional

import numpy as np

SUMMARY_FIELDS = ("kinetic_energy", "mean_speed", "packing_fraction", "packing_fraction_p99",
                  "coordination_number", "bed_height_max", "max_speed", "contacts", "time", "step")


class NoResult(LookupError):
    pass


def _h5():
    import h5py
    return h5py


def series_file(job_dir: pathlib.Path, finished: bool) -> Optional[pathlib.Path]:
    res = job_dir / "result.h5"
    if res.is_file():
        return res
    ck = job_dir / "checkpoint.h5"
    if ck.is_file():
        return ck
    return None


def read_series(path: pathlib.Path, names: Optional[list[str]] = None) -> dict[str, np.ndarray]:
    h5py = _h5()
    try:
        with h5py.File(path, "r") as f:
            if "series" not in f:
                return {}
            grp = f["series"]
            keys = list(grp.keys())
            order = [k for k in ("time", "step") if k in keys] + sorted(k for k in keys if k not in ("time", "step"))
            if names:
                order = [k for k in order if k in names or k in ("time", "step")]
            return {k: np.asarray(grp[k][:], dtype=float) for k in order}
    except OSError as e:
        raise NoResult(f"cannot read {path.name}: {e}") from None


def last_row(series: dict[str, np.ndarray]) -> dict[str, float]:
    return {k: float(v[-1]) for k, v in series.items() if len(v)}


def result_summary(path: pathlib.Path) -> tuple[dict, Optional[float], int]:
    """(last series row, wall_seconds, last step) of a result.h5."""
    h5py = _h5()
    row = last_row(read_series(path))
    wall = None
    try:
        with h5py.File(path, "r") as f:
            if "wall_seconds" in f.attrs:
                wall = float(f.attrs["wall_seconds"])
    except OSError:
        pass
    return clean(row), wall, int(row.get("step", -1))


def clean(values: dict) -> dict:
    """JSON-safe numbers (NaN and infinities become null)."""
    return {k: (float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None) for k, v in values.items()}


def series_json(series: dict[str, np.ndarray]) -> dict:
    return {k: [float(x) if math.isfinite(x) else None for x in v.tolist()] for k, v in series.items()}


def series_csv(series: dict[str, np.ndarray]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(series)
    w.writerow(names)
    n = max((len(v) for v in series.values()), default=0)
    for i in range(n):
        w.writerow([repr(float(series[k][i])) if i < len(series[k]) else "" for k in names])
    return buf.getvalue()


def final_snapshot(path: pathlib.Path) -> dict[str, np.ndarray]:
    h5py = _h5()
    with h5py.File(path, "r") as f:
        last = sorted(f["snapshots"], key=int)[-1]
        g = f[f"snapshots/{last}"]
        return {k: g[k][:] for k in g}


def job_document_json(doc: dict) -> str:
    return json.dumps(doc, indent=2, sort_keys=True)
