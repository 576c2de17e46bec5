"""The same database code on PostgreSQL: a throwaway cluster (initdb + pg_ctl, as the
`postgres` user when run as root) on a free loopback port. Skipped, with the reason,
where PostgreSQL's server binaries are not installed."""
from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import tempfile
import threading

import pytest

from svc_harness import TINY_JOB, free_port


def _bin(name):
    p = shutil.which(name)
    if p:
        return p
    for d in sorted(pathlib.Path("/usr/lib/postgresql").glob("*/bin"), reverse=True):
        if (d / name).is_file():
            return str(d / name)
    return None


@pytest.fixture(scope="module")
def pg_url():
    initdb, pg_ctl = _bin("initdb"), _bin("pg_ctl")
    if not (initdb and pg_ctl):
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not installed")
    as_user: list[str] = []
    root = pathlib.Path(tempfile.mkdtemp(prefix="frazil-pg-"))
    if os.geteuid() == 0:
        try:
            import pwd
            pw = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no 'postgres' user for initdb")
        os.chown(root, pw.pw_uid, pw.pw_gid)
        as_user = ["runuser", "-u", "postgres", "--"]
    data = root / "db"
    port = free_port()
    subprocess.run([*as_user, initdb, "-D", str(data), "-A", "trust", "-U", "postgres", "--no-sync"],
                   check=True, capture_output=True)
    opts = f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off"
    subprocess.run([*as_user, pg_ctl, "-D", str(data), "-o", opts, "-l", str(root / "log"), "-w", "start"],
                   check=True, capture_output=True)
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run([*as_user, pg_ctl, "-D", str(data), "-m", "immediate", "stop"], capture_output=True)
        shutil.rmtree(root, ignore_errors=True)


def test_postgres_queue_auth_and_restart(app_factory, pg_url, tmp_path):
    from frazil_service.auth import add_user
    from frazil_service.dispatch import Dispatcher
    from frazil_service.migrations import current

    client, settings = app_factory(database_url=pg_url, data_dir=tmp_path / "pg1")
    ctx = client.app.state.ctx
    assert current(ctx.db.engine) == "0008"  # issue 31 (calibrations), after 0006
    H = {"Authorization": f"Bearer {add_user(ctx.db, 'pgalice')}"}
    ids = [client.post("/v1/jobs", json={"job": TINY_JOB}, headers=H).json()["id"] for _ in range(12)]
    study = client.post("/v1/studies", json={"preset": "paper", "size": "tiny"}, headers=H).json()
    assert study["jobs"] == 10
    d = Dispatcher(ctx.settings, ctx.db)
    got, lock = [], threading.Lock()

    def worker(k):
        while True:
            env = d.hand_out(f"pg-w{k}")
            if not env:
                return
            job_id = json.loads(env)["job_id"]
            with lock:
                got.append(job_id)
            d.apply_status(job_id, "finished", 1.0, 0.0, "")

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 22 and len(set(got)) == 22 and set(ids) <= set(got)
    listing = client.get("/v1/jobs", params={"state": "finished", "limit": 100}, headers=H).json()
    assert listing["total"] == 22
    client.__exit__(None, None, None)
    # a second service on the same database sees it all
    c2, _ = app_factory(database_url=pg_url, data_dir=tmp_path / "pg2")
    assert c2.get(f"/v1/studies/{study['id']}", headers=H).json()["state"] == "finished"
    assert c2.get("/v1/jobs").status_code == 401


