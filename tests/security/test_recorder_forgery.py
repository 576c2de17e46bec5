"""Issue 27, findings 6 and 7: what an engine certificate could do to the recorder.

6. Frames, series and a status line put on alice's job keys landed in her finished, final
   recording.rrd (the recorder checked no token). Now the recorder logs only messages that
   carry the token of the job's current assignment, which it learns from the service.
7. A queryable on `jobs/*/latest_frame` was asked by the recorder for every job it started
   recording, so an engine certificate learnt every job id. The recorder asks no more.

The real service, a real worker, `frazil-record --all` with the recorder certificate, and an
attacker session with the engine certificate, all on the closed fabric."""
from __future__ import annotations

import threading
import time

import numpy as np

from fabric_attacks import submit
from recorder_support import SHORT_JOB, wait_final
from svc_harness import wait_for

from frazil_proto import codec, keys
from frazil_viewer import layout, readback

FORGED_STEP = 987_654_321


def forged_messages(job_id: str, engine_id: str) -> list[tuple[str, bytes]]:
    """A frame, a statistic and a status as an engine certificate can make them: the job's
    id and engine, any token but the assignment's."""
    ids = np.arange(4, dtype=np.uint32)
    far = np.full((4, 3), 77.0, np.float32)
    return [
        (keys.job_frames(job_id), codec.encode_frame(job_id, FORGED_STEP, 99.0, ids, far, far, radii=np.ones(4),
                                                     engine_id=engine_id, token="0" * 32)),
        (keys.job_stats(job_id), codec.encode_stats(job_id, FORGED_STEP, 99.0, {"forged_series": 1.0},
                                                    engine_id=engine_id, token="0" * 32)),
        (keys.job_status(job_id), codec.encode_status(job_id, codec.JobState.Failed, 1.0, -1.0, "forged line",
                                                      engine_id=engine_id)),
    ]


def assert_untouched(rrd):
    s = readback.summarize(rrd)
    assert "forged_series" not in s.series, sorted(s.series)
    assert FORGED_STEP not in list(s.frame_steps)
    texts = readback.read_texts(rrd)
    assert not [t for t in texts if "forged" in t], texts
    assert texts[-1] == "finished", texts
    return s


def test_forged_frames_series_and_status_stay_out_of_a_recording(cluster, attacker):
    c = cluster.client()
    cluster.add_worker("w1")
    rec = cluster.add_recorder()
    evil = attacker("engine")
    job_id = submit(c, SHORT_JOB)
    cluster.wait_state(c, job_id, ("running", "finished"))
    stop = threading.Event()
    sent = [0]

    def flood():
        pubs = forged_messages(job_id, "w1")
        while not stop.is_set():
            for key, payload in pubs:
                evil.put(key, payload)
                sent[0] += 1
            time.sleep(0.01)

    t = threading.Thread(target=flood, daemon=True)
    t.start()
    try:
        cluster.wait_state(c, job_id, ("finished",))
        rrd = wait_final(cluster, job_id)
        time.sleep(1.0)          # forged messages after the end, too
    finally:
        stop.set()
        t.join(5)
    assert sent[0] > 100
    s = assert_untouched(rrd)
    # The legitimate recording is whole: every snapshot's frame and the result's series.
    assert len(s.frame_steps) >= 10 and "kinetic_energy" in s.series
    assert "not the token of the job's current assignment" in rec.log.read_text()
    # After the end, forged "running" messages do not reopen the final recording.
    evil.put(keys.job_status(job_id), codec.encode_status(job_id, codec.JobState.Running, 0.1, -1.0, "forged line",
                                                          engine_id="w1", token="f" * 32))
    time.sleep(1.0)
    assert_untouched(rrd)


def test_the_recorder_asks_no_engine_for_a_job_id(cluster, attacker):
    c = cluster.client()
    evil = attacker("engine")
    asked = []
    queryable = evil.declare_queryable(keys.job_wildcard("latest_frame"), lambda q: asked.append(str(q.key_expr)))
    try:
        time.sleep(0.5)          # the declaration reaches the service's router
        cluster.add_worker("w1")
        cluster.add_recorder()
        jobs = [submit(c, SHORT_JOB) for _ in range(2)]
        for job_id in jobs:
            cluster.wait_state(c, job_id, ("finished",))
            rrd = wait_final(cluster, job_id)
            assert readback.summarize(rrd).frame_steps.shape[0] >= 10
        assert asked == [], asked
    finally:
        queryable.undeclare()
