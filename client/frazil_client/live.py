"""Live streams of the service (issue 28): Server-Sent Events parsed, and a recording
followed into a Rerun viewer.

Nothing here imports rerun, the viewer package or the service: the desktop viewer is a
process (`rerun -` reads a Rerun stream on its standard input), and rerun's notebook
widget is imported only when a notebook asks for it.
"""
from __future__ import annotations

import importlib.util
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
from typing import Any, Optional, Sequence, Union

from frazil_api import rrd_stream

__all__ = ["SSEDecoder", "LiveView", "ViewerError", "rerun_command", "viewer_argv", "in_notebook"]

_EOL = re.compile(rb"\r\n|\r|\n")


class ViewerError(Exception):
    """The viewer could not be started (the message says which command and why)."""


class SSEDecoder:
    """The event-stream format of the HTML standard ("Server-sent events", 9.2.6), fed bytes
    as they arrive. `feed` returns what completed: an event as {"event", "id", "data"} (data
    parsed as JSON where it is JSON), or None for a comment line (the service's heartbeat).
    Lines end in CR LF, LF or CR; nothing else splits a line (str.splitlines would also cut at
    U+2028 inside a JSON string)."""

    def __init__(self, last_id: Optional[str] = None):
        self._buf = b""
        self._data: list[str] = []
        self._event = ""
        self.last_id = last_id     # the id of the last event dispatched: sent back as Last-Event-ID
        self._id = last_id         # the id field as read; it becomes last_id only at dispatch, so a
                                   # connection cut inside an event never skips that event
        self.retry_ms: Optional[int] = None

    def feed(self, chunk: bytes) -> list[Optional[dict]]:
        self._buf += chunk
        out: list[Optional[dict]] = []
        pos = 0
        while (m := _EOL.search(self._buf, pos)) is not None:
            if m.group() == b"\r" and m.end() == len(self._buf):
                break  # a CR at the end may be the first half of CR LF
            item = self._line(self._buf[pos:m.start()].decode("utf-8", "replace"))
            if item is not False:
                out.append(item)
            pos = m.end()
        self._buf = self._buf[pos:]
        return out

    def _line(self, line: str):
        if not line:
            return self._dispatch()
        if line.startswith(":"):
            return None
        name, colon, value = line.partition(":")
        if colon and value.startswith(" "):
            value = value[1:]
        if name == "data":
            self._data.append(value)
        elif name == "event":
            self._event = value
        elif name == "id":
            if "\0" not in value:
                self._id = value
        elif name == "retry":
            if value.isdigit():
                self.retry_ms = int(value)
        return False

    def _dispatch(self):
        data, event = self._data, self._event or "message"
        self._data, self._event = [], ""
        self.last_id = self._id
        if not data:
            return False
        text = "\n".join(data)
        try:
            parsed: Any = json.loads(text)
        except ValueError:
            parsed = text
        return {"event": event, "id": self.last_id, "data": parsed}


# ---------------------------------------------------------------------- the viewer
def rerun_command() -> list[str]:
    """The viewer's command: FRAZIL_RERUN (split as a shell would), else `rerun` on PATH or
    beside this Python."""
    if os.environ.get("FRAZIL_RERUN"):
        return shlex.split(os.environ["FRAZIL_RERUN"])
    exe = shutil.which("rerun") or shutil.which("rerun", path=os.path.dirname(sys.executable))
    if exe is None:
        raise ViewerError("no `rerun` viewer found: pip install rerun-sdk (the version in requirements.lock), "
                          "or set FRAZIL_RERUN to the viewer's command")
    return [exe]


def viewer_argv(viewer: Union[str, Sequence[str], None] = None) -> list[str]:
    """The command that reads the live stream on its standard input: `viewer` (a command
    line, or argv) as given, else the viewer command with `-` (rerun's name for stdin)."""
    if viewer is None:
        return [*rerun_command(), "-"]
    return shlex.split(viewer) if isinstance(viewer, str) else list(viewer)


def in_notebook() -> bool:
    """True inside a Jupyter kernel (where a widget can be shown)."""
    shell = sys.modules.get("IPython")
    try:
        ip = shell.get_ipython() if shell is not None else None
    except Exception:
        return False
    return ip is not None and "IPKernelApp" in getattr(ip, "config", {})


def notebook_viewer_available() -> bool:
    return importlib.util.find_spec("rerun_notebook") is not None


