"""End to end: the real service (subprocess), a real SQLite file, Zenoh on loopback and
the real engine binary (see conftest.py for which worker front-end runs it)."""
from __future__ import annotations

import io
import pathlib
import signal
import subprocess
import time

import h5py
import numpy as np
import pytest

from svc_harness import ENGINE, TINY_JOB, engine_has_serve, wait_for

# Long enough to be seen, read and interrupted mid-run, with frequent checkpoints: about
# 6 s on one core of a 2026-12 CPU. The tests that use it poll a running job every 0.2 s
# and the service records its stream every 0.5 s, so it must run for seconds; at 0.3 s of
# simulated time it took 1.2 s once the engine got faster, and a poll could miss it.
MID_JOB = {"name": "mid", "insertion": {"grid": [10, 10, 8], "base_height": 0.03}, "time": {"duration": 1.0},
           "output": {"diagnostics_every": 200, "snapshot_interval": 0.1, "checkpoint_interval": 0.01}}
PNG = b"\x89PNG\r\n\x1a\n"


def test_the_end_to_end_tests_use_the_real_worker(real_worker):
    assert real_worker and engine_has_serve(), f"{ENGINE} has no 'serve' command: run `make build`"


def submit(c, job, **kw):
    r = c.post("/v1/jobs", json={"job": job, **kw})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_job_runs_and_results_come_back(cluster):
    cluster.add_worker("w1")
    c = cluster.client()
    job_id = submit(c, TINY_JOB)
    j = cluster.wait_state(c, job_id)
    assert j["engine_id"] == "w1" and j["attempt"] == 1 and j["progress"] == 1.0
    for k in ("kinetic_energy", "mean_speed", "packing_fraction", "coordination_number"):
        assert j["summary"][k] is not None, j["summary"]
    assert j["wall_seconds"] is not None

    r = c.get(f"/v1/jobs/{job_id}/result.h5")
    assert r.status_code == 200
    with h5py.File(io.BytesIO(r.content), "r") as f:
        fmt = f.attrs["format"]
        assert (fmt.decode() if isinstance(fmt, bytes) else fmt) == "frazil-result" and int(f.attrs["particles"]) == 48
        ke = f["series/kinetic_energy"][:]
    s = c.get(f"/v1/jobs/{job_id}/series").json()
    assert s["source"] == "result" and s["rows"] == len(ke)
    assert np.array_equal(np.array(s["series"]["kinetic_energy"]), ke)
    assert j["summary"]["kinetic_energy"] == pytest.approx(float(ke[-1]))
    csv = c.get(f"/v1/jobs/{job_id}/series.csv").text.splitlines()
    assert csv[0].startswith("time,step,") and len(csv) == len(ke) + 1
    for name in ("kinetic_energy", "mean_speed", "packing_fraction", "cor_profile"):
        r = c.get(f"/v1/jobs/{job_id}/plots/{name}.png")
        assert r.status_code == 200 and r.content.startswith(PNG), name
    assert c.get(f"/v1/jobs/{job_id}/recording.rrd").status_code == 404
    eng = c.get("/v1/engines").json()
    assert [e["engine_id"] for e in eng] == ["w1"] and eng[0]["job_id"] is None and eng[0]["threads"] == 1
    # the commit the worker was built from (issue 29), as the engine says it
    built = subprocess.run([str(ENGINE), "--version"], capture_output=True, text=True).stdout
    assert eng[0]["commit"] and f"git {eng[0]['commit']};" in built, (eng[0], built)


def test_study_expands_and_completes(cluster):
    cluster.add_worker("w1")
    cluster.add_worker("w2")
    c = cluster.client()
    r = c.post("/v1/studies", json={"preset": "paper", "size": "tiny"})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["jobs"] == 10

    def done():
        st = c.get(f"/v1/studies/{sid}").json()
        return st if st["state"] in ("finished", "failed", "finished_partly") else None

    st = wait_for(done, 240, 0.5)
    assert st and st["state"] == "finished", (st, cluster.logs())
    assert {m["id"] for m in st["members"]} == {f"{sid}.{k:02d}" for k in range(10)}
    summary = c.get(f"/v1/studies/{sid}/summary").json()["rows"]
    assert len(summary) == 10 and all(row["kinetic_energy"] is not None and row["wall_seconds"] is not None
                                      for row in summary)
    # frictionless and frictional cases differ
    ke = {row["label"]: row["kinetic_energy"] for row in summary}
    assert ke["e = 0.5, friction 0"] != ke["e = 0.5, friction 0.3"]
    csv = c.get(f"/v1/studies/{sid}/summary", params={"format": "csv"}).text.splitlines()
    assert len(csv) == 11 and "kinetic_energy" in csv[0]
    for name in ("cor_profile", "kinetic_energy", "mean_speed", "packing_fraction"):
        r = c.get(f"/v1/studies/{sid}/plots/{name}.png")
        assert r.status_code == 200 and r.content.startswith(PNG)
    runs = {e["engine_id"]: e["jobs_run"] for e in c.get("/v1/engines").json()}
    assert sum(runs.values()) == 10


