"""An append-only .rrd file with a committed length (proto: frazil_proto.recording_index).

Rerun's own file sink (`RecordingStream.save`) truncates the file it opens and gives no way
to know where its last whole message ends, so a reader of a file that is still being
written can only guess. Here the recording stream's sink is a binary stream, and `append`
writes what it returns to the file and then moves the committed length in the index past
it. Readers take only the committed prefix.

The file is one Rerun stream: one stream header, then messages. Rerun 0.23 makes every
`BinaryStream.read` a stream of its own (the 12-byte header "RRF2" + version + options, the
messages, and a 16-byte End message), and its decoder stops at the first End and rejects a
second header; so the first read keeps its header, every later one (of this or any later
segment) must carry the same header, which is cut, and no End is written. A prefix that ends
at a message boundary is then a valid .rrd (`rerun rrd verify` accepts it, and the viewer
and `rerun.dataframe` read it whole), and segments from several recorder sessions read as
one recording. `tests/viewer/test_recorder.py` checks all of this against the installed
rerun, so a version whose framing differs fails there.

Opening an existing recording never drops what it committed: bytes past the committed
length (a writer killed in the middle of a write) were never part of the recording and are
cut, and the new segment is appended after the committed ones. The file is held with an
exclusive lock while open, so two recorders never interleave their bytes in one file: the
second gets `RecordingBusy`.
"""
from __future__ import annotations

import fcntl
import functools
import os
import pathlib

import rerun as rr

from frazil_proto.recording_index import RecordingIndex, read_index, write_index

STREAM_HEADER_BYTES = 12
END_MESSAGE = bytes(16)          # message kind End (0), length 0


@functools.lru_cache(maxsize=1)
def stream_header() -> bytes:
    """The stream header this process's rerun writes (magic, version, options)."""
    probe = rr.RecordingStream("frazil-probe", recording_id="probe")
    data = probe.binary_stream().read(flush=True) or b""
    probe.disconnect()
    return _checked(data)[:STREAM_HEADER_BYTES]


def _checked(data: bytes) -> bytes:
    if len(data) < STREAM_HEADER_BYTES + len(END_MESSAGE) or data[:4] != b"RRF2" \
            or data[-len(END_MESSAGE):] != END_MESSAGE:
        raise RuntimeError(f"rerun {rr.__version__}: a binary stream read is not header + messages + End "
                           "(the framing this writer relies on, rrd_file.py)")
    return data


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
            if index is None:
                # Nothing yet, or written whole by rerun's own file sink (an older recorder):
                # all of it counts but the End message that sink closes with, after which
                # rerun would read nothing more.
                self.length, segments = size, (1 if size else 0)
                if size >= STREAM_HEADER_BYTES + len(END_MESSAGE):
                    with open(self.path, "rb") as f:
                        f.seek(size - len(END_MESSAGE))
                        if f.read() == END_MESSAGE:
                            self.length = size - len(END_MESSAGE)
            else:
                self.length, segments = min(index.length, size), index.segments
            if size > self.length:
                os.ftruncate(self._fd, self.length)
            if self.length:
                with open(self.path, "rb") as f:
                    header = f.read(STREAM_HEADER_BYTES)
                if header != stream_header():
                    raise RecordingBusy(f"{self.path} was written by another rerun version (stream header "
                                        f"{header!r}, this one writes {stream_header()!r})")
            self.segments = segments + 1
            # Before any byte of the new segment: a kill from here on leaves an index that
            # still names only the committed bytes.
            write_index(self.path, RecordingIndex(self.length, False, self.segments))
        except BaseException:
            os.close(self._fd)
            raise

    @property
    def closed(self) -> bool:
        return self._fd < 0

    def append(self, data: bytes) -> None:
        """Writes one binary-stream read (whole Rerun messages) and commits it."""
        if not data:
            return
        data = _checked(data)
        if data[:STREAM_HEADER_BYTES] != stream_header():
            raise RuntimeError(f"{self.path}: a stream header {data[:STREAM_HEADER_BYTES]!r} unlike this "
                               f"process's {stream_header()!r}")
        data = data[STREAM_HEADER_BYTES if self.length else 0:-len(END_MESSAGE)]
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self.length += len(data)
        write_index(self.path, RecordingIndex(self.length, False, self.segments))

    def close(self, final: bool) -> None:
        """Syncs the file and writes the index a last time (`final`: the job's recording is
        complete; False when the recorder stops while the job may still run)."""
        if self.closed:
            return
        try:
            os.fsync(self._fd)
            write_index(self.path, RecordingIndex(self.length, final, self.segments))
        finally:
            os.close(self._fd)
            self._fd = -1
