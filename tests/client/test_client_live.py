"""The client's live side (issue 28) against a real service, a real engine worker and a real
recorder: `frazil view` and `frazil watch --view` pipe the live recording into the viewer's
command, `Job.events()` / `Job.wait()` / `frazil watch` follow the service's events and poll
only where a relay in between refuses them, and a connection cut inside an event is resumed
with Last-Event-ID, repeating nothing and losing nothing."""
from __future__ import annotations

import json
import pathlib
import shlex
import subprocess
import sys
import time

import pytest

from client_relay import Relay
from frazil_client.progress import MEMBER_READ_S
from svc_harness import TINY_JOB, wait_for

RERUN = pathlib.Path(sys.executable).parent / "rerun"
# Long enough to be running while a view joins and while a poller would read it many times.
SHORT_JOB = {**TINY_JOB, "name": "short", "time": {"duration": 0.1}}
# Each test here watches a run as it happens: they submit with rerun, so that the service does
# not answer with the same job finished earlier in this module (issue 29, dedup).


@pytest.fixture(scope="module")
def recorded(lab):
    lab.cluster.add_recorder()
    return lab


def saver(path: pathlib.Path) -> str:
    """A viewer command that keeps what it reads on stdin (FRAZIL_RERUN)."""
    return f"sh -c {shlex.quote('cat > ' + shlex.quote(str(path)))}"


def final_recording(lab, job_id: str) -> bytes:
    with lab.client() as c:
        assert wait_for(lambda: (rec := c.job(job_id).info.recording) is not None and rec.final, 60), \
            f"{job_id}: no final recording\n{lab.cluster.logs()}"
    return (lab.cluster.data / "jobs" / job_id / "recording.rrd").read_bytes()


