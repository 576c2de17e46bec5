"""Issue 27, finding 16: `frazil-service users add` before the first `serve` left DATA 0755
and frazil.db 0644, and a second local user read the user names and token hashes. Now
every entry point that makes DATA or the database makes them private (DATA 0700, the
database and its -wal/-shm 0600)."""
from __future__ import annotations

import os
import stat
import subprocess

from inputs_support import svc_harness


def cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*svc_harness.service_argv(), *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, **(env or {})})


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def unreadable_by_nobody(path) -> bool:
    """Whether an unprivileged account (nobody) fails to open path (only checkable as root)."""
    r = subprocess.run(["python3", "-c", f"import os; os.setgid(65534); os.setuid(65534); open({str(path)!r}, 'rb')"],
                       capture_output=True, text=True)
    return r.returncode != 0 and "PermissionError" in r.stderr


def test_users_add_before_serve_keeps_data_private(tmp_path):
    os.umask(0o022)  # as a lab's shell has it
    data = tmp_path / "lab"
    r = cli("users", "add", "alice", "--data", str(data))
    assert r.returncode == 0, r.stderr
    token = r.stdout.strip().splitlines()[0]
    assert mode(data) == 0o700 and mode(data / "jobs") == 0o700
    for f in data.iterdir():
        if f.is_file():
            assert mode(f) & 0o077 == 0, (f, oct(mode(f)))
    assert mode(data / "frazil.db") == 0o600
    if os.geteuid() == 0:
        assert unreadable_by_nobody(data / "frazil.db")
    # A database outside DATA (FRAZIL_DATABASE_URL) is made 0600 too, its folder 0700.
    other = tmp_path / "elsewhere" / "users.db"
    r = cli("users", "add", "bob", "--data", str(tmp_path / "lab2"), env={"FRAZIL_DATABASE_URL": f"sqlite:///{other}"})
    assert r.returncode == 0, r.stderr
    assert mode(other) == 0o600 and mode(other.parent) == 0o700
    # Legitimate: the users are there and the token is alice's.
    r = cli("users", "list", "--data", str(data))
    assert r.returncode == 0 and any(ln.startswith("alice") for ln in r.stdout.splitlines()), r.stderr
    assert token.startswith("fzl_")
    for f in data.iterdir():
        if f.is_file():
            assert mode(f) & 0o077 == 0, (f, oct(mode(f)))
