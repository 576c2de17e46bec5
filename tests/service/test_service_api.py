"""REST, database, auth, quotas, the state machine and the queue (no engine needed)."""
from __future__ import annotations

import subprocess
import threading
import time

import pytest
from sqlalchemy import select

from svc_harness import TINY_JOB, service_argv


def submit(client, job=None, **kw):
    r = client.post("/v1/jobs", json={"job": job or TINY_JOB, **kw})
    assert r.status_code == 201, r.text
    return r.json()


# ----------------------------------------------------------------------------- jobs

def test_job_life_cycle_over_rest(app_client):
    j = submit(app_client)
    assert j["id"].startswith("job-") and j["state"] == "queued" and j["owner"] == "local"
    assert j["particles"] == 48 and j["steps"] == 6000
    got = app_client.get(f"/v1/jobs/{j['id']}").json()
    assert got["submitted"] == TINY_JOB and got["links"]["result"].endswith("/result.h5")
    assert got["job"]["material"]["friction"] == 0.3  # the filled document (issue 29)
    for what in ("result.h5", "series", "series.csv", "plots/kinetic_energy.png", "recording.rrd"):
        assert app_client.get(f"/v1/jobs/{j['id']}/{what}").status_code == 404, what
    # the COR profile needs only the document
    r = app_client.get(f"/v1/jobs/{j['id']}/plots/cor_profile.png")
    assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert app_client.get(f"/v1/jobs/{j['id']}/plots/nonsense.png").status_code == 422
    c = app_client.post(f"/v1/jobs/{j['id']}/cancel")
    assert c.status_code == 200 and c.json()["state"] == "cancelled"
    assert app_client.post(f"/v1/jobs/{j['id']}/cancel").status_code == 409
    assert app_client.delete(f"/v1/jobs/{j['id']}").status_code == 204
    assert app_client.get(f"/v1/jobs/{j['id']}").status_code == 404
    assert app_client.delete(f"/v1/jobs/{j['id']}").status_code == 404


def test_delete_removes_files(app_client):
    j = submit(app_client)
    settings = app_client.app.state.ctx.settings
    d = settings.job_dir(j["id"])
    d.mkdir(parents=True)
    (d / "checkpoint.h5").write_bytes(b"x")
    assert app_client.delete(f"/v1/jobs/{j['id']}").status_code == 204
    assert not d.exists()


def test_list_filters_and_pages(app_client):
    ids = [submit(app_client, {**TINY_JOB, "name": f"j{i}"})["id"] for i in range(7)]
    app_client.post(f"/v1/jobs/{ids[0]}/cancel")
    page = app_client.get("/v1/jobs", params={"limit": 3}).json()
    assert page["total"] == 7 and len(page["items"]) == 3 and page["items"][0]["id"] == ids[-1]  # newest first
    rest = app_client.get("/v1/jobs", params={"limit": 3, "offset": 6}).json()
    assert [i["id"] for i in rest["items"]] == [ids[0]]
    assert app_client.get("/v1/jobs", params={"state": "cancelled"}).json()["total"] == 1
    assert app_client.get("/v1/jobs", params=[("state", "cancelled"), ("state", "queued")]).json()["total"] == 7
    assert app_client.get("/v1/jobs", params={"owner": "local"}).json()["total"] == 7
    assert app_client.get("/v1/jobs", params={"owner": "nobody"}).json()["total"] == 0
    assert app_client.get("/v1/jobs", params={"state": "bogus"}).status_code == 422
    assert app_client.get("/v1/jobs", params={"limit": 0}).status_code == 422


def test_health_metrics_engines(app_client):
    assert app_client.get("/healthz").json()["status"] == "ok"
    submit(app_client)
    m = app_client.get("/metrics").text
    assert 'frazil_jobs{state="queued"} 1.0' in m and "frazil_jobs_submitted_total 1.0" in m
    assert "frazil_http_requests_total" in m
    assert app_client.get("/v1/engines").json() == []
    assert app_client.get("/v1/me").json()["name"] == "local"


# ----------------------------------------------------------------------------- auth

