"""Issue 15, finding 4: insertion.path named any file the server can read. Service jobs
now take initial particles only from an upload checked on arrival (POST /v1/packings) or
from the final state of one's own job; the service opens no path a user names, and a
worker reads only inside its data dir. Real service, real workers, real HDF5 files."""
from __future__ import annotations

import errno
import json
import os

import h5py
import numpy as np

from inputs_support import (cluster, hub, lattice, packing_job, upload, wait_for, worker_hub,  # noqa: F401
                            workers, write_packing)


def test_server_paths_are_refused_alike_and_never_opened(cluster, tmp_path):
    c = cluster.client()
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    (tmp_path / "plain.txt").write_text("not hdf5")
    paths = ["/etc/shadow", str(cluster.data / "frazil.db"), str(cluster.data), str(tmp_path / "missing.h5"),
             str(tmp_path / "plain.txt"), str(fifo), str(write_packing(tmp_path / "real.h5"))]
    messages = set()
    for p in paths:
        doc = {"insertion": {"kind": "hdf5", "path": p}, "domain": {"size_x": 0.2, "size_y": 0.2}}
        r = c.post("/v1/jobs", json={"job": doc})
        assert r.status_code == 422, (p, r.text)
        err = r.json()["errors"][0]
        assert err["field"] == "insertion.path", err
        messages.add(err["msg"])
    # One message for all: nothing tells "no such file", "a directory" or "not HDF5" apart.
    assert len(messages) == 1 and "POST /v1/packings" in messages.pop()
    # The FIFO was never opened: no reader waits on it (a writer's non-blocking open
    # then fails with ENXIO; before, a service thread sat in open() and /healthz hung).
    try:
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        reader = True
    except OSError as e:
        assert e.errno == errno.ENXIO, e
        reader = False
    assert not reader
    assert c.get("/healthz").status_code == 200
    # Legitimate: upload the same file, run a job from it on a real worker.
    cluster.add_worker("w1", client=c)
    r = upload(c, tmp_path / "real.h5")
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["particles"] == 48 and meta["datasets"] == ["positions"]
    jid = c.post("/v1/jobs", json={"job": packing_job(meta["id"])}).json()["id"]
    done = cluster.wait_state(c, jid)
    assert done["particles"] == 48
    with h5py.File(cluster.data / "jobs" / jid / "result.h5") as f:
        first = f["snapshots"][min(f["snapshots"].keys(), key=int)]
        assert np.allclose(np.sort(first["positions"][:, 2]), np.sort(lattice()[:, 2]))


def test_uploads_that_reach_other_files_or_break_bounds_are_refused(cluster, tmp_path):
    ta, tb = cluster.add_user("alice"), cluster.add_user("bob")
    a, b = cluster.client(ta), cluster.client(tb)
    cluster.add_worker("w1", client=a)
    # bob has a finished job: its result.h5 is what the attack reads.
    jb = b.post("/v1/jobs", json={"job": {"name": "bob", "insertion": {"grid": [4, 4, 3], "base_height": 0.03},
                                          "time": {"duration": 0.01},
                                          "output": {"snapshot_interval": 0.01, "checkpoint_interval": 0.01}}}).json()["id"]
    cluster.wait_state(b, jb)
    bob_result = cluster.data / "jobs" / jb / "result.h5"
    with h5py.File(bob_result) as f:
        step = max(f["snapshots"].keys(), key=int)
    # External link into bob's result, a soft link, an external raw-data file.
    ext = tmp_path / "external.h5"
    with h5py.File(ext, "w") as f:
        f["positions"] = h5py.ExternalLink(str(bob_result), f"/snapshots/{step}/positions")
    soft = tmp_path / "soft.h5"
    with h5py.File(soft, "w") as f:
        f.create_dataset("data", data=lattice())
        f["positions"] = h5py.SoftLink("/data")
    raw = tmp_path / "raw.bin"
    lattice().astype("<f8").tofile(raw)
    extstore = tmp_path / "extstore.h5"
    with h5py.File(extstore, "w") as f:
        f.create_dataset("positions", shape=(48, 3), dtype="<f8", external=[(str(raw), 0, 48 * 24)])
    # Bounds: a tiny compressed file declaring a billion particles, wrong shapes, no positions.
    bomb = tmp_path / "bomb.h5"
    with h5py.File(bomb, "w") as f:
        f.create_dataset("positions", shape=(10 ** 9, 3), dtype="<f8", chunks=(4096, 3), compression="gzip")
    flat = write_packing(tmp_path / "flat.h5", lattice()[:, :2])
    radii = write_packing(tmp_path / "radii.h5", radii=np.full(47, 0.015))
    neg = write_packing(tmp_path / "neg.h5", radii=np.full(48, -0.015))
    inf_v = write_packing(tmp_path / "inf.h5", velocities=np.where(np.eye(48, 3) > 0, np.inf, 0.0))
    empty = tmp_path / "empty.h5"
    with h5py.File(empty, "w") as f:
        f.create_dataset("radii", data=np.ones(3))
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF\r\n\x1a\n" + os.urandom(2000))
    want = {ext: "link", soft: "link", extstore: "other files", bomb: "max_packing_particles", flat: "N x 3",
            radii: "N = 48", neg: "non-positive radius", inf_v: "not a finite number", empty: "positions",
            junk: "not an HDF5 file"}
    for path, words in want.items():
        r = upload(a, path)
        assert r.status_code == 422, (path.name, r.text)
        assert words in r.json()["detail"], (path.name, r.json())
    assert a.get("/v1/packings").json() == []
    # Legitimate: radii and velocities are kept; only the owner sees or uses a packing.
    good = write_packing(tmp_path / "good.h5", radii=np.full(48, 0.015), velocities=np.zeros((48, 3)))
    meta = upload(a, good).json()
    assert meta["datasets"] == ["positions", "radii", "velocities"]
    assert [m["id"] for m in a.get("/v1/packings").json()] == [meta["id"]]
    assert b.get(f"/v1/packings/{meta['id']}").status_code == 404
    assert b.delete(f"/v1/packings/{meta['id']}").status_code == 404
    r = b.post("/v1/jobs", json={"job": packing_job(meta["id"])})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "insertion.packing", r.text
    r = a.post("/v1/jobs", json={"job": packing_job(meta["id"])})
    assert r.status_code == 201, r.text
    ja = r.json()["id"]
    cluster.wait_state(a, ja)
    # The job keeps its own copy: deleting the packing does not touch it.
    assert a.delete(f"/v1/packings/{meta['id']}").status_code == 204
    assert a.get(f"/v1/packings/{meta['id']}").status_code == 404
    assert (cluster.data / "jobs" / ja / "input.h5").is_file()


