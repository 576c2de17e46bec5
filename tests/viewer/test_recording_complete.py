"""Issue 28: a recording is complete when it says final, even when the recorder falls behind.

The real service with its own supervised recorder (`frazil-record --all`, slowed on purpose
by the test setting FRAZIL_RECORD_DELAY_S so that its queue drops frames), two real engine
workers, all over the closed fabric on loopback; the test's own Zenoh session (recorder
certificate) counts the frames the engines publish. The tiny paper study's recordings must
each hold a frame at every snapshot step of their result.h5, and their index must say what
was dropped and filled in.
"""
from __future__ import annotations

import json
import pathlib
import sys

import h5py
import pytest
import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "service"))
from svc_harness import Cluster, FrameCounter, engine_has_serve, wait_for  # noqa: E402

from frazil_proto import codec, keys  # noqa: E402
from frazil_proto.recording_index import read_index  # noqa: E402
from frazil_viewer import layout, readback  # noqa: E402

# Seconds the recorder sleeps before each live message: a tiny job publishes a few hundred
# messages (statistics, progress, frames) within a second or two, so the recorder's queue
# falls behind and its per-job bound on queued frames drops some.
DELAY_S = 0.01


@pytest.fixture
def slowed_cluster(tmp_path):
    assert engine_has_serve(), "frazil-engine with a 'serve' command is needed: run `make build`"
    c = Cluster(tmp_path, True, env={"FRAZIL_RECORD": "true", "FRAZIL_RECORD_DELAY_S": str(DELAY_S)})
    c.service.record = True
    try:
        c.start()
        c.service.wait_recorder()
        yield c
    finally:
        c.close()


def snapshot_steps(result: pathlib.Path) -> set:
    with h5py.File(result, "r") as f:
        return {int(f["snapshots"][k].attrs["step"]) for k in f["snapshots"]}


def test_the_paper_studys_recordings_hold_every_snapshot_with_the_recorder_slowed(slowed_cluster):
    cluster = slowed_cluster
    counter = FrameCounter(cluster.service.client_config("recorder"))
    try:
        cluster.add_worker("w1")
        cluster.add_worker("w2")
        c = cluster.client()
        r = c.post("/v1/studies", json={"preset": "paper", "size": "tiny"})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]

        def done():
            st = c.get(f"/v1/studies/{sid}").json()
            return st if st["state"] in ("finished", "failed", "finished_partly") else None

        st = wait_for(done, 300, 0.5)
        assert st and st["state"] == "finished", (st, cluster.logs())
        members = sorted(m["id"] for m in st["members"])

        def index_of(job_id):
            try:
                return read_index(cluster.data / "jobs" / job_id / "recording.rrd")
            except (OSError, ValueError):
                return None

        def all_final():
            return all(getattr(index_of(j), "final", False) for j in members)

        assert wait_for(all_final, 300, 0.5), \
            ({j: index_of(j) for j in members}, cluster.logs())
        dropped = filled = 0
        for job_id in members:
            jdir = cluster.data / "jobs" / job_id
            rrd = jdir / "recording.rrd"
            idx = read_index(rrd)
            snaps = snapshot_steps(jdir / "result.h5")
            s = readback.summarize(rrd, with_series=False)
            frames = {int(x) for x in s.frame_steps}
            assert snaps <= frames, (job_id, sorted(snaps - frames), idx)
            assert idx.complete is True and idx.final, (job_id, idx)
            assert list(idx.frame_steps) == sorted(frames), (job_id, idx)
            # Every published frame reached the recorder and was either logged live or
            # dropped; the rest of the recording's frames were filled in from the result.
            published = counter.of(job_id)
            live = len(published) - idx.dropped
            assert idx.filled == len(frames) - live, (job_id, idx, sorted(published), sorted(frames),
                                                      cluster.lines_of(job_id))
            # The document came over the fabric: the job text, the COR profile, the domain.
            assert {layout.JOB, layout.COR_PROFILE, layout.DOMAIN} <= s.static_entities, (job_id, s.static_entities)
            dropped += idx.dropped
            filled += idx.filled
        # The slowdown made the live stream drop frames, and the fill put them back.
        assert dropped > 0 and filled > 0, (dropped, filled)
    finally:
        counter.close()


def test_the_document_and_snapshot_queryables_answer_one_job_and_one_snapshot_per_query(tmp_path):
    """The service's side (service/frazil_service/announce.py): the document, the listing
    and one snapshot of a finished job, equal to its result.h5; error replies for a job it
    does not know, a wildcard, a step it has no snapshot for and a step that is no number."""
    import numpy as np
    from svc_harness import TINY_JOB, started_cluster

    gen = started_cluster(tmp_path, engine_has_serve())
    cluster = next(gen)
    session = None
    try:
        cluster.add_worker("w1")
        c = cluster.client()
        r = c.post("/v1/jobs", json={"job": TINY_JOB})
        assert r.status_code == 201, r.text
        job_id = r.json()["id"]
        cluster.wait_state(c, job_id)
        session = zenoh.open(zenoh.Config.from_file(str(cluster.service.client_config("recorder"))))

        def ask(selector):
            ok, err = [], []
            for reply in session.get(selector, timeout=10):
                (ok.append(reply.ok.payload.to_bytes()) if reply.ok is not None
                 else err.append(reply.err.payload.to_string()))
            return ok, err

        ok, _ = ask(keys.announce_document(job_id))
        doc = json.loads(ok[0])
        assert doc["job_id"] == job_id and doc["document"]["name"] == TINY_JOB["name"]
        assert "size_x" in doc["document"]["domain"] and "restitution" in doc["document"]
        # The engine's restitution profiles, as stored at admission, and the very ones the
        # worker's engine wrote beside the result (issue 30: one implementation of e(v0)).
        on_disk = json.loads((cluster.data / "jobs" / job_id / "restitution.json").read_text())
        assert doc["restitution"] == on_disk and doc["restitution"]["pair"]["label"] == "e = 0.5"
        ok, _ = ask(keys.announce_snapshots(job_id))
        listing = json.loads(ok[0])
        result = cluster.data / "jobs" / job_id / "result.h5"
        assert listing["ready"] is True and listing["state"] == "finished"
        assert set(listing["steps"]) == snapshot_steps(result) and len(listing["times"]) == len(listing["steps"])
        step = listing["steps"][-1]
        ok, _ = ask(keys.announce_snapshot_selector(job_id, step))
        frame = codec.decode_frame(ok[0])
        with h5py.File(result, "r") as f:
            snap = f["snapshots"][str(step)]
            assert frame.step == step and frame.time == float(snap.attrs["time"])
            np.testing.assert_array_equal(frame.positions, snap["positions"][:].astype(np.float32))
            np.testing.assert_array_equal(frame.radii, snap["radii"][:].astype(np.float32))
        for selector in (keys.announce_document("job-unknown"), keys.announce_snapshots("job-unknown"),
                         f"{keys.ANNOUNCE_JOBS}/*/document", f"{keys.ANNOUNCE_JOBS}/*/snapshots?step=0",
                         keys.announce_snapshot_selector(job_id, step + 1),
                         f"{keys.announce_snapshots(job_id)}?step=last"):
            ok, err = ask(selector)
            assert ok == [] and err, (selector, ok, err)
    finally:
        if session is not None:
            session.close()
        gen.close()
