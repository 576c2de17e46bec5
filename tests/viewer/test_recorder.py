"""The recorder's processing path in-process (LiveRecorder.handle), without a network."""
from __future__ import annotations

import json
import logging
import subprocess
import warnings

import numpy as np
import pytest

from frazil_proto import announce, codec, keys
from frazil_proto.recording_index import index_path, read_index
from frazil_viewer import layout, readback
from frazil_viewer.live import LiveRecorder, Scope, open_recording
from frazil_viewer.recording import JobRecording
from frazil_viewer.rrd_file import (STREAM_HEADER_BYTES, AppendOnlyRrd, FramingError, RecordingBusy,
                                    message_boundary, split_read, stream_header)
from viewer_support import rerun_cli

N = 6


def frame(job, step, t, radii=True, ids=None):
    ids = np.arange(N, dtype=np.uint32) if ids is None else np.asarray(ids, np.uint32)
    pos = np.c_[ids * 0.03, np.full(len(ids), 0.05), np.full(len(ids), 0.1)].astype(np.float32)
    vel = np.zeros((len(ids), 3), np.float32)
    r = np.full(len(ids), 0.015, np.float32) + ids * 1e-4 if radii else None
    return codec.encode_frame(job, step, t, ids, pos, vel, radii=r)


class Fake(LiveRecorder):
    """No Zenoh session: SendRadii requests are counted; the
    service vouches for every job id in `known` (each with N particles), gives the
    documents in `documents` (job id -> document) and, with `results` (job id -> {step:
    time}; a job left out has no result yet), the snapshots of the jobs' results."""

    def __init__(self, *a, known=None, documents=None, results=None, **kw):
        super().__init__(*a, **kw)
        self.sent = []
        self.known = known
        self.asked = []
        self.documents = {} if documents is None else documents
        self.profiles: dict = {}   # job id -> the engine's restitution profiles (the document reply's)
        self.results = results
        self.snapshot_asked = []

    def query_document(self, job_id):
        doc = self.documents.get(job_id)
        return None if doc is None else (doc, self.profiles.get(job_id))

    def can_fill(self, job_id):
        return self.results is not None

    def query_snapshots(self, job_id):
        res = self.results.get(job_id)
        if res is None:
            return {"job_id": job_id, "state": "running", "ready": False, "steps": [], "times": []}
        return {"job_id": job_id, "state": "finished", "ready": True, "steps": sorted(res),
                "times": [res[k] for k in sorted(res)]}

    def query_snapshot(self, job_id, step):
        self.snapshot_asked.append(step)
        res = self.results.get(job_id) or {}
        if step not in res:
            return None, f"no snapshot at step {step}"
        return codec.decode_frame(frame(job_id, step, res[step])), ""

    def query_announcement(self, job_id):
        self.asked.append(job_id)
        if self.known is not None and job_id not in self.known:
            return None
        self._trusted.add(job_id)       # these messages carry no assignment token
        return announce.Announcement(job_id, N, "running")

    def send_radii_request(self, job_id):
        self.sent.append(job_id)


def feed(r, job, topic, data, now):
    r.handle(topic, keys.job(job, topic), data, now=now)


def test_missing_radii_are_requested_at_most_once_a_second(tmp_path):
    r = Fake(Scope("job", "j1"), tmp_path)
    feed(r, "j1", "frames", frame("j1", 10, 0.01, radii=False), now=100.0)
    feed(r, "j1", "frames", frame("j1", 20, 0.02, radii=False), now=100.5)
    assert r.sent == ["j1"]
    feed(r, "j1", "frames", frame("j1", 30, 0.03, radii=False), now=101.2)
    assert r.sent == ["j1", "j1"]
    feed(r, "j1", "frames", frame("j1", 40, 0.04, radii=True), now=101.3)
    feed(r, "j1", "frames", frame("j1", 50, 0.05, radii=False), now=103.0)   # known now: no request
    assert r.sent == ["j1", "j1"]
    r.close()
    s = readback.summarize(tmp_path / "jobs" / "j1" / "recording.rrd")
    assert list(s.frame_steps) == [10, 20, 30, 40, 50]


