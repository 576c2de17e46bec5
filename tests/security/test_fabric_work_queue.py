"""Finding 2 of issue 15, draining the queue by posing as an engine: only the engine role
may ask for work (access control), and a request under an engine id that holds a running
job must repeat that engine's secret before the service re-queues the job."""
from __future__ import annotations

import json
import time

import pytest
import zenoh

import fabric_testbed
from fabric_attacks import LONG_JOB, dropped, progress_advances, running, submit
from frazil_proto import keys
from svc_harness import TINY_JOB, wait_for


def ask(session, selector: str) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(selector, timeout=3.0) if r.ok is not None]


def test_recorder_and_anonymous_peers_get_no_work(cluster, attacker):
    c = cluster.client()
    queued = submit(c, TINY_JOB)  # no worker yet: it waits in the queue
    rec = attacker("recorder")
    for _ in range(5):
        assert ask(rec, keys.work_request_selector("evil")) == []
    with pytest.raises(zenoh.ZError):
        zenoh.open(fabric_testbed.zenoh_config(fabric_testbed.anonymous_config(cluster.service.endpoint)))
    j = c.get(f"/v1/jobs/{queued}").json()
    assert j["state"] == "queued" and j["engine_id"] is None and j["attempt"] == 0, j
    # A real worker then takes it and finishes it.
    cluster.add_worker("w1")
    done = cluster.wait_state(c, queued, timeout=120)
    assert done["engine_id"] == "w1" and done["attempt"] == 1


def test_engine_credentials_under_a_real_engines_id_do_not_requeue_its_job(cluster, attacker):
    c = cluster.client()
    cluster.add_worker("w1")
    victim = submit(c, LONG_JOB)
    before = running(cluster, c, victim)
    evil = attacker("engine")
    wrong0 = dropped(c)["wrong_engine"]
    for selector in (keys.work_request_selector("w1"), keys.work_request_selector("w1", "0" * 32),
                     keys.work_request_selector("w1", "deadbeef")):
        for _ in range(2):
            assert ask(evil, selector) == []  # refused (an error reply), and nothing changed
    assert wait_for(lambda: dropped(c)["wrong_engine"] == wrong0 + 6, 10), dropped(c)
    j = c.get(f"/v1/jobs/{victim}").json()
    assert (j["state"], j["engine_id"], j["attempt"], j["lost"]) == ("running", "w1", before["attempt"], 0), j
    assert "asked for work" not in j["message"]
    # The real engine still holds and runs it; its owner's cancel reaches it; w1 goes on.
    assert progress_advances(c, victim)
    assert c.post(f"/v1/jobs/{victim}/cancel").status_code == 200
    nxt = submit(c, TINY_JOB)
    assert cluster.wait_state(c, nxt, timeout=120)["engine_id"] == "w1"


def test_a_work_reply_carries_the_assignment_and_binds_it(cluster, attacker):
    """An engine-role peer asking under its own id gets a job (it is an engine), but the
    reply's tokens are its own: they do not let it touch another engine's job."""
    c = cluster.client()
    cluster.add_worker("w1")
    victim = submit(c, LONG_JOB)
    running(cluster, c, victim)
    evil = attacker("engine")
    mine = submit(c, TINY_JOB)
    env = json.loads(ask(evil, keys.work_request_selector("evil-1", "a" * 32))[0])
    assert env["job_id"] == mine and len(env["token"]) == 32 and len(env["control_token"]) == 32
    from frazil_proto import codec
    bad0 = dropped(c)["bad_token"]
    evil.put(keys.job_status(victim), codec.encode_status(victim, "failed", 0, -1, "x", engine_id="w1",
                                                          token=env["token"]),
             congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_for(lambda: dropped(c)["bad_token"] == bad0 + 1, 10), dropped(c)
    assert c.get(f"/v1/jobs/{victim}").json()["state"] == "running"
    # Its own job, with its own token, it may report on (that is what an engine is for).
    mac = codec.status_mac(env["control_token"], mine, "failed", 0, -1, "evil-1 gave up", "evil-1", env["token"])
    evil.put(keys.job_status(mine), codec.encode_status(mine, "failed", 0, -1, "evil-1 gave up",
                                                        engine_id="evil-1", token=env["token"], mac=mac),
             congestion_control=zenoh.CongestionControl.BLOCK)
    got = cluster.wait_state(c, mine, ("failed",), timeout=20)
    assert got["message"] == "evil-1 gave up"
    time.sleep(0.5)
    assert c.get(f"/v1/jobs/{victim}").json()["state"] == "running"
    assert c.post(f"/v1/jobs/{victim}/cancel").status_code == 200
