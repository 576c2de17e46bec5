"""Reading a Frazil .rrd back with rerun's own chunk API (`rerun.chunk.RrdReader`, 0.46).

Used by the tests and by `frazil-record inspect FILE.rrd`. Rerun 0.46 has no
`rerun.dataframe` any more; its dataframe queries need DataFusion (the `rerun-sdk[catalog]`
extra), which nothing else here needs. A recording is small enough to read whole, so this
walks its chunks (Arrow record batches, one entity each) in file order and takes the
columns it needs: timelines by name, components by their descriptor in the field metadata
(`rerun:component_type`, e.g. `rerun.components.Position3D`; named here by the last part,
`Position3D`). A file without a footer (every live recording: rrd_file.py) reads the same, front to back;
rerun's warning about the missing footer is silenced here, since that is by design.
"""
from __future__ import annotations

import pathlib
import warnings
from dataclasses import dataclass, field
from typing import Iterator, Optional

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from . import layout

_COMPONENT_TYPE = b"rerun:component_type"
_COMPONENT = b"rerun:component"
_KIND = b"rerun:kind"


@dataclass
class Summary:
    application_id: str
    recording_id: str
    entities: dict                          # entity path -> sorted component names (short)
    static_entities: set                    # entities with static data only
    frame_times: np.ndarray                 # s, one per logged particles frame
    frame_steps: np.ndarray
    series: dict = field(default_factory=dict)   # name -> (times s, values)


@dataclass
class Column:
    """One component column of one entity, over all its chunks: a row per logged value."""
    times: np.ndarray                       # sim_time in s (NaN where the row has none: static)
    steps: np.ndarray                       # step (-1 where none)
    values: list                            # per row: an Arrow list scalar (the component batch)


def _short(component_type: str) -> str:
    return component_type.rsplit(".", 1)[-1]


def _field_kind(f: pa.Field) -> str:
    meta = f.metadata or {}
    kind = meta.get(_KIND, b"").decode()
    if kind:
        return kind
    return "control" if f.name.startswith("rerun.controls") else "data"


def _component_name(f: pa.Field) -> str:
    meta = f.metadata or {}
    ctype = meta.get(_COMPONENT_TYPE) or meta.get(_COMPONENT) or f.name.encode()
    return _short(ctype.decode())


class Recording:
    """The chunks of a file's first recording store, by entity."""

    def __init__(self, path):
        with warnings.catch_warnings():
            # Expected: a live recording is a footerless stream (rrd_file.py), read front to back.
            warnings.filterwarnings("ignore", message="RRD file has no footer")
            reader = RrdReader(str(path))
        stores = reader.recordings()
        if not stores:
            raise ValueError(f"{path}: no recording in the file")
        self.application_id = stores[0].application_id
        self.recording_id = stores[0].recording_id
        self.chunks: dict = {}
        for chunk in reader.stream(store=stores[0]):
            ent = chunk.entity_path.lstrip("/") or "/"
            self.chunks.setdefault(ent, []).append((chunk.is_static, chunk.to_record_batch()))

    def entities(self) -> Iterator[tuple[str, set, bool]]:
        """(entity, short component names, whether it has temporal data) of every entity
        but rerun's own (`__properties`, ...)."""
        for ent, chunks in self.chunks.items():
            if ent.startswith("__"):
                continue
            comps, temporal = set(), False
            for is_static, batch in chunks:
                for f in batch.schema:
                    if _field_kind(f) == "data":
                        comps.add(_component_name(f))
                temporal |= not is_static
            yield ent, comps, temporal

    def column(self, entity: str, component: str, static: Optional[bool] = None) -> Column:
        """Every non-null value of `component` (short name, e.g. "Position3D") logged to
        `entity`, in order of sim_time (static rows first), then of logging. `static`:
        only static (True) or only temporal (False) rows."""
        rows = []
        for is_static, batch in self.chunks.get(entity, []):
            if static is not None and is_static != static:
                continue
            names = {f.name: f for f in batch.schema}
            cols = [i for i, f in enumerate(batch.schema) if _field_kind(f) == "data"
                    and _component_name(f) == component]
            if not cols:
                continue
            col = batch.column(cols[0])
            n = batch.num_rows
            t = batch.column(layout.TIMELINE_TIME) if layout.TIMELINE_TIME in names else None
            s = batch.column(layout.TIMELINE_STEP) if layout.TIMELINE_STEP in names else None
            t_ns = t.cast(pa.int64()).to_numpy(zero_copy_only=False) if t is not None else np.full(n, -2 ** 62)
            s_np = s.cast(pa.int64()).to_numpy(zero_copy_only=False) if s is not None else np.full(n, -1)
            valid = col.is_valid().to_numpy(zero_copy_only=False)
            for i in np.flatnonzero(valid):
                rows.append((int(t_ns[i]), len(rows), int(s_np[i]), col[int(i)]))
        rows.sort(key=lambda r: (r[0], r[1]))
        times = np.array([r[0] * 1e-9 if r[0] != -2 ** 62 else np.nan for r in rows], np.float64)
        return Column(times, np.array([r[2] for r in rows], np.int64), [r[3] for r in rows])