def test_radii_follow_particle_ids(tmp_path):
    rec = JobRecording("j2", tmp_path / "r.rrd")
    first = codec.decode_frame(frame("j2", 1, 0.0))
    assert rec.log_frame(first)
    # Same particles in another order, no radii: each keeps its own radius.
    order = [5, 3, 1, 0, 2, 4]
    assert rec.log_frame(codec.decode_frame(frame("j2", 2, 0.01, radii=False, ids=order)))
    # An unknown particle: radii not all known.
    assert not rec.log_frame(codec.decode_frame(frame("j2", 3, 0.02, radii=False, ids=[0, 1, 9])))
    # The same step twice (latest_frame reply and subscription) is logged once.
    assert rec.log_frame(codec.decode_frame(frame("j2", 2, 0.01, radii=False, ids=order)))
    rec.close()
    radii = readback.read_component(tmp_path / "r.rrd", layout.PARTICLES, "Radius", static=False)
    np.testing.assert_allclose(radii[0], 0.015 + np.arange(N) * 1e-4, rtol=1e-6)
    np.testing.assert_allclose(radii[1], 0.015 + np.array(order) * 1e-4, rtol=1e-6)
    assert len(readback.read_frames(tmp_path / "r.rrd")) == 3


def test_bad_messages_are_skipped_and_counted(tmp_path, caplog):
    r = Fake(Scope("job", "j3"), tmp_path)
    caplog.set_level(logging.WARNING, logger="frazil_viewer")
    r.handle("frames", "frazil/v1/jobs/j3/frames", b"\x00" * 3, now=1.0)           # too short
    r.handle("stats", "frazil/v1/jobs/j3/stats", frame("j3", 1, 0.0), now=1.0)     # a frame on stats
    r.handle("frames", "frazil/v1/jobs/j3/nonsense", frame("j3", 1, 0.0), now=1.0)  # unknown topic
    r.handle("frames", "frazil/v1/jobs/other/frames", frame("other", 1, 0.0), now=1.0)  # out of scope
    r.handle("status", "not/a/frazil/key", b"", now=1.0)
    assert r.counters.skipped == 5
    assert len([m for m in caplog.messages if m.startswith("skipped a message")]) == 5
    assert r.jobs == {}
    feed(r, "j3", "frames", frame("j3", 1, 0.0), now=2.0)                          # still recording
    assert "j3" in r.jobs
    r.close()


def test_terminal_status_closes_after_linger_and_late_messages_are_skipped(tmp_path):
    r = Fake(Scope("all"), tmp_path, linger_s=1.0)
    feed(r, "j4", "frames", frame("j4", 1, 0.0), now=10.0)
    feed(r, "j4", "status", codec.encode_status("j4", "finished", 1.0), now=10.1)
    feed(r, "j4", "frames", frame("j4", 2, 0.01), now=10.5)        # a frame after the status: kept
    r.housekeeping(now=11.0)
    assert "j4" in r.jobs
    r.housekeeping(now=11.6)
    assert "j4" not in r.jobs and "j4" in r.closed
    feed(r, "j4", "frames", frame("j4", 3, 0.02), now=12.0)
    feed(r, "j4", "stats", codec.encode_stats("j4", 3, 0.02, {"a": 1.0}), now=12.0)
    assert r.counters.late["j4"] == 2 and "j4" not in r.jobs
    rrd = tmp_path / "jobs" / "j4" / "recording.rrd"
    assert list(readback.summarize(rrd).frame_steps) == [1, 2]
    assert read_index(rrd).final and read_index(rrd).segments == 1
    # Running again (re-queued and resumed): the same file gains a segment, and keeps the first.
    feed(r, "j4", "status", codec.encode_status("j4", "running", 0.5), now=13.0)
    assert "j4" in r.jobs and not read_index(rrd).final
    feed(r, "j4", "frames", frame("j4", 4, 0.03), now=13.1)
    feed(r, "j4", "status", codec.encode_status("j4", "finished", 1.0), now=13.2)
    r.housekeeping(now=14.5)
    assert "j4" not in r.jobs
    assert list(readback.summarize(rrd).frame_steps) == [1, 2, 4]
    assert read_index(rrd).final and read_index(rrd).segments == 2
    assert not (tmp_path / "jobs" / "j4" / "recording.1.rrd").exists()
    r.close()


