"""A job's series and results: result.h5 once the run finished, else the service's record
of the Statistics stream (stream_series.py: the run so far). Never checkpoint.h5, the
engine's private resume format.

Layout of result.h5: docs/engine.md; it is written under a temporary name and renamed, so
a reader sees a complete file or none.
"""
from __future__ import annotations

import csv
import io
import math
import pathlib
from dataclasses import dataclass
from typing import Optional

import numpy as np

from . import stream_series, untrusted_files

SUMMARY_FIELDS = ("kinetic_energy", "mean_speed", "packing_fraction", "packing_fraction_p99",
                  "coordination_number", "bed_height_max", "max_speed", "contacts", "time", "step")


class NoResult(LookupError):
    pass


RESULT = "result"  # SeriesOut.source: result.h5 /series
STREAM = "stream"  # SeriesOut.source: the Statistics stream's record


@dataclass(frozen=True)
class SeriesSource:
    """Where a job's series come from now: `kind` RESULT (path: result.h5) or STREAM (path:
    the record in the job's folder)."""
    kind: str
    path: pathlib.Path

    def read(self, names: Optional[list[str]] = None) -> dict[str, np.ndarray]:
        if self.kind == RESULT:
            return read_series(self.path, names)
        try:
            return stream_series.read_series(self.path.parent, names)
        except stream_series.RecordError as e:
            raise NoResult(str(e)) from None

    def mtime(self) -> float:
        return self.path.stat().st_mtime


def series_source(job_dir: pathlib.Path) -> Optional[SeriesSource]:
    """result.h5 when it is there (a finished run), else the stream's record (running, or
    ended without a result), else None."""
    res = job_dir / "result.h5"
    if res.is_file():
        return SeriesSource(RESULT, res)
    rec = stream_series.record_path(job_dir)
    if rec.is_file():
        return SeriesSource(STREAM, rec)
    return None


def read_series(path: pathlib.Path, names: Optional[list[str]] = None) -> dict[str, np.ndarray]:
    """result.h5 /series as columns: time, step, then the other names sorted. The file is a
    worker's: opened as untrusted (untrusted_files.py; issue 27, findings 2 and 3), every
    column a hard-linked, unfiltered, fully stored 1-D dataset of real numbers, so the read
    makes at most as many bytes as the file holds."""
    try:
        with untrusted_files.open_file(path) as f:
            grp = untrusted_files.member(f, "series")
            if grp is None:
                return {}
            keys = list(grp.keys())
            order = [k for k in ("time", "step") if k in keys] + sorted(k for k in keys if k not in ("time", "step"))
            if names:
                order = [k for k in order if k in names or k in ("time", "step")]
            budget = path.stat().st_size
            out = {}
            for k in order:
                ds = untrusted_files.member(grp, k, f"/series/{k}")
                budget -= untrusted_files.check_dataset(ds, f"/series/{k}", max_bytes=budget)
                if len(ds.shape) != 1:
                    raise untrusted_files.UntrustedFileError(f"'/series/{k}' must be one column, not {ds.shape}")
                out[k] = np.asarray(ds[()], dtype=float)
            return out
    except untrusted_files.UntrustedFileError as e:
        raise NoResult(f"{path.name} is not a result the engine wrote: {e}") from None
    except OSError as e:
        raise NoResult(f"cannot read {path.name}: {e}") from None


def last_row(series: dict[str, np.ndarray]) -> dict[str, float]:
    return {k: float(v[-1]) for k, v in series.items() if len(v)}


def result_summary(path: pathlib.Path) -> tuple[dict, Optional[float], int]:
    """(last series row, wall_seconds, last step) of a result.h5."""
    row = last_row(read_series(path))
    try:
        with untrusted_files.open_file(path) as f:
            wall = untrusted_files.read_scalar_attr(f, "wall_seconds")
    except (untrusted_files.UntrustedFileError, OSError):
        wall = None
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
