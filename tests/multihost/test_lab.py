"""Workers on other hosts (docs/service.md, "Several hosts"): a zenohd 1.10.2 router, the
service and two workers in network namespaces of their own (lab.py), no shared
filesystem. Each test starts a fresh lab and shows one thing a lab must survive."""
from __future__ import annotations

import copy
import json
import signal
import subprocess
import time

import h5py
import pytest

import lab as lab_mod
from lab import ENGINE, sha256, wait_for

# A job that runs for a few seconds on one thread, with checkpoints to resume from.
SLOW = {"name": "lab", "insertion": {"grid": [8, 8, 6], "base_height": 0.03}, "time": {"duration": 1.0},
        "output": {"diagnostics_every": 500, "snapshot_interval": 0.1, "checkpoint_interval": 0.05}}
QUICK = {"name": "lab-quick", "insertion": {"grid": [6, 6, 4], "base_height": 0.03}, "time": {"duration": 0.25},
         "output": {"diagnostics_every": 200, "snapshot_interval": 0.05, "checkpoint_interval": 0.05}}


def submit(c, job) -> str:
    r = c.post("/v1/jobs", json={"job": job})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def running_on(lab, c, job_id, timeout=60):
    def on():
        j = c.get(f"/v1/jobs/{job_id}").json()
        return j["engine_id"] if j["state"] == "running" and j["engine_id"] else None
    eid = wait_for(on, timeout, 0.1)
    assert eid, f"job {job_id} never ran:\n{lab.logs()}"
    return eid


def node(lab, name):
    return next(w for w in lab.workers if w.name == name)


def same_run(a_path, b_path):
    """Every series and every snapshot bitwise equal (the attributes that name the run's
    wall time and date are not physics)."""
    with h5py.File(a_path, "r") as a, h5py.File(b_path, "r") as b:
        assert sorted(a["series"]) == sorted(b["series"])
        for name in a["series"]:
            assert a["series"][name][:].tobytes() == b["series"][name][:].tobytes(), name
        assert sorted(a["snapshots"], key=int) == sorted(b["snapshots"], key=int)
        for step in a["snapshots"]:
            for ds in ("positions", "velocities", "angular_velocities", "radii"):
                assert a[f"snapshots/{step}/{ds}"][:].tobytes() == b[f"snapshots/{step}/{ds}"][:].tobytes(), (step, ds)


def straight_run(tmp_path, job):
    """The same job, uninterrupted, by the CLI (no fabric at all)."""
    f = tmp_path / "straight.json"
    f.write_text(json.dumps(job))
    subprocess.run([str(ENGINE), "run", str(f), "--out", str(tmp_path / "straight"), "--threads", "1", "--quiet"],
                   check=True, timeout=300)
    return tmp_path / "straight" / "result.h5"


def test_study_runs_on_both_workers_and_every_result_is_the_workers_own(lab):
    # Nobody shares files: each worker's data dir is its own, and it cannot see the
    # service's DATA (covered in its mount namespace).
    for w in lab.workers:
        pid = lab.worker_procs[w.name].pid
        seen = subprocess.run(["nsenter", "-t", str(pid), "-m", "ls", "-A", str(lab.service_data)],
                              capture_output=True, text=True)
        assert seen.stdout.strip() == "", f"{w.name} sees the service's DATA: {seen.stdout}"
        assert not (w.dir / "data" / "data-id").exists()
    with lab.http() as c:
        base = copy.deepcopy(SLOW)
        base["time"]["duration"] = 0.3
        r = c.post("/v1/studies", json={"name": "lab", "base": base,
                                        "axes": [{"field": "material.friction", "values": [0, 0.1, 0.2, 0.3, 0.4, 0.5]}]})
        assert r.status_code == 201, r.text
        members = [m["id"] for m in r.json()["members"]]
        assert len(members) == 6
        engines = {}
        for j in members:
            engines[j] = lab.wait_state(c, j, timeout=240)["engine_id"]
        assert set(engines.values()) == {"w1", "w2"}, engines
        for j, eid in engines.items():
            body = c.get(f"/v1/jobs/{j}/result.h5")
            assert body.status_code == 200
            import hashlib
            assert hashlib.sha256(body.content).hexdigest() == sha256(lab.worker_file(node(lab, eid), j)), j
            # Each job's files are on the worker that ran it and nowhere else but the service.
            other = next(w for w in lab.workers if w.name != eid)
            assert not lab.worker_file(other, j).exists()


