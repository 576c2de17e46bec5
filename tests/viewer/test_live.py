"""`frazil-record` recording live over real Zenoh sessions on 127.0.0.1.

The recorder runs as its own process (the console script). Most tests feed it with
replay_engine.ReplayEngine, which replays a real result.h5 on the v1 keys; the last test
records the real worker (`frazil-engine serve`) and is skipped while the engine has no
`serve` command.
"""
from __future__ import annotations

import json
import pathlib
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
import zenoh

from viewer_support import (TINY_JOB, check_recording, engine_bin, expected_from_result, free_port,
                            record_cmd, rerun_cli, subprocess_env)
from replay_engine import ReplayEngine, Result, config_json5, peer_config, vouch_for

from frazil_proto import codec, keys
from frazil_proto.recording_index import read_index
from frazil_viewer import layout, readback


class Recorder:
    """frazil-record as a subprocess; its stderr is collected line by line."""

    def __init__(self, endpoint: str, data: pathlib.Path, *args: str):
        self.cfg = data.parent / f"zenoh-{free_port()}.json5"
        self.cfg.write_text(config_json5(endpoint))
        self.proc = subprocess.Popen(record_cmd() + ["--zenoh", str(self.cfg), *args, "--data", str(data)],
                                     stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                                     env=subprocess_env())
        self.lines: list = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, text: str, timeout: float = 30.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in list(self.lines):
                if text in line:
                    return line
            if self.proc.poll() is not None:
                self._reader.join(2)
                break
            time.sleep(0.02)
        raise AssertionError(f"no line with {text!r} from frazil-record (rc {self.proc.poll()}):\n"
                             + "\n".join(self.lines))

    def wait(self, timeout: float = 60.0) -> int:
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise AssertionError("frazil-record did not exit:\n" + "\n".join(self.lines))
        self._reader.join(5)
        return rc

    def terminate(self, timeout: float = 60.0) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.wait(timeout)

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@pytest.fixture
def net(tmp_path):
    """A listening peer session (the 'engine side') and the data dir."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    session = zenoh.open(peer_config(listen=endpoint))
    data = tmp_path / "data"
    data.mkdir()
    yield session, endpoint, data
    session.close()


@pytest.fixture
def recorders():
    started = []
    yield started
    for r in started:
        r.kill()


def test_live_recording_equals_result(tiny_result, net, recorders):
    session, endpoint, data = net
    job_id = "live-0001"
    rec = Recorder(endpoint, data, "--job", job_id, "--exit-when-done")
    recorders.append(rec)
    engine = ReplayEngine(session, job_id, Result(tiny_result), data)
    assert engine.wait_for_subscribers(), "the recorder's subscriptions never arrived"
    engine.run_all()
    assert rec.wait() == 0, "\n".join(rec.lines)
    rrd = data / "jobs" / job_id / "recording.rrd"
    s = check_recording(rrd, tiny_result, recording_id=job_id)
    assert len(s.frame_times) == 5
    texts = readback.read_texts(rrd)
    assert texts[0].startswith("running") and texts[-1] == "finished", texts
    assert not [line for line in rec.lines if "skipped a message" in line]
    engine.close()


def test_joining_mid_run_asks_for_radii_and_never_for_the_latest_frame(tiny_result, net, recorders):
    """A recorder that joins mid-run draws from the next frame on, asking for radii with
    SendRadii; it never queries latest_frame (issue 27, finding 7: whoever serves that key
    would learn every job id the recorder asks about)."""
    session, endpoint, data = net
    job_id = "late-0001"
    result = Result(tiny_result)
    engine = ReplayEngine(session, job_id, result, data)
    engine.status(codec.JobState.Running)
    events = result.events()
    third = [i for i, e in enumerate(events) if e[0] == "frame"][2]
    engine.play(0, third + 1, pause_s=0)         # 3 frames gone before the recorder exists
    rec = Recorder(endpoint, data, "--job", job_id, "--exit-when-done")
    recorders.append(rec)
    assert engine.wait_for_subscribers()
    rec.wait_line("subscribed to")
    engine.status(codec.JobState.Running, 0.5)   # the recorder's first message: it opens the job
    rec.wait_line(f"job {job_id}: recording to")
    engine.play(third + 1, pause_s=0.3)          # slow enough for SendRadii to arrive in between
    engine.status(codec.JobState.Finished, 1.0)
    assert rec.wait() == 0, "\n".join(rec.lines)
    assert engine.latest_queries == 0
    assert any(c.command == codec.ControlCommand.SendRadii for c in engine.controls)

    rrd = data / "jobs" / job_id / "recording.rrd"
    _, snaps, _ = expected_from_result(tiny_result)
    frames = readback.read_frames(rrd)
    # The frames after the join came live; the three before it were filled in from the
    # result before the recording was made final (issue 28).
    assert sorted(f[1] for f in frames) == [s[1] for s in snaps]
    by_step = {f[1]: f[2] for f in frames}
    for _, step, pos_exp in snaps:
        np.testing.assert_array_equal(by_step[step], pos_exp)
    idx = read_index(rrd)
    assert idx.final and idx.complete is True and idx.filled == 3 and idx.dropped == 0, idx
    assert sorted(engine.announcer.snapshot_queries) == [s[1] for s in snaps[:3]]
    assert readback.read_component(rrd, layout.PARTICLES, "Radius", static=False)
    # Series from the join on: each value is the result's value at that time.
    series, _, _ = expected_from_result(tiny_result)
    got = readback.read_series(rrd)
    t, v = got["kinetic_energy"]
    assert len(t) > 0
    idx = np.searchsorted(series["time"], t)
    np.testing.assert_array_equal(v, series["kinetic_energy"][idx])
    engine.close()


def test_missing_radii_makes_the_recorder_send_send_radii(tiny_result, net, recorders):
    session, endpoint, data = net
    job_id = "noradii-0001"
    result = Result(tiny_result)
    # No latest_frame answer and the first frame long gone: the recorder sees frames
    # without radii and must ask for them.
    engine = ReplayEngine(session, job_id, result, data, serve_latest=False)
    engine.status(codec.JobState.Running)
    first = [i for i, e in enumerate(result.events()) if e[0] == "frame"][0]
    engine.play(0, first + 1, pause_s=0)
    rec = Recorder(endpoint, data, "--job", job_id, "--exit-when-done")
    recorders.append(rec)
    assert engine.wait_for_subscribers()
    rec.wait_line("subscribed to")
    engine.play(first + 1, pause_s=0.3)      # slow enough for the control to arrive in between
    engine.status(codec.JobState.Finished, 1.0)
    assert rec.wait() == 0, "\n".join(rec.lines)
    assert any(c.command == codec.ControlCommand.SendRadii and c.job_id == job_id for c in engine.controls)
    rrd = data / "jobs" / job_id / "recording.rrd"
    radii = readback.read_component(rrd, layout.PARTICLES, "Radius", static=False)
    assert radii and np.allclose(radii[0], 0.015)
    engine.close()


def test_bad_messages_are_skipped_with_one_warning_each(tiny_result, net, recorders):
    session, endpoint, data = net
    job_id = "bad-0001"
    rec = Recorder(endpoint, data, "--job", job_id, "--exit-when-done")
    recorders.append(rec)
    engine = ReplayEngine(session, job_id, Result(tiny_result), data)
    assert engine.wait_for_subscribers()
    good = codec.encode_frame(job_id, 1, 0.0, np.arange(2, dtype=np.uint32), np.zeros((2, 3)), np.zeros((2, 3)))
    bad = [
        (keys.job_frames(job_id), b"not a flatbuffer at all"),                        # garbage
        (keys.job_stats(job_id), codec.encode_status(job_id, "running")),             # wrong identifier
        (keys.job_frames(job_id), good[:20]),                                         # truncated
        (keys.job_frames(job_id), codec.encode_frame("other-job", 1, 0.0, [0], [[0, 0, 0]], [[0, 0, 0]])),
        (keys.job_status(job_id), b""),                                               # empty
    ]
    for key, payload in bad:
        session.put(key, payload)
    engine.run_all()
    assert rec.wait() == 0, "\n".join(rec.lines)
    warnings = [line for line in rec.lines if "skipped a message" in line]
    assert len(warnings) == len(bad), "\n".join(rec.lines)
    check_recording(data / "jobs" / job_id / "recording.rrd", tiny_result, recording_id=job_id)
    engine.close()


def test_all_records_many_jobs_and_sigterm_closes_cleanly(tiny_result, net, recorders):
    session, endpoint, data = net
    rec = Recorder(endpoint, data, "--all", "--linger", "0.3")
    recorders.append(rec)
    result = Result(tiny_result)
    for job_id in ("st-aaaa.01", "st-aaaa.02"):
        engine = ReplayEngine(session, job_id, result, data)
        assert engine.wait_for_subscribers()
        engine.run_all(pause_s=0)
        rec.wait_line(f"job {job_id}: closed")
        # Closed means complete: readable now, while the recorder keeps running.
        check_recording(data / "jobs" / job_id / "recording.rrd", tiny_result, recording_id=job_id)
        engine.close()
    # A third job still running when the recorder is stopped.
    engine = ReplayEngine(session, "job-running", result, data)
    assert engine.wait_for_subscribers()
    engine.status(codec.JobState.Running)
    frames_at = [i for i, e in enumerate(result.events()) if e[0] == "frame"]
    engine.play(0, frames_at[1] + 1, pause_s=0)
    rec.wait_line("job job-running: recording to")
    time.sleep(1.0)
    assert rec.terminate() == 0, "\n".join(rec.lines)
    rrd = data / "jobs" / "job-running" / "recording.rrd"
    frames = readback.read_frames(rrd)
    assert [f[1] for f in frames] == [0, 1000]
    assert readback.read_texts(rrd) == ["running"]
    assert "st-aaaa.01" in readback.summarize(data / "jobs" / "st-aaaa.01" / "recording.rrd").recording_id
    engine.close()


def test_all_records_no_job_the_service_does_not_vouch_for(tiny_result, net, recorders):
    """Security finding 7: frames for a made-up job id opened a recording. Now they open
    nothing, and a real job beside them is recorded whole."""
    session, endpoint, data = net
    rec = Recorder(endpoint, data, "--all", "--linger", "0.3")
    recorders.append(rec)
    rec.wait_line("subscribed to")
    forged = codec.encode_frame("forged-0001", 1, 0.0, np.arange(2, dtype=np.uint32), np.zeros((2, 3)),
                                np.zeros((2, 3)), radii=np.ones(2))
    session.put(keys.job_frames("forged-0001"), forged)
    session.put(keys.job_status("forged-0001"), codec.encode_status("forged-0001", codec.JobState.Running))
    rec.wait_line("job forged-0001: the service does not know it")
    engine = ReplayEngine(session, "real-0001", Result(tiny_result), data)
    assert engine.wait_for_subscribers()
    engine.run_all(pause_s=0)
    rec.wait_line("job real-0001: closed")
    check_recording(data / "jobs" / "real-0001" / "recording.rrd", tiny_result, recording_id="real-0001")
    assert not (data / "jobs" / "forged-0001").exists()
    engine.close()


def test_study_scope_records_members_only(tiny_result, net, recorders):
    session, endpoint, data = net
    rec = Recorder(endpoint, data, "--study", "st-bbbb", "--linger", "0.2")
    recorders.append(rec)
    result = Result(tiny_result)
    other = ReplayEngine(session, "st-cccc.01", result, data)
    member = ReplayEngine(session, "st-bbbb.07", result, data)
    assert member.wait_for_subscribers()
    time.sleep(0.3)
    assert not other.pub_frames.matching_status.matching
    member.run_all(pause_s=0)
    rec.wait_line("job st-bbbb.07: closed")
    assert rec.terminate() == 0
    assert (data / "jobs" / "st-bbbb.07" / "recording.rrd").is_file()
    assert not (data / "jobs" / "st-cccc.01" / "recording.rrd").exists()
    member.close()
    other.close()


def test_connect_streams_live_to_a_remote_viewer(tiny_result, net, recorders, tmp_path):
    """--connect: a `rerun --save` process stands in for the remote viewer."""
    session, endpoint, data = net
    port = free_port()
    saved = tmp_path / "viewer-side.rrd"
    viewer = subprocess.Popen(rerun_cli() + ["--bind", "127.0.0.1", "--port", str(port), "--save", str(saved)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.5)
        job_id = "conn-0001"
        rec = Recorder(endpoint, data, "--job", job_id, "--exit-when-done",
                       "--connect", f"rerun+http://127.0.0.1:{port}/proxy")
        recorders.append(rec)
        engine = ReplayEngine(session, job_id, Result(tiny_result), data)
        assert engine.wait_for_subscribers()
        engine.run_all()
        assert rec.wait() == 0, "\n".join(rec.lines)
        time.sleep(1.0)
    finally:
        viewer.send_signal(signal.SIGINT)
        try:
            viewer.wait(20)
        except subprocess.TimeoutExpired:
            viewer.kill()
    check_recording(data / "jobs" / job_id / "recording.rrd", tiny_result, recording_id=job_id)
    check_recording(saved, tiny_result, recording_id=job_id)
    engine.close()


# ----------------------------------------------------------------------------- the real worker

def has_serve(exe: pathlib.Path) -> bool:
    r = subprocess.run([str(exe), "serve", "--help"], capture_output=True, text=True)
    return r.returncode == 0


def test_records_the_real_worker(tmp_path, net, recorders):
    """The engine worker runs the tiny job pushed to it; the recording equals its result.h5."""
    exe = engine_bin()
    if not has_serve(exe):
        pytest.skip(f"{exe} has no 'serve' command yet (the worker)")
    session, endpoint, data = net
    cfg = tmp_path / "worker.json5"
    cfg.write_text(config_json5(endpoint, role="engine"))
    engine_id = "viewer-test-worker"
    token_seen = threading.Event()
    liveliness = session.liveliness().declare_subscriber(keys.engine(engine_id), lambda s: token_seen.set())
    worker = subprocess.Popen([str(exe), "serve", "--zenoh", str(cfg), "--data", str(data), "--engine-id", engine_id,
                               "--frame-interval", str(TINY_JOB["output"]["snapshot_interval"])],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert token_seen.wait(30), "the worker never declared its liveliness token"
        job_id = "worker-0001"
        token = "a1" * 16
        jdir = data / "jobs" / job_id
        # The stand-in service knows the document as the worker ran it (the job.json the
        # worker writes); the recorder itself reads nothing of DATA but its recordings.
        announcer = vouch_for(session, job_id, 48, token, engine_id,   # TINY_JOB's 4 x 4 x 3 grid
                              result=jdir / "result.h5",
                              document=lambda: json.loads((jdir / "job.json").read_text())
                              if (jdir / "job.json").is_file() else None)
        rec = Recorder(endpoint, data, "--job", job_id, "--exit-when-done")
        recorders.append(rec)
        rec.wait_line("subscribed to")
        time.sleep(0.5)
        envelope = {"schema_version": 1, "job_id": job_id, "job": TINY_JOB, "token": token}
        session.put(keys.engine_jobs(engine_id), json.dumps(envelope).encode(), **keys.put_qos(keys.engine_jobs(engine_id)))
        assert rec.wait(120) == 0, "\n".join(rec.lines)
    finally:
        worker.send_signal(signal.SIGTERM)
        try:
            worker.wait(30)
        except subprocess.TimeoutExpired:
            worker.kill()
        liveliness.undeclare()
        announcer.undeclare()
    result = data / "jobs" / job_id / "result.h5"
    assert result.is_file()
    rrd = data / "jobs" / job_id / "recording.rrd"
    series, snaps, _ = expected_from_result(result)
    s = readback.summarize(rrd)
    assert s.recording_id == job_id
    # The job document came over the fabric (the stand-in service's `document` queryable).
    assert {layout.JOB, layout.COR_PROFILE, layout.DOMAIN} <= s.static_entities
    assert announcer.document_queries >= 1
    for n, (t, v) in s.series.items():       # every statistics message equals its /series row
        idx = np.searchsorted(series["time"], t - 1e-12)
        np.testing.assert_allclose(series["time"][idx], t, atol=1e-9, err_msg=n)
        np.testing.assert_array_equal(v, series[n][idx], err_msg=n)
    assert sorted(s.series) == sorted(n for n in series if n not in layout.INDEX_NAMES)
    # Frames every snapshot interval: the ones at snapshot times equal the snapshots in float32.
    frames = {step: pos for _, step, pos in readback.read_frames(rrd)}
    common = [sn for sn in snaps if sn[1] in frames]
    # Issue 28: every snapshot has its frame, those the live stream missed filled in.
    assert len(common) == len(snaps), (sorted(frames), [sn[1] for sn in snaps])
    idx = read_index(rrd)
    assert idx.final and idx.complete is True and set(idx.frame_steps) >= {sn[1] for sn in snaps}, idx
    for t, step, pos in common:
        np.testing.assert_allclose(frames[step], pos, rtol=0, atol=1e-6)
    assert readback.read_texts(rrd)[-1] == "finished"