def verify(path: pathlib.Path) -> None:
    r = subprocess.run([str(RERUN), "rrd", "verify", "--check-footers=false", str(path)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def submit(lab, doc: dict) -> str:
    with lab.client() as c:
        return c.submit(doc, rerun=True).id


def test_view_pipes_the_live_recording_into_the_viewer(recorded, tmp_path):
    """Joined as the job is submitted (before it runs), `frazil view` ends once the recording
    is final, having given the viewer's stdin the final recording.rrd byte for byte."""
    lab = recorded
    assert RERUN.is_file(), f"{RERUN}: the viewer package (rerun-sdk) is needed"
    job_id = submit(lab, SHORT_JOB)
    got = tmp_path / "view.rrd"
    r = lab.frazil("view", job_id, env=lab.env(FRAZIL_RERUN=saver(got)))
    assert r.returncode == 0, r.stdout + r.stderr
    final = final_recording(lab, job_id)
    assert len(final) > 1000 and got.read_bytes() == final
    verify(got)
    # Another user's job is a 404, said as such, and no viewer is started.
    other = lab.cluster.add_user("bob")
    r = lab.frazil("view", job_id, env=lab.env(FRAZIL_TOKEN=other, FRAZIL_RERUN=saver(tmp_path / "bob.rrd")))
    assert r.returncode == 2 and "frazil list" in r.stderr, r.stdout + r.stderr
    assert not (tmp_path / "bob.rrd").exists()


def test_watch_view_shows_the_bar_and_the_viewer(recorded, tmp_path):
    lab = recorded
    job_id = submit(lab, SHORT_JOB)
    got = tmp_path / "watch.rrd"
    r = lab.frazil("watch", job_id, "--view", env=lab.env(FRAZIL_RERUN=saver(got)))
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"{job_id} finished" in r.stdout and "100%" in r.stderr, r.stdout + r.stderr
    assert got.read_bytes() == final_recording(lab, job_id)


def test_view_of_a_study_is_every_member_in_one_stream(recorded, tmp_path):
    """One Rerun stream: one stream header (12 bytes), then every member's messages."""
    lab = recorded
    with lab.client() as c:
        study = c.study(base=TINY_JOB, axes={"material.friction": [0.0, 0.3]})
    got = tmp_path / "study.rrd"
    with lab.client() as c:
        live = c.get_study(study.id).view(viewer=saver(got))
        try:
            live.wait(timeout=60, viewer=True)
        except TimeoutError:
            raise AssertionError(f"{live}: {[c.job(m.id).info.recording for m in study.members]}\n"
                                 f"{lab.cluster.logs()}") from None
    members = [final_recording(lab, m.id) for m in study.members]
    data = got.read_bytes()
    assert len(data) == sum(map(len, members)) - 12 * (len(members) - 1), (len(data), [len(m) for m in members])
    assert data[:12] == members[0][:12]
    verify(got)


def test_events_each_state_once_and_progress_to_one(recorded):
    lab = recorded
    with lab.client() as c:
        job = c.submit(SHORT_JOB, rerun=True)
        evs = list(job.events(timeout=300))
    kinds = [e["event"] for e in evs]
    assert kinds[-1] == "end" and kinds.count("end") == 1, kinds
    assert evs[-1]["data"] == {"job_id": job.id, "state": "finished"}
    states = [e["data"]["state"] for e in evs if e["event"] == "state"]
    assert states[0] == "queued" and states[-1] == "finished" and "running" in states, states
    assert len(states) == len(set(states)), states  # each change once (one attempt: no state twice)
    progress = [e["data"]["progress"] for e in evs if e["event"] == "progress"]
    assert progress and progress[-1] == 1.0, progress
    assert all(e["id"] for e in evs)  # each resumable (the service's ids are cursors: not unique)
    assert any(e["event"] == "summary" for e in evs), kinds


def test_a_cut_connection_resumes_with_last_event_id(recorded):
    """The relay cuts the first event stream one byte before the end of its fourth event
    (that event's id has arrived, its blank line not): the client reconnects with the id of
    the third, and gets each event once: the same states and statistics rows as a stream
    read whole."""
    lab = recorded
    relay = Relay(lab.url, cut_events_after=3)
    try:
        with lab.client() as c:
            job_id = c.submit(SHORT_JOB, rerun=True).id
        from frazil_client import Client
        with Client(relay.url, lab.token) as c:
            evs = list(c.job(job_id).events(timeout=300))
        asked = relay.headers_of("GET", f"/v1/jobs/{job_id}/events")
        assert relay.cuts == 1 and len(asked) == 2, asked
        assert "last-event-id" not in asked[0] and asked[1]["last-event-id"] == evs[2]["id"], (asked, evs[:4])
        with lab.client() as c:
            whole = list(c.job(job_id).events(timeout=60))
    finally:
        relay.close()

    def lasting(es):  # state changes and statistics rows: every one once, whenever read
        return [(e["event"], json.dumps(e["data"], sort_keys=True)) for e in es if e["event"] in ("state", "summary")]
    assert lasting(evs) == lasting(whole) and len(lasting(evs)) > 3
    assert evs[-1]["event"] == "end" and [e["event"] for e in evs].count("end") == 1


def test_wait_and_watch_follow_events_and_poll_only_where_refused(recorded, tmp_path):
    """Through a relay that passes events, Job.wait() and `frazil submit --watch` read the job
    once at the end however small --poll is; through one that refuses them (404, as a service
    without the route), they poll and still end."""
    lab = recorded
    short = tmp_path / "short.json"
    short.write_text(json.dumps(SHORT_JOB))
    relay = Relay(lab.url)
    refusing = Relay(lab.url, refuse_events=True)
    try:
        from frazil_client import Client
        with Client(relay.url, lab.token) as c:
            job = c.submit(SHORT_JOB, rerun=True)
            assert job.wait(poll=0.05, timeout=300) is job and job.state == "finished"
        path = f"/v1/jobs/{job.id}"
        assert relay.count("GET", path + "/events") == 1 and relay.count("GET", path) == 1, relay.paths()

        r = lab.frazil("submit", short, "--rerun", "--watch", "--poll", "0.05", env=lab.env(FRAZIL_URL=relay.url))
        job_id = r.stdout.split()[0]
        assert r.returncode == 0 and f"{job_id} finished" in r.stdout and "100%" in r.stderr, r.stdout + r.stderr
        path = f"/v1/jobs/{job_id}"
        assert relay.count("GET", path + "/events") == 1 and relay.count("GET", path) == 1, relay.paths()

        r = lab.frazil("submit", short, "--rerun", "--watch", "--poll", "0.05", env=lab.env(FRAZIL_URL=refusing.url))
        job_id = r.stdout.split()[0]
        assert r.returncode == 0 and f"{job_id} finished" in r.stdout and "100%" in r.stderr, r.stdout + r.stderr
        path = f"/v1/jobs/{job_id}"
        assert refusing.count("GET", path + "/events") == 1 and refusing.count("GET", path) > 3, refusing.paths()

        with Client(refusing.url, lab.token) as c:
            job = c.submit(SHORT_JOB, rerun=True)
            assert job.wait(poll=0.05, timeout=300).state == "finished"
            study = c.study(base=TINY_JOB, axes={"material.friction": [0.0, 0.3]}, rerun=True)
            assert study.wait(poll=0.05, timeout=300).state == "finished"
        assert refusing.count("GET", f"/v1/studies/{study.id}/events") == 1
        assert refusing.count("GET", f"/v1/studies/{study.id}") > 1
    finally:
        relay.close()
        refusing.close()


def test_study_wait_follows_the_study_events(recorded):
    lab = recorded
    relay = Relay(lab.url)
    try:
        from frazil_client import Client
        with Client(relay.url, lab.token) as c:
            study = c.study(base=TINY_JOB, axes={"material.friction": [0.0, 0.3]}, rerun=True)
            t0 = time.monotonic()
            assert study.wait(progress=True, poll=0.05, timeout=300) is study
            took = time.monotonic() - t0
            assert study.state == "finished" and {m.state.value for m in study.members} == {"finished"}
        assert relay.count("GET", f"/v1/studies/{study.id}/events") == 1
        # The end's one read, and the member bars' (their progress and ETA, issue 29) at most
        # once a second while a member runs: never a poll every 0.05 s.
        reads = relay.count("GET", f"/v1/studies/{study.id}")
        assert 1 <= reads <= 2 + took / MEMBER_READ_S, (reads, took, relay.paths())
    finally:
        relay.close()
