"""Sending a job file that may change while it is sent: an open descriptor and a fixed length.

Starlette's FileResponse takes the length from `stat(path)`, opens the path afterwards and
reads until a short read. A file that grows in between (the recording, while the recorder
appends) makes it send more than the length it announced, and the server then drops the
connection; a file replaced in between (result.h5 and the checkpoint are written by
rename) makes it send another file's bytes under the first one's length. Here the file is
opened once, the length is fixed from that descriptor (or given: the committed prefix of a
recording), and exactly that many bytes of that inode are sent, whatever happens to the
path meanwhile.
"""
from __future__ import annotations

import os
import pathlib
import re
from email.utils import formatdate
from typing import Optional

import anyio
from starlette.responses import Response
from starlette.types import Receive, Scope, Send

CHUNK_BYTES = 256 * 1024
_RANGE = re.compile(r"^bytes=(\d*)-(\d*)$")


class FileSnapshot(Response):
    def __init__(self, path: pathlib.Path, status_code: int = 200, *, media_type: str = "application/octet-stream",
                 filename: Optional[str] = None, length: Optional[int] = None, headers: Optional[dict] = None):
        self.fd = -1                                   # for __del__ when the open fails
        self.fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
        try:
            st = os.fstat(self.fd)
        except BaseException:
            os.close(self.fd)
            raise
        self.length = st.st_size if length is None else max(0, min(int(length), st.st_size))
        super().__init__(content=None, status_code=status_code, media_type=media_type, headers=headers)
        self.headers["content-length"] = str(self.length)
        self.headers["accept-ranges"] = "bytes"
        self.headers["last-modified"] = formatdate(st.st_mtime, usegmt=True)
        self.headers["etag"] = f'"{st.st_ino:x}-{st.st_mtime_ns:x}-{self.length:x}"'
        if filename:
            self.headers["content-disposition"] = f'attachment; filename="{filename}"'

    def _range(self, header: Optional[str]) -> Optional[tuple[int, int]]:
        """(start, end) of a single `Range: bytes=...` within the snapshot; None: the whole
        file (no header, or several ranges, which a server may answer whole: RFC 9110 14.2).
        Raises ValueError for a range that does not fit."""
        if not header or "," in header:
            return None
        m = _RANGE.match(header.strip())
        if not m or (not m.group(1) and not m.group(2)):
            return None
        if m.group(1):
            start = int(m.group(1))
            end = min(int(m.group(2)) + 1, self.length) if m.group(2) else self.length
        else:
            start, end = max(0, self.length - int(m.group(2))), self.length
        if start >= self.length or end <= start:
            raise ValueError(f"bytes */{self.length}")
        return start, end

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            headers = dict(self.raw_headers)
            try:
                rng = self._range(dict(scope.get("headers") or []).get(b"range", b"").decode("latin-1"))
            except ValueError as unsatisfiable:
                await Response(status_code=416, headers={"content-range": str(unsatisfiable)})(scope, receive, send)
                return
            start, end, status = 0, self.length, self.status_code
            if rng is not None:
                start, end, status = rng[0], rng[1], 206
                headers[b"content-range"] = f"bytes {start}-{end - 1}/{self.length}".encode()
                headers[b"content-length"] = str(end - start).encode()
            await send({"type": "http.response.start", "status": status, "headers": list(headers.items())})
            if scope.get("method") == "HEAD":
                await send({"type": "http.response.body", "body": b"", "more_body": False})
                return
            offset = start
            while True:
                n = min(CHUNK_BYTES, end - offset)
                chunk = await anyio.to_thread.run_sync(os.pread, self.fd, n, offset) if n else b""
                if n and not chunk:
                    # Only if someone cut the file below what was announced: never from Frazil's
                    # own writers (append-only or replaced by rename). Better a loud error.
                    raise RuntimeError(f"file shrank while being sent ({offset} of {end} bytes)")
                offset += len(chunk)
                await send({"type": "http.response.body", "body": chunk, "more_body": offset < end})
                if offset >= end:
                    break
        finally:
            self.close()

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __del__(self):  # a response that was never sent (e.g. the client went away first)
        self.close()
