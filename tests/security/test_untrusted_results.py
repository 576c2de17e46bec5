"""Issue 27, findings 2 to 5: every file from a worker is untrusted input. A holder of the
engine certificate takes a job as a worker would and offers files of its own making: a
result.h5 linking into another user's result (2), a decompression bomb and a fill-value
bomb (3), poisoned answers to the service's fetches of another worker's files (4), and
offers far larger than the job can produce (5). Each attack fails; a real worker on a data
dir of its own (its files over the fabric) still gets its jobs done and served."""
from __future__ import annotations

import re
import time

import pytest
import zenoh

from fabric_attacks import submit
from frazil_proto import file_transfer as ft
from frazil_proto import keys
from svc_harness import TINY_JOB, Cluster, engine_has_serve, wait_for
from untrusted_worker import (FakeWorker, engine_like_result, fill_bomb_result, gzip_bomb_result, linked_result,
                              rss_peak_kb, session, soft_linked_result)

MB = 1 << 20


@pytest.fixture
def cluster(tmp_path):
    assert engine_has_serve(), "frazil-engine with a 'serve' command is needed: run `make build`"
    # A finished run's result missing for 5 s, nothing of it on its way: back to the queue.
    c = Cluster(tmp_path, True, env={"FRAZIL_TRANSFER_GIVE_UP_S": "5"})
    try:
        yield c.start()
    finally:
        c.close()


def refused(c) -> dict[str, float]:
    """frazil_fabric_refused_files_total by reason, from /metrics."""
    return {m.group(1): float(m.group(2)) for m in
            re.finditer(r'^frazil_fabric_refused_files_total\{reason="([a-z_]+)"\} ([0-9.e+]+)$',
                        c.get("/metrics").text, re.M)}


def own_worker(cluster, tmp_path, engine_id="w1", client=None):
    """A real worker on a data dir of its own: its files travel over the fabric."""
    return cluster.add_worker(engine_id, data=tmp_path / f"{engine_id}-data", client=client)


def finished_over_fabric(cluster, c, tmp_path, job=TINY_JOB) -> tuple[str, dict]:
    job_id = submit(c, job)
    done = cluster.wait_state(c, job_id, timeout=180)
    r = c.get(f"/v1/jobs/{job_id}/series")
    assert r.status_code == 200 and r.json()["source"] == "result", r.text
    return job_id, r.json()


def failed_with(cluster, c, job_id, words: str, timeout=30.0) -> dict:
    j = cluster.wait_state(c, job_id, ("failed",), timeout=timeout)
    assert words in j["message"], j
    return j


