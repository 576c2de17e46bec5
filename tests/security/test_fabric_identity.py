"""Issue 27, findings 1, 9 and 10: who an engine is, and what a readable token is worth.

Real service, real C++ workers, real Zenoh on loopback with the fabric's own certificates.
Each test makes the attack, asserts that it fails, and that legitimate work still flows."""
from __future__ import annotations

import secrets
import threading
import time

import zenoh

from fabric_attacks import LONG_JOB, dropped, progress_advances, running, submit
from frazil_proto import codec, keys
from svc_harness import TINY_JOB, wait_for


def ask(session, selector: str) -> tuple[list[bytes], list[str]]:
    """A work request: (ok payloads, error texts)."""
    ok, err = [], []
    for r in session.get(selector, timeout=3.0):
        if r.ok is not None:
            ok.append(r.ok.payload.to_bytes())
        else:
            err.append(r.err.payload.to_string())
    return ok, err


def put(s, key, payload):
    s.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


def test_asking_under_an_idle_workers_id_gets_nothing_and_the_worker_keeps_its_work(cluster, attacker):
    """Finding 1: asking for work under the id of an idle worker listed in /v1/engines,
    without its secret, got a job that then showed running on w1 at progress 0 for good,
    and w1's own requests were dropped."""
    c = cluster.client()
    cluster.add_worker("w1")
    assert [e["engine_id"] for e in c.get("/v1/engines").json()] == ["w1"]
    evil = attacker("engine")
    wrong0 = dropped(c)["wrong_engine"]
    # With nothing queued, and then while a job is queued: never a job, always a refusal.
    for selector in (keys.work_request_selector("w1", secrets.token_hex(16)), keys.work_request_selector("w1")):
        ok, err = ask(evil, selector)
        assert ok == [] and len(err) == 1, (ok, err)
    assert "held by another worker process" in ask(evil, keys.work_request_selector("w1", "ab" * 16))[1][0]
    stop = threading.Event()
    got = []

    def hammer():  # asks under w1 as fast as it can while the user's jobs are queued
        while not stop.is_set():
            got.extend(ask(evil, keys.work_request_selector("w1", "cd" * 16))[0])

    t = threading.Thread(target=hammer, daemon=True)
    t.start()
    try:
        jobs = [submit(c, TINY_JOB) for _ in range(3)]
        done = [cluster.wait_state(c, j, timeout=120) for j in jobs]
    finally:
        stop.set()
        t.join(10)
    assert got == [], "the hijacker got a job"
    assert all(d["engine_id"] == "w1" and d["attempt"] == 1 and d["lost"] == 0 for d in done), done
    assert dropped(c)["wrong_engine"] >= wrong0 + 4
    # The worker was told nothing wrong: it logged no refusal of its own requests.
    assert "work request refused" not in cluster.workers["w1"].log.read_text()


def test_asking_under_a_busy_workers_id_changes_nothing_and_its_job_finishes(cluster, attacker):
    c = cluster.client()
    cluster.add_worker("w1")
    victim = submit(c, {**TINY_JOB, "time": {"duration": 2.0}})
    before = running(cluster, c, victim)
    evil = attacker("engine")
    for _ in range(5):
        ok, err = ask(evil, keys.work_request_selector("w1", secrets.token_hex(16)))
        assert ok == [] and err, (ok, err)
    queued = submit(c, TINY_JOB)  # also queued while the hijacker asks
    assert ask(evil, keys.work_request_selector("w1", secrets.token_hex(16)))[0] == []
    done = cluster.wait_state(c, victim, timeout=180)
    assert (done["engine_id"], done["attempt"], done["lost"]) == ("w1", before["attempt"], 0), done
    assert cluster.wait_state(c, queued, timeout=120)["engine_id"] == "w1"


def test_fake_engines_do_not_fill_a_users_listing(cluster, attacker):
    """Finding 9: 2,000 liveliness tokens made by hand appeared in every user's listing."""
    user, admin = cluster.client(cluster.add_user("alice")), cluster.client(cluster.add_user("boss", admin=True))
    cluster.add_worker("w1", client=user)
    evil = attacker("engine")
    tokens = [evil.liveliness().declare_token(keys.engine(f"fake-{k:04d}")) for k in range(2000)]
    # Some fakes also ask for work (each a claim of its own id): bounded in what users see.
    asked = 0
    for k in range(0, 300):
        ok, err = ask(evil, keys.work_request_selector(f"fake-{k:04d}", secrets.token_hex(16)))
        asked += ok == [b""]
    assert asked == 300
    assert wait_for(lambda: len(admin.get("/v1/engines").json()) >= 1000, 60), len(admin.get("/v1/engines").json())
    listing = user.get("/v1/engines").json()
    ids = [e["engine_id"] for e in listing]
    assert "w1" in ids and len(ids) <= 256, len(ids)
    assert not any(i.startswith("fake-") and int(i[5:]) >= 300 for i in ids), "an engine that never asked is listed"
    assert len(admin.get("/v1/engines").json()) <= 1024
    # The real worker still takes the user's work.
    j = submit(user, TINY_JOB)
    assert cluster.wait_state(user, j, timeout=120)["engine_id"] == "w1"
    for tok in tokens:
        tok.undeclare()


def test_a_token_read_by_a_viewer_does_not_authenticate_a_status(cluster, attacker):
    """Finding 10: the recorder certificate read every job's token from its statuses, and
    with it an engine certificate failed another user's running job."""
    c = cluster.client()
    cluster.add_worker("w1")
    victim = submit(c, LONG_JOB)
    running(cluster, c, victim)
    viewer, evil = attacker("recorder"), attacker("engine")
    seen = []
    sub = viewer.declare_subscriber(keys.job_status(victim), lambda s: seen.append(codec.decode_status(s.payload.to_bytes())))
    assert wait_for(lambda: seen, 20), "the recorder role sees no status"
    st = seen[-1]
    assert st.token and st.engine_id == "w1" and len(st.mac) == 32  # readable token; a MAC beside it
    bad0 = dropped(c)["bad_token"]
    forged = [
        codec.encode_status(victim, "failed", 0, -1, "forged, no mac", engine_id="w1", token=st.token),
        codec.encode_status(victim, "failed", 0, -1, "forged, replayed mac", engine_id="w1", token=st.token,
                            mac=st.mac),
        codec.encode_status(victim, "failed", 0, -1, "forged, keyed by the token", engine_id="w1", token=st.token,
                            mac=codec.status_mac(st.token, victim, "failed", 0, -1, "forged, keyed by the token",
                                                 "w1", st.token)),
    ]
    for payload in forged:
        put(evil, keys.job_status(victim), payload)
    put(evil, keys.job_stats(victim), codec.encode_stats(victim, 2 ** 62, 9.0, {"kinetic_energy": -1.0},
                                                         engine_id="w1", token=st.token))
    assert wait_for(lambda: dropped(c)["bad_token"] >= bad0 + 4, 20), dropped(c)
    time.sleep(1.0)
    j = c.get(f"/v1/jobs/{victim}").json()
    assert j["state"] == "running" and "forged" not in j["message"], j
    assert (j["summary"] or {}).get("step", 0) < 2 ** 62
    # The real worker's statuses still move the job: progress, then its owner's cancel.
    assert progress_advances(c, victim)
    assert c.post(f"/v1/jobs/{victim}/cancel").status_code == 200
    assert cluster.wait_state(c, victim, ("cancelled",), timeout=60)["engine_id"] == "w1"
    sub.undeclare()
