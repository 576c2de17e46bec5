"""Issue 26 at the seed's reduced size: an 8,000-sphere bed settled for 0.5 s (the
default job, the seed's frictional e = 0.5 case) is a starting point. Branched with
friction 0.1 for 0.1 s, the branch runs, its first impact window counts every contact in
touch at t = 0, and its energy ledger closes as a fresh run's does (physics.md check 7).
Uploaded as a packing, the same bed runs; squeezed past the overlap bound, it is refused
naming the worst pair and its overlap as a fraction of R.

Real service, a real two-thread worker, real SQLite, real HDF5 (svc_harness.py). The
settle is the module's one long run (about a minute on 2 cores)."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from svc_harness import started_cluster

# The default job is the seed's reduced frictional case: 8,000 spheres, e = 0.5, mu = 0.3.
BED = {"name": "reduced bed", "output": {"snapshot_interval": 0.25, "checkpoint_interval": 0.25}}


@pytest.fixture(scope="module")
def bed(tmp_path_factory, real_worker):
    gen = started_cluster(tmp_path_factory.mktemp("settled"), real_worker)
    cluster = next(gen)
    c = cluster.client(cluster.add_user("alice"))
    cluster.add_worker("w2", client=c, threads=2)
    r = c.post("/v1/jobs", json={"job": BED})
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]
    cluster.wait_state(c, job_id, timeout=900)
    cluster.c, cluster.bed_id = c, job_id
    cluster.bed_result = cluster.data / "jobs" / job_id / "result.h5"
    yield cluster
    gen.close()


def series(result, *names):
    with h5py.File(result, "r") as f:
        return [f[f"series/{n}"][()] for n in names]


def new_contacts_of_first_window(result):
    with h5py.File(result, "r") as f:
        return int(f["impacts/pair/speed"][0].sum()), int(f["impacts/wall/speed"][0].sum())


def test_the_settled_bed_branched_with_less_friction_runs_counts_its_contacts_and_closes_its_ledger(bed):
    parent_residual, parent_overlap = series(bed.bed_result, "energy_residual_relative", "max_overlap_relative")
    assert parent_overlap[-1] < 1e-3  # a settled bed: far inside the 0.01 R bound
    r = bed.c.post("/v1/jobs", json={"job": {"insertion": {"from_job": bed.bed_id}, "material": {"friction": 0.1},
                                             "time": {"duration": 0.1}, "name": "mu 0.1"}})
    assert r.status_code == 201, r.text
    branch = r.json()
    assert branch["lineage"]["parent"] == bed.bed_id and branch["lineage"]["kind"] == "branch", branch
    bed.wait_state(bed.c, branch["id"], timeout=600)
    result = bed.data / "jobs" / branch["id"] / "result.h5"
    contacts, walls, residual, time = series(result, "contacts", "wall_contacts", "energy_residual_relative", "time")
    assert time[0] == 0.0 and abs(time[-1] - 0.1) < 1e-9
    # A new friction: every contact in touch at t = 0 starts fresh and is counted.
    assert contacts[0] > 10000 and walls[0] > 300, (contacts[0], walls[0])  # 18,000 and 440 here
    assert new_contacts_of_first_window(result) == (int(contacts[0]), int(walls[0]))
    # The ledger closes as in the fresh run (check 7: 1e-4 of the initial energy).
    worst, parent_worst = np.abs(residual).max(), np.abs(parent_residual).max()
    print(f"worst relative residual: branch {worst:.3g}, parent {parent_worst:.3g}; parent max overlap {parent_overlap[-1]:.3g} R")
    assert worst < 1e-4 and parent_worst < 1e-4, (worst, parent_worst)
    # The branch's filled document is the parent's but for the patch and the insertion.
    with h5py.File(bed.bed_result, "r") as f:
        parent_doc = json.loads(f.attrs["job"])
    with h5py.File(result, "r") as f:
        branch_doc = json.loads(f.attrs["job"])
    for section in ("restitution", "contact", "gravity", "domain", "neighbor", "output"):
        assert branch_doc[section] == parent_doc[section], section
    assert branch_doc["material"] == {**parent_doc["material"], "friction": 0.1}


def test_the_settled_bed_uploaded_as_a_packing_runs_and_squeezed_past_the_bound_is_refused(bed, tmp_path):
    with h5py.File(bed.bed_result, "r") as f:
        last = max(f["snapshots"], key=int)
        final = {n: f[f"snapshots/{last}/{n}"][()] for n in ("positions", "radii", "velocities")}
        domain = json.loads(f.attrs["job"])["domain"]
    path = tmp_path / "bed.h5"

    def upload(positions, name):
        with h5py.File(path, "w") as f:
            f.create_dataset("positions", data=positions)
            f.create_dataset("radii", data=final["radii"])
            f.create_dataset("velocities", data=final["velocities"])
        r = bed.c.post(f"/v1/packings?name={name}", content=path.read_bytes())
        assert r.status_code == 201, r.text
        return r.json()["id"]

    doc = {"name": "packed", "domain": domain, "time": {"duration": 0.01}}
    r = bed.c.post("/v1/jobs", json={"job": {**doc, "insertion": {"kind": "hdf5", "packing": upload(final["positions"], "bed")}}})
    assert r.status_code == 201, r.text
    bed.wait_state(bed.c, r.json()["id"], timeout=300)
    # The footprint 3 % narrower: side by side neighbours overlap by about 0.06 R.
    squeezed = final["positions"].copy()
    squeezed[:, :2] *= 0.97
    before = [j["id"] for j in bed.c.get("/v1/jobs").json()["items"]]
    r = bed.c.post("/v1/jobs", json={"job": {**doc, "insertion": {"kind": "hdf5", "packing": upload(squeezed, "squeezed")}}})
    assert r.status_code == 422, r.text
    problem = r.json()
    assert problem["field"] == "insertion.packing", problem
    msg = problem["errors"][0]["msg"]
    assert msg.startswith("particles ") and "of the smaller radius R" in msg and "at most 0.01 R" in msg, msg
    worst = float(msg.split("overlap by ")[1].split(" ")[0])
    assert 0.03 < worst < 0.2, msg
    assert [j["id"] for j in bed.c.get("/v1/jobs").json()["items"]] == before  # nothing was queued