def test_links_and_bombs_in_a_result_are_refused_and_real_results_still_served(cluster, tmp_path):
    ta, tb = cluster.add_user("alice"), cluster.add_user("bob")
    alice, bob = cluster.client(ta), cluster.client(tb)
    w1 = own_worker(cluster, tmp_path, client=alice)
    # alice's job, by a real worker over the fabric: its result passes the checks.
    alice_job, alice_series = finished_over_fabric(cluster, alice, tmp_path)
    alice_result = cluster.data / "jobs" / alice_job / "result.h5"
    alice_bytes = alice_result.read_bytes()
    w1.kill()
    evil = FakeWorker(cluster, "evil1")
    pid = cluster.service.proc.pid
    try:
        base = refused(bob)
        assert base == {"not_a_worker_file": 0, "too_large": 0, "bad_file": 0, "unfetchable": 0}, base
        _, bomb_bytes = gzip_bomb_result(tmp_path / "gzip.h5")
        attacks = [
            (linked_result(tmp_path / "linked.h5", alice_result), "is an external link"),
            (soft_linked_result(tmp_path / "soft.h5"), "is a soft link"),
            (tmp_path / "gzip.h5", "gzip-filtered"),
            (fill_bomb_result(tmp_path / "fill.h5"), "would take 8000000000 bytes to read"),
        ]
        assert (tmp_path / "gzip.h5").stat().st_size < 1.6 * MB and bomb_bytes > 11.7e9  # the bomb, or worse
        peak0 = rss_peak_kb(pid)
        for k, (path, words) in enumerate(attacks):
            victim = submit(bob, {**TINY_JOB, "name": f"bob-{k}"})
            env = evil.take_job()
            assert env["job_id"] == victim
            evil.status("running")
            evil.offer("result.h5", path.read_bytes())
            j = failed_with(cluster, bob, victim, words)
            assert "refused a file from the worker" in j["message"] and "evil1" in j["message"], j
            assert not (cluster.data / "jobs" / victim / "result.h5").exists()
            # bob never gets alice's rows: no result, no series of hers.
            r = bob.get(f"/v1/jobs/{victim}/series")
            assert r.status_code in (404, 409) or r.json()["series"] != alice_series["series"], r.text
            assert bob.get(f"/v1/jobs/{victim}/result.h5").status_code in (404, 409)
        assert refused(bob)["bad_file"] == len(attacks), refused(bob)
        grew_mb = (rss_peak_kb(pid) - peak0) / 1024
        print(f"service peak RSS grew {grew_mb:.1f} MB over {len(attacks)} refused results "
              f"(the gzip bomb decompresses to {bomb_bytes / 1e9:.1f} GB)")
        assert grew_mb < 100, grew_mb
        # A result already in DATA (a worker on the shared DATA writes there itself) is read
        # as untrusted too: a bomb there costs one 404, in well under a second.
        bomb_job = submit(bob, {**TINY_JOB, "name": "bob-bomb-in-data"})
        evil.take_job()
        jdir = cluster.data / "jobs" / bomb_job
        jdir.mkdir(parents=True, exist_ok=True)
        for path in (tmp_path / "gzip.h5", tmp_path / "fill.h5", tmp_path / "linked.h5"):
            (jdir / "result.h5").write_bytes(path.read_bytes())
            t0 = time.monotonic()
            for route in ("series", "series.csv", "impacts", "plots/kinetic_energy.png"):
                r = bob.get(f"/v1/jobs/{bomb_job}/{route}")
                assert r.status_code in (404, 409, 422), (path.name, route, r.status_code, r.text[:300])
                assert len(r.content) < 10_000
            assert time.monotonic() - t0 < 5.0
        grew_mb = (rss_peak_kb(pid) - peak0) / 1024
        print(f"service peak RSS grew {grew_mb:.1f} MB after reading the bombs from DATA")
        assert grew_mb < 100, grew_mb
        assert alice_result.read_bytes() == alice_bytes
    finally:
        evil.close()
    # Legitimate work still flows: a real worker's job, over the fabric, finished and served.
    own_worker(cluster, tmp_path, "w2", client=alice)
    job_id, series = finished_over_fabric(cluster, alice, tmp_path)
    assert series["rows"] > 0 and len(series["series"]["time"]) == series["rows"]
    assert alice.get(f"/v1/jobs/{job_id}/impacts").status_code == 200
    assert alice.get(f"/v1/jobs/{job_id}/plots/kinetic_energy.png").status_code == 200
    assert alice.get(f"/v1/jobs/{alice_job}/series").json()["series"] == alice_series["series"]


