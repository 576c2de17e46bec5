"""What the attack tests share: the jobs, the dropped-message counter, and waiting."""
from __future__ import annotations

import re

from svc_harness import wait_for

# About a minute of simulated settling on one core: long enough to attack while it runs;
# every test cancels it (over REST) when done, which is itself legitimate traffic.
LONG_JOB = {"name": "long", "insertion": {"grid": [10, 10, 8], "base_height": 0.03}, "time": {"duration": 5.0},
            "output": {"diagnostics_every": 200, "snapshot_interval": 0.1, "checkpoint_interval": 0.5}}

DROP_REASONS = ("bad_key", "undecodable", "wrong_engine", "bad_token", "not_running")


def submit(c, job) -> str:
    # rerun: these tests resubmit a job that has finished and need it to run again (issue 29:
    # without it the finished one would be the answer, and nothing would reach a worker).
    r = c.post("/v1/jobs", json={"job": job, "rerun": True})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def dropped(c) -> dict[str, float]:
    """frazil_fabric_dropped_messages_total by reason, from /metrics."""
    text = c.get("/metrics").text
    out = {}
    for m in re.finditer(r'^frazil_fabric_dropped_messages_total\{reason="([a-z_]+)"\} ([0-9.e+]+)$', text, re.M):
        out[m.group(1)] = float(m.group(2))
    return out


def running(cluster, c, job_id: str) -> dict:
    return cluster.wait_state(c, job_id, ("running",), timeout=60)


def progress_advances(c, job_id: str, timeout=30.0) -> bool:
    """The job's own engine keeps reporting: its progress grows."""
    first = c.get(f"/v1/jobs/{job_id}").json()["progress"]
    return bool(wait_for(lambda: c.get(f"/v1/jobs/{job_id}").json()["progress"] > first, timeout))
