"""Following a recording over REST (issue 28): `GET /v1/jobs/{id}/recording.rrd?follow=true`
and a study's recordings as one stream, against the real service, a real engine worker and
`frazil-record` as its own process, all over the closed fabric; and the limits every
stream shares (the per-user cap, Range with follow, a reader too slow to take its chunks)."""
from __future__ import annotations

import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import threading
import time

import httpx
import pytest

from svc_harness import ROOT, TINY_JOB, Cluster, wait_for
from test_service_e2e import MID_JOB, submit

sys.path.insert(0, str(ROOT / "viewer"))
from frazil_proto.recording_index import read_index  # noqa: E402
from frazil_viewer import readback  # noqa: E402

RERUN = pathlib.Path(sys.executable).parent / "rerun"
HEADER = 12            # a Rerun stream header (frazil_proto/rrd_stream.py)


def cluster_with(tmp_path, **env) -> Cluster:
    c = Cluster(tmp_path, True, {f"FRAZIL_{k.upper()}": str(v) for k, v in env.items()})
    return c.start()


@pytest.fixture
def lab(tmp_path, real_worker):
    """Alice and Bob, a recorder; the worker is the test's to add (a follower may join first)."""
    assert real_worker
    c = cluster_with(tmp_path, max_streams_per_user=128)
    try:
        ta, tb = c.add_user("alice"), c.add_user("bob")
        c.alice, c.bob = c.client(ta), c.client(tb)
        c.add_recorder()
        yield c
    finally:
        c.close()


class Follower(threading.Thread):
    """Reads a followed stream to its end, as `frazil view` would."""

    def __init__(self, client: httpx.Client, path: str, follow: bool = True):
        super().__init__(daemon=True)
        self.client, self.path, self.follow = client, path, follow
        self.data = bytearray()
        self.status = self.headers = self.error = None
        self.first_byte_at = None
        self.start()

    def run(self):
        try:
            params = {"follow": "true"} if self.follow else {}
            with self.client.stream("GET", self.path, params=params, timeout=httpx.Timeout(180, connect=20)) as r:
                self.status, self.headers = r.status_code, r.headers
                for chunk in r.iter_raw():
                    if self.first_byte_at is None:
                        self.first_byte_at = time.monotonic()
                    self.data += chunk
        except Exception as e:  # noqa: BLE001 - the test reads it
            self.error = e

    def result(self, timeout=180) -> bytes:
        self.join(timeout)
        assert not self.is_alive(), f"{self.path}: the follow did not end"
        assert self.error is None, f"{self.path}: {self.error!r}"
        assert self.status == 200, (self.status, bytes(self.data[:500]))
        assert self.headers["x-frazil-follow"] == "true"
        assert self.headers["transfer-encoding"] == "chunked" and "content-length" not in self.headers
        assert self.headers["content-type"] == "application/octet-stream"
        return bytes(self.data)


def final_recording(cluster, job_id: str, timeout=60) -> bytes:
    path = cluster.data / "jobs" / job_id / "recording.rrd"
    assert wait_for(lambda: (lambda i: i is not None and i.final)(read_index(path) if path.exists() else None),
                    timeout), f"{path}: never final\n{cluster.logs()}"
    return path.read_bytes()[:read_index(path).length]