def test_service_killed_and_restarted_mid_run(cluster):
    cluster.add_worker("w1")
    c = cluster.client()
    running = submit(c, MID_JOB)
    queued = submit(c, TINY_JOB)
    cluster.wait_state(c, running, ("running",))
    cluster.service.kill(signal.SIGKILL)
    time.sleep(1.0)
    cluster.service.start()
    # nothing lost: the queued job is still queued (or already taken), the running one re-attached
    states = {j: c.get(f"/v1/jobs/{j}").json()["state"] for j in (running, queued)}
    assert states[running] in ("running", "finished") and states[queued] in ("queued", "running", "finished")
    a = cluster.wait_state(c, running, timeout=90)
    b = cluster.wait_state(c, queued, timeout=90)
    assert a["lost"] == 0 and a["attempt"] == 1, a  # re-attached, not re-run
    assert b["state"] == "finished"
    assert c.get(f"/v1/jobs/{running}/result.h5").status_code == 200


def _record_is_the_result(job_dir: pathlib.Path) -> bool:
    """Whether the service's record of the statistics stream holds exactly result.h5's
    series: every diagnostics row came over the stream (none decimated, none missing) and,
    after a resume, the repeated rows replaced the lost attempt's."""
    from frazil_service import stream_series
    with h5py.File(job_dir / "result.h5", "r") as f:
        result = {k: f["series"][k][:].astype(float) for k in f["series"]}
    try:
        record = stream_series.read_series(job_dir)
    except stream_series.RecordError:
        return False
    return record.keys() == result.keys() and all(
        np.array_equal(record[k], result[k], equal_nan=True) for k in result)


def test_series_of_a_running_job_come_from_the_stream(cluster):
    c = cluster.client()
    cluster.add_worker("w1")
    job_id = submit(c, MID_JOB)

    def mid_run():
        if c.get(f"/v1/jobs/{job_id}").json()["state"] != "running":
            return None
        r = c.get(f"/v1/jobs/{job_id}/series")
        return r.json() if r.status_code == 200 and r.json()["rows"] >= 3 else None

    s = wait_for(mid_run, 60, interval=0.2)
    assert s and s["source"] == "stream", s
    assert c.get(f"/v1/jobs/{job_id}").json()["state"] == "running"  # still mid-run
    cluster.wait_state(c, job_id, timeout=120)
    assert c.get(f"/v1/jobs/{job_id}/series").json()["source"] == "result"
    with h5py.File(cluster.data / "jobs" / job_id / "result.h5", "r") as f:
        result = {k: f["series"][k][:].astype(float) for k in f["series"]}
    at = [list(result["step"]).index(step) for step in s["series"]["step"]]
    assert at == list(range(len(at)))  # the run's first rows, in order
    assert s["series"].keys() == result.keys()
    for k, values in s["series"].items():
        got = np.array([np.nan if v is None else v for v in values])
        assert np.array_equal(got, result[k][at], equal_nan=True), k
    assert wait_for(lambda: _record_is_the_result(cluster.data / "jobs" / job_id), 10)


def _read(path):
    with h5py.File(path, "r") as f:
        series = {k: f["series"][k][:] for k in f["series"]}
        last = sorted(f["snapshots"], key=int)[-1]
        snap = {k: f[f"snapshots/{last}/{k}"][:] for k in f[f"snapshots/{last}"]}
        return series, last, snap


def test_worker_sigkill_resumes_on_another_worker(cluster):
    c = cluster.client()
    cluster.add_worker("w1")
    reference = submit(c, MID_JOB)
    cluster.wait_state(c, reference, timeout=120)

    job_id = submit(c, MID_JOB, rerun=True)  # the same job again (issue 29: else the reference answers)
    ck = cluster.data / "jobs" / job_id / "checkpoint.h5"
    assert wait_for(lambda: c.get(f"/v1/jobs/{job_id}").json()["state"] == "running" and ck.is_file(), 60)
    time.sleep(0.5)
    assert c.get(f"/v1/jobs/{job_id}").json()["state"] == "running"  # still mid-run
    cluster.workers["w1"].kill(signal.SIGKILL)
    j = wait_for(lambda: (lambda x: x if x["state"] == "queued" else None)(c.get(f"/v1/jobs/{job_id}").json()), 30)
    assert j and j["lost"] == 1 and "w1" in j["message"], j
    cluster.add_worker("w2")
    j = cluster.wait_state(c, job_id, timeout=120)
    assert j["engine_id"] == "w2" and j["attempt"] == 2 and j["lost"] == 1
    # w2 repeated the rows since the checkpoint: the record keeps the newest of each step.
    assert wait_for(lambda: _record_is_the_result(cluster.data / "jobs" / job_id), 10)

    ref_series, ref_last, ref_snap = _read(cluster.data / "jobs" / reference / "result.h5")
    series, last, snap = _read(cluster.data / "jobs" / job_id / "result.h5")
    assert series.keys() == ref_series.keys() and last == ref_last
    for k in ref_series:
        if k in ("neighbor_rebuilds",):
            continue
        assert np.array_equal(series[k], ref_series[k], equal_nan=True), k
    for k in ref_snap:
        assert np.array_equal(snap[k], ref_snap[k]), k


