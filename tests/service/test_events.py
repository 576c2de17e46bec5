"""Server-Sent Events of a job and a study (issue 28), against the real service, a real
engine worker and `frazil-record`, all over the closed fabric; and 50 followers with 50
event streams at once, after which the service holds no more threads or descriptors than
before."""
from __future__ import annotations

import json
import os
import threading
import time

import httpx

from svc_harness import TINY_JOB, wait_for
from test_follow import Follower, final_recording, lab  # noqa: F401 - lab is a fixture
from test_service_e2e import MID_JOB, submit

TERMINAL = ("finished", "failed", "cancelled")


def read_events(client: httpx.Client, path: str, last_id=None, stop_after=None) -> list[dict]:
    """Parsed events ({"event", "id", "data"}) until the stream closes, or until
    `stop_after(events)` says so (the connection is then dropped, as a client's would be)."""
    headers = {"Last-Event-ID": last_id} if last_id else {}
    out, ev = [], {}
    with client.stream("GET", path, headers=headers, timeout=httpx.Timeout(180, connect=20)) as r:
        assert r.status_code == 200, r.read()
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith(":"):
                continue
            if not line:
                if ev:
                    ev["data"] = json.loads(ev["data"])
                    out.append(ev)
                    ev = {}
                    if stop_after is not None and stop_after(out):
                        return out
                continue
            field, _, value = line.partition(": ")
            ev[field] = value
    return out


def states(events):
    return [e["data"]["state"] for e in events if e["event"] == "state"]


def check_job_stream(events: list[dict], job_id: str, want_states=("queued", "running", "finished")) -> None:
    assert [e["event"] for e in events][-1] == "end" and events[-1]["data"] == {"job_id": job_id, "state": "finished"}
    assert states(events) == list(want_states), states(events)
    progress = [e["data"]["progress"] for e in events if e["event"] == "progress"]
    assert progress and progress[-1] == 1.0 and progress == sorted(progress), progress
    ids = [e["id"] for e in events[:-1]]    # the end names where the stream stands: its last event's id
    assert len(set(ids)) == len(ids) and events[-1]["id"] == events[-2]["id"]
    steps = [e["data"]["step"] for e in events if e["event"] == "summary"]
    assert steps and steps == sorted(steps) and len(set(steps)) == len(steps)


def test_job_events_each_state_once_progress_to_one_and_a_resume_that_loses_nothing(lab):
    a = lab.alice
    job_id = submit(a, MID_JOB)
    path = f"/v1/jobs/{job_id}/events"
    whole: list = []
    t = threading.Thread(target=lambda: whole.extend(read_events(a, path)), daemon=True)
    t.start()
    time.sleep(0.5)
    lab.add_worker("w1", client=a)
    # Cut a stream after its first statistics rows, and go on from its last id.
    first = read_events(a, path, stop_after=lambda evs: sum(e["event"] == "summary" for e in evs) >= 3)
    rest = read_events(a, path, last_id=first[-1]["id"])
    t.join(180)
    assert not t.is_alive()
    lab.wait_state(a, job_id)
    check_job_stream(whole, job_id)
    check_job_stream(first + rest, job_id)

    def of(events, kind):   # each source in its own order (within a poll the sources are not ordered)
        return [json.dumps(e["data"], sort_keys=True) for e in events if e["event"] == kind]
    for kind in ("state", "summary", "end"):
        assert of(first + rest, kind) == of(whole, kind), kind
    # After the end, from the beginning: the same history; from the last id: only the end.
    again = read_events(a, path)
    for kind in ("state", "summary", "end"):
        assert of(again, kind) == of(whole, kind), kind
    tail = read_events(a, path, last_id=whole[-2]["id"])
    assert [e["event"] for e in tail] == ["end"]
    summary = a.get(f"/v1/jobs/{job_id}").json()["summary"]
    last_row = [e for e in whole if e["event"] == "summary"][-1]["data"]
    assert last_row["values"]["kinetic_energy"] == summary["kinetic_energy"]
    r = a.get(path, headers={"Last-Event-ID": "s.1.0.x"})
    assert r.status_code == 400 and r.headers["content-type"] == "application/problem+json"
    assert lab.bob.get(path).status_code == 404