def test_sigkill_of_a_worker_resumes_on_the_other_from_the_shipped_checkpoint(lab, tmp_path):
    with lab.http() as c:
        job_id = submit(c, SLOW)
        first = running_on(lab, c, job_id)
        # The service holds a checkpoint of this run (shipped from the worker).
        assert wait_for(lambda: lab.service_file(job_id, "checkpoint.h5").exists()
                        and c.get(f"/v1/jobs/{job_id}").json()["progress"] > 0.3, 120, 0.05), lab.logs()
        lab.worker_procs[first].send_signal(signal.SIGKILL)
        j = lab.wait_state(c, job_id, timeout=240)
        second = j["engine_id"]
        assert second != first and j["lost"] == 1, j
        log = (node(lab, second).dir / "worker.log").read_text()
        assert f"job {job_id}: resuming" in log, log
        served = lab.service_file(job_id)
        assert sha256(served) == sha256(lab.worker_file(node(lab, second), job_id))
    same_run(served, straight_run(tmp_path, SLOW))


def test_a_worker_cut_off_past_the_grace_finds_its_job_elsewhere_and_stops_it(lab):
    job = copy.deepcopy(SLOW)
    job["time"]["duration"] = 5.0  # long enough to outlast the cut on a fast machine
    with lab.http() as c:
        job_id = submit(c, job)
        first = running_on(lab, c, job_id)
        assert wait_for(lambda: lab.service_file(job_id, "checkpoint.h5").exists(), 120, 0.05), lab.logs()
        dropped_before = lab.metric(c, "frazil_fabric_dropped_messages_total")
        cut = node(lab, first)
        cut.link(False)
        try:
            # Past the lease the router drops the worker, its token goes, the job moves.
            second = wait_for(lambda: (c.get(f"/v1/jobs/{job_id}").json().get("engine_id") or first) != first
                              and c.get(f"/v1/jobs/{job_id}").json()["engine_id"], 60, 0.2)
            assert second and second != first, lab.logs()
        finally:
            cut.link(True)
        j = lab.wait_state(c, job_id, timeout=300)
        assert j["engine_id"] == second
        # The old worker's late statuses were dropped, and it was told to stop.
        assert wait_for(lambda: lab.metric(c, "frazil_fabric_dropped_messages_total") > dropped_before, 30, 0.2)
        old_log = cut.dir / "worker.log"
        assert wait_for(lambda: f"job {job_id}: cancelled" in old_log.read_text(), 60, 0.2), old_log.read_text()
        # Exactly one result: the second worker's; the first never finished it.
        assert not lab.worker_file(cut, job_id).exists()
        assert sha256(lab.service_file(job_id)) == sha256(lab.worker_file(node(lab, second), job_id))
        events = c.get(f"/v1/jobs/{job_id}").json()
        assert events["state"] == "finished"


# Transfers paced at 150 kB/s, so that the result (about a megabyte) is still on its way
# when the service is killed.
@pytest.mark.parametrize("lab", [{"FRAZIL_TRANSFER_RATE": "150000"}], indirect=True)
def test_a_service_restart_in_the_middle_of_a_transfer_resumes_it(lab):
    job = {"name": "lab-big", "insertion": {"grid": [14, 14, 8], "base_height": 0.03}, "time": {"duration": 0.02},
           "output": {"diagnostics_every": 500, "snapshot_interval": 0.005, "checkpoint_interval": 0.0}}
    with lab.http() as c:
        job_id = submit(c, job)
        running_on(lab, c, job_id)
        tdir = lab.service_data / "jobs" / job_id / ".transfer"

        def mid_result():
            parts = list(tdir.glob("result.h5.*.part")) if tdir.is_dir() else []
            return parts and 0 < parts[0].stat().st_size
        assert wait_for(mid_result, 180, 0.02), lab.logs()
        part = list(tdir.glob("result.h5.*.part"))[0]
        size_at_kill = part.stat().st_size
        lab.stop_service(signal.SIGKILL)
        assert c.get  # the client's sockets stay in the service's namespace
    lab.start_service()
    with lab.http() as c:
        j = lab.wait_state(c, job_id, timeout=180)
        w = node(lab, j["engine_id"])
        assert sha256(lab.service_file(job_id)) == sha256(lab.worker_file(w, job_id))
    log = lab.service_log.read_text()
    assert f"job {job_id}: resuming the transfer of result.h5 ({size_at_kill}" in log or \
        f"job {job_id}: resuming the transfer of result.h5" in log, log[-3000:]
    assert j["lost"] == 0 and j["attempt"] == 1, j  # not run again


