"""docs/slurm/frazil-workers.sbatch, run as Slurm would run one array task (no Slurm here:
the SLURM_* variables it reads are set by hand): its worker joins a real service with the
credentials an admin issues, runs a job in a data dir of its own on the "node", and stops
cleanly on the TERM that Slurm sends before the time limit."""
from __future__ import annotations

import os
import signal
import subprocess

import pytest

import lab as lab_mod
from svc_harness import ENGINE, TINY_JOB, Cluster, service_argv, wait_for

SCRIPT = lab_mod.ROOT / "docs" / "slurm" / "frazil-workers.sbatch"


@pytest.fixture
def cluster(tmp_path):
    """A service listening on QUIC, as a router would for workers on other hosts (files
    travel both ways: docs/security.md, QUIC for routers)."""
    assert ENGINE.is_file(), f"{ENGINE} is missing: run `make build`"
    c = Cluster(tmp_path, True)
    c.service.endpoint = f"quic/127.0.0.1:{c.service.zenoh_port}"
    try:
        yield c.start()
    finally:
        c.close()


def test_the_slurm_script_starts_a_worker_that_runs_a_job_and_stops_on_term(cluster, tmp_path):
    fabric = tmp_path / "issued"
    r = subprocess.run([*service_argv(), "fabric", "issue", "engine", "--data", str(cluster.data), "--out", str(fabric),
                        "--connect", cluster.service.endpoint], capture_output=True, text=True, timeout=120,
                       env=cluster.service.env)
    assert r.returncode == 0, r.stderr
    node_tmp = tmp_path / "node-tmp"
    node_tmp.mkdir()
    env = {**os.environ, "PATH": f"{ENGINE.parent}:{os.environ['PATH']}", "FRAZIL_FABRIC": str(fabric),
           "TMPDIR": str(node_tmp), "SLURM_JOB_ID": "4242", "SLURM_ARRAY_JOB_ID": "4242",
           "SLURM_ARRAY_TASK_ID": "3", "SLURM_CPUS_PER_TASK": "1"}
    log = tmp_path / "slurm-task.log"
    task = subprocess.Popen(["bash", str(SCRIPT)], env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)
    try:
        c = cluster.client()
        assert wait_for(lambda: "slurm-4242-3" in [e["engine_id"] for e in c.get("/v1/engines").json()], 60), \
            log.read_text()
        job_id = c.post("/v1/jobs", json={"job": TINY_JOB}).json()["id"]
        j = cluster.wait_state(c, job_id, timeout=120)
        assert j["engine_id"] == "slurm-4242-3"
        # Its own data dir on the node; the result reached the service over the fabric.
        node_data = node_tmp / "frazil-worker-4242-3"
        assert (node_data / "jobs" / job_id / "result.h5").is_file()
        assert (cluster.data / "jobs" / job_id / "result.h5").read_bytes() == \
            (node_data / "jobs" / job_id / "result.h5").read_bytes()
        task.send_signal(signal.SIGTERM)
        assert task.wait(timeout=90) == 0, log.read_text()
        assert not node_data.exists()  # the task cleans up after itself
    finally:
        if task.poll() is None:
            task.kill()
            task.wait()
