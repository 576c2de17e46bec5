"""Downloading a recording while it is written, and a recorder killed in the middle of a job
(issue: a download of recording.rrd was cut short while the recorder appended to it).

The real service, a real engine worker and `frazil-record` as its own process, all on Zenoh
over loopback; the test's own Zenoh session counts the frames the job publishes."""
from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

from svc_harness import ROOT, FrameCounter, wait_for
from test_service_e2e import MID_JOB, submit

sys.path.insert(0, str(ROOT / "viewer"))
from frazil_proto.recording_index import read_index  # noqa: E402
from frazil_viewer import readback  # noqa: E402
from frazil_proto.rrd_stream import message_boundary  # noqa: E402

RERUN = pathlib.Path(sys.executable).parent / "rerun"


@pytest.fixture
def lab(cluster):
    cluster.add_worker("w1")
    counter = FrameCounter(cluster.service.client_config("recorder"))   # a viewer
    try:
        yield cluster, counter
    finally:
        counter.close()


def verify(path: pathlib.Path) -> None:
    # A live recording is a footerless Rerun stream (viewer/frazil_viewer/rrd_file.py), which
    # rerun 0.46 verifies with --check-footers=false; `download` checks whole messages.
    r = subprocess.run([str(RERUN), "rrd", "verify", "--check-footers=false", str(path)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, f"{path.name}: {r.stderr[-2000:]}"


def frame_steps(path: pathlib.Path) -> list:
    return [int(s) for s in readback.summarize(path, with_series=False).frame_steps]


def download(c, job_id: str):
    r = c.get(f"/v1/jobs/{job_id}/recording.rrd")   # httpx raises if fewer bytes come than announced
    assert r.status_code == 200, r.text
    assert int(r.headers["content-length"]) == len(r.content)
    # The committed prefix: whole Rerun messages to the last byte, never a half message
    # (rerun reads a torn file up to its last whole message without complaint).
    assert message_boundary(r.content) == (len(r.content), False), f"{len(r.content)} bytes: not whole messages"
    return r.content, r.headers["x-frazil-recording-final"] == "true"


def committed(rrd: pathlib.Path) -> int:
    index = read_index(rrd) if rrd.is_file() else None
    return index.length if index is not None else 0


def wait_frames(cluster, c, job_id: str, path: pathlib.Path, n: int) -> bytes:
    """Downloads until the recording holds n frames; returns that download (kept at path)."""
    rrd = cluster.data / "jobs" / job_id / "recording.rrd"

    def enough():
        if committed(rrd) == 0:
            return False
        data, _ = download(c, job_id)
        path.write_bytes(data)
        return len(frame_steps(path)) >= n and data
    data = wait_for(enough, 60)
    assert data, cluster.logs()
    return data


def recorder_dropped(recorder, job_id: str) -> int:
    """The frames of job_id the recorder says it dropped (its close line)."""
    import re
    m = re.findall(rf"job {re.escape(job_id)}: closed .*; ([0-9]+) frames dropped while behind", recorder.log.read_text())
    assert m, f"no close line for {job_id}:\n{recorder.log.read_text()[-2000:]}"
    return int(m[-1])


def wait_final(cluster, c, job_id: str) -> dict:
    cluster.wait_state(c, job_id)
    ok = wait_for(lambda: (c.get(f"/v1/jobs/{job_id}").json().get("recording") or {}).get("final"), 60)
    assert ok, cluster.logs()
    return c.get(f"/v1/jobs/{job_id}").json()["recording"]


def test_twenty_downloads_while_frames_arrive_are_each_complete_and_valid(lab, tmp_path):
    cluster, counter = lab
    cluster.add_recorder()
    c = cluster.client()
    job_id = submit(c, MID_JOB)
    wait_frames(cluster, c, job_id, tmp_path / "first.rrd", 1)
    assert c.get(f"/v1/jobs/{job_id}").json()["state"] == "running"

    got = [download(c, job_id) for _ in range(20)]       # back to back, as fast as it goes

    growing = [data for data, final in got if not final]
    assert len(growing) >= 10, "the job ended before the downloads: the test proves nothing"
    for k, (data, _) in enumerate(got):
        path = tmp_path / f"download-{k:02d}.rrd"
        path.write_bytes(data)
        verify(path)
        if k:
            # Each download is the recording as it then was: the one before is its prefix.
            assert data.startswith(got[k - 1][0])
    first_steps = frame_steps(tmp_path / "download-00.rrd")
    assert first_steps, "the first download holds no frame"

    info = wait_final(cluster, c, job_id)
    data, final = download(c, job_id)
    assert final and len(data) == info["bytes"] and data.startswith(got[-1][0])
    path = tmp_path / "final.rrd"
    path.write_bytes(data)
    verify(path)
    published = counter.of(job_id)
    assert len(published) >= 10, published
    steps = frame_steps(path)
    # Every frame published is in the recording, or the recorder says it dropped it: frames
    # are display data, dropped when the recorder falls behind (a loaded machine), never
    # lost silently.
    missing = published - set(steps)
    dropped = recorder_dropped(cluster.recorders[0], job_id)
    assert len(missing) <= dropped, f"frames published but not recorded: {sorted(missing)} ({dropped} dropped)"
    assert len(steps) >= 10 and set(first_steps) <= set(steps)


def test_a_recorder_killed_mid_job_keeps_its_frames_and_the_next_one_appends(lab, tmp_path):
    cluster, counter = lab
    first = cluster.add_recorder()
    c = cluster.client()
    job_id = submit(c, MID_JOB)
    rrd = cluster.data / "jobs" / job_id / "recording.rrd"
    before = wait_frames(cluster, c, job_id, tmp_path / "before.rrd", 3)
    assert c.get(f"/v1/jobs/{job_id}").json()["state"] == "running", "the job ended before the kill"
    first.kill()                                          # SIGKILL, in the middle of the job
    kept = read_index(rrd)
    assert not kept.final and kept.segments == 1
    before_steps = frame_steps(tmp_path / "before.rrd")

    cluster.add_recorder()
    info = wait_final(cluster, c, job_id)
    data, final = download(c, job_id)
    assert final and len(data) == info["bytes"]
    assert data.startswith(before), "bytes a reader had seen before the kill were rewritten"
    path = tmp_path / "after.rrd"
    path.write_bytes(data)
    verify(path)
    steps = frame_steps(path)
    assert set(before_steps) <= set(steps)
    assert max(steps) > max(before_steps), "the restarted recorder added no frame"
    assert read_index(rrd).segments == 2
    s = readback.summarize(path, with_series=False)
    assert s.recording_id == job_id                     # one recording, two segments
    published_after = {st for st in counter.of(job_id) if st > max(before_steps)}
    assert published_after and max(published_after) in steps
