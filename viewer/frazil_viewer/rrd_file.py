"""An append-only .rrd file with a committed length (proto: frazil_proto.recording_index).

Rerun's own file sink (`FileSink`, `RecordingStream.save`) truncates the file it opens and
gives no way to know where its last whole message ends, so a reader of a file that is still
being written can only guess. Here one sink of the job's recording stream is a binary stream
(`rr.BinaryStream`), and `append` writes what a read of it returns to the file and then
moves the committed length in the index past it. Readers take only the committed prefix.

The framing is rerun's; frazil_proto/rrd_stream.py says what Frazil relies on of it.
Every `BinaryStream.read` is a whole stream of its own: a stream header, messages, an End
message with the RRD footer, and a stream footer. The footer's offsets count
from the start of that read, so they would point at the wrong bytes in a file made of many
reads; the footer is optional (rerun's `FileSink(write_footer=False)` writes none, and
`rerun rrd optimize` adds one after the fact). So the file is one footerless stream: the
first read keeps its header, every later one (of this or any later segment) must carry the
same header, which is cut, and each read's End message and stream footer are cut. A prefix
that ends at a message boundary is then a valid .rrd (`rerun rrd verify` accepts it, and
the viewer and `rerun.chunk.RrdReader` read it whole), and segments from several recorder
sessions read as one recording. Each read is walked message by message before a byte is
written, so a rerun whose framing differs raises here instead of writing a file nobody can
read; `tests/viewer/test_recorder.py` checks all of this against the installed rerun.

Opening an existing recording never drops what it committed: bytes past the committed
length (a writer killed in the middle of a write) were never part of the recording and are
cut, and the new segment is appended after the committed ones. A file without an index
(written whole by rerun's own file sink: convert, or an older recorder) counts up to its End
message, whose footer is cut. The file is held with an exclusive lock while open, so two
recorders never interleave their bytes in one file: the second gets `RecordingBusy`.
"""
from __future__ import annotations

import fcntl
import functools
import os
import pathlib
import struct
from typing import BinaryIO, Optional

import rerun as rr

from frazil_proto import rrd_stream
from frazil_proto.rrd_stream import (FOOTER_ENTRY, FOOTER_ID, FOURCC, KIND_END, MESSAGE_HEADER,  # noqa: F401
                                    MESSAGE_HEADER_BYTES, MESSAGE_KINDS, STREAM_FOOTER_BYTES,
                                    STREAM_HEADER_BYTES, FramingError, check_header, message_boundary)
from frazil_proto.recording_index import RecordingIndex, read_index, write_index


def _check_end(data, end: int) -> int:
    """`data[end:]` must be exactly an End message with its RRD footer and a stream footer
    pointing at that footer; returns the footer's length."""
    kind, length = MESSAGE_HEADER.unpack_from(data, end)
    tail = data[end + MESSAGE_HEADER_BYTES + length:]
    if kind != KIND_END or len(tail) != STREAM_FOOTER_BYTES:
        raise FramingError(f"the End message at byte {end} is followed by {len(tail)} bytes, "
                           f"not a {STREAM_FOOTER_BYTES}-byte stream footer")
    offset, footer_len, _crc = FOOTER_ENTRY.unpack_from(tail, 0)
    fixed = bytes(tail[FOOTER_ENTRY.size:])
    if fixed != FOURCC + FOOTER_ID + struct.pack("<I", 1) or offset != end + MESSAGE_HEADER_BYTES \
            or footer_len != length:
        raise FramingError(f"stream footer {bytes(tail)!r} does not point at the End message at byte {end}")
    return length


def split_read(data: bytes) -> tuple[bytes, memoryview]:
    """One binary-stream read -> (its stream header, its whole messages without the End
    message and the stream footer)."""
    header = check_header(data)
    end, has_end = message_boundary(data)
    if not has_end:
        raise FramingError(f"a binary-stream read of {len(data)} bytes has no End message after its "
                           f"messages (they stop at byte {end})")
    _check_end(data, end)
    return header, memoryview(data)[STREAM_HEADER_BYTES:end]


