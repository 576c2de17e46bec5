"""A job's recording on disk: `DATA/jobs/{id}/recording.rrd` and its index `recording.json`.

The recorder (viewer/) writes the .rrd append-only and, after each append, the index:

    {"format": "frazil-recording-index", "version": 1,
     "length": 123456,      # bytes of recording.rrd that are complete: whole Rerun messages
     "final": false,        # true once the recorder closed the job's recording
     "segments": 2,         # recorder sessions in the file (one per time a recorder opened it)
     "dropped": 3,          # frames the live stream dropped (the recorder fell behind), all segments
     "filled": 3,           # frames filled in from result.h5 before the recording was made final
     "complete": true,      # once final: every snapshot of result.h5 has a frame in the recording;
                            # null while not final, or when there was no result (failed, cancelled)
     "frame_steps": [0, 1000, 2000]}   # the steps with a frame in the recording, all segments

The last four fields (issue 28) are optional: an index without them (an older recorder)
reads as dropped 0, filled 0, complete null and no frame steps known.

Readers (the service) serve `recording.rrd[0:length]`: a prefix that is always a valid
.rrd, however far the recorder has got with the bytes after it. The index is replaced by
rename, so a reader sees an old index or a new one, never a half-written one; it is written
before the bytes it could describe (with the old length) and after them (with the new), so
`length` never counts a byte that is not yet on disk. A file without an index (written whole
by an older recorder, or by `frazil-record convert`) is complete at its current size.

The file is one Rerun stream: one stream header, then whole messages, and no End message
or footer (rerun 0.46 reads such a stream front to back, as it writes for long streaming
sessions). Each segment (one per time a recorder opened the file) adds its own store info,
blueprint and static data with the same application and recording id, so Rerun reads the
segments as one recording. `length` always falls on a message boundary. The framing is
rerun's; viewer/frazil_viewer/rrd_file.py writes it and says how.
"""
from __future__ import annotations

import json
import os
import pathlib
import tempfile
from dataclasses import dataclass
from typing import Optional

RECORDING_NAME = "recording.rrd"
FORMAT = "frazil-recording-index"
VERSION = 1


@dataclass(frozen=True)
class RecordingIndex:
    length: int
    final: bool
    segments: int
    dropped: int = 0
    filled: int = 0
    complete: Optional[bool] = None
    frame_steps: tuple = ()


def index_path(recording: pathlib.Path) -> pathlib.Path:
    """recording.rrd -> recording.json (recording.2.rrd -> recording.2.json)."""
    recording = pathlib.Path(recording)
    return recording.with_suffix(".json")


def _count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def read_index(recording: pathlib.Path) -> Optional[RecordingIndex]:
    """The index of a recording; None when there is none. A malformed index raises ValueError."""
    try:
        doc = json.loads(index_path(recording).read_text())
    except FileNotFoundError:
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{index_path(recording)}: not a {FORMAT} document")
    if doc.get("version") != VERSION:
        raise ValueError(f"{index_path(recording)}: version {doc.get('version')!r}, this code reads {VERSION}")
    length, final, segments = doc.get("length"), doc.get("final"), doc.get("segments")
    dropped, filled = doc.get("dropped", 0), doc.get("filled", 0)
    complete, steps = doc.get("complete"), doc.get("frame_steps", [])
    if not (_count(length) and isinstance(final, bool) and _count(segments) and _count(dropped)
            and _count(filled) and (complete is None or isinstance(complete, bool))
            and isinstance(steps, list) and all(_count(x) for x in steps)):
        raise ValueError(f"{index_path(recording)}: bad fields {doc!r}")
    return RecordingIndex(length, final, segments, dropped, filled, complete, tuple(sorted(set(steps))))


def write_index(recording: pathlib.Path, index: RecordingIndex) -> None:
    """Replaces the index atomically (a unique temporary file in the same folder, then rename)."""
    target = index_path(recording)
    doc = {"format": FORMAT, "version": VERSION, "length": int(index.length), "final": bool(index.final),
           "segments": int(index.segments), "dropped": int(index.dropped), "filled": int(index.filled),
           "complete": None if index.complete is None else bool(index.complete),
           "frame_steps": sorted({int(x) for x in index.frame_steps})}
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f)
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def complete_length(recording: pathlib.Path, size: int) -> tuple[int, bool]:
    """How many of a recording's `size` bytes on disk a reader may take, and whether the
    recording is final: (index length, index final), or (size, True) without an index."""
    index = read_index(recording)
    if index is None:
        return size, True
    return min(index.length, size), index.final