def test_poisoned_fetches_do_not_decide_and_unfetchable_results_do_not_stay_running(cluster, tmp_path):
    c = cluster.client()
    # Two sessions with the engine certificate answer every fetch on engines/*/files: one
    # says "no such offer", the other sends well-formed chunks (right length, their own
    # digest) of junk.
    liar, junk = session(cluster), session(cluster)
    asked = {"liar": 0, "junk": 0}

    def lie(q):
        asked["liar"] += 1
        q.reply_err(b"no such offer")

    def junk_chunk(q):
        asked["junk"] += 1
        q.reply(q.key_expr, ft.pack_chunk(b"\x00" * int(q.parameters.get("length") or 0)))

    decls = [liar.declare_queryable(f"{keys.PREFIX}/engines/*/files", lie),
             junk.declare_queryable(f"{keys.PREFIX}/engines/*/files", junk_chunk)]
    try:
        w1 = own_worker(cluster, tmp_path)
        t0 = time.monotonic()
        job_id, series = finished_over_fabric(cluster, c, tmp_path)
        took = time.monotonic() - t0
        assert asked["liar"] > 0 and asked["junk"] > 0, asked  # they were asked, and did not decide
        print(f"finished over the fabric in {took:.1f} s with two poisoning repliers ({asked})")
        assert series["rows"] > 0
        # The fetched result is the worker's own, byte for byte.
        assert (cluster.data / "jobs" / job_id / "result.h5").read_bytes() == \
            (tmp_path / "w1-data" / "jobs" / job_id / "result.h5").read_bytes()
        w1.kill()
    finally:
        for d in decls:
            d.undeclare()
        liar.close()
        junk.close()
    # A worker that says Finished but whose result cannot be fetched (it serves junk): the
    # job does not stay running; it goes back to the queue, and then runs elsewhere.
    stuck = submit(c, {**TINY_JOB, "name": "unfetchable"})
    evil = FakeWorker(cluster, "evil2")
    try:
        env = evil.take_job()
        assert env["job_id"] == stuck
        evil.status("running")
        real = engine_like_result(tmp_path / "r.h5").read_bytes()
        evil.offer("result.h5", real, serve=b"\x01" * len(real))
        evil.status("finished", 1.0)
        t0 = time.monotonic()
        j = cluster.wait_state(c, stuck, ("queued", "failed"), timeout=60)
        print(f"an unfetchable result went back to the queue after {time.monotonic() - t0:.1f} s")
        assert "could not be fetched from engine evil2" in j["message"], j
        assert refused(c)["unfetchable"] >= 1
    finally:
        evil.close()
    own_worker(cluster, tmp_path, "w2")
    done = cluster.wait_state(c, stuck, timeout=180)
    assert done["engine_id"] == "w2"
    assert c.get(f"/v1/jobs/{stuck}/series").json()["source"] == "result"


def test_offers_beyond_what_the_job_can_produce_are_refused_unfetched(cluster, tmp_path):
    c = cluster.client()
    evil = FakeWorker(cluster, "evil3")
    try:
        # 1 TiB of result for a job of 48 particles and 6,000 steps.
        victim = submit(c, TINY_JOB)
        evil.take_job()
        evil.status("running")
        evil.offer("result.h5", b"x", size=1 << 40, sha256="0" * 64)
        j = failed_with(cluster, c, victim, "more than this job can produce")
        assert "1099511627776 bytes" in j["message"], j
        time.sleep(1.0)
        assert evil.served == 0, "the service fetched part of a refused offer"
        jdir = cluster.data / "jobs" / victim
        held = sum(p.stat().st_size for p in jdir.rglob("*") if p.is_file()) if jdir.exists() else 0
        assert held < MB, held
        # A name no worker writes (the service's own input.h5) is refused too.
        other = submit(c, TINY_JOB)
        evil.take_job()
        evil.status("running")
        evil.offer("input.h5", engine_like_result(tmp_path / "in.h5").read_bytes())
        failed_with(cluster, c, other, "no file a worker writes")
        got = refused(c)
        assert got["too_large"] == 1 and got["not_a_worker_file"] == 1, got
    finally:
        evil.close()
    # A real worker's offers of the same job fit its bound by far and are all fetched.
    own_worker(cluster, tmp_path)
    job_id, series = finished_over_fabric(cluster, c, tmp_path)
    assert (cluster.data / "jobs" / job_id / "checkpoint.h5").is_file()
    assert refused(c) == got
