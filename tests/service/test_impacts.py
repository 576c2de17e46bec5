"""GET /v1/jobs/{id}/impacts and /v1/jobs/{id}/plots/impacts.png against a real engine run
(in-process app on a tmp SQLite file; the engine binary writes the job's folder), and from
the statistics stream of a running job (a real worker over Zenoh)."""
from __future__ import annotations

import json
import subprocess

import h5py
import numpy as np

from frazil_proto import impacts as proto
from svc_harness import ENGINE, wait_for
from test_service_e2e import MID_JOB

PNG = b"\x89PNG\r\n\x1a\n"
# Low and long enough for the cloud to land: pair and wall contacts in several windows.
IMPACT_JOB = {"name": "impacts", "insertion": {"grid": [4, 4, 3], "base_height": 0.02},
              "time": {"duration": 0.12},
              "output": {"diagnostics_every": 1000, "snapshot_interval": 0.06, "checkpoint_interval": 0.06}}


def submit(client, job=IMPACT_JOB, headers=None):
    r = client.post("/v1/jobs", json={"job": job}, headers=headers or {})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def run_engine_into(client, job_id, tmp_path, job=IMPACT_JOB):
    """The real engine runs the job into the service's folder for it; the job is marked finished."""
    from frazil_service.models import Job
    ctx = client.app.state.ctx
    doc = tmp_path / f"{job_id}.json"
    doc.write_text(json.dumps(job))
    r = subprocess.run([str(ENGINE), "run", str(doc), "--out", str(ctx.settings.job_dir(job_id)), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with ctx.db.write() as s:
        s.get(Job, job_id).state = "finished"
    return ctx.settings.job_dir(job_id) / "result.h5"


def test_impacts_json_and_plot_come_from_the_result(app_client, tmp_path):
    c = app_client
    job_id = submit(c)
    # Nothing written yet: a clear 404 (problem details), for the JSON and the plot.
    for path in ("impacts", "plots/impacts.png"):
        r = c.get(f"/v1/jobs/{job_id}/{path}")
        assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json", r.text
        assert "no impact statistics yet" in r.json()["detail"]
    result = run_engine_into(c, job_id, tmp_path)

    r = c.get(f"/v1/jobs/{job_id}/impacts")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["source"] == "result" and body["definition"] == "proto/impacts.json"
    assert body["speed_edges"] == proto.speed_edges().tolist() and len(body["speed_labels"]) == 52
    assert body["restitution_edges"] == proto.restitution_edges().tolist() and len(body["restitution_labels"]) == 20
    with h5py.File(result, "r") as f:
        assert body["time"] == f["series/time"][:].tolist()
        assert body["windows"] == len(body["time"]) == f["impacts/time"].shape[0]
        for kind in proto.KINDS:
            for q in proto.QUANTITIES:
                assert np.array_equal(np.array(body[kind][q], dtype=np.uint64), f[f"impacts/{kind}/{q}"][:]), (kind, q)
            assert body[kind]["total"] == f[f"impacts/{kind}/speed"][:].sum(axis=1).tolist()
    # The cloud landed: wall contacts, then contacts in the bed; each counted once in
    # speed and once in restitution.
    assert sum(body["wall"]["total"]) > 0 and sum(body["pair"]["total"]) > 0
    for kind in proto.KINDS:
        assert np.array(body[kind]["restitution"]).sum() == sum(body[kind]["total"])

    r = c.get(f"/v1/jobs/{job_id}/plots/impacts.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png" and r.content.startswith(PNG)
    # The series plots are still the jobs router's.
    assert c.get(f"/v1/jobs/{job_id}/plots/kinetic_energy.png").status_code == 200
    assert c.get(f"/v1/jobs/{job_id}/plots/impactz.png").status_code == 422


def test_impacts_of_a_running_job_come_from_the_stream_never_the_checkpoint(cluster):
    """A real worker runs the job; mid-run /impacts answers from the service's record of the
    Statistics stream (each message's impact counts), row for row the result's /impacts."""
    c = cluster.client()
    cluster.add_worker("w1")
    # Seconds long: 48 spheres for 0.3 s ran in 0.3 s, often done before a poll saw it running.
    job_id = submit(c, MID_JOB)
    d = cluster.data / "jobs" / job_id

    def mid_run():
        if c.get(f"/v1/jobs/{job_id}").json()["state"] != "running":
            return None
        r = c.get(f"/v1/jobs/{job_id}/impacts")
        return r.json() if r.status_code == 200 and r.json()["windows"] >= 3 else None

    mid = wait_for(mid_run, 60, interval=0.2)
    assert mid and mid["source"] == "stream", mid
    assert (d / "checkpoint.h5").is_file()  # there, and not what answered
    r = c.get(f"/v1/jobs/{job_id}/plots/impacts.png")
    assert r.status_code == 200 and r.content.startswith(PNG)
    assert not (d / "plots" / "impacts.png").exists()  # a growing record's plot is not cached
    cluster.wait_state(c, job_id, timeout=120)
    done = c.get(f"/v1/jobs/{job_id}/impacts").json()
    assert done["source"] == "result" and done["windows"] > mid["windows"]
    with h5py.File(d / "result.h5", "r") as f:
        at = [f["impacts/time"][:].tolist().index(t) for t in mid["time"]]
        assert at == list(range(len(at)))  # the run's first rows, in order
        for kind in proto.KINDS:
            for q in proto.QUANTITIES:
                assert np.array_equal(np.array(mid[kind][q], dtype=np.uint64), f[f"impacts/{kind}/{q}"][at]), (kind, q)
    assert sum(done["wall"]["total"]) > 0


def test_the_stream_record_keeps_the_newest_impact_row_per_step(app_client, tmp_path):
    """The record's impact rows follow its series rule (one row per step, the newest: a
    resume repeats rows); they are not series; rows of an engine without them are left out."""
    from frazil_service import stream_series
    c = app_client
    job_id = submit(c)
    d = c.app.state.ctx.settings.job_dir(job_id)
    d.mkdir(parents=True)

    def row(step, n, impacts=True):
        r = {"time": step * 5e-6, "step": float(step), "kinetic_energy": 1.0}
        if impacts:
            r[stream_series.IMPACTS] = {f: np.full(proto.columns(f.split("_", 1)[1]), n, np.uint64)
                                        for f in proto.FIELDS}
        return r
    stream_series.append(d, [row(0, 1), row(1000, 2), row(2000, 3, impacts=False), row(3000, 4)])
    stream_series.append(d, [row(3000, 5)])  # a resume repeats the row at step 3000
    body = c.get(f"/v1/jobs/{job_id}/impacts").json()
    assert body["source"] == "stream" and body["time"] == [0.0, 1000 * 5e-6, 3000 * 5e-6]
    assert [r[0] for r in body["pair"]["speed"]] == [1, 2, 5] and body["wall"]["total"] == [52, 104, 260]
    assert set(c.get(f"/v1/jobs/{job_id}/series").json()["series"]) == {"time", "step", "kinetic_energy"}
    assert c.get(f"/v1/jobs/{job_id}/plots/impacts.png").content.startswith(PNG)


def test_another_user_s_job_is_not_found(app_factory):
    from frazil_service.auth import add_user
    client, _ = app_factory()
    db = client.app.state.ctx.db
    ta, tb = add_user(db, "alice"), add_user(db, "bob")
    client.app.state.ctx.auth._open = (0.0, False)  # drop the 2 s cache
    A, B = ({"Authorization": f"Bearer {t}"} for t in (ta, tb))
    job_id = submit(client, headers=A)
    for path in ("impacts", "plots/impacts.png"):
        r = client.get(f"/v1/jobs/{job_id}/{path}", headers=B)
        assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json", path
        assert r.json()["detail"] == f"no job '{job_id}'", path
        mine = client.get(f"/v1/jobs/{job_id}/{path}", headers=A)   # the owner: not yet
        assert mine.status_code == 404 and "no impact statistics yet" in mine.json()["detail"], path
        assert client.get(f"/v1/jobs/{job_id}/{path}").status_code == 401, path
    assert client.get("/v1/jobs/job-000000000000/impacts", headers=A).status_code == 404