def test_auth_isolation_and_401(app_factory):
    from frazil_service.auth import add_user
    client, settings = app_factory()
    db = client.app.state.ctx.db
    # open mode while no users exist
    assert client.get("/v1/jobs").status_code == 200
    ta, tb, tadm = add_user(db, "alice"), add_user(db, "bob"), add_user(db, "boss", admin=True)
    client.app.state.ctx.auth._open = (0.0, False)  # drop the 2 s cache
    assert client.get("/v1/jobs").status_code == 401
    assert client.get("/v1/jobs", headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert client.get("/v1/jobs", headers={"Authorization": "Basic abc"}).status_code == 401
    assert client.post("/v1/jobs", json={"job": TINY_JOB}).status_code == 401
    A, B, ADM = ({"Authorization": f"Bearer {t}"} for t in (ta, tb, tadm))
    ja = client.post("/v1/jobs", json={"job": TINY_JOB}, headers=A).json()
    jb = client.post("/v1/jobs", json={"job": TINY_JOB}, headers=B).json()
    assert ja["owner"] == "alice" and jb["owner"] == "bob"
    # B cannot see, download or cancel A's job: 404 as if it did not exist
    for path in ("", "/series", "/series.csv", "/result.h5", "/plots/cor_profile.png", "/recording.rrd"):
        assert client.get(f"/v1/jobs/{ja['id']}{path}", headers=B).status_code == 404, path
    assert client.post(f"/v1/jobs/{ja['id']}/cancel", headers=B).status_code == 404
    assert client.delete(f"/v1/jobs/{ja['id']}", headers=B).status_code == 404
    assert [j["id"] for j in client.get("/v1/jobs", headers=B).json()["items"]] == [jb["id"]]
    assert client.get("/v1/jobs", params={"owner": "alice"}, headers=B).json()["total"] == 0
    # the admin sees and may cancel all
    assert client.get("/v1/jobs", headers=ADM).json()["total"] == 2
    assert client.get("/v1/jobs", params={"owner": "alice"}, headers=ADM).json()["total"] == 1
    assert client.post(f"/v1/jobs/{ja['id']}/cancel", headers=ADM).json()["state"] == "cancelled"
    # studies too
    sa = client.post("/v1/studies", json={"preset": "paper", "size": "tiny"}, headers=A).json()
    assert client.get(f"/v1/studies/{sa['id']}", headers=B).status_code == 404
    assert client.get(f"/v1/studies/{sa['id']}/summary", headers=B).status_code == 404
    assert client.get(f"/v1/studies/{sa['id']}/plots/kinetic_energy.png", headers=B).status_code == 404
    assert client.post(f"/v1/studies/{sa['id']}/cancel", headers=B).status_code == 404
    assert client.get("/v1/studies", headers=B).json()["total"] == 0
    assert client.get(f"/v1/studies/{sa['id']}", headers=A).status_code == 200
    # public endpoints
    assert client.get("/healthz").status_code == 200 and client.get("/metrics").status_code == 200
    assert client.get("/v1/me", headers=A).json() == {
        "name": "alice", "is_admin": False, "auth": "token", "queued_or_running": 10,
        # Charged: steps x (particles + 0.01 x the 196 cells of the tiny bed's grid) (issue 27, finding 13).
        "particle_steps_active": pytest.approx(10 * 30000 * (144 + 0.01 * 196)), "quota_jobs": settings.max_queued_jobs,
        "quota_particle_steps": settings.max_particle_steps}


def test_tokens_are_stored_hashed(app_factory):
    from frazil_service.auth import add_user, hash_token
    from frazil_service.models import User
    client, _ = app_factory()
    db = client.app.state.ctx.db
    token = add_user(db, "carol")
    with db.read() as s:
        u = s.execute(select(User).where(User.name == "carol")).scalar_one()
    assert u.token_hash == hash_token(token) and token not in u.token_hash


def test_auth_on_and_off(app_factory, tmp_path):
    on, _ = app_factory(auth="on", data_dir=tmp_path / "on")
    assert on.get("/v1/jobs").status_code == 401
    from frazil_service.auth import add_user
    off, _ = app_factory(auth="off", data_dir=tmp_path / "off")
    add_user(off.app.state.ctx.db, "dave")
    assert off.get("/v1/jobs").status_code == 200


def test_cli_users(tmp_path):
    data = tmp_path / "d"
    r = subprocess.run([*service_argv(), "users", "add", "erin", "--data", str(data)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    token = r.stdout.strip()
    assert token.startswith("fzl_") and len(token) > 40 and "shown only once" in r.stderr
    r = subprocess.run([*service_argv(), "users", "add", "erin", "--data", str(data)], capture_output=True, text=True)
    assert r.returncode == 2 and "exists" in r.stderr
    subprocess.run([*service_argv(), "users", "add", "frank", "--admin", "--data", str(data)], check=True,
                   capture_output=True)
    r = subprocess.run([*service_argv(), "users", "list", "--data", str(data)], capture_output=True, text=True)
    lines = r.stdout.splitlines()
    assert any(ln.startswith("erin") and " user " in ln for ln in lines)
    assert any(ln.startswith("frank") and "admin" in ln for ln in lines)
    assert (data / "frazil.db").is_file()


# ----------------------------------------------------------------------------- quotas

def test_quotas(app_factory):
    from frazil_service.auth import add_user
    client, settings = app_factory(max_queued_jobs=3, max_particle_steps=48 * 6000 * 2.5)
    H = {"Authorization": f"Bearer {add_user(client.app.state.ctx.db, 'gina')}"}
    assert client.post("/v1/jobs", json={"job": TINY_JOB}, headers=H).status_code == 201
    assert client.post("/v1/jobs", json={"job": TINY_JOB}, headers=H).status_code == 201
    r = client.post("/v1/jobs", json={"job": TINY_JOB}, headers=H)
    assert r.status_code == 429 and "max_particle_steps" in r.json()["detail"]
    r = client.post("/v1/studies", json={"preset": "paper", "size": "tiny"}, headers=H)
    assert r.status_code == 429
    # a finished/cancelled job frees its share
    first = client.get("/v1/jobs", headers=H).json()["items"][0]["id"]
    client.post(f"/v1/jobs/{first}/cancel", headers=H)
    assert client.post("/v1/jobs", json={"job": TINY_JOB}, headers=H).status_code == 201


def test_priority_bounds(app_client):
    assert app_client.post("/v1/jobs", json={"job": TINY_JOB, "priority": 11}).status_code == 422
    assert app_client.post("/v1/jobs", json={"job": TINY_JOB, "priority": -10}).status_code == 201


# ----------------------------------------------------------------------------- state machine and queue

def test_state_machine():
    from frazil_service import queue as q
    from frazil_service.models import Job
    job = Job(id="job-x", state=q.QUEUED, progress=0.0, requeues=0, lost=0)
    q.transition(job, q.RUNNING)
    assert job.started_at is not None
    q.transition(job, q.QUEUED, message="back")
    assert job.requeues == 1 and job.engine_id is None
    q.transition(job, q.RUNNING)
    q.transition(job, q.FINISHED)
    assert job.progress == 1.0 and job.finished_at is not None
    for target in q.STATES:
        with pytest.raises(q.TransitionError):
            q.transition(job, target)
    job2 = Job(id="job-y", state=q.QUEUED, progress=0.0, requeues=0, lost=0)
    with pytest.raises(q.TransitionError):
        q.transition(job2, q.FINISHED)
    # engine losses: counted up to max_attempts, then failed with the reason
    q.transition(job2, q.RUNNING)
    assert q.requeue(job2, counted=True, reason="engine w1 vanished", max_attempts=2) == q.QUEUED
    q.transition(job2, q.RUNNING)
    assert q.requeue(job2, counted=False, reason="interrupted", max_attempts=2) == q.QUEUED
    q.transition(job2, q.RUNNING)
    assert q.requeue(job2, counted=True, reason="engine w2 vanished", max_attempts=2) == q.FAILED
    assert "w2 vanished" in job2.message and "2 attempts" in job2.message


def _dispatcher(client):
    from frazil_service.dispatch import Dispatcher
    ctx = client.app.state.ctx
    return Dispatcher(ctx.settings, ctx.db)


def test_fair_order_and_priorities(app_factory):
    import json as _json
    from frazil_service.auth import add_user
    client, _ = app_factory()
    db = client.app.state.ctx.db
    H = {n: {"Authorization": f"Bearer {add_user(db, n)}"} for n in ("ann", "ben")}
    # ann queues 4 jobs first, ben 2 later; ben's second has a higher priority
    a = [client.post("/v1/jobs", json={"job": {**TINY_JOB, "name": f"a{i}"}}, headers=H["ann"]).json()["id"]
         for i in range(4)]
    b = [client.post("/v1/jobs", json={"job": {**TINY_JOB, "name": f"b{i}"}, "priority": p},
                     headers=H["ben"]).json()["id"] for i, p in enumerate((0, 5))]
    d = _dispatcher(client)
    order = [_json.loads(d.hand_out(f"w{k}"))["job_id"] for k in range(6)]
    # alternate between users (fewest running first), each user's queue by priority then age
    assert order == [a[0], b[1], a[1], b[0], a[2], a[3]]
    assert d.hand_out("w9") == b""


def test_a_studys_members_are_handed_out_dearest_first(app_factory):
    """The paper preset alternates frictionless and frictional members; the frictional ones
    cost 1.66 times as much (proto/settle_cost_profile.json) and go out first, each kind in
    index order, so two workers end the study together instead of one running a frictional
    case alone at the end. A later job of the same user still waits for the whole study."""
    import json as _json
    client, _ = app_factory()
    study = client.post("/v1/studies", json={"preset": "paper", "size": "tiny"})
    assert study.status_code == 201, study.text
    members = client.get(f"/v1/studies/{study.json()['id']}").json()["members"]
    later = submit(client, {**TINY_JOB, "material": {"friction": 0.5}, "name": "later"})["id"]
    by_index = sorted(members, key=lambda m: m["id"])  # ids end in the member index, zero-padded
    friction = {m["id"]: client.get(f"/v1/jobs/{m['id']}").json()["job"]["material"]["friction"] for m in by_index}
    assert sorted(set(friction.values())) == [0.0, 0.3]
    d = _dispatcher(client)
    order = [_json.loads(d.hand_out(f"w{k}"))["job_id"] for k in range(len(members) + 1)]
    expected = [m["id"] for m in by_index if friction[m["id"]] > 0] + [m["id"] for m in by_index if friction[m["id"]] == 0]
    assert order == expected + [later]


def test_each_job_handed_out_once_under_concurrency(app_factory):
    import json as _json
    client, _ = app_factory()
    ids = {submit(client)["id"] for _ in range(20)}
    d = _dispatcher(client)
    got, lock = [], threading.Lock()

    def worker(k):
        while True:
            env = d.hand_out(f"w{k}")
            if not env:
                return
            job_id = _json.loads(env)["job_id"]
            with lock:
                got.append(job_id)
            d.apply_status(job_id, "finished", 1.0, 0.0, "")  # so the next request is not a stale one

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(got) == sorted(ids)


def test_status_updates_and_engine_loss(app_factory):
    import json as _json
    client, settings = app_factory(max_attempts=2)
    j = submit(client)["id"]
    d = _dispatcher(client)
    assert _json.loads(d.hand_out("w1"))["job_id"] == j
    got = client.get(f"/v1/jobs/{j}").json()
    assert got["state"] == "running" and got["engine_id"] == "w1" and got["attempt"] == 1
    d.apply_status(j, "running", 0.4, 12.0, "")
    d.progress._pending[j].stats = {"kinetic_energy": 1.5, "time": 0.01}
    d.progress._pending[j].step = 2000
    d.progress.flush()
    got = client.get(f"/v1/jobs/{j}").json()
    assert got["progress"] == pytest.approx(0.4) and got["eta_s"] == 12.0
    assert got["summary"]["kinetic_energy"] == 1.5
    # SIGTERM path: status queued -> back in the queue, not counted
    d.apply_status(j, "queued", 0.4, -1, "interrupted: SIGTERM")
    got = client.get(f"/v1/jobs/{j}").json()
    assert got["state"] == "queued" and got["lost"] == 0 and "interrupted" in got["message"]
    assert _json.loads(d.hand_out("w2"))["job_id"] == j
    assert client.get(f"/v1/jobs/{j}").json()["attempt"] == 1
    # the engine vanishes: counted; a second loss exhausts max_attempts = 2
    d.maintenance.engine_lost("w2", "engine w2 vanished")
    got = client.get(f"/v1/jobs/{j}").json()
    assert got["state"] == "queued" and got["lost"] == 1
    d.hand_out("w3")
    assert client.get(f"/v1/jobs/{j}").json()["attempt"] == 2
    d.maintenance.engine_lost("w3", "engine w3 vanished")
    got = client.get(f"/v1/jobs/{j}").json()
    assert got["state"] == "failed" and "w3 vanished" in got["message"] and "2 attempts" in got["message"]
    # statuses for ended or unknown jobs change nothing
    d.apply_status(j, "finished", 1, 0, "")
    assert client.get(f"/v1/jobs/{j}").json()["state"] == "failed"
    d.apply_status("job-unknown", "finished", 1, 0, "")


def test_idle_engine_asking_for_work_resolves_its_stale_job(app_factory):
    import json as _json
    client, settings = app_factory()
    j1, j2 = submit(client)["id"], submit(client)["id"]
    d = _dispatcher(client)
    assert _json.loads(d.hand_out("w1"))["job_id"] == j1
    # w1 asks again without having reported: j1 lost its status; no result -> re-queued
    assert _json.loads(d.hand_out("w1"))["job_id"] in (j1, j2)
    states = {j: client.get(f"/v1/jobs/{j}").json()["state"] for j in (j1, j2)}
    assert sorted(states.values()) == ["queued", "running"]


def test_restart_loses_nothing(app_factory, tmp_path):
    data = tmp_path / "persist"
    c1, _ = app_factory(data_dir=data)
    ids = [submit(c1)["id"] for _ in range(3)]
    c1.post(f"/v1/jobs/{ids[2]}/cancel")
    _dispatcher(c1).hand_out("w1")
    c1.__exit__(None, None, None)
    c2, settings = app_factory(data_dir=data)
    states = {j: c2.get(f"/v1/jobs/{j}").json()["state"] for j in ids}
    assert states == {ids[0]: "running", ids[1]: "queued", ids[2]: "cancelled"}
    assert (data / "frazil.db").is_file()
    with c2.app.state.ctx.db.read() as s:
        mode = s.connection().exec_driver_sql("PRAGMA journal_mode").scalar()
    assert mode == "wal"


def test_running_job_of_an_engine_that_never_returns_is_requeued(app_factory, tmp_path):
    client, settings = app_factory(reattach_grace_s=0.0)
    j = submit(client)["id"]
    d = _dispatcher(client)
    d.hand_out("w-gone")
    d.sweep()  # w-gone has no liveliness token
    got = client.get(f"/v1/jobs/{j}").json()
    assert got["state"] == "queued" and got["lost"] == 1 and "w-gone" in got["message"]


def test_migrations_reach_head(app_client):
    from frazil_service.migrations import current
    assert current(app_client.app.state.ctx.db.engine) == "0008"  # issue 31 (calibrations), after 0006


def test_series_and_plots_from_the_stream_record_never_the_checkpoint(app_client):
    """Before result.h5, series come from the service's record of the statistics stream
    (same /series layout), one row per step, the newest; never from checkpoint.h5."""
    import h5py
    import numpy as np

    from frazil_service import stream_series
    j = submit(app_client)["id"]
    d = app_client.app.state.ctx.settings.job_dir(j)
    d.mkdir(parents=True)
    # A readable checkpoint.h5 with other numbers: were it read, they would show.
    with h5py.File(d / "checkpoint.h5", "w") as f:
        for k in ("time", "step", "kinetic_energy", "mean_speed", "packing_fraction"):
            f[f"series/{k}"] = np.array([7.0, 7.0, 7.0])
    assert app_client.get(f"/v1/jobs/{j}/series").status_code == 404  # a checkpoint alone: no series
    assert app_client.get(f"/v1/jobs/{j}/plots/kinetic_energy.png").status_code == 404

    def row(step, ke):
        return {"time": step * 5e-6, "step": float(step), "kinetic_energy": ke, "mean_speed": 0.1,
                "packing_fraction": 0.3}
    stream_series.append(d, [row(0, 1.0), row(2000, 2.0), row(4000, 3.0), row(6000, 4.0)])
    # A resume from the checkpoint at step 2000: the engine repeats the rows after it.
    stream_series.append(d, [row(4000, 30.0)])
    with open(stream_series.record_path(d), "a") as f:
        f.write('{"time": 0.5, "step": 9')  # an append still being written: not a row yet
    s = app_client.get(f"/v1/jobs/{j}/series").json()
    assert s["source"] == "stream" and s["rows"] == 3, s
    assert s["series"]["step"] == [0.0, 2000.0, 4000.0] and s["series"]["kinetic_energy"] == [1.0, 2.0, 30.0]
    assert list(s["series"])[:2] == ["time", "step"]
    csv = app_client.get(f"/v1/jobs/{j}/series.csv", params={"names": "kinetic_energy"}).text.splitlines()
    assert csv == ["time,step,kinetic_energy", "0.0,0.0,1.0", "0.01,2000.0,2.0", "0.02,4000.0,30.0"]
    assert app_client.get(f"/v1/jobs/{j}/series", params={"format": "csv"}).text.startswith("time,step,")
    for name in ("kinetic_energy", "mean_speed", "packing_fraction"):
        r = app_client.get(f"/v1/jobs/{j}/plots/{name}.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert not (d / "plots").exists()  # a growing record's plots are not cached
    (d / "checkpoint.h5").write_bytes(b"not HDF5")  # nothing reads it
    assert app_client.get(f"/v1/jobs/{j}/series").json()["rows"] == 3
    assert app_client.get(f"/v1/jobs/{j}/result.h5").status_code == 404  # not finished
