"""A job's series as the engine's Statistics stream carried it: the service's own record,
from which a job that has no result.h5 yet (running, failed, cancelled) answers /series
and its plots. checkpoint.h5 is the engine's private resume format; the service stores
it and hands it back for a resume (file_transfer.py) but never opens it.

The stream (`frazil/v1/jobs/{id}/stats`, proto/keys.md) carries one Statistics message per
diagnostics row, the names of proto/diagnostics.json, every row the engine adds to its
series (engine/worker/engine_worker.cpp, on_diagnostics; not decimated; published with
congestion control "block", so a slow service slows the publisher rather than losing
rows). What the stream cannot carry are rows published while the service was down or cut
off from the fabric: those are missing here, and only result.h5 has them.

Layout: DATA/jobs/{id}/series-stream.jsonl, the service's alone (the engine neither
writes nor reads it; it is never offered to a worker). Append-only, one JSON object per
row, {name: value} with `time` and `step` among them, appended by the dispatcher's flush
(progress_buffer.py) in the order the rows arrived. A reader takes the complete lines; the last
line may be a partial append and is then skipped. A row whose message carried impact
statistics (Statistics.impacts, proto/impacts.json) also has the key `impacts`:
{"pair_speed": [52 integers], "pair_restitution": [20], "wall_speed", "wall_restitution"},
the counts of the window that row closes; it is not a series (read_impacts reads it).

After a resume the engine repeats the rows since its last checkpoint (and a job re-run
from the start repeats all of them): a row at step s replaces every recorded row from
step s on, so the record keeps one row per step, the newest, and nothing a lost attempt
had computed beyond where the current one is.
"""
from __future__ import annotations

import json
import math
import os
import pathlib
from typing import Iterable, Optional

import numpy as np

from frazil_proto import impacts as impact_bins

RECORD_NAME = "series-stream.jsonl"
IMPACTS = "impacts"  # a row's key for its window's impact statistics, not a series


class RecordError(LookupError):
    pass


def record_path(job_dir: pathlib.Path) -> pathlib.Path:
    return job_dir / RECORD_NAME


def append(job_dir: pathlib.Path, rows: Iterable[dict]) -> None:
    """Appends rows ({name: number}, with time and step) in one write; the folder is made
    if the job has none yet (a worker without DATA)."""
    text = "".join(json.dumps(_row_json(row)) + "\n" for row in rows)
    if not text:
        return
    job_dir.mkdir(mode=0o700, parents=True, exist_ok=True)  # private, as all of DATA (docs/security.md)
    fd = os.open(record_path(job_dir), os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
    try:
        os.write(fd, text.encode())
    finally:
        os.close(fd)


def _row_json(row: dict) -> dict:
    out = {k: float(v) for k, v in row.items() if k != IMPACTS}
    if row.get(IMPACTS) is not None:
        out[IMPACTS] = {f: [int(c) for c in row[IMPACTS][f]] for f in impact_bins.FIELDS}
    return out


def rows(job_dir: pathlib.Path) -> list[dict]:
    """The record's rows, one per step (the newest), in step order."""
    try:
        data = record_path(job_dir).read_bytes()
    except FileNotFoundError:
        raise RecordError("no statistics recorded") from None
    except OSError as e:
        raise RecordError(f"cannot read {RECORD_NAME}: {e}") from None
    kept: list[dict] = []
    for line in data.split(b"\n")[:-1]:  # after the last newline: a partial append, or nothing
        try:
            row = json.loads(line)
            step = float(row["step"])
        except (ValueError, KeyError, TypeError):
            continue
        if not isinstance(row, dict) or not math.isfinite(step):
            continue
        while kept and kept[-1]["step"] >= step:
            kept.pop()
        kept.append(row)
    return kept


def read_series(job_dir: pathlib.Path, names: Optional[list[str]] = None) -> dict[str, np.ndarray]:
    """The record as columns, laid out as result.h5's /series (results.read_series): time,
    step, then the other names sorted; with names, those and time and step. A name missing
    from a row (not sent by that engine) is NaN there."""
    kept = rows(job_dir)
    keys = sorted({k for r in kept for k in r if k != IMPACTS})
    order = [k for k in ("time", "step") if k in keys] + [k for k in keys if k not in ("time", "step")]
    if names:
        order = [k for k in order if k in names or k in ("time", "step")]
    return {k: np.array([r.get(k, math.nan) for r in kept], dtype=float) for k in order}


def read_impacts(job_dir: pathlib.Path) -> Optional[impact_bins.Impacts]:
    """The record's impact statistics, laid out as result.h5's /impacts: the rows (one per
    step, the newest) whose message carried them, in step order; None if none did (an
    engine from before impact statistics)."""
    kept = [r for r in rows(job_dir) if isinstance(r.get(IMPACTS), dict)]
    if not kept:
        return None
    counts = {}
    for f in impact_bins.FIELDS:
        n = impact_bins.columns(f.split("_", 1)[1])
        try:
            a = np.array([r[IMPACTS][f] for r in kept], dtype=np.uint64)
        except (KeyError, TypeError, ValueError, OverflowError) as e:
            raise RecordError(f"{RECORD_NAME}: impact statistics {f}: {e}") from None
        if a.shape != (len(kept), n):
            raise RecordError(f"{RECORD_NAME}: impact statistics {f}: want {n} counts per row")
        counts[f] = a
    return impact_bins.Impacts(time=np.array([float(r.get("time", math.nan)) for r in kept]), **counts)


def mtime(job_dir: pathlib.Path) -> Optional[float]:
    try:
        return record_path(job_dir).stat().st_mtime
    except OSError:
        return None
