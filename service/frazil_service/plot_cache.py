"""PNG plots cached on disk beside what they show (a finished job's DATA/jobs/{id}/plots/,
a finished study's DATA/studies/{id}/): rendered again once their source is newer."""
from __future__ import annotations

import os
import pathlib
import tempfile
from typing import Callable, Optional


def cached_png(path: Optional[pathlib.Path], source_mtime: Optional[float], render: Callable[[], bytes]) -> bytes:
    """The PNG at path if it is at least as new as source_mtime, else render() (kept at
    path when both are given; a cache that cannot be written is skipped)."""
    if path is not None and source_mtime is not None and path.is_file() and path.stat().st_mtime >= source_mtime:
        return path.read_bytes()
    png = render()
    if path is not None and source_mtime is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            # A name of its own: two requests rendering the same plot at once must not write
            # into one temporary file, or the rename could publish a mix of both.
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(png)
                os.replace(tmp, path)
            except BaseException:
                os.unlink(tmp)
                raise
        except OSError:
            pass
    return png