def verify(path: pathlib.Path) -> None:
    # Footerless, as live recordings are (rrd_file.py): rerun 0.46 verifies them so.
    r = subprocess.run([str(RERUN), "rrd", "verify", "--check-footers=false", str(path)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, f"{path.name}: {r.stderr[-2000:]}"


def messages(data: bytes) -> list[bytes]:
    """The whole messages after the stream header; asserts the bytes are exactly that."""
    assert data[:4] == b"RRF2"
    out, pos = [], HEADER
    while pos < len(data):
        kind, n = int.from_bytes(data[pos:pos + 8], "little"), int.from_bytes(data[pos + 8:pos + 16], "little")
        assert kind in (1, 2, 3) and pos + 16 + n <= len(data), f"not a whole message at byte {pos}"
        out.append(data[pos:pos + 16 + n])
        pos += 16 + n
    return out


def test_three_followers_get_the_final_recording(lab, tmp_path):
    """Before the job starts, at half time and after its end: the same bytes as the final
    recording.rrd, which rerun verifies and reads back; Bob reaches none of it."""
    a, b = lab.alice, lab.bob
    job_id = submit(a, MID_JOB)            # no worker yet: queued, no recording
    path = f"/v1/jobs/{job_id}/recording.rrd"
    early = Follower(a, path)
    time.sleep(1.0)
    assert early.is_alive() and not early.data          # waits for the recording to exist
    lab.add_worker("w1", client=a)
    assert wait_for(lambda: a.get(f"/v1/jobs/{job_id}").json()["progress"] >= 0.5, 120), lab.logs()
    assert a.get(f"/v1/jobs/{job_id}").json()["state"] == "running"
    half = Follower(a, path)
    for route in (path + "?follow=true", f"/v1/jobs/{job_id}/events"):
        r = b.get(route, timeout=10)
        assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json", route
    lab.wait_state(a, job_id, timeout=180)
    final = final_recording(lab, job_id)
    late = Follower(a, path)
    got = [f.result() for f in (early, half, late)]
    assert early.first_byte_at < half.first_byte_at
    for name, data in zip(("before the start", "at half time", "after the end"), got):
        assert data == final, f"{name}: {len(data)} bytes, the final recording {len(final)}"
    out = tmp_path / "followed.rrd"
    out.write_bytes(got[0])
    verify(out)
    s = readback.summarize(out, with_series=False)
    assert len(s.frame_steps) >= 2 and s.recording_id, s
    assert b.get(path, params={"follow": "true"}).status_code == 404


def test_a_follower_reads_on_into_the_segment_of_a_resumed_job(lab, tmp_path):
    """The worker SIGKILLed mid-run, the job resumed on another one and recorded by a new
    recorder as a second segment: one follow from before the kill gets all of it."""
    a = lab.alice
    lab.add_worker("w1", client=a)
    job_id = submit(a, MID_JOB)
    rec = lab.data / "jobs" / job_id / "recording.rrd"
    ck = lab.data / "jobs" / job_id / "checkpoint.h5"
    assert wait_for(lambda: a.get(f"/v1/jobs/{job_id}").json()["state"] == "running" and ck.is_file()
                    and rec.exists() and (lambda i: i is not None and i.length > 0)(read_index(rec)), 60), lab.logs()
    follower = Follower(a, f"/v1/jobs/{job_id}/recording.rrd")
    time.sleep(0.5)
    lab.workers["w1"].kill(signal.SIGKILL)
    assert wait_for(lambda: a.get(f"/v1/jobs/{job_id}").json()["state"] == "queued", 30)
    # The recorder goes too, so that the resumed run is a new segment of the same file (a
    # recorder that lives on keeps the file open and just goes on writing it).
    lab.recorders[0].kill(signal.SIGKILL)
    first_segment = read_index(rec).length
    lab.add_recorder()
    lab.add_worker("w2", client=a)
    j = lab.wait_state(a, job_id, timeout=180)
    assert j["engine_id"] == "w2" and j["attempt"] == 2
    final = final_recording(lab, job_id)
    assert read_index(rec).segments >= 2 and len(final) > first_segment
    data = follower.result()
    assert data == final, f"followed {len(data)} bytes, final {len(final)}, first segment {first_segment}"
    out = tmp_path / "resumed.rrd"
    out.write_bytes(data)
    verify(out)


def test_a_study_is_one_stream_of_its_members_recordings(lab, tmp_path):
    a, b = lab.alice, lab.bob
    r = a.post("/v1/studies", json={"name": "live", "base": TINY_JOB,
                                    "axes": [{"field": "material.friction", "values": [0.0, 0.3]}]})
    assert r.status_code == 201, r.text
    study = r.json()
    members = [m["id"] for m in study["members"]]
    path = f"/v1/studies/{study['id']}/recording.rrd"
    follower = Follower(a, path)
    for route in (path, path + "?follow=true", f"/v1/studies/{study['id']}/events"):
        assert b.get(route, timeout=10).status_code == 404, route
    lab.add_worker("w1", client=a)
    for m in members:
        lab.wait_state(a, m, timeout=120)
    finals = {m: final_recording(lab, m) for m in members}
    data = follower.result()
    assert data[:HEADER] == finals[members[0]][:HEADER]
    got = messages(data)
    want = [msg for m in members for msg in messages(finals[m])]
    assert sorted(got) == sorted(want) and len(got) == len(want)
    # Each member's messages in its own order: the stream interleaves whole messages only.
    for m in members:
        own = set(messages(finals[m]))
        assert [x for x in got if x in own] == messages(finals[m])
    snap = a.get(path)
    assert snap.status_code == 200 and snap.headers["x-frazil-follow"] == "false"
    assert snap.content == finals[members[0]] + b"".join(finals[m][HEADER:] for m in members[1:])
    out = tmp_path / "study.rrd"
    out.write_bytes(data)
    verify(out)
    import warnings

    from rerun.chunk import RrdReader
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")   # footerless, as every live recording
        ids = {s.recording_id for s in RrdReader(str(out)).recordings()}
    assert ids == {readback.load(lab.data / "jobs" / m / "recording.rrd").recording_id for m in members}
    assert len(ids) == 2


@pytest.fixture
def capped(tmp_path, real_worker):
    """A cap of two streams and a send timeout of 1 s; no worker (jobs stay queued)."""
    assert real_worker
    c = cluster_with(tmp_path, max_streams_per_user=2, stream_send_timeout_s=1)
    try:
        c.alice = c.client(c.add_user("alice"))
        yield c
    finally:
        c.close()


def open_events(client: httpx.Client, job_id: str):
    cm = client.stream("GET", f"/v1/jobs/{job_id}/events", timeout=httpx.Timeout(30, connect=10))
    r = cm.__enter__()
    return cm, r


def test_the_stream_cap_range_and_a_slot_freed_at_once(capped):
    a = capped.alice
    job_id = submit(a, TINY_JOB)
    r = a.get(f"/v1/jobs/{job_id}/recording.rrd", params={"follow": "true"}, headers={"Range": "bytes=0-99"})
    assert r.status_code == 400 and r.headers["content-type"] == "application/problem+json"
    assert "Range" in r.json()["detail"] and "follow" in r.json()["detail"]
    held = [open_events(a, job_id), open_events(a, job_id)]
    assert all(r.status_code == 200 for _, r in held)
    for route in (f"/v1/jobs/{job_id}/events", f"/v1/jobs/{job_id}/recording.rrd?follow=true"):
        r = a.get(route, timeout=10)
        assert r.status_code == 429 and r.headers["content-type"] == "application/problem+json", route
        assert "max_streams_per_user = 2" in r.json()["detail"]
    cm, _ = held.pop()
    cm.__exit__(None, None, None)                      # a disconnect
    again = wait_for(lambda: (lambda x: x if x[1].status_code == 200 else x[0].__exit__(None, None, None))(
        open_events(a, job_id)), 2.0, 0.05)
    assert again, "the slot of a closed stream was not freed"
    for cm, _ in (*held, again):
        cm.__exit__(None, None, None)


def test_a_reader_too_slow_is_cut_off_and_frees_its_slot(capped):
    """A reader that takes nothing is cut off after stream_send_timeout_s, its stream
    truncated (no final chunk), and its slot comes back; the service buffered none of it."""
    a = capped.alice
    job_id = submit(a, TINY_JOB)
    d = capped.data / "jobs" / job_id
    d.mkdir(parents=True, exist_ok=True)
    # A final recording larger than every buffer on the way (socket buffers up to 4 MB each).
    msg = (2).to_bytes(8, "little") + (1 << 20).to_bytes(8, "little") + os.urandom(1 << 20)
    (d / "recording.rrd").write_bytes(b"RRF2" + bytes(8) + msg * 48)
    (d / "recording.json").write_text(json.dumps({"format": "frazil-recording-index", "version": 1,
                                                  "length": 12 + len(msg) * 48, "final": True, "segments": 1}))
    token = a.headers["authorization"]
    host, port = capped.service.url.rsplit("/", 1)[1].split(":")
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect((host, int(port)))
    s.sendall(f"GET /v1/jobs/{job_id}/recording.rrd?follow=true HTTP/1.1\r\nHost: x\r\n"
              f"Authorization: {token}\r\n\r\n".encode())
    time.sleep(0.5)
    rss = lambda: int(open(f"/proc/{capped.service.proc.pid}/status").read().split("VmRSS:")[1].split()[0])  # noqa: E731
    before = rss()
    assert wait_for(lambda: "cut off" in capped.service.log.read_text(), 20), capped.service.log.read_text()[-3000:]
    assert rss() - before < 32 << 10, "the service buffered a slow reader's stream"     # kB: far less than 48 MB
    # Both slots free again: the cut-off stream's included.
    held = [open_events(a, job_id), open_events(a, job_id)]
    assert [r.status_code for _, r in held] == [200, 200]
    for cm, _ in held:
        cm.__exit__(None, None, None)
    s.settimeout(5)
    got = b""
    try:
        while True:
            part = s.recv(1 << 20)
            if not part:
                break
            got += part
    except (socket.timeout, ConnectionError):
        pass
    s.close()
    assert b"200 OK" in got[:200] and len(got) < 12 + len(msg) * 48, "the slow reader got it all"
