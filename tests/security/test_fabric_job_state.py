"""Finding 1 of issue 15, forged job state: a status or statistic counts only on its own
job's key, from the engine the job was handed to, with that assignment's token, while the
job runs. Everything else is dropped and counted; no message deletes files."""
from __future__ import annotations

import time

import zenoh

from fabric_attacks import LONG_JOB, dropped, progress_advances, running, submit
from frazil_proto import codec, keys
from svc_harness import TINY_JOB, wait_for


def put(s, key, payload):
    s.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


def test_forged_status_and_statistics_with_engine_credentials_change_nothing(cluster, attacker):
    c = cluster.client()
    cluster.add_worker("w1")
    victim = submit(c, LONG_JOB)
    before = running(cluster, c, victim)
    assert progress_advances(c, victim)
    ghost = cluster.data / "jobs" / "job-ghost0000001"
    ghost.mkdir(parents=True)
    (ghost / "keep.txt").write_text("not the fabric's to delete")
    counts0 = dropped(c)
    assert set(counts0) == set(codec_reasons()) and all(v == 0 for v in counts0.values()), counts0

    evil = attacker("engine")  # a certificate of the engine role, not the engine that holds the job
    # A Failed naming the victim, on another job's key.
    put(evil, keys.job_status("nothing-here"), codec.encode_status(victim, "failed", 0, -1, "evil says failed",
                                                                   engine_id="w1", token="0" * 32))
    # On the right key, claiming to be the real engine without its token, then as itself.
    put(evil, keys.job_status(victim), codec.encode_status(victim, "finished", 1, 0, "evil finished it",
                                                           engine_id="w1", token="0" * 32))
    put(evil, keys.job_status(victim), codec.encode_status(victim, "failed", 0, -1, "evil failed it",
                                                           engine_id="evil", token=""))
    put(evil, keys.job_status(victim), codec.encode_status(victim, "finished", 1, 0, "no token at all"))
    # Statistics with an enormous step and extra fields.
    put(evil, keys.job_stats(victim), codec.encode_stats(victim, 2 ** 62, 99.0, {"kinetic_energy": -1.0, "pwned": 1.0},
                                                         engine_id="w1", token="f" * 32))
    # A status for a job id with no row; and bytes that are no message at all.
    put(evil, keys.job_status("job-ghost0000001"), codec.encode_status("job-ghost0000001", "failed", 0, -1, "x",
                                                                       engine_id="w1", token="0" * 32))
    put(evil, keys.job_status(victim), b"\x00not a flatbuffer at all")

    # The recorder role may not put statuses at all (access control): never even counted.
    rec = attacker("recorder")
    put(rec, keys.job_status(victim), codec.encode_status(victim, "failed", 0, -1, "recorder failed it",
                                                          engine_id="w1", token="0" * 32))

    want = {"bad_key": 1, "bad_token": 2, "wrong_engine": 2, "not_running": 1, "undecodable": 1}
    got = wait_for(lambda: (lambda d: d if all(d[k] >= v for k, v in want.items()) else None)(dropped(c)), 30)
    assert got, f"dropped counter {dropped(c)}, want at least {want}\n{cluster.logs()}"
    time.sleep(1.0)  # let anything else arrive (it must not)
    assert dropped(c) == {**{k: 0.0 for k in counts0}, **{k: float(v) for k, v in want.items()}}, dropped(c)

    j = c.get(f"/v1/jobs/{victim}").json()
    assert j["state"] == "running" and j["engine_id"] == "w1" and "evil" not in j["message"], j
    assert "recorder" not in j["message"] and j["attempt"] == before["attempt"]
    assert (j["summary"] or {}).get("pwned") is None and (j["summary"] or {}).get("step", 0) < 2 ** 62, j["summary"]
    assert (ghost / "keep.txt").is_file(), "a status for an unknown id deleted files"
    assert c.get(f"/v1/jobs/{victim}/result.h5").status_code in (404, 409)

    # Legitimate traffic still flows: the real engine's progress and statistics count, the
    # user's cancel reaches it (the Cancel carries the control token), and it takes the next job.
    assert progress_advances(c, victim)
    assert wait_for(lambda: (c.get(f"/v1/jobs/{victim}").json()["summary"] or {}).get("kinetic_energy") is not None)
    assert c.post(f"/v1/jobs/{victim}/cancel").status_code == 200
    nxt = submit(c, TINY_JOB)
    done = cluster.wait_state(c, nxt, timeout=120)
    assert done["engine_id"] == "w1" and done["summary"]["kinetic_energy"] is not None
    assert c.get(f"/v1/jobs/{nxt}/result.h5").status_code == 200

    # Statistics for the ended job, with the largest step: its summary stays.
    summary = done["summary"]
    bad_token = dropped(c)["bad_token"]
    put(evil, keys.job_stats(nxt), codec.encode_stats(nxt, 2 ** 63 - 1, 1.0, {"kinetic_energy": 123.0},
                                                      engine_id="w1", token="0" * 32))
    assert wait_for(lambda: dropped(c)["bad_token"] == bad_token + 1, 20), dropped(c)
    assert c.get(f"/v1/jobs/{nxt}").json()["summary"] == summary
    assert "job-ghost0000001" not in c.get("/v1/jobs").text


def codec_reasons():
    from fabric_attacks import DROP_REASONS
    return DROP_REASONS