def test_a_finished_job_seen_again_keeps_its_recording(tmp_path):
    d = tmp_path / "jobs" / "j5"
    d.mkdir(parents=True)
    (d / "recording.rrd").write_bytes(b"complete recording")
    r = Fake(Scope("all"), tmp_path)
    feed(r, "j5", "status", codec.encode_status("j5", "finished", 1.0), now=1.0)
    assert r.jobs == {} and (d / "recording.rrd").read_bytes() == b"complete recording"
    r.close()


def verify(path):
    """rerun's own check of every message. `--check-footers=false`: a live recording is a
    footerless stream by design (rrd_file.py), which rerun 0.46 verifies only so; whole
    messages up to the last byte are checked by assert_whole_messages."""
    r = subprocess.run([*rerun_cli(), "rrd", "verify", "--check-footers=false", str(path)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr


def committed_prefix(path):
    return path.read_bytes()[:read_index(path).length]


def assert_whole_messages(data: bytes):
    """One stream header, then whole messages up to the last byte: no End, no half message."""
    assert data[:STREAM_HEADER_BYTES] == stream_header()
    assert message_boundary(data) == (len(data), False), f"{len(data)} bytes do not end at a message boundary"


def test_every_commit_is_a_valid_prefix_and_a_reopen_appends(tmp_path):
    path = tmp_path / "recording.rrd"
    rec = JobRecording("j7", path)
    seen = []
    for step in range(1, 6):
        rec.log_frame(codec.decode_frame(frame("j7", step, step * 1e-3)))
        assert rec.commit() > 0
        prefix = tmp_path / f"prefix-{step}.rrd"
        prefix.write_bytes(committed_prefix(path))
        assert_whole_messages(prefix.read_bytes())
        seen.append(prefix)
    rec.close(final=False)                      # the recorder stops; the job goes on
    assert not read_index(path).final
    for k, prefix in enumerate(seen, start=1):
        verify(prefix)
        assert list(readback.summarize(prefix).frame_steps) == list(range(1, k + 1))
    before = path.read_bytes()
    rec = JobRecording("j7", path)              # a restarted recorder
    assert rec.segments == 2
    rec.log_frame(codec.decode_frame(frame("j7", 6, 6e-3)))
    rec.close()
    assert path.read_bytes()[:len(before)] == before        # nothing committed is rewritten
    verify(path)
    s = readback.summarize(path)
    assert s.recording_id == "j7" and list(s.frame_steps) == [1, 2, 3, 4, 5, 6]
    assert read_index(path).final and read_index(path).length == path.stat().st_size
    assert_whole_messages(path.read_bytes())


def test_a_prefix_cut_mid_message_is_told_apart(tmp_path):
    """What the checks above rest on: a cut inside a message, or an End and footer left in,
    is not whole messages (rerun itself reads such a file up to its last whole message and
    says nothing, so `rerun rrd verify` alone would not tell)."""
    path = tmp_path / "recording.rrd"
    rec = JobRecording("j13", path)
    for step in (1, 2):
        rec.log_frame(codec.decode_frame(frame("j13", step, step * 1e-3)))
        rec.commit()
    rec.close()
    data = path.read_bytes()
    assert_whole_messages(data)
    end, _ = message_boundary(data[:-1])
    assert end < len(data) - 1
    with pytest.raises(AssertionError):
        assert_whole_messages(data[:-1])
    with pytest.raises(AssertionError):
        assert_whole_messages(data + bytes(16))           # an End message of rerun 0.23


def test_a_binary_stream_read_is_header_messages_end_and_footer():
    """The framing rrd_file.py cuts, as the installed rerun writes it."""
    import rerun as rr
    probe = rr.RecordingStream(layout.APPLICATION_ID, recording_id="framing")
    stream = probe.binary_stream()
    probe.log("a", rr.TextLog("one"))
    data = stream.read(flush=True)
    probe.disconnect()
    header, messages = split_read(data)
    assert header == stream_header() and header[:4] == b"RRF2"
    assert data[-12:-4] == b"RRF2FOOT"
    assert message_boundary(bytes(header) + bytes(messages)) == (STREAM_HEADER_BYTES + len(messages), False)
    with pytest.raises(FramingError):
        split_read(data[:-1])                            # a footer cut short
    with pytest.raises(FramingError):
        split_read(header + bytes(messages))             # no End: not what a read returns


def test_a_torn_tail_is_cut_before_the_next_segment(tmp_path):
    """A writer killed in the middle of a write leaves bytes past the committed length:
    they were never served, and are cut before the next segment, so the file stays valid."""
    path = tmp_path / "recording.rrd"
    rec = JobRecording("j8", path)
    rec.log_frame(codec.decode_frame(frame("j8", 1, 0.0)))
    rec.commit()
    committed = read_index(path).length
    rec._file.close(final=False)
    with open(path, "ab") as f:
        f.write(b"\x52\x52\x46\x32 half a message")
    rec = JobRecording("j8", path)
    assert path.stat().st_size == committed
    rec.log_frame(codec.decode_frame(frame("j8", 2, 1e-3)))
    rec.close()
    verify(path)
    assert list(readback.summarize(path).frame_steps) == [1, 2]


def test_a_second_recorder_writes_its_own_file(tmp_path):
    jdir = tmp_path / "jobs" / "j9"
    held = AppendOnlyRrd(jdir / "recording.rrd")
    with pytest.raises(RecordingBusy):
        AppendOnlyRrd(jdir / "recording.rrd")
    rec = open_recording("j9", jdir)
    assert rec.path.name == "recording.1.rrd" and index_path(rec.path).name == "recording.1.json"
    rec.log_frame(codec.decode_frame(frame("j9", 1, 0.0)))
    rec.close()
    held.close(final=True)
    assert list(readback.summarize(rec.path).frame_steps) == [1]


def test_job_document_comes_from_the_service_when_it_has_it(tmp_path):
    """Issue 28: the document comes over the fabric (the service's `document` queryable),
    asked again every doc_poll_s until it comes; a job.json on disk is never read."""
    r = Fake(Scope("job", "j6"), tmp_path, doc_poll_s=0.5)
    (tmp_path / "jobs" / "j6").mkdir(parents=True)
    (tmp_path / "jobs" / "j6" / "job.json").write_text(json.dumps({"name": "from disk"}))
    feed(r, "j6", "frames", frame("j6", 1, 0.0), now=1.0)
    assert not r.jobs["j6"].doc_loaded
    job = {"name": "later", "domain": {"size_x": 0.2, "size_y": 0.1},
           "restitution": {"model": "higa", "e_max": 0.89, "v_c": 0.5},
           "insertion": {"grid": [2, 2, 2], "radius": 0.015, "base_height": 0.14, "spacing": 0.036}}
    r.documents["j6"] = job
    # With the engine's restitution profiles, as the service's document reply has them.
    r.profiles["j6"] = {"pair": {"model": "higa", "label": "Higa e_max 0.89, v_c 0.5 m/s",
                                 "speeds": [0.1, 0.5, 1.0], "e": [0.89, 0.89, 0.8]}}
    r.housekeeping(now=1.2)
    assert not r.jobs["j6"].doc_loaded          # asked every 0.5 s
    r.housekeeping(now=1.6)
    assert r.jobs["j6"].doc_loaded
    r.close()
    s = readback.summarize(tmp_path / "jobs" / "j6" / "recording.rrd")
    assert {layout.JOB, layout.COR_PROFILE, layout.DOMAIN, layout.SLICE_PLANE} <= s.static_entities
    text = readback.read_component(tmp_path / "jobs" / "j6" / "recording.rrd", layout.JOB, "Text", static=True)
    assert "later" in text[-1][0] and "from disk" not in text[-1][0]


# ----------------------------------------------------------------------------- completeness (issue 28)

class Sample:
    """What Zenoh hands a subscriber callback."""

    class _Payload(bytes):
        def to_bytes(self):
            return bytes(self)

    def __init__(self, key, data):
        self.key_expr, self.payload = key, Sample._Payload(data)


def drop_frames(r, job, steps):
    """Frames through the Zenoh callback while the processing thread takes nothing: past
    max_pending_frames they are dropped; returns the ones queued (taken by `take`)."""
    on_frame = r._callback("frames")
    for st in steps:
        on_frame(Sample(keys.job_frames(job), frame(job, st, st * 1e-3)))


def take(r):
    while not r._queue.empty():
        topic, key, data, vouched, size = r._queue.get_nowait()
        r._release(topic, key, vouched, size)
        r.handle(topic, key, data, now=1.0)


def test_a_finished_recording_is_filled_in_from_the_result_before_it_is_final(tmp_path):
    results = {"j7": {k: k * 1e-3 for k in range(0, 100, 10)}}        # 10 snapshots
    r = Fake(Scope("all"), tmp_path, linger_s=0.5, max_pending_frames=2, results=results)
    r.announced["j7"] = announce.Announcement("j7", N, "running")
    r._trusted.add("j7")                       # the messages carry no token; can_fill is the Fake's
    drop_frames(r, "j7", range(0, 100, 10))    # 2 queued, 8 dropped
    take(r)
    assert r.counters.dropped_frames == 8
    feed(r, "j7", "status", codec.encode_status("j7", "finished", 1.0), now=2.0)
    r.housekeeping(now=2.1)                    # lingering: nothing asked yet
    assert r.snapshot_asked == [] and "j7" in r.jobs
    rrd = tmp_path / "jobs" / "j7" / "recording.rrd"
    assert read_index(rrd).dropped == 8 and not read_index(rrd).final and read_index(rrd).complete is None
    r.housekeeping(now=2.6)                    # FILL_PER_PASS (4) snapshots per pass
    assert len(r.snapshot_asked) == 4 and "j7" in r.jobs
    r.housekeeping(now=2.7)                    # the last 4: then final
    assert "j7" not in r.jobs and sorted(r.snapshot_asked) == list(range(20, 100, 10))
    idx = read_index(rrd)
    assert idx.final and idx.complete is True and idx.dropped == 8 and idx.filled == 8, idx
    assert list(idx.frame_steps) == list(range(0, 100, 10))
    assert list(readback.summarize(rrd).frame_steps) == list(range(0, 100, 10))
    r.close()


def test_drops_and_frames_count_across_segments_and_only_the_missing_are_filled(tmp_path):
    results = {"j8": {k: k * 1e-3 for k in range(1, 9)}}
    r = Fake(Scope("all"), tmp_path, max_pending_frames=1, results=results)
    r.announced["j8"] = announce.Announcement("j8", N, "running")
    r._trusted.add("j8")
    drop_frames(r, "j8", [1, 2, 3])            # 1 logged, 2 dropped
    take(r)
    r.close()                                  # the recorder stops while the job runs: not final
    rrd = tmp_path / "jobs" / "j8" / "recording.rrd"
    idx = read_index(rrd)
    assert not idx.final and idx.dropped == 2 and list(idx.frame_steps) == [1] and idx.complete is None
    r2 = Fake(Scope("all"), tmp_path, max_pending_frames=1, results=results, linger_s=0.0)
    r2.announced["j8"] = announce.Announcement("j8", N, "running")
    r2._trusted.add("j8")
    drop_frames(r2, "j8", [5, 6])              # 5 logged, 6 dropped
    take(r2)
    feed(r2, "j8", "status", codec.encode_status("j8", "finished", 1.0), now=1.0)
    for k in range(5):
        r2.housekeeping(now=2.0 + k)
    assert "j8" not in r2.jobs
    assert sorted(r2.snapshot_asked) == [2, 3, 4, 6, 7, 8]     # not 1 (segment 1), not 5 (this one)
    idx = read_index(rrd)
    assert idx.final and idx.segments == 2 and idx.dropped == 3 and idx.filled == 6 and idx.complete is True
    assert list(idx.frame_steps) == list(range(1, 9))
    assert sorted(set(readback.summarize(rrd).frame_steps)) == list(range(1, 9))
    r2.close()


def test_a_failed_job_is_closed_without_a_fill_and_complete_is_null(tmp_path):
    r = Fake(Scope("all"), tmp_path, linger_s=0.0, results={"j9f": {1: 0.0, 2: 0.001}})
    feed(r, "j9f", "frames", frame("j9f", 1, 0.0), now=1.0)
    feed(r, "j9f", "status", codec.encode_status("j9f", "failed", 0.5, message="boom"), now=1.1)
    r.housekeeping(now=2.0)
    assert "j9f" not in r.jobs and r.snapshot_asked == []
    idx = read_index(tmp_path / "jobs" / "j9f" / "recording.rrd")
    assert idx.final and idx.complete is None and idx.filled == 0
    r.close()


def test_a_result_that_never_comes_closes_final_but_not_complete(tmp_path):
    r = Fake(Scope("all"), tmp_path, linger_s=0.0, fill_timeout_s=5.0, results={})
    feed(r, "j10", "frames", frame("j10", 1, 0.0), now=1.0)
    feed(r, "j10", "status", codec.encode_status("j10", "finished", 1.0), now=1.1)
    r.housekeeping(now=2.0)
    r.housekeeping(now=5.0)
    assert "j10" in r.jobs                     # waiting: the worker's files may still be in transfer
    r.housekeeping(now=7.1)
    assert "j10" not in r.jobs
    idx = read_index(tmp_path / "jobs" / "j10" / "recording.rrd")
    assert idx.final and idx.complete is False
    r.close()


def test_an_index_without_the_issue_28_fields_reads_with_their_defaults(tmp_path):
    rrd = tmp_path / "recording.rrd"
    index_path(rrd).write_text(json.dumps({"format": "frazil-recording-index", "version": 1, "length": 12,
                                           "final": True, "segments": 1}))
    idx = read_index(rrd)
    assert (idx.dropped, idx.filled, idx.complete, idx.frame_steps) == (0, 0, None, ())
    index_path(rrd).write_text(json.dumps({"format": "frazil-recording-index", "version": 1, "length": 12,
                                           "final": True, "segments": 1, "dropped": -1}))
    with pytest.raises(ValueError):
        read_index(rrd)


@pytest.mark.parametrize("job_id,member", [("st-1.01", True), ("st-1.x", True), ("st-10.01", False),
                                           ("st-1", False), ("st-1.", False)])
def test_study_scope(job_id, member):
    assert Scope("study", "st-1").matches(job_id) is member
    assert Scope("study", "st-1").key("frames") == "frazil/v1/jobs/st-1.$*/frames"


def test_blueprint_builds_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        layout.default_blueprint(1.5)
        layout.default_blueprint(1.5, layout.Scene(0.2, 0.1, 0.191, 0.05))


def blueprint_eyes(path) -> list:
    """Every EyeControls3D a file's blueprints set: {"position": [x, y, z], "look_target": ...}."""
    from rerun.chunk import RrdReader
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")    # footerless by design
        reader = RrdReader(str(path))
    eyes = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            if not chunk.entity_path.rstrip("/").endswith("/EyeControls3D"):
                continue
            for row in chunk.to_record_batch().to_pylist():
                eye = {}
                for name, value in row.items():
                    field = name.rsplit(":", 1)[-1]
                    if field in ("position", "look_target", "eye_up") and value is not None:
                        eye[field] = np.asarray(value, np.float64).reshape(-1)[:3]
                if eye:
                    eyes.append(eye)
    return eyes


def test_the_blueprint_sets_the_default_cameras(tmp_path):
    """EyeControls3D: the 3D view looks at the middle of the cloud from above the (-x, -y)
    corner; the slice view faces the plane y = y_mid from -y."""
    path = tmp_path / "r.rrd"
    rec = JobRecording("j14", path)
    rec.log_job({"name": "cams", "domain": {"size_x": 0.2, "size_y": 0.1},
                 "insertion": {"grid": [2, 2, 2], "radius": 0.015, "base_height": 0.14, "spacing": 0.036}})
    rec.close()
    eyes = blueprint_eyes(path)
    assert len(eyes) == 2, eyes
    top = 0.14 + 0.036 + 0.015
    centre = np.array([0.1, 0.05, top / 2])
    overview = [e for e in eyes if abs(e["look_target"][1] - 0.05) < 1e-6 and e["position"][0] < 0.1 - 1e-6]
    facing = [e for e in eyes if abs(e["position"][0] - 0.1) < 1e-6]
    assert len(overview) == 1 and len(facing) == 1, eyes
    o, f = overview[0], facing[0]
    np.testing.assert_allclose(o["look_target"], centre, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(o["position"] - centre), 1.9 * 0.2, rtol=1e-5)
    assert o["position"][1] < centre[1] and o["position"][2] > centre[2]
    np.testing.assert_allclose(f["look_target"], centre, atol=1e-6)   # y_mid = size_y / 2 here
    assert f["position"][1] < 0.05 and abs(f["position"][2] - centre[2]) < 1e-6
    for e in (o, f):
        np.testing.assert_allclose(e["eye_up"], [0, 0, 1])


def test_a_recording_from_rerun_s_own_file_sink_gains_a_segment(tmp_path):
    """A recording written whole by an older recorder (rerun's file sink, no index)."""
    import rerun as rr
    path = tmp_path / "recording.rrd"
    old = rr.RecordingStream(layout.APPLICATION_ID, recording_id="j10")
    old.save(str(path))
    old.set_time(layout.TIMELINE_STEP, sequence=1)
    old.set_time(layout.TIMELINE_TIME, duration=0.0)
    old.log(layout.PARTICLES, rr.Points3D([[0.0, 0.0, 0.0]]))
    old.flush()
    old.disconnect()
    rec = JobRecording("j10", path)
    assert rec.segments == 2
    rec.log_frame(codec.decode_frame(frame("j10", 2, 1e-3)))
    rec.close()
    verify(path)
    assert list(readback.summarize(path).frame_steps) == [1, 2]


def test_a_job_the_service_does_not_know_opens_no_recording(tmp_path):
    """Finding 7 of the security review: the recorder opened a recording for any job id."""
    r = Fake(Scope("all"), tmp_path, known={"j11"})
    feed(r, "forged-1", "frames", frame("forged-1", 1, 0.0), now=1.0)
    feed(r, "forged-1", "status", codec.encode_status("forged-1", "running", 0.1), now=1.5)   # not asked again
    assert r.jobs == {} and r.counters.unannounced == 2 and r.asked == ["forged-1"]
    assert not (tmp_path / "jobs" / "forged-1").exists()
    feed(r, "forged-1", "frames", frame("forged-1", 2, 1e-3), now=2.6)                          # asked again
    assert r.asked == ["forged-1", "forged-1"]
    feed(r, "j11", "frames", frame("j11", 1, 0.0), now=3.0)                                     # the real job
    assert "j11" in r.jobs
    r.close()
    assert list(readback.summarize(tmp_path / "jobs" / "j11" / "recording.rrd").frame_steps) == [1]


def test_a_particle_id_beyond_the_job_s_count_is_skipped_not_sized_for(tmp_path):
    """Finding 7: a frame carrying particle id 2^32-1 made the recorder allocate 16 GiB."""
    r = Fake(Scope("all"), tmp_path)
    feed(r, "j12", "frames", frame("j12", 1, 0.0), now=1.0)
    feed(r, "j12", "frames", frame("j12", 2, 1e-3, ids=[0, 1, 2 ** 32 - 1]), now=1.1)
    feed(r, "j12", "frames", frame("j12", 3, 2e-3, ids=[0, N]), now=1.2)                      # one past the end
    assert r.counters.skipped == 2
    rec = r.jobs["j12"].rec
    assert rec._radius_by_id.shape[0] == N
    feed(r, "j12", "frames", frame("j12", 4, 3e-3), now=1.3)                                   # legitimate: kept
    r.close()
    assert list(readback.summarize(tmp_path / "jobs" / "j12" / "recording.rrd").frame_steps) == [1, 4]
