"""Shared parts of the inputs-and-bounds attack tests (tests/security/test_inputs_*.py,
issue 15 findings 4, 5, 6, 9, 10): the real service and workers of tests/service's
harness, the Zenoh hub of tests/worker (playing the service side of the wire), and HDF5
packings written with h5py."""
from __future__ import annotations

import importlib.util
import json
import pathlib
import subprocess
import sys

import h5py
import numpy as np
import pytest

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT / "tests" / "service"))

import svc_harness  # noqa: E402
from svc_harness import ENGINE, TINY_JOB, Cluster, wait_for  # noqa: E402,F401


def _load_worker_hub():
    spec = importlib.util.spec_from_file_location("worker_hub", ROOT / "tests" / "worker" / "conftest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


worker_hub = _load_worker_hub()

GIB = float(1 << 30)
# A packing of 48 spheres of radius 0.015 m on a 0.04 m lattice in a 0.2 m x 0.2 m box.
DOMAIN = {"size_x": 0.2, "size_y": 0.2}
PACKING_JOB_TIME = {"duration": 0.02}
PACKING_JOB_OUTPUT = {"diagnostics_every": 100, "snapshot_interval": 0.01, "checkpoint_interval": 0.01}


def lattice(n: int = 48) -> np.ndarray:
    i = np.arange(n)
    return np.stack([0.02 + 0.04 * (i % 4), 0.02 + 0.04 * ((i // 4) % 4), 0.02 + 0.04 * (i // 16)], axis=1)


def write_packing(path: pathlib.Path, positions=None, **extra) -> pathlib.Path:
    with h5py.File(path, "w") as f:
        f.create_dataset("positions", data=lattice() if positions is None else positions)
        for name, data in extra.items():
            f.create_dataset(name, data=data)
    return path


def packing_job(packing_id: str, name: str = "from-packing") -> dict:
    return {"name": name, "insertion": {"kind": "hdf5", "packing": packing_id}, "domain": dict(DOMAIN),
            "time": dict(PACKING_JOB_TIME), "output": dict(PACKING_JOB_OUTPUT)}


def upload(client, path: pathlib.Path, name: str = "bed"):
    return client.post("/v1/packings", params={"name": name}, content=path.read_bytes(),
                       headers={"Content-Type": "application/octet-stream"})


def engine(*args: str, stdin: str | None = None, timeout: float = 300, address_space_mb: int | None = None):
    """Runs the real engine binary; returns (rc, stdout, stderr). With address_space_mb the
    engine runs under that RLIMIT_AS (ulimit -v): an allocation past it is bad_alloc."""
    argv = [str(ENGINE), *args]
    if address_space_mb is not None:
        argv = ["bash", "-c", f'ulimit -v {int(address_space_mb) * 1024} && exec "$0" "$@"', *argv]
    r = subprocess.run(argv, input=stdin, capture_output=True, text=True, timeout=timeout)
    return r.returncode, r.stdout, r.stderr


def validate_batch(docs: list[dict], memory_bytes: float) -> list[dict]:
    rc, out, err = engine("validate", "-", "--batch", "--particles", "--memory-bytes", str(int(memory_bytes)),
                             stdin=json.dumps([{"job": d} for d in docs]))
    assert rc == 0, err
    return json.loads(out)


@pytest.fixture
def cluster(tmp_path):
    assert svc_harness.engine_has_serve(), f"{ENGINE} with a 'serve' command is needed: run `make build`"
    # A worker of 16 GiB, whatever this machine has, so that the bounds tested hold anywhere.
    c = Cluster(tmp_path, True, env={"FRAZIL_WORKER_MEMORY_BYTES": str(16 << 30)})
    try:
        yield c.start()
    finally:
        c.close()


@pytest.fixture
def hub():
    h = worker_hub.Hub()
    yield h
    h.close()


@pytest.fixture
def workers(hub, tmp_path):
    started = []

    def start(engine_id: str, data: pathlib.Path):
        w = worker_hub.Worker(hub, tmp_path, data, engine_id)
        started.append(w)
        return w

    yield start
    for w in started:
        w.kill()
