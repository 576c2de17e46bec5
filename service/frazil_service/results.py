"""A job's series and results: result.h5 once the run finished, else the service's record
of the Statistics stream (stream_series.py: the run so far). Never checkpoint.h5, the
engine's private resume format.

Layout of result.h5: docs/engine.md; it is written under a temporary name and renamed, so
a reader sees a complete file or none.
"""
from __future__ import annotations

import collections
import csv
import io
import json
import math
import pathlib
import re
import threading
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


# ----------------------------------------------------------------------------- provenance (issue 29)

_PROVENANCE_TEXT_BYTES = 1 << 20  # a worker's text attribute: the engine's are a few kB
_provenance_lock = threading.Lock()
_provenance_cache: "collections.OrderedDict[tuple, Optional[dict]]" = collections.OrderedDict()


def _text_attr(f, name: str) -> Optional[str]:
    """A string attribute of a worker's file, or None (missing, not text, or too long)."""
    try:
        if name not in f.attrs:
            return None
        aid = f.attrs.get_id(name)
        if aid.shape not in ((), None) or aid.dtype.kind not in ("S", "O", "U"):
            return None
        if aid.get_storage_size() > _PROVENANCE_TEXT_BYTES:
            return None
        raw = f.attrs[name]
    except (OSError, KeyError, TypeError, ValueError):
        return None
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    return raw if isinstance(raw, str) and len(raw) <= _PROVENANCE_TEXT_BYTES else None


def read_provenance(path: pathlib.Path) -> Optional[dict]:
    """How the run of this result.h5 went (the engine's attributes: engine_version,
    build_info and its commit, wall_seconds, and the segments, one per attempt: worker,
    host, instruction-set path, threads, steps), or None without a readable result. The
    file is a worker's: opened as untrusted, text attributes bounded, the segments checked
    to be JSON objects."""
    from .content_hash import commit_of
    try:
        with untrusted_files.open_file(path) as f:
            version, build = _text_attr(f, "engine_version"), _text_attr(f, "build_info")
            out: dict = {"engine_version": version, "commit": commit_of(build or "") or None, "build_info": build,
                         "wall_seconds": untrusted_files.read_scalar_attr(f, "wall_seconds"),
                         "simd_path": _text_attr(f, "simd_path"), "host": _text_attr(f, "host"),
                         "worker_id": _text_attr(f, "worker_id"), "segments": []}
            threads = untrusted_files.read_scalar_attr(f, "threads")
            out["threads"] = int(threads) if threads is not None and math.isfinite(threads) else None
            raw = _text_attr(f, "provenance")
    except untrusted_files.UntrustedFileError:
        return None
    if raw:
        try:
            segs = json.loads(raw).get("segments", [])
        except (ValueError, AttributeError):
            segs = []
        out["segments"] = [s for s in segs if isinstance(s, dict)][:10000] if isinstance(segs, list) else []
    return out


def provenance(job_dir: pathlib.Path) -> Optional[dict]:
    """read_provenance of the job's result.h5, cached per job by the file's identity (a
    status poll costs one stat)."""
    path = job_dir / "result.h5"
    try:
        st = path.stat()
    except OSError:
        return None
    key = (str(path), st.st_ino, st.st_size, st.st_mtime_ns)
    with _provenance_lock:
        if key in _provenance_cache:
            _provenance_cache.move_to_end(key)
            return _provenance_cache[key]
    value = read_provenance(path)
    with _provenance_lock:
        _provenance_cache[key] = value
        while len(_provenance_cache) > 4096:
            _provenance_cache.popitem(last=False)
    return value


# ----------------------------------------------------------------------------- result.xdmf (issue 29)

_XDMF_H5 = re.compile(rb"(<DataItem\b[^>]*>)\s*([^<:]*):(/snapshots/[0-9]+/[A-Za-z_]+)\s*(</DataItem>)")
XDMF_MAX_BYTES = 256 << 20


def xdmf_for_download(path: pathlib.Path, h5_name: str = "result.h5") -> bytes:
    """The engine's result.xdmf with each HDF5 reference rewritten to `h5_name:/snapshots/...`,
    so that it opens next to a fetched result.h5 (ParaView, meshio, h5py). NoResult if it
    is missing or is not the engine's (a worker's file: untrusted_files checked it on arrival)."""
    try:
        with open(path, "rb") as fh:
            text = fh.read(XDMF_MAX_BYTES + 1)
    except OSError as e:
        raise NoResult(f"no result.xdmf: {e.strerror}") from None
    if len(text) > XDMF_MAX_BYTES or not text.startswith(b"<?xml"):
        raise NoResult("result.xdmf is not the engine's")
    name = h5_name.encode()
    return _XDMF_H5.sub(lambda m: m.group(1) + name + b":" + m.group(3) + m.group(4), text)
