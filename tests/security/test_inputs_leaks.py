"""Issue 15, finding 10: /v1/engines showed every running job id to any token holder, and
auth=auto ran open (everyone the admin) on any address until the first user existed.
Real service, real worker, loopback only."""
from __future__ import annotations

import os
import subprocess

import httpx

from inputs_support import TINY_JOB, cluster, svc_harness, wait_for  # noqa: F401


def test_engines_show_job_ids_to_admins_only(cluster):
    ta, tb, tadm = cluster.add_user("alice"), cluster.add_user("bob"), cluster.add_user("boss", admin=True)
    a, b, adm = cluster.client(ta), cluster.client(tb), cluster.client(tadm)
    cluster.add_worker("w1", client=a)
    long_job = {**TINY_JOB, "name": "long", "time": {"duration": 20.0}}
    jid = a.post("/v1/jobs", json={"job": long_job}).json()["id"]
    cluster.wait_state(a, jid, ("running",))
    assert wait_for(lambda: [e["job_id"] for e in adm.get("/v1/engines").json()] == [jid], 30)
    for client in (a, b):  # not even the owner learns other ids this way; her own job she can list
        engines = client.get("/v1/engines").json()
        assert [e["engine_id"] for e in engines] == ["w1"]
        assert [e["job_id"] for e in engines] == [None]
    assert b.get(f"/v1/jobs/{jid}").status_code == 404
    assert a.post(f"/v1/jobs/{jid}/cancel").status_code == 200


def _serve(data, host: str, port: int):
    return subprocess.Popen([*svc_harness.service_argv(), "serve", "--host", host, "--port", str(port), "--data",
                             str(data), "--no-record", "--zenoh-listen", f"tls/127.0.0.1:{svc_harness.free_port()}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "FRAZIL_AUTH": "auto"})


def test_auto_auth_refuses_a_non_loopback_address_while_open(tmp_path):
    data = tmp_path / "data"
    port = svc_harness.free_port()
    p = _serve(data, "0.0.0.0", port)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 2, out
    assert "auth=auto" in out and "frazil-service users add" in out and "FRAZIL_AUTH=on" in out, out
    # Legitimate: on loopback the open single-user mode still serves.
    p = _serve(data, "127.0.0.1", port)
    try:
        assert wait_for(lambda: _get(f"http://127.0.0.1:{port}/v1/me"), 60), p.poll()
        assert httpx.get(f"http://127.0.0.1:{port}/v1/me").json()["name"] == "local"
    finally:
        p.terminate()
        p.wait(30)
    # and once a user exists, auto means tokens, so any address is fine.
    r = subprocess.run([*svc_harness.service_argv(), "users", "add", "alice", "--data", str(data)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    p = _serve(data, "0.0.0.0", port)
    try:
        assert wait_for(lambda: _get(f"http://127.0.0.1:{port}/healthz"), 60), p.poll()
        assert httpx.get(f"http://127.0.0.1:{port}/v1/me").status_code == 401
    finally:
        p.terminate()
        p.wait(30)


def _get(url: str) -> bool:
    try:
        return httpx.get(url, timeout=2).status_code in (200, 401)
    except httpx.HTTPError:
        return False
