"""Issue 27, finding 12: a snapshot every step costs about 150 B per particle-step, and a
job of about 120 GB was accepted: no disk quota. Now each job's expected output bytes
(snapshots, checkpoints, series, from its particles, steps and intervals) are counted at
submission against max_output_bytes over every job of the user that still has files; a
429 names the field and the figures. Real service, real worker, real files."""
from __future__ import annotations

import pathlib
import sys
import types

import pytest

from inputs_support import ROOT, TINY_JOB, Cluster, validate_batch

sys.path.insert(0, str(ROOT / "service"))
from frazil_service.api.admission import output_terms  # noqa: E402


def expected_bytes(doc: dict) -> float:
    v = validate_batch([doc], 16 << 30)[0]
    assert v["ok"], v
    facts = types.SimpleNamespace(particles=int(v["particles"]), steps=int(v["steps"]), full=v["job"])
    return sum(output_terms(facts).values())


def bytes_under(path: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


# 8,000 spheres with a snapshot every step for 1e5 steps: the audit's ~120 GB job.
FLOOD = {"name": "flood", "insertion": {"grid": [20, 20, 20]}, "time": {"duration": 0.5},
         "output": {"snapshot_interval": 1e-9, "checkpoint_interval": 0.1}}
SNAPPY = {**TINY_JOB, "name": "snappy", "output": {"diagnostics_every": 10, "snapshot_interval": 0.001,
                                                   "checkpoint_interval": 0.01}}


@pytest.fixture
def cluster(tmp_path):
    # Room for two of SNAPPY's outputs, not three.
    quota = 2.5 * expected_bytes(SNAPPY)
    c = Cluster(tmp_path, True, env={"FRAZIL_WORKER_MEMORY_BYTES": str(16 << 30),
                                     "FRAZIL_MAX_OUTPUT_BYTES": str(quota)})
    try:
        yield c.start()
    finally:
        c.close()


def test_a_job_that_would_fill_the_disk_is_refused(tmp_path):
    assert expected_bytes(FLOOD) > 100e9  # what the audit's job wrote: about 120 GB
    c = Cluster(tmp_path, True, env={"FRAZIL_WORKER_MEMORY_BYTES": str(16 << 30)}).start()  # the default quota
    try:
        alice = c.client(c.add_user("alice"))
        r = alice.post("/v1/jobs", json={"job": FLOOD})
        assert r.status_code == 429, r.text
        body = r.json()
        assert body["field"] == "output.snapshot_interval" and "max_output_bytes" in body["detail"], body
        assert " GB" in body["detail"], body
        # Legitimate: the same bed with the default snapshots is accepted.
        ok = {**FLOOD, "output": {}}
        assert alice.post("/v1/jobs", json={"job": ok}).status_code == 201
    finally:
        c.close()


def test_each_users_output_is_bounded_and_counted_from_what_jobs_write(cluster):
    alice, bob = cluster.client(cluster.add_user("alice")), cluster.client(cluster.add_user("bob"))
    cluster.add_worker("w1", client=alice)
    first = alice.post("/v1/jobs", json={"job": SNAPPY}).json()["id"]
    cluster.wait_state(alice, first)
    # The estimate bounds what the job really left in DATA (and is not far above it).
    real = bytes_under(cluster.data / "jobs" / first)
    estimate = expected_bytes(SNAPPY)
    assert real <= estimate <= 10 * real, (real, estimate)
    # The same document again is answered by the finished job (issue 29, dedup) unless
    # "rerun" asks for a new run: here each run counts against alice's output.
    assert alice.post("/v1/jobs", json={"job": SNAPPY}).status_code == 200
    assert alice.post("/v1/jobs", json={"job": SNAPPY, "rerun": True}).status_code == 201
    # Attack: a third, past 2.5 jobs' worth of alice's output.
    r = alice.post("/v1/jobs", json={"job": SNAPPY, "rerun": True})
    assert r.status_code == 429, r.text
    assert "max_output_bytes" in r.json()["detail"] and r.json()["field"] == "output.snapshot_interval", r.text
    # Another user's quota is their own; deleting a job frees its share.
    assert bob.post("/v1/jobs", json={"job": SNAPPY}).status_code == 201
    assert alice.delete(f"/v1/jobs/{first}").status_code == 204
    assert alice.post("/v1/jobs", json={"job": SNAPPY, "rerun": True}).status_code == 201