def test_study_events_members_and_their_summaries(lab):
    a = lab.alice
    r = a.post("/v1/studies", json={"name": "ev", "base": TINY_JOB,
                                    "axes": [{"field": "material.friction", "values": [0.0, 0.3]}]})
    assert r.status_code == 201, r.text
    sid, members = r.json()["id"], [m["id"] for m in r.json()["members"]]
    path = f"/v1/studies/{sid}/events"
    whole: list = []
    t = threading.Thread(target=lambda: whole.extend(read_events(a, path)), daemon=True)
    t.start()
    lab.add_worker("w1", client=a)
    t.join(180)
    assert not t.is_alive()
    assert whole[-1]["event"] == "end" and whole[-1]["data"] == {"study_id": sid, "state": "finished"}
    for m in members:
        assert [e["data"]["state"] for e in whole if e["event"] == "state" and e["data"]["job_id"] == m] \
            == ["running", "finished"]
        summaries = [e["data"] for e in whole if e["event"] == "summary" and e["data"]["job_id"] == m]
        assert len(summaries) == 1
        assert summaries[0]["values"]["kinetic_energy"] == a.get(f"/v1/jobs/{m}").json()["summary"]["kinetic_energy"]
    study = [e["data"] for e in whole if e["event"] == "study"]
    assert study[-1]["progress"] == 1.0 and study[-1]["counts"]["finished"] == 2
    # A resume just after a member's finish (before its summary) gets that summary, once.
    fin = next(i for i, e in enumerate(whole) if e["event"] == "state" and e["data"]["state"] == "finished")
    rest = read_events(a, path, last_id=whole[fin]["id"])
    assert rest[0]["event"] == "summary" and rest[0]["data"] == whole[fin + 1]["data"]
    assert [e["data"] for e in rest if e["event"] == "state"] == \
        [e["data"] for e in whole[fin + 1:] if e["event"] == "state"]


def _targets(pid: int) -> set:
    out = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            out.add(f"{fd} {os.readlink(f'/proc/{pid}/fd/{fd}')}")
        except OSError:
            pass
    return out


def _counts(pid: int) -> tuple[int, int]:
    """(threads, descriptors) of the service, leaving out two kinds that are no stream's: the
    database's files (its connection pool keeps up to pool_size SQLite connections open for
    reuse, whoever used them last) and Zenoh's shared-memory segments (/dev/shm/*.zenoh, which
    the fabric session maps as the engine's traffic needs them)."""
    fds = 0
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        target = target.split(" (deleted)")[0]
        fds += not (target.endswith(("frazil.db", "frazil.db-wal", "frazil.db-shm"))
                    or (target.startswith("/dev/shm/") and target.endswith(".zenoh")))
    return len(os.listdir(f"/proc/{pid}/task")), fds


def test_fifty_followers_and_fifty_event_streams_then_nothing_left(lab):
    a = lab.alice
    lab.add_worker("w1", client=a)
    pid = lab.service.proc.pid
    warm = submit(a, TINY_JOB)                # warm the service: its pools, the recorder's first job
    lab.wait_state(a, warm)
    final_recording(lab, warm)
    time.sleep(1.0)
    before, targets = _counts(pid), _targets(pid)
    many = httpx.Client(base_url=lab.service.url, headers=dict(a.headers), timeout=60,
                        limits=httpx.Limits(max_connections=200, max_keepalive_connections=0))
    job_id = submit(a, MID_JOB)
    assert wait_for(lambda: a.get(f"/v1/jobs/{job_id}").json()["state"] == "running", 60)
    followers = [Follower(many, f"/v1/jobs/{job_id}/recording.rrd") for _ in range(50)]
    streams: list = [[] for _ in range(50)]
    errors: list = []

    def events(k):
        try:
            streams[k].extend(read_events(many, f"/v1/jobs/{job_id}/events"))
        except Exception as e:  # noqa: BLE001
            errors.append(e)
    threads = [threading.Thread(target=events, args=(k,), daemon=True) for k in range(50)]
    for t in threads:
        t.start()
    during = wait_for(lambda: (lambda n: n if n[1] >= before[1] + 80 else None)(_counts(pid)), 30)
    assert during, f"100 streams open, yet the service holds {_counts(pid)} (threads, fds), {before} before"
    lab.wait_state(a, job_id, timeout=240)
    final = final_recording(lab, job_id)
    for f in followers:
        assert f.result() == final
    for t in threads:
        t.join(120)
    assert not errors and not any(t.is_alive() for t in threads), errors
    for evs in streams:
        assert states(evs) == ["queued", "running", "finished"] and evs[-1]["event"] == "end"
    many.close()
    settled = wait_for(lambda: (lambda n: n[0] <= before[0] and n[1] <= before[1])(_counts(pid)), 30, 0.2)
    assert settled, f"after 100 streams the service holds {_counts(pid)} (threads, fds); before {before}: " \
        f"{sorted(_targets(pid) - targets)}"
