"""Finding 3 of issue 15, workers take orders from anyone: a worker accepts a job only as
the service's answer to its own query or as a push from the service (access control),
a Cancel only with the job's control token, and only the recorder role may read frames."""
from __future__ import annotations

import json
import threading
import time

import zenoh

from fabric_attacks import LONG_JOB, dropped, progress_advances, running, submit
from frazil_proto import codec, keys
from svc_harness import TINY_JOB, wait_for


def envelope(job_id: str, job: dict) -> bytes:
    return json.dumps({"schema_version": 1, "job_id": job_id, "job": job}).encode()


def test_pushes_and_fake_work_replies_run_nothing(cluster, attacker):
    c = cluster.client()
    queued_victim = submit(c, TINY_JOB)  # queued while no worker exists
    rec, evil = attacker("recorder"), attacker("engine")
    seen: list[str] = []
    # The recorder role may subscribe to statuses: it would see any job the worker ran.
    sub = rec.declare_subscriber(keys.job_wildcard("status"), lambda s: seen.append(str(s.key_expr)))
    # Both try to answer work requests themselves (declaring the queryable is denied).
    answers = [s.declare_queryable(keys.WORK_REQUEST,
                                   lambda q, jid=jid: q.reply(keys.WORK_REQUEST, envelope(jid, TINY_JOB)))
               for s, jid in ((rec, "job-fakereply01"), (evil, "job-fakereply02"))]
    w = cluster.add_worker("w1")
    # Pushes from both, to the idle worker, with a made-up id and with the queued victim's id
    # (a forged document that would plant a "finished" result).
    forged = {**TINY_JOB, "time": {"duration": 0.001}}
    for s in (rec, evil):
        for jid, job in (("job-pushed00001", TINY_JOB), (queued_victim, forged)):
            s.put(keys.engine_jobs("w1"), envelope(jid, job), congestion_control=zenoh.CongestionControl.BLOCK)
    # The worker runs the one job the service hands it: the victim's own, unchanged.
    done = cluster.wait_state(c, queued_victim, timeout=120)
    assert done["engine_id"] == "w1" and done["attempt"] == 1
    time.sleep(1.5)
    for jid in ("job-pushed00001", "job-fakereply01", "job-fakereply02"):
        assert not (cluster.data / "jobs" / jid).exists(), f"{jid} ran:\n{w.log.read_text()[-2000:]}"
        assert keys.job_status(jid) not in seen
    with open(cluster.data / "jobs" / queued_victim / "job.json") as f:
        assert json.load(f)["time"]["duration"] == TINY_JOB["time"]["duration"]  # not the forged document
    # Pushing to a busy worker does not make it fail a job of the attacker's choosing.
    victim = submit(c, LONG_JOB)
    running(cluster, c, victim)
    nxt = submit(c, TINY_JOB)  # queued behind the long job
    for s in (rec, evil):
        s.put(keys.engine_jobs("w1"), envelope(nxt, TINY_JOB), congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(1.5)
    assert c.get(f"/v1/jobs/{nxt}").json()["state"] == "queued"
    assert keys.job_status(nxt) not in seen
    assert c.post(f"/v1/jobs/{victim}/cancel").status_code == 200
    assert cluster.wait_state(c, nxt, timeout=120)["engine_id"] == "w1"
    sub.undeclare()
    for a in answers:
        a.undeclare()


def test_cancel_needs_the_service_and_its_control_token(cluster, attacker):
    c = cluster.client()
    cluster.add_worker("w1")
    victim = submit(c, LONG_JOB)
    running(cluster, c, victim)
    rec, evil = attacker("recorder"), attacker("engine")
    for s in (rec, evil):
        for token in ("", "0" * 32):
            s.put(keys.job_control(victim), codec.encode_control(victim, codec.ControlCommand.Cancel, "evil", token=token),
                  congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(2.0)
    j = c.get(f"/v1/jobs/{victim}").json()
    assert j["state"] == "running" and j["engine_id"] == "w1", j
    assert progress_advances(c, victim), "the job stopped"
    # The recorder's SendRadii is still honoured: the next frame carries radii.
    radii = threading.Event()
    frames = rec.declare_subscriber(keys.job_frames(victim),
                                    lambda s: codec.decode_frame(s.payload.to_bytes()).radii is not None and radii.set())
    time.sleep(0.5)
    rec.put(keys.job_control(victim), codec.encode_control(victim, codec.ControlCommand.SendRadii, "viewer"))
    assert radii.wait(30), "SendRadii from the recorder role was not honoured"
    frames.undeclare()
    # The owner's cancel (from the service, with the token) stops it; the worker confirms.
    assert c.post(f"/v1/jobs/{victim}/cancel").status_code == 200
    log = cluster.workers["w1"].log
    assert wait_for(lambda: f"job {victim}: cancelled" in log.read_text(), 60), log.read_text()[-2000:]
    assert "ignored a Cancel without the job's control token" in log.read_text()
    assert dropped(c)["bad_token"] == 0


def test_latest_frame_only_for_the_recorder_role(cluster, attacker):
    c = cluster.client()
    cluster.add_worker("w1")
    victim = submit(c, LONG_JOB)
    running(cluster, c, victim)
    rec, evil = attacker("recorder"), attacker("engine")

    def latest(s):
        return [r.ok for r in s.get(keys.job_latest_frame(victim), timeout=5.0) if r.ok is not None]

    assert wait_for(lambda: latest(rec), 30), "the recorder role gets the latest frame"
    got = codec.decode_frame(latest(rec)[0].payload.to_bytes())
    assert got.job_id == victim and got.engine_id == "w1" and got.count == 800
    assert latest(evil) == []  # an engine may not read another job's particles
    stolen: list = []
    sub = evil.declare_subscriber(keys.job_wildcard("frames"), lambda s: stolen.append(s))
    time.sleep(3.0)
    assert stolen == []
    sub.undeclare()
    assert c.post(f"/v1/jobs/{victim}/cancel").status_code == 200
