"""The content hash of a job (issue 29, "same job, same result"): what makes two submissions
the same run, so that the second is answered with the first's result instead of running.

The engine is bitwise reproducible for a given filled document and build (docs/engine.md),
so the key is exactly those two:

    sha256( canonical(filled document) + "\\n" + engine commit )

canonical() is json.dumps with sorted keys, separators (",", ":") and ensure_ascii=False,
after every float that is a whole number is written as an int and every other float as
Python's repr (the shortest text that reads back the same double): so neither key order
nor number formatting (0.3, 0.30, 3e-1; 1, 1.0) changes the hash. The filled document is
the engine validator's, with every default and the seed, so a default left out and the
same value written out are the same job too. The commit is the validator's own
(`frazil-engine --version`: "git <sha>"), the build the service's workers run.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import threading
from typing import Any

_COMMIT = re.compile(r"\bgit ([0-9a-fA-F]{4,40})\b")


def _normal(node: Any) -> Any:
    if isinstance(node, bool) or node is None or isinstance(node, (int, str)):
        return node
    if isinstance(node, float):
        # Whole floats as ints (1.0 -> 1); json.dumps writes the rest as repr.
        return int(node) if node.is_integer() else node
    if isinstance(node, dict):
        return {str(k): _normal(v) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        return [_normal(v) for v in node]
    raise TypeError(f"not a JSON value: {type(node).__name__}")


def canonical(doc: Any) -> str:
    return json.dumps(_normal(doc), sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def content_hash(filled: dict, engine_commit: str) -> str:
    return hashlib.sha256((canonical(filled) + "\n" + engine_commit).encode("utf-8")).hexdigest()


def commit_of(version_text: str) -> str:
    """The commit in an engine's version or build line ("0.1.0 (git d9599b5; ...)"), or ""."""
    m = _COMMIT.search(version_text or "")
    return m.group(1).lower() if m else ""


_lock = threading.Lock()
_cache: dict[tuple[str, int, int], str] = {}


def engine_commit(engine_bin: str, timeout_s: float = 30.0) -> str:
    """The commit of the engine binary the service validates with (cached per binary, by its
    path, size and modification time: a rebuilt engine is asked again)."""
    try:
        st = os.stat(engine_bin)
        key = (engine_bin, st.st_size, st.st_mtime_ns)
    except OSError:
        key = (engine_bin, -1, -1)
    with _lock:
        if key in _cache:
            return _cache[key]
    try:
        r = subprocess.run([engine_bin, "--version"], capture_output=True, text=True, timeout=timeout_s)
        commit = commit_of(r.stdout + r.stderr)
    except (OSError, subprocess.TimeoutExpired):
        commit = ""
    # An engine that names no commit gets "unknown": its jobs still dedup among themselves,
    # but never with a build that names one.
    commit = commit or "unknown"
    with _lock:
        _cache[key] = commit
    return commit
