"""Issue 15, findings 5 and 9: memory from the domain's area and the particles' height,
integer overflow in the grid, particles made before the memory check, NaN positions from
HDF5, and jobs that reach a worker without the service. The real service validates with
the real engine binary (one implementation of the checks); the real engine refuses
before it allocates. Each attack fails; the paper case and a valid job still pass."""
from __future__ import annotations

import json

import numpy as np

from inputs_support import (GIB, TINY_JOB, cluster, engine, hub, lattice, packing_job, upload,  # noqa: F401
                            validate_batch, worker_hub, workers, write_packing)


def far_domain(side: float) -> dict:
    return {"name": f"four-in-{side:g}m", "insertion": {"grid": [2, 2, 1]}, "domain": {"size_x": side, "size_y": side},
            "time": {"duration": 0.001}}


def test_a_huge_domain_is_refused_before_the_engine_allocates(cluster, tmp_path):
    c = cluster.client()
    # Attack: four particles in 3 km x 3 km (accepted before, 201; the engine hit bad_alloc).
    r = c.post("/v1/jobs", json={"job": far_domain(3000)})
    assert r.status_code == 422, r.text
    err = r.json()["errors"][0]
    assert err["field"] == "domain.size_x" and "cells" in err["msg"], err
    # The engine itself refuses it (exit 2, one line) before making the grid: under a
    # 2 GiB address space it says why instead of dying of bad_alloc (exit 1 before).
    job = tmp_path / "far.json"
    job.write_text(json.dumps(far_domain(30000)))  # refused on any machine (8 TB of cells)
    rc, _, err_text = engine("run", str(job), "--out", str(tmp_path / "out"), "--quiet", address_space_mb=2048)
    assert rc == 2 and "domain.size_x" in err_text and "bad_alloc" not in err_text, err_text
    assert not (tmp_path / "out").exists()
    # The same limit lets a legitimate small job run.
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps(TINY_JOB))
    rc, _, err_text = engine("run", str(ok), "--out", str(tmp_path / "ok"), "--quiet", address_space_mb=2048)
    assert rc == 0 and (tmp_path / "ok" / "result.h5").is_file(), err_text
    # Legitimate: the paper's bed of 135,000 particles is still accepted, counted right.
    paper = {"name": "paper-bed", "insertion": {"count": 135000}, "time": {"duration": 0.01}}
    r = c.post("/v1/jobs", json={"job": paper})
    assert r.status_code == 201, r.text
    assert r.json()["particles"] == 135000
    # and the estimate grows with the domain: 300 m needs ~0.8 GB of cells (779 MB
    # measured before), refused by a 512 MiB worker, accepted by a 4 GiB one.
    small, big = validate_batch([far_domain(300)], 0.5 * GIB)[0], validate_batch([far_domain(300)], 4 * GIB)[0]
    assert not small["ok"] and small["field"] == "domain.size_x", small
    assert big["ok"] and 0.7e9 < big["estimated_bytes"] < 1e9, big


def test_grid_sides_cannot_overflow(cluster):
    c = cluster.client()
    for grid in ([2147483648, 1, 1], [4294967297, 1, 1], [100000, 100000, 100000]):
        r = c.post("/v1/jobs", json={"job": {"insertion": {"grid": grid}}})
        assert r.status_code == 422, (grid, r.text)
        assert r.json()["errors"][0]["field"].startswith("insertion.grid"), r.json()
    rc, _, err = engine("validate", "-", stdin=json.dumps({"insertion": {"grid": [2147483648, 1, 1]}}))
    assert rc == 2 and err.startswith("error: insertion.grid"), err
    # Legitimate grids are counted exactly.
    r = c.post("/v1/jobs", json={"job": TINY_JOB})
    assert r.status_code == 201 and r.json()["particles"] == 48, r.text


def test_non_finite_and_far_out_hdf5_positions_are_refused(cluster, tmp_path):
    c = cluster.client()
    # Through the service: a NaN position is refused on upload, before any job exists.
    pos = write_packing(tmp_path / "good.h5")
    bad = lattice()
    bad[7, 2] = np.nan
    r = upload(c, write_packing(tmp_path / "nan.h5", bad))
    assert r.status_code == 422 and "not a finite number" in r.json()["detail"], r.text
    # One far-out particle makes the grid tall: refused at submission, by the engine's
    # estimate, naming the packing (from reading the code: it did the same as a wide domain).
    far = lattice()
    far[47] = [0.1, 0.1, 1e8]  # 4e10 cells of 3 cm: 300 GB
    pid = upload(c, write_packing(tmp_path / "far.h5", far)).json()["id"]
    r = c.post("/v1/jobs", json={"job": packing_job(pid)})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["field"] == "insertion.packing" and "height" in r.json()["errors"][0]["msg"], r.text
    # The engine command line (a local user's own file) refuses NaN too, naming the file.
    job = tmp_path / "nan.json"
    job.write_text(json.dumps({"insertion": {"kind": "hdf5", "path": str(tmp_path / "nan.h5")},
                               "domain": {"size_x": 0.2, "size_y": 0.2}}))
    rc, _, err = engine("validate", str(job), "--particles")
    assert rc == 2 and "insertion.path" in err and "not a finite number" in err, err
    # Legitimate: the same lattice without the NaN is accepted both ways.
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"insertion": {"kind": "hdf5", "path": str(pos)}, "domain": {"size_x": 0.2, "size_y": 0.2}}))
    rc, _, err = engine("validate", str(good), "--particles")
    assert rc == 0, err
    pid = upload(c, pos).json()["id"]
    assert c.post("/v1/jobs", json={"job": packing_job(pid)}).status_code == 201


def test_a_worker_checks_what_skips_the_service(hub, workers, tmp_path):
    """Jobs that reach a worker over Zenoh skip the service: the engine's own checks stop them."""
    data = tmp_path / "data"
    w = workers("w-bounds", data)
    hub.work.append(json.dumps(worker_hub.envelope("job-wrap", {"insertion": {"grid": [2147483648, 1, 1]}})).encode())
    hub.work.append(json.dumps(worker_hub.envelope("job-far", far_domain(30000))).encode())
    assert "insertion.grid" in hub.wait_state("job-wrap", "failed").message
    assert "domain.size_x" in hub.wait_state("job-far", "failed").message
    assert not (data / "jobs" / "job-far" / "checkpoint.h5").exists()
    # Legitimate work still runs on the same worker.
    hub.work.append(json.dumps(worker_hub.envelope("job-ok", worker_hub.SMALL_JOB)).encode())
    hub.wait_state("job-ok", "finished")
    assert w.proc.poll() is None
