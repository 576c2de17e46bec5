"""`frazil-record convert RESULT.h5 -o OUT.rrd`: the same recording, offline, from a result file.

Snapshots become frames (positions and velocities cast to float32, the wire precision, so
that a converted and a live recording hold the same numbers), every row of /series a
statistics message (with its /impacts row, if the file has them), in time order, through
the same JobRecording as live recording.
"""
from __future__ import annotations

import json
import pathlib
from typing import Optional

import h5py
import numpy as np

from frazil_proto import codec, impacts, keys

from . import colormap, impact_plots, layout
from .recording import JobRecording


def _text(value) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def default_recording_id(result: pathlib.Path, job_name: str) -> str:
    """DATA/jobs/{id}/result.h5 -> id (the live recording's id); else a name from the job."""
    parent = result.resolve().parent.name
    for candidate in (parent, job_name):
        try:
            return keys.check_id(candidate)
        except ValueError:
            continue
    return "job"


def convert(result: pathlib.Path, out: pathlib.Path, *, recording_id: Optional[str] = None,
            speed_max: float = colormap.SPEED_MAX, connect: Optional[str] = None) -> dict:
    """Writes OUT.rrd from RESULT.h5; returns counts (frames, stats rows, series names)."""
    result = pathlib.Path(result)
    with h5py.File(result, "r") as f:
        if _text(f.attrs.get("format", "")) != "frazil-result":
            raise ValueError(f"{result}: not a frazil-result file (format attribute {f.attrs.get('format')!r})")
        job = json.loads(f.attrs["job"])
        job_name = _text(f.attrs.get("job_name", job.get("name", "job")))
        rid = recording_id or default_recording_id(result, job_name)
        series = {name: f["series"][name][:] for name in f["series"]}
        hits = impacts.read(result, group=f["impacts"]) if "impacts" in f else None
        steps = sorted(f["snapshots"], key=int) if "snapshots" in f else []
        times = series["time"]
        step_col = series["step"].astype(np.int64)
        names = [n for n in series if n not in layout.INDEX_NAMES]

        # Written beside OUT and renamed over it at the end: OUT is never half a recording.
        out = pathlib.Path(out)
        partial = out.with_name(f".{out.name}.partial")
        rec = JobRecording(rid, partial, connect=connect, speed_max=speed_max, append=False)
        # The engine's restitution profiles, written beside result.h5 by the run (issue 30).
        profiles_file = result.parent / "restitution.json"
        rec.log_job(job, json.loads(profiles_file.read_text()) if profiles_file.is_file() else None)
        rec.note(f"converted from {result.name} (engine {_text(f.attrs.get('engine_version', '?'))}, "
                 f"{int(f.attrs.get('particles', 0))} particles, {int(f.attrs.get('steps', 0))} steps)")

        # Merge frames and statistics rows by step, statistics first at equal steps (the
        # engine computes diagnostics before it writes a snapshot of the same step).
        row = 0
        for key in steps:
            snap = f["snapshots"][key]
            step = int(snap.attrs["step"])
            while row < len(times) and step_col[row] <= step:
                rec.log_stats(codec.Stats(rid, int(step_col[row]), float(times[row]),
                                          {n: float(series[n][row]) for n in names},
                                          impacts=impact_plots.row(hits, row)))
                row += 1
            n = snap["positions"].shape[0]
            radii = snap["radii"][:].astype(np.float32) if "radii" in snap else None
            ang = snap["angular_velocities"][:].astype(np.float32) if "angular_velocities" in snap else None
            frame = codec.Frame(job_id=rid, step=step, time=float(snap.attrs["time"]),
                                ids=np.arange(n, dtype=np.uint32),
                                positions=snap["positions"][:].astype(np.float32),
                                velocities=snap["velocities"][:].astype(np.float32),
                                radii=radii, angular_velocities=ang)
            rec.log_frame(frame)
        while row < len(times):
            rec.log_stats(codec.Stats(rid, int(step_col[row]), float(times[row]),
                                      {n: float(series[n][row]) for n in names},
                                      impacts=impact_plots.row(hits, row)))
            row += 1
        rec.log_status(codec.Status(rid, codec.JobState.Finished, progress=1.0))
        rec.close()
        partial.replace(out)
    return {"recording_id": rid, "frames": rec.frames, "stats": rec.stats, "series": names}
