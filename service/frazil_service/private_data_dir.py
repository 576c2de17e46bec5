"""DATA readable by the service's account only (docs/security.md, finding 8 of issue 15).

DATA holds frazil.db (every job document, user names, token hashes), every result and
checkpoint, and the fabric's private keys. Folders are 0700 and files 0600; the service,
the workers (frazil-engine serve) and the recorder run with umask 077, so what they make
later is private too. An older DATA (0755/0644) is tightened at start. Every entry point
that may be the first to make DATA or the database (`serve`, `users add|token|list`,
`fabric ...`, any Database on a SQLite file) goes through here first (issue 27, finding
16: `users add` before the first `serve` left DATA 0755 and frazil.db 0644).
"""
from __future__ import annotations

import os
import pathlib
import stat

UMASK = 0o077


def tighten(path: pathlib.Path) -> None:
    """Removes group and other permissions from path and everything below it."""
    path = pathlib.Path(path)
    for root, dirs, files in os.walk(path):
        for name in [*dirs, *files]:
            _private(pathlib.Path(root) / name)
    _private(path)


def _private(p: pathlib.Path) -> None:
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        return
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        os.chmod(p, mode & 0o700)


def prepare(data_dir: pathlib.Path, sqlite_file: pathlib.Path | None) -> None:
    """Makes DATA and DATA/jobs 0700, the SQLite file 0600 before SQLite creates it (its
    -wal and -shm files copy that mode), and tightens what is there already."""
    data_dir = pathlib.Path(data_dir)
    data_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
    (data_dir / "jobs").mkdir(mode=0o700, exist_ok=True)
    if sqlite_file is not None:
        private_sqlite_file(sqlite_file)
    tighten(data_dir)


def sqlite_file_of(url: str) -> pathlib.Path | None:
    """The file of a sqlite:/// URL (None for another database or an in-memory one)."""
    if not url.startswith("sqlite:///"):
        return None
    path = url.split("///", 1)[1].split("?", 1)[0]
    return None if path in ("", ":memory:") else pathlib.Path(path)


def private_sqlite_file(path: pathlib.Path) -> None:
    """The SQLite file 0600 in a 0700 folder (when it makes that folder) before SQLite
    opens it: SQLite creates a missing file with the process's umask (0644), and its -wal
    and -shm files take the main file's mode."""
    path = pathlib.Path(path)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.close(os.open(path, os.O_WRONLY | os.O_CREAT, 0o600))
    _private(path)
    for extra in (path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")):
        _private(extra)
