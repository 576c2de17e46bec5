"""What the recorder's attack tests share (issue 27, findings 6, 7, 8, 14, 15): a lab whose
recorder is `frazil-record --all` beside the service, the service's own supervised recorder,
the jobs, and reading what a recording holds."""
from __future__ import annotations

import os
import pathlib
import signal
import time
from typing import Optional

from svc_harness import Cluster, wait_for

from frazil_proto.recording_index import read_index

# A job of a few seconds on one core, with frames and statistics all along.
SHORT_JOB = {"name": "short", "insertion": {"grid": [6, 6, 4]}, "time": {"duration": 0.4},
             "output": {"snapshot_interval": 0.02, "diagnostics_every": 2000}}


def recording(cluster, job_id: str) -> pathlib.Path:
    return cluster.data / "jobs" / job_id / "recording.rrd"


def wait_final(cluster, job_id: str, timeout: float = 60.0) -> pathlib.Path:
    """The job's recording, once its index says final."""
    rrd = recording(cluster, job_id)

    def final():
        try:
            idx = read_index(rrd)
        except (OSError, ValueError):
            return False
        return idx is not None and idx.final

    assert wait_for(final, timeout, 0.1), f"recording of {job_id} never final:\n{cluster.logs()}"
    return rrd


def children(pid: int, name: str) -> list[int]:
    """Process ids whose parent is pid and whose command line names `name`."""
    out = []
    for d in pathlib.Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (d / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and name.encode() in cmd:
            out.append(int(d.name))
    return out


def rss_bytes(pid: int) -> int:
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmRSS for {pid}")


def recording_cluster(tmp: pathlib.Path):
    """A lab whose service starts (and supervises) its own recorder, as `serve` does by
    default; yields the started cluster."""
    c = Cluster(tmp, True, env={"FRAZIL_RECORD": "true"})
    c.service.record = True
    try:
        yield c.start()
    finally:
        c.close()


def service_recorder(cluster, timeout: float = 30.0, not_pid: Optional[int] = None) -> int:
    """The pid of the recorder the service runs (another than not_pid), once it subscribed."""
    found = {}

    def up():
        pids = [p for p in children(cluster.service.proc.pid, "frazil-record") if p != not_pid]
        if pids:
            found["pid"] = pids[0]
        return bool(pids)

    assert wait_for(up, timeout, 0.02), f"no recorder under the service:\n{cluster.logs()}"
    return found["pid"]


def kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    time.sleep(0)