def test_worker_sigterm_requeues_without_counting(cluster):
    c = cluster.client()
    cluster.add_worker("w1")
    job_id = submit(c, MID_JOB, rerun=True)  # the same job again (issue 29: else the reference answers)
    ck = cluster.data / "jobs" / job_id / "checkpoint.h5"
    assert wait_for(lambda: ck.is_file(), 60)
    cluster.workers["w1"].kill(signal.SIGTERM)
    j = wait_for(lambda: (lambda x: x if x["state"] == "queued" else None)(c.get(f"/v1/jobs/{job_id}").json()), 30)
    assert j and j["lost"] == 0 and j["message"].startswith("interrupted"), j
    cluster.add_worker("w2")
    j = cluster.wait_state(c, job_id, timeout=120)
    assert j["attempt"] == 1 and j["engine_id"] == "w2"


def test_cancel_a_running_job(cluster):
    c = cluster.client()
    cluster.add_worker("w1")
    job_id = submit(c, MID_JOB)
    cluster.wait_state(c, job_id, ("running",))
    r = c.post(f"/v1/jobs/{job_id}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    # the worker stops and takes the next job
    nxt = submit(c, TINY_JOB)
    assert cluster.wait_state(c, nxt, timeout=60)["engine_id"] == "w1"
    assert c.get(f"/v1/jobs/{job_id}").json()["state"] == "cancelled"


def test_a_lost_cancel_is_sent_again(cluster):
    """A Cancel can be lost (put before the worker subscribed to the job's control key): the
    job's state here says cancelled while its worker runs it on to its end, and the lab's
    queue waits on that worker. Here the service's Cancel is never sent (the job is marked
    cancelled in the database behind its back); the worker's next running status makes the
    service send it, and the worker takes the next job within seconds, not after minutes."""
    import sqlite3
    c = cluster.client()
    cluster.add_worker("w1")
    long_job = {**MID_JOB, "name": "long", "time": {"duration": 30.0}}
    job_id = submit(c, long_job)
    cluster.wait_state(c, job_id, ("running",))
    with sqlite3.connect(cluster.data / "frazil.db") as db:
        db.execute("UPDATE jobs SET state = 'cancelled' WHERE id = ?", (job_id,))
    nxt = submit(c, TINY_JOB)
    assert cluster.wait_state(c, nxt, timeout=60)["engine_id"] == "w1"
    assert "sending the Cancel again" in cluster.service.log.read_text()
    assert c.get(f"/v1/jobs/{job_id}").json()["state"] == "cancelled"


def test_users_see_only_their_own_jobs(cluster):
    ta = cluster.add_user("alice")
    tb = cluster.add_user("bob")
    anon = cluster.client()
    assert wait_for(lambda: anon.get("/v1/jobs").status_code == 401, 10)  # auth is on once users exist
    assert anon.post("/v1/jobs", json={"job": TINY_JOB}).status_code == 401
    a, b = cluster.client(ta), cluster.client(tb)
    cluster.add_worker("w1", client=a)
    ja = submit(a, TINY_JOB)
    cluster.wait_state(a, ja)
    for path in ("", "/result.h5", "/series", "/series.csv", "/plots/kinetic_energy.png"):
        assert b.get(f"/v1/jobs/{ja}{path}").status_code == 404, path
        assert a.get(f"/v1/jobs/{ja}{path}").status_code == 200, path
    assert b.post(f"/v1/jobs/{ja}/cancel").status_code == 404
    assert b.delete(f"/v1/jobs/{ja}").status_code == 404
    assert b.get("/v1/jobs").json()["total"] == 0
    assert anon.get(f"/v1/jobs/{ja}").status_code == 401
    assert anon.get("/v1/engines").status_code == 401


def test_recording_is_served(tmp_path, real_worker):
    """With recording on, the service starts frazil-record (viewer package) and serves
    DATA/jobs/{id}/recording.rrd."""
    import shutil
    import sys as _sys
    from svc_harness import Cluster
    if not ENGINE.is_file():
        pytest.skip("engine not built")
    if not (shutil.which("frazil-record") or shutil.which("frazil-record", path=str(pathlib.Path(_sys.executable).parent))):
        pytest.skip("frazil-record (viewer package) is not installed")
    cl = Cluster(tmp_path, real_worker, env={"FRAZIL_RECORD": "true"})
    cl.service.record = True
    try:
        cl.start()
        cl.add_worker("w1")
        c = cl.client()
        cl.service.wait_recorder()  # the recorder subscribes before the job starts
        job_id = submit(c, TINY_JOB)
        cl.wait_state(c, job_id)
        rrd = cl.data / "jobs" / job_id / "recording.rrd"
        assert wait_for(lambda: rrd.is_file() and rrd.stat().st_size > 0, 30), cl.logs()
        r = c.get(f"/v1/jobs/{job_id}/recording.rrd")
        assert r.status_code == 200 and len(r.content) > 0
    finally:
        cl.close()