class _ProcessSink:
    """The desktop viewer (or FRAZIL_RERUN's command) with the stream on its stdin."""

    def __init__(self, argv: list[str]):
        self.argv = argv
        try:
            self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE)
        except OSError as e:
            raise ViewerError(f"cannot start the viewer {argv[0]}: {e.strerror}; set FRAZIL_RERUN to the "
                              f"viewer's command") from None

    def write(self, data: bytes) -> bool:
        """False once the viewer has gone (its window closed): nobody reads any more."""
        try:
            self.proc.stdin.write(data)
            self.proc.stdin.flush()
            return True
        except (BrokenPipeError, ValueError, OSError):
            return False

    def close(self) -> None:
        try:
            self.proc.stdin.close()
        except OSError:
            pass

    def wait(self, timeout: Optional[float] = None) -> int:
        return self.proc.wait(timeout)


class _NotebookSink:
    """rerun's notebook widget (rerun-notebook). Its `send_rrd` takes whole Rerun streams, so
    the bytes are cut at message boundaries and each batch goes with the stream header
    (the framing: frazil_api/rrd_stream.py)."""

    def __init__(self, width: Union[int, str, None] = None, height: Union[int, str, None] = None):
        from rerun.notebook import Viewer  # only here: the client installs without rerun
        self.viewer = Viewer(width=width, height=height, use_global_recording=False)
        self.viewer.display()
        self._header: Optional[bytes] = None
        self._buf = b""

    def write(self, data: bytes) -> bool:
        self._buf += data
        if self._header is None:
            if len(self._buf) < rrd_stream.STREAM_HEADER_BYTES:
                return True
            self._header = self._buf[:rrd_stream.STREAM_HEADER_BYTES]
            self._buf = self._buf[rrd_stream.STREAM_HEADER_BYTES:]
        end, _ = rrd_stream.message_boundary(self._buf, start=0, strict=False)
        if end:
            self.viewer._flush_hook(self._header + self._buf[:end])
            self._buf = self._buf[end:]
        return True

    def close(self) -> None:
        pass

    def wait(self, timeout: Optional[float] = None) -> int:
        return 0


class LiveView:
    """A recording's live stream copied into a viewer, in a thread of its own (`Job.view`,
    `Study.view`, `frazil view`, `frazil watch --view`). `wait()` until the recording is
    final (or the viewer was closed); `stop()` ends the copy; `bytes` counts what was sent;
    `error` holds what ended it early. `chunks` is an iterable of bytes with a `close()`
    that may be called from another thread (api.Follow)."""

    def __init__(self, chunks, sink, what: str):
        self.sink, self.what = sink, what
        self.bytes = 0
        self.error: Optional[BaseException] = None
        self.viewer_closed = False
        self._stop = threading.Event()
        self._chunks = chunks
        self.thread = threading.Thread(target=self._run, name=f"frazil-view-{what}", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            for chunk in self._chunks:
                if self._stop.is_set():
                    break
                if not self.sink.write(chunk):
                    self.viewer_closed = True
                    break
                self.bytes += len(chunk)
        except BaseException as e:  # kept for wait(); a thread has nobody else to tell
            if not self._stop.is_set():
                self.error = e
        finally:
            self._chunks.close()  # the HTTP response: the service frees the stream's slot at once
            self.sink.close()

    @property
    def done(self) -> bool:
        return not self.thread.is_alive()

    @property
    def process(self) -> Optional[subprocess.Popen]:
        """The viewer's process (None for the notebook widget)."""
        return getattr(self.sink, "proc", None)

    def wait(self, timeout: Optional[float] = None, viewer: bool = False) -> "LiveView":
        """Waits until the stream has ended (and, with `viewer`, until the viewer has exited);
        raises what broke the stream off, if anything did."""
        self.thread.join(timeout)
        if self.thread.is_alive():
            raise TimeoutError(f"the live view of {self.what} still streams after {timeout} s")
        if self.error is not None:
            raise self.error
        if viewer:
            self.sink.wait()
        return self

    def stop(self) -> None:
        """Ends the copy now (the viewer keeps what it has)."""
        self._stop.set()
        self._chunks.close()

    def __repr__(self) -> str:
        state = "streaming" if not self.done else ("viewer closed" if self.viewer_closed else "ended")
        return f"LiveView({self.what!r}, {state}, {self.bytes} bytes)"


def open_sink(viewer: Union[str, Sequence[str], None] = None, notebook: Optional[bool] = None):
    """Where a live view goes: `viewer` (a command) if given, else FRAZIL_RERUN's command if
    set; in a notebook with rerun-notebook installed, its widget; else the desktop viewer."""
    if viewer is None:
        if notebook is None:
            notebook = (in_notebook() and notebook_viewer_available() and not os.environ.get("FRAZIL_RERUN"))
        if notebook:
            return _NotebookSink()
    return _ProcessSink(viewer_argv(viewer))