def test_postgres_where_tags_and_shares_in_the_database(app_factory, pg_url, tmp_path):
    """Issue 29 on PostgreSQL: `where` on the filled document finds a default that was never
    submitted (friction 0.3), compares numbers as numbers and array elements; tags and
    shares are the same SQL as on SQLite (sharing.py, record_query.py)."""
    from frazil_service.auth import add_user

    client, _ = app_factory(database_url=pg_url, data_dir=tmp_path / "pgw")
    ctx = client.app.state.ctx
    A = {"Authorization": f"Bearer {add_user(ctx.db, 'pgwalice')}"}
    B = {"Authorization": f"Bearer {add_user(ctx.db, 'pgwbob')}"}
    default = client.post("/v1/jobs", json={"job": TINY_JOB}, headers=A).json()["id"]
    explicit = client.post("/v1/jobs", json={"job": {**TINY_JOB, "material": {"friction": 0.0}}}, headers=A).json()["id"]
    wide = client.post("/v1/jobs", json={"job": {**TINY_JOB, "insertion": {"grid": [5, 4, 3], "base_height": 0.03}}},
                       headers=A).json()["id"]

    def ids(*where, headers=A, **params):
        r = client.get("/v1/jobs", params={"where": list(where), **params}, headers=headers)
        assert r.status_code == 200, r.text
        return sorted(j["id"] for j in r.json()["items"])

    assert ids("material.friction==0.3") == sorted([default, wide])       # never submitted: the default
    assert ids("material.friction == 3e-1") == sorted([default, wide])
    assert ids("material.friction<0.1") == [explicit]
    assert ids("insertion.grid.0>=5") == [wide]
    assert ids("restitution.model in constant,higa", "material.friction!=0") == sorted([default, wide])
    r = client.get("/v1/jobs", params={"where": "material.colour==1"}, headers=A)
    assert r.status_code == 422 and r.json()["field"] == "material.colour"
    assert client.patch(f"/v1/jobs/{wide}", json={"tags": ["wide", "pg"]}, headers=A).status_code == 200
    assert [j["id"] for j in client.get("/v1/jobs", params={"tag": ["pg", "wide"]}, headers=A).json()["items"]] == [wide]
    assert ids("material.friction==0.3", headers=B, shared="true") == []
    assert client.put(f"/v1/jobs/{wide}/sharing", json={"users": ["pgwbob"]}, headers=A).status_code == 200
    assert ids("material.friction==0.3", headers=B, shared="true") == [wide]
    assert ids("material.friction==0.3", headers=B) == []                  # without shared=true: bob's own only


def test_postgres_calibration_keeps_optunas_journal_in_the_database(app_factory, pg_url, tmp_path):
    """Issue 31 on PostgreSQL: the calibration driver asks, Optuna's journal lands in the
    service's own tables, the trials run (the real engine, on the service's DATA as a worker
    there writes them) and are told their loss; a second service on the same database shows
    the same trial table."""
    import time

    from frazil_service.auth import add_user
    from frazil_service.dispatch import Dispatcher
    from frazil_service.models import CalibrationLog
    from sqlalchemy import func, select
    from svc_harness import run_one_handed_out, wait_for

    client, settings = app_factory(database_url=pg_url, data_dir=tmp_path / "pgc")
    ctx = client.app.state.ctx
    H = {"Authorization": f"Bearer {add_user(ctx.db, 'pgcal')}"}
    spec = {"parameters": [{"field": "material.friction", "low": 0.0, "high": 0.6}],
            "targets": [{"series": "kinetic_energy", "time": 0.02, "value": 1e-4, "sigma": 1e-4, "space": "log"}],
            "trials": 3, "parallel": 1, "pruner": "none"}
    r = client.post("/v1/studies", json={"base": TINY_JOB, "calibrate": spec}, headers=H)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    d = Dispatcher(ctx.settings, ctx.db)

    end = time.monotonic() + 120
    while client.get(f"/v1/studies/{sid}", headers=H).json()["state"] == "running" and time.monotonic() < end:
        if not run_one_handed_out(ctx, d, "pg-cal", tmp_path):
            time.sleep(0.1)
    out = client.get(f"/v1/studies/{sid}", headers=H).json()
    cal = out["calibration"]
    assert out["state"] == "finished", cal
    assert [t["state"] for t in cal["trials"]] == ["complete"] * 3 and cal["best_loss"] is not None
    assert cal["calibrated_job_id"] and cal["calibrated"]
    with ctx.db.read() as s:
        logs = s.execute(select(func.count()).select_from(CalibrationLog).where(CalibrationLog.study_id == sid)).scalar_one()
    assert logs > 3
    client.__exit__(None, None, None)
    c2, _ = app_factory(database_url=pg_url, data_dir=tmp_path / "pgc")
    again = c2.get(f"/v1/studies/{sid}/trials", headers=H).json()
    assert again["trials"] == cal["trials"] and again["best_params"] == cal["best_params"]
    assert wait_for(lambda: c2.get(f"/v1/studies/{sid}", headers=H).json()["state"] == "finished", 5)