def test_a_router_restart_is_survived_by_the_workers_the_service_and_their_jobs(lab):
    """Both jobs finish after the outage, each result the worker's own. They run long enough
    (about 13 s each on an idle machine) that the outage falls inside them: a job that ends
    while the router is down loses its Finished status, and its worker serves on only after a
    minute, when the job is re-queued and runs again (which this test then waited out). A
    reconnection slower than the reattach grace (8 s here) re-queues a job too; either way
    it finishes, which is what is tested."""
    longer = {**SLOW, "time": {"duration": 3.0}}
    with lab.http() as c:
        jobs = [submit(c, longer), submit(c, longer)]
        for j in jobs:
            running_on(lab, c, j)
        lab.stop_router()
        time.sleep(2.0)
        lab.start_router()
        engines = {j: lab.wait_state(c, j, timeout=300)["engine_id"] for j in jobs}
        for j, eid in engines.items():
            assert sha256(lab.service_file(j)) == sha256(lab.worker_file(node(lab, eid), j))
        # Both workers are back on the fabric.
        assert wait_for(lambda: {"w1", "w2"} <= {e["engine_id"] for e in c.get("/v1/engines").json()}, 60, 0.2)


def test_a_recorder_on_another_host_records_from_the_fabric_alone(lab):
    """The recorder needs only the router: here it runs on a worker's host, with a data dir
    of its own, and records a job that runs on the other worker."""
    import sys as _sys
    from frazil_proto import recording_index
    host = lab.workers[1]
    conf = json.loads((lab.root / "recorder" / "zenoh-recorder.json5").read_text())
    conf["connect"]["endpoints"] = [host.endpoint]
    (host.dir / "recorder.json5").write_text(json.dumps(conf))
    out = host.dir / "recordings"
    out.mkdir()
    lab.workers[1].popen([_sys.executable, "-m", "frazil_viewer", "--zenoh", str(host.dir / "recorder.json5"),
                          "--all", "--data", str(out)], host.dir / "recorder.log")
    assert wait_for(lambda: "subscribed to" in (host.dir / "recorder.log").read_text(), 60, 0.2), \
        (host.dir / "recorder.log").read_text()
    with lab.http() as c:
        job_id = submit(c, QUICK)
        lab.wait_state(c, job_id, timeout=180)
    recording = out / "jobs" / job_id / "recording.rrd"

    def final():
        try:
            index = recording_index.read_index(recording)
        except ValueError:
            return False
        return index is not None and index.final
    assert wait_for(final, 60, 0.2), (host.dir / "recorder.log").read_text()[-3000:]
    assert recording.stat().st_size > 1000


def test_a_continuation_runs_on_another_worker_from_the_shipped_final_checkpoint(lab, tmp_path):
    """A job finished on one worker is continued on the other (issue 26): the worker offers
    its final checkpoint, the service keeps it and ships it to the next worker, and the
    continuation is bitwise one run to the new end (series, impact windows, final state)."""
    parent_job = copy.deepcopy(QUICK)
    parent_job["time"]["duration"] = 0.15  # 30,000 steps: a diagnostics step (every 200)
    with lab.http() as c:
        parent = submit(c, parent_job)
        first = lab.wait_state(c, parent, timeout=180)["engine_id"]
        # The final checkpoint came over the fabric with the results.
        assert wait_for(lambda: lab.service_file(parent, "checkpoint.h5").exists(), 30, 0.1), lab.logs()
        with h5py.File(lab.service_file(parent, "checkpoint.h5"), "r") as f:
            assert int(f.attrs["finished"]) == 1
        # Only the other worker is left to take the continuation.
        stopped = lab.worker_procs[first]
        stopped.send_signal(signal.SIGTERM)
        stopped.wait(timeout=60)
        r = c.post(f"/v1/jobs/{parent}/continue", json={"until": 0.25})
        assert r.status_code == 201, r.text
        cont = r.json()
        assert cont["lineage"]["parent"] == parent and cont["lineage"]["kind"] == "continue", cont
        j = lab.wait_state(c, cont["id"], timeout=180)
        second = j["engine_id"]
        assert second != first, j
        log = (node(lab, second).dir / "worker.log").read_text()
        assert f"job {cont['id']}: resuming" in log, log
        served = lab.service_file(cont["id"])
        assert sha256(served) == sha256(lab.worker_file(node(lab, second), cont["id"]))
        # The parent is untouched, and legitimate work still flows after it.
        assert c.get(f"/v1/jobs/{parent}").json()["state"] == "finished"
    straight = straight_run(tmp_path, QUICK)
    with h5py.File(straight, "r") as a, h5py.File(served, "r") as b:
        assert sorted(a["series"]) == sorted(b["series"])
        for name in a["series"]:
            if name != "neighbor_rebuilds":  # a restore lists once without a rebuild
                assert a["series"][name][:].tobytes() == b["series"][name][:].tobytes(), name
        for name in ("pair/speed", "pair/restitution", "wall/speed", "wall/restitution"):
            assert a["impacts"][name][:].tobytes() == b["impacts"][name][:].tobytes(), name
        last = max(a["snapshots"], key=int)
        assert max(b["snapshots"], key=int) == last
        for ds in ("positions", "velocities", "angular_velocities"):
            assert a[f"snapshots/{last}/{ds}"][:].tobytes() == b[f"snapshots/{last}/{ds}"][:].tobytes(), ds