def load(path) -> Recording:
    return Recording(path)


def _rec(path_or_rec) -> Recording:
    return path_or_rec if isinstance(path_or_rec, Recording) else load(path_or_rec)


def summarize(path, with_series: bool = True) -> Summary:
    rec = load(path)
    entities, temporal = {}, set()
    for ent, comps, is_temporal in rec.entities():
        entities.setdefault(ent, set()).update(comps)
        if is_temporal:
            temporal.add(ent)
    static = set(entities) - temporal
    frame_times = frame_steps = np.zeros(0)
    if layout.PARTICLES in entities:
        col = rec.column(layout.PARTICLES, "Position3D", static=False)
        frame_times, frame_steps = col.times, col.steps
    out = Summary(rec.application_id, rec.recording_id,
                  {k: sorted(v) for k, v in sorted(entities.items())}, static, frame_times, frame_steps)
    if with_series:
        out.series = read_series(rec)
    return out


def read_series(path_or_rec) -> dict:
    """name -> (times in s, float64 values) for every series/<name> entity."""
    rec = _rec(path_or_rec)
    out = {}
    prefix = f"{layout.SERIES}/"
    for ent in sorted(rec.chunks):
        if not ent.startswith(prefix):
            continue
        col = rec.column(ent, "Scalar", static=False)
        if not col.values:
            continue
        values = np.array([v.as_py()[0] for v in col.values], dtype=np.float64)
        out[ent[len(prefix):]] = (col.times, values)
    return out


def read_component(path_or_rec, entity: str, component: str, static: Optional[bool] = None) -> list:
    """The values of one component of one entity as Python lists, in time order."""
    return [v.as_py() for v in _rec(path_or_rec).column(entity, component, static).values]


def read_frames(path_or_rec, entity: str = layout.PARTICLES) -> list:
    """[(sim_time s, step, positions (N, 3) float32)] of every logged frame of `entity`."""
    col = _rec(path_or_rec).column(entity, "Position3D", static=False)
    out = []
    for t, step, cell in zip(col.times, col.steps, col.values):
        flat = cell.values.flatten().to_numpy(zero_copy_only=False)
        out.append((float(t), int(step), flat.reshape(-1, 3).astype(np.float32)))
    return out


def read_texts(path_or_rec, entity: str = layout.STATUS) -> list:
    """Every TextLog line of `entity`, in time order (logging order at equal times)."""
    return [cell.as_py()[0] for cell in _rec(path_or_rec).column(entity, "Text").values]


def format_summary(s: Summary) -> str:
    lines = [f"application {s.application_id}, recording {s.recording_id}",
             f"frames: {len(s.frame_times)}" + (f", sim_time {s.frame_times[0]:.6g} .. {s.frame_times[-1]:.6g} s"
                                                if len(s.frame_times) else ""),
             "entities:"]
    for ent, comps in s.entities.items():
        lines.append(f"  {ent}{' (static)' if ent in s.static_entities else ''}: {', '.join(comps)}")
    if s.series:
        lines.append(f"series: {len(s.series)} names, {max(len(t) for t, _ in s.series.values())} rows")
    return "\n".join(lines)
