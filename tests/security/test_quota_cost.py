"""Issue 27, finding 13: the quota counted particles x steps, but a step's time follows the
domain's cell grid: 4 particles in a 300 m domain cost 1,300-3,100x more per charged
particle-step, and a job within quota would hold a worker for about a year. Now the
service charges steps x (particles + cell_step_weight x the cells of the engine's own
cost estimate), and cancels a run past max_job_wall_s with a message saying why. Real
service, real engine, real worker."""
from __future__ import annotations

import json
import time

import pytest

from inputs_support import TINY_JOB, Cluster, engine, validate_batch


def four_in(side: float, duration: float) -> dict:
    return {"name": f"four-in-{side:g}m", "insertion": {"grid": [2, 2, 1]}, "domain": {"size_x": side, "size_y": side},
            "time": {"duration": duration},
            "output": {"snapshot_interval": 0, "checkpoint_interval": 0, "diagnostics_every": 1000}}


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path, True, env={"FRAZIL_WORKER_MEMORY_BYTES": str(16 << 30), "FRAZIL_MAX_JOB_WALL_S": "4"})
    try:
        yield c.start()
    finally:
        c.close()


def charged(client, doc: dict) -> float:
    """What the service charges for doc: the rise of /v1/me's active particle-steps."""
    before = client.get("/v1/me").json()["particle_steps_active"]
    r = client.post("/v1/jobs", json={"job": doc})
    assert r.status_code == 201, r.text
    after = client.get("/v1/me").json()["particle_steps_active"]
    client.post(f"/v1/jobs/{r.json()['id']}/cancel")
    return after - before


def seconds(tmp_path, doc: dict) -> float:
    path = tmp_path / f"{doc['name']}.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / f"run-{doc['name']}"
    t0 = time.monotonic()
    rc, _, err = engine("run", str(path), "--out", str(out), "--quiet", "--threads", "1")
    assert rc == 0, err
    return time.monotonic() - t0


def test_the_charge_follows_the_cell_grid(cluster, tmp_path):
    alice = cluster.client(cluster.add_user("alice"))
    # Attack: 4 particles in a 300 m domain for 1e10 steps: 4e10 particle-steps, a fifth
    # of the quota before, years of a worker's time.
    far = four_in(300, 5e4)
    v = validate_batch([far], 16 << 30)[0]
    assert v["ok"] and v["particles"] * v["steps"] < 2e11, v
    r = alice.post("/v1/jobs", json={"job": far})
    assert r.status_code == 429, r.text
    assert r.json()["field"] == "domain.size_x" and "cells" in r.json()["detail"], r.text
    # Seconds per charged particle-step: 4 particles in a 30 m domain against the reduced
    # bed of 8,000 spheres. Charged particles x steps, the far one cost 1,300-3,100x more
    # (2,800x measured here); charged with its cells it costs about the same.
    far30 = four_in(30, 0.05)
    bed = {"name": "bed", "insertion": {"grid": [20, 20, 20]}, "time": {"duration": 0.02},
           "output": {"snapshot_interval": 0, "checkpoint_interval": 0, "diagnostics_every": 1000}}
    per_far = seconds(tmp_path, far30) / charged(alice, far30)
    per_bed = seconds(tmp_path, bed) / charged(alice, bed)
    assert per_far < 50 * per_bed, f"{per_far / per_bed:.0f}x more per charged particle-step (1,300x before)"
    # Legitimate: the paper's bed of 135,000 particles is charged about its particles x steps.
    paper = {"name": "paper-bed", "insertion": {"count": 135000}, "time": {"duration": 0.01}}
    pv = validate_batch([paper], 16 << 30)[0]
    assert charged(alice, paper) < 1.05 * pv["particles"] * pv["steps"]
    assert alice.post("/v1/studies", json={"preset": "paper", "size": "tiny"}).status_code == 201


def test_a_run_past_the_wall_time_bound_is_cancelled(cluster):
    alice = cluster.client(cluster.add_user("alice"))
    cluster.add_worker("w1", client=alice)
    # Within every quota, but hours of a worker's time.
    long = alice.post("/v1/jobs", json={"job": four_in(10, 200)}).json()["id"]
    cluster.wait_state(alice, long, ("running",), 30)
    t0 = time.monotonic()
    done = cluster.wait_state(alice, long, ("cancelled", "failed", "finished"), 30)
    assert done["state"] == "cancelled" and "max_job_wall_s = 4 s" in done["message"], done
    assert time.monotonic() - t0 < 10
    # The worker was told to stop: it takes and finishes the next job.
    quick = alice.post("/v1/jobs", json={"job": TINY_JOB}).json()["id"]
    assert cluster.wait_state(alice, quick, timeout=60)["engine_id"] == "w1"