def whole_length(f: BinaryIO, size: int) -> int:
    """The bytes of an .rrd file (size `size`) up to its last whole message or its first
    End message: what a reader can take as a complete, footerless stream. Reads only the
    message headers."""
    def read_at(pos: int, n: int) -> bytes:
        f.seek(pos)
        return f.read(n)
    return rrd_stream.whole_length(read_at, size)


@functools.lru_cache(maxsize=1)
def stream_header() -> bytes:
    """The stream header this process's rerun writes (magic, version, options)."""
    probe = rr.RecordingStream("frazil-probe", recording_id="probe", send_properties=False)
    stream = probe.binary_stream()
    probe.log("probe", rr.TextLog("probe"))
    data = stream.read(flush=True) or b""
    probe.disconnect()
    try:
        header, _ = split_read(data)
    except FramingError as exc:
        raise RuntimeError(f"rerun {rr.__version__}: a binary-stream read is not header + messages + End + "
                           f"stream footer (the framing rrd_file.py relies on): {exc}") from None
    return header


class RecordingBusy(RuntimeError):
    """Another live process holds this recording open, or it was written by another rerun
    version (whose stream header differs): write another file."""


class AppendOnlyRrd:
    def __init__(self, path: pathlib.Path):
        self.path = pathlib.Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise RecordingBusy(f"{self.path} is being written by another recorder") from None
        try:
            size = os.fstat(self._fd).st_size
            index = read_index(self.path)
            with open(self.path, "rb") as f:
                if index is not None:
                    self.length, segments = min(index.length, size), index.segments
                elif size:
                    # Written whole by rerun's own file sink: every message up to its End
                    # counts; the End, the RRD footer and the stream footer are cut (rerun
                    # would read nothing after them).
                    self.length, segments = whole_length(f, size), 1
                else:
                    self.length, segments = 0, 0
                if self.length:
                    f.seek(0)
                    header = f.read(STREAM_HEADER_BYTES)
                    if header != stream_header():
                        raise RecordingBusy(f"{self.path} was written by another rerun version (stream header "
                                            f"{header!r}, this one writes {stream_header()!r})")
            if size > self.length:
                os.ftruncate(self._fd, self.length)
            self.segments = segments + 1
            # Issue 28: what the earlier segments dropped, filled and hold carries over, so
            # the final index counts every segment and the fill knows what is there.
            self.dropped = index.dropped if index is not None else 0
            self.filled = index.filled if index is not None else 0
            self.frame_steps: set = set(index.frame_steps) if index is not None else set()
            # Before any byte of the new segment: a kill from here on leaves an index that
            # still names only the committed bytes.
            self._write_index(False)
        except FramingError as exc:
            os.close(self._fd)
            raise RecordingBusy(f"{self.path} is not a Rerun stream this writer can append to: {exc}") from None
        except BaseException:
            os.close(self._fd)
            raise

    @property
    def closed(self) -> bool:
        return self._fd < 0

    def append(self, data: bytes) -> int:
        """Writes one binary-stream read as whole Rerun messages and commits them; returns
        the bytes added to the file."""
        if not data:
            return 0
        header, messages = split_read(data)
        if header != stream_header():
            raise FramingError(f"{self.path}: a stream header {header!r} unlike this process's {stream_header()!r}")
        added = 0
        for part in ((header, messages) if self.length == 0 else (messages,)):
            view = memoryview(part)
            added += len(view)
            while view:
                view = view[os.write(self._fd, view):]
        self.length += added
        self._write_index(False)
        return added

    def _write_index(self, final: bool, complete: Optional[bool] = None) -> None:
        write_index(self.path, RecordingIndex(self.length, final, self.segments, self.dropped, self.filled,
                                              complete if final else None, tuple(self.frame_steps)))

    def close(self, final: bool, complete: Optional[bool] = None) -> None:
        """Syncs the file and writes the index a last time (`final`: the job's recording is
        over; False when the recorder stops while the job may still run). `complete`: with
        final, whether every snapshot of the job's result has a frame here (None: no result
        to compare with)."""
        if self.closed:
            return
        try:
            os.fsync(self._fd)
            self._write_index(final, complete)
        finally:
            os.close(self._fd)
            self._fd = -1