def test_from_job_starts_from_my_finished_job_only(cluster, tmp_path):
    ta, tb = cluster.add_user("alice"), cluster.add_user("bob")
    a, b = cluster.client(ta), cluster.client(tb)
    cluster.add_worker("w1", client=a)
    first = a.post("/v1/jobs", json={"job": {"name": "settle", "insertion": {"grid": [4, 4, 3], "base_height": 0.03},
                                             "time": {"duration": 0.02},
                                             "output": {"snapshot_interval": 0.01, "checkpoint_interval": 0.01}}})
    j1 = first.json()["id"]
    cont = {"name": "continue", "insertion": {"kind": "hdf5", "from_job": j1},
            "domain": {"size_x": 0.144, "size_y": 0.144},  # the first job's, fitted to 4 x 4 nodes 0.036 m apart
            "time": {"duration": 0.01}, "output": {"snapshot_interval": 0.01, "checkpoint_interval": 0.01}}
    # Not finished yet (or never): refused, saying so.
    r = a.post("/v1/jobs", json={"job": {**cont, "insertion": {"kind": "hdf5", "from_job": "job-000000000000"}}})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "insertion.from_job", r.text
    cluster.wait_state(a, j1)
    # Another user's job does not exist for bob.
    r = b.post("/v1/jobs", json={"job": cont})
    assert r.status_code == 422 and "no job" in r.json()["errors"][0]["msg"], r.text
    # Legitimate: alice continues from her job's final state.
    r = a.post("/v1/jobs", json={"job": cont})
    assert r.status_code == 201, r.text
    j2 = r.json()["id"]
    cluster.wait_state(a, j2)
    with h5py.File(cluster.data / "jobs" / j1 / "result.h5") as f1, \
            h5py.File(cluster.data / "jobs" / j2 / "result.h5") as f2:
        last = f1["snapshots"][max(f1["snapshots"].keys(), key=int)]
        start = f2["snapshots"][min(f2["snapshots"].keys(), key=int)]
        assert np.array_equal(last["radii"][:], start["radii"][:])
        assert np.allclose(last["positions"][:], start["positions"][:])


def test_a_worker_reads_no_file_outside_its_data_dir(hub, workers, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    outside = write_packing(tmp_path / "outside.h5")
    (data / "link.h5").symlink_to(outside)
    fifo = data / "fifo"
    os.mkfifo(fifo)
    w = workers("w-paths", data)
    for k, p in enumerate(["/etc/passwd", str(outside), str(data / "link.h5"), str(fifo),
                           str(data / ".." / "outside.h5")]):
        job = {"insertion": {"kind": "hdf5", "path": p}, "domain": {"size_x": 0.2, "size_y": 0.2}}
        envelope = json.dumps(worker_hub.envelope(f"job-p{k}", job)).encode()
        hub.work.append(envelope)

        def failed():
            return hub.last_status(f"job-p{k}") is not None and hub.states(f"job-p{k}")[-1] == "failed"
        # Twice in many runs the hub never received the Failed status of one job that the
        # worker's log says it failed (cause not found). The service re-queues a job whose
        # worker never reported (its next work request resolves it as stale); this hub, which
        # has no such rule, offers the job once more, and the worker fails it again.
        if not wait_for(failed, 20, 0.05) and not hub.states(f"job-p{k}") and envelope not in hub.work:
            print(f"job-p{k}: no status 20 s after it was handed out; offered again")
            hub.work.append(envelope)
        w.wait(failed, 70, f"job-p{k} to fail",
               context=lambda: f"(states {hub.states(f'job-p{k}')}, work requests {len(hub.work_requests)})")
        msg = hub.last_status(f"job-p{k}").message
        assert "only inside its data dir" in msg, (p, msg)
    # Legitimate: the service's layout, DATA/jobs/{id}/input.h5 for a packing.
    (data / "jobs" / "job-ok").mkdir(parents=True)
    write_packing(data / "jobs" / "job-ok" / "input.h5")
    job = {"insertion": {"kind": "hdf5", "packing": "pk-0000000000000000"}, "domain": {"size_x": 0.2, "size_y": 0.2},
           "time": {"duration": 0.01}, "output": {"snapshot_interval": 0.01, "checkpoint_interval": 0.01}}
    hub.work.append(json.dumps(worker_hub.envelope("job-ok", job)).encode())
    hub.wait_state("job-ok", "finished")
