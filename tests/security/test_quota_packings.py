"""Issue 27, finding 11: a 1.9 KB packing upload that declares 2 M particles was kept as
112 MB (57,000x), three 83 KB ones took 1.68 GB of disk and raised the service's memory
from 0.2 to 1.9 GB, and nothing bounded a user's packings. Now an upload may expand at
most max_packing_expansion times (checked on the shapes, before any data is read), one
upload is read at a time, and each user's packings together are bounded by
max_packing_bytes. Real service, real HDF5 files; legitimate uploads still pass."""
from __future__ import annotations

import concurrent.futures
import pathlib

import h5py
import numpy as np
import pytest

from inputs_support import Cluster, lattice, packing_job, upload, write_packing

MB = 1e6


def rss_bytes(pid: int) -> int:
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def bytes_under(path: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.exists() else 0


def bomb(path: pathlib.Path, n: int) -> pathlib.Path:
    """Datasets of n particles with no data written: HDF5 reads them as the fill value."""
    with h5py.File(path, "w") as f:
        for name, cols in (("positions", 3), ("velocities", 3), ("radii", 0)):
            shape = (n, cols) if cols else (n,)
            f.create_dataset(name, shape=shape, dtype="f8", chunks=True, compression="gzip", fillvalue=0.015)
    return path


@pytest.fixture
def cluster(tmp_path):
    # 1.5 MB of packings a user: room for three 20,000-particle beds (480 KB each), not four.
    c = Cluster(tmp_path, True, env={"FRAZIL_WORKER_MEMORY_BYTES": str(16 << 30),
                                     "FRAZIL_MAX_PACKING_BYTES": str(int(1.5 * MB))})
    try:
        yield c.start()
    finally:
        c.close()


def test_packing_bombs_are_refused_before_they_are_read(cluster, tmp_path):
    c = cluster.client()
    packings = cluster.data / "packings"
    small = bomb(tmp_path / "small.h5", 2_000_000)
    assert small.stat().st_size < 20_000  # the audit's was 1.9 KB
    big = [bomb(tmp_path / f"big{k}.h5", 10_000_000) for k in range(3)]
    assert all(p.stat().st_size < 200_000 for p in big)  # the audit's were 83 KB
    rss0 = rss_bytes(cluster.service.proc.pid)
    r = upload(c, small)
    assert r.status_code == 422, r.text
    assert "max_packing_expansion" in r.json()["detail"] and "2000000 particles" in r.json()["detail"], r.text
    # Three at once, as in the audit: each refused on its shapes, nothing read or kept.
    with concurrent.futures.ThreadPoolExecutor(3) as pool:
        answers = list(pool.map(lambda p: upload(cluster.client(), p), big))
    assert [a.status_code for a in answers] == [422, 422, 422], [a.text for a in answers]
    grown = rss_bytes(cluster.service.proc.pid) - rss0
    assert grown < 100 * MB, f"service memory grew {grown / MB:.0f} MB (1,700 MB before)"
    assert bytes_under(packings) < 0.1 * MB, f"{bytes_under(packings)} bytes kept (1.68 GB before)"
    assert c.get("/v1/packings").json() == []
    # Legitimate: a bed stored with its data passes, and a job runs from it.
    cluster.add_worker("w1", client=c)
    r = upload(c, write_packing(tmp_path / "bed.h5"))
    assert r.status_code == 201, r.text
    job = c.post("/v1/jobs", json={"job": packing_job(r.json()["id"])}).json()
    assert cluster.wait_state(c, job["id"])["particles"] == 48
    # So does a compressed one that expands within the bound (float32, gzip: ~3x).
    comp = tmp_path / "comp.h5"
    with h5py.File(comp, "w") as f:
        f.create_dataset("positions", data=lattice().astype("f4"), compression="gzip")
    r = upload(c, comp)
    assert r.status_code == 201, r.text


def test_each_users_packings_are_bounded(cluster, tmp_path):
    ta, tb = cluster.add_user("alice"), cluster.add_user("bob")
    a, b = cluster.client(ta), cluster.client(tb)
    rng = np.random.default_rng(1)
    bed = write_packing(tmp_path / "bed20k.h5", rng.uniform(0.02, 0.5, size=(20_000, 3)))
    ids = []
    for _ in range(3):
        r = upload(a, bed)
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    # Attack: a fourth, past 1.5 MB of alice's packings.
    r = upload(a, bed)
    assert r.status_code == 429, r.text
    assert "max_packing_bytes" in r.json()["detail"], r.text
    assert len(a.get("/v1/packings").json()) == 3
    assert bytes_under(cluster.data / "packings") < 2 * MB
    # Another user's quota is their own; deleting a packing frees its share.
    assert upload(b, bed).status_code == 201
    assert a.delete(f"/v1/packings/{ids[0]}").status_code == 204
    assert upload(a, bed).status_code == 201
