"""Reading a Frazil .rrd back with rerun's own dataframe API (rerun.dataframe, 0.23).

Used by the tests and by `frazil-record inspect FILE.rrd`.
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import rerun.dataframe as rdf

from . import layout


@dataclass
class Summary:
    application_id: str
    recording_id: str
    entities: dict                          # entity path -> sorted component names (short)
    static_entities: set                    # entities with static data only
    frame_times: np.ndarray                 # s, one per logged particles frame
    frame_steps: np.ndarray
    series: dict = field(default_factory=dict)   # name -> (times s, values)


def _short(component: str) -> str:
    return component.rsplit(".", 1)[-1]


def _seconds(col: pa.ChunkedArray) -> np.ndarray:
    return col.cast(pa.int64()).to_numpy().astype(np.float64) * 1e-9


def load(path) -> "rdf.Recording":
    return rdf.load_recording(str(path))


def summarize(path, with_series: bool = True) -> Summary:
    rec = load(path)
    entities, temporal = {}, set()
    for c in rec.schema().component_columns():
        ent = c.entity_path.lstrip("/") or "/"
        if ent.startswith("__"):
            continue
        entities.setdefault(ent, set()).add(_short(c.component_name))
        if not c.is_static:
            temporal.add(ent)
    static = set(entities) - temporal
    frame_times = frame_steps = np.zeros(0)
    if layout.PARTICLES in entities:
        view = rec.view(index=layout.TIMELINE_TIME, contents={f"/{layout.PARTICLES}": ["Position3D"]})
        table = view.select().read_all()
        col = table.column(f"/{layout.PARTICLES}:Position3D")
        keep = col.is_valid().to_numpy(zero_copy_only=False)
        frame_times = _seconds(table.column(layout.TIMELINE_TIME))[keep]
        frame_steps = table.column(layout.TIMELINE_STEP).to_numpy()[keep]
    out = Summary(rec.application_id(), rec.recording_id(),
                  {k: sorted(v) for k, v in sorted(entities.items())}, static, frame_times, frame_steps)
    if with_series:
        out.series = read_series(rec)
    return out


def read_series(rec) -> dict:
    """name -> (times in s, float64 values) for every series/<name> entity."""
    if isinstance(rec, (str, pathlib.Path)):
        rec = load(rec)
    view = rec.view(index=layout.TIMELINE_TIME, contents=f"/{layout.SERIES}/**")
    table = view.select().read_all()
    times = _seconds(table.column(layout.TIMELINE_TIME))
    out = {}
    prefix = f"/{layout.SERIES}/"
    for name in table.schema.names:
        if not (name.startswith(prefix) and name.endswith(":Scalar")):
            continue
        col = table.column(name)
        keep = col.is_valid().to_numpy(zero_copy_only=False)
        values = np.array([v[0] for v in col.filter(pa.array(keep)).to_pylist()], dtype=np.float64)
        out[name[len(prefix):-len(":Scalar")]] = (times[keep], values)
    return out


def read_frames(path_or_rec, entity: str = layout.PARTICLES) -> list:
    """[(sim_time s, step, positions (N, 3) float32)] of every logged frame of `entity`."""
    rec = load(path_or_rec) if isinstance(path_or_rec, (str, pathlib.Path)) else path_or_rec
    view = rec.view(index=layout.TIMELINE_TIME, contents={f"/{entity}": ["Position3D"]})
    table = view.select().read_all()
    if f"/{entity}:Position3D" not in table.schema.names:
        return []  # no frame with any point (rerun leaves out columns of empty lists only)
    col = table.column(f"/{entity}:Position3D")
    times = _seconds(table.column(layout.TIMELINE_TIME))
    steps = table.column(layout.TIMELINE_STEP).to_numpy()
    out = []
    for i in range(table.num_rows):
        cell = col[i]
        if not cell.is_valid:
            continue
        flat = cell.values.flatten().to_numpy(zero_copy_only=False)
        out.append((times[i], int(steps[i]), flat.reshape(-1, 3).astype(np.float32)))
    return out


def read_texts(path_or_rec, entity: str = layout.STATUS) -> list:
    """Every TextLog line of `entity`, in time order."""
    rec = load(path_or_rec) if isinstance(path_or_rec, (str, pathlib.Path)) else path_or_rec
    view = rec.view(index="log_tick", contents={f"/{entity}": ["Text"]})
    table = view.select().read_all()
    col = table.column(f"/{entity}:Text")
    return [cell.as_py()[0] for cell in col if cell.is_valid]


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
