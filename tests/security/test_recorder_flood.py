"""Issue 27, finding 8: frames on made-up job ids were all queued (the bound was per key),
and the recorder's memory grew 400-620 MB per 0.5 GB sent, never returned. Now messages of
ids the service has not vouched for share one small lane, and queued frames of all jobs
together are bounded; a real job beside the flood is still recorded, final."""
from __future__ import annotations

import threading

import numpy as np

from fabric_attacks import submit
from recorder_support import SHORT_JOB, rss_bytes, wait_final

from frazil_proto import codec, keys
from frazil_viewer import readback

FLOOD_BYTES = 512 << 20
FRAME_PARTICLES = 40_000                  # about 1 MB a frame
RSS_GROWTH_BOUND = 200 << 20              # measured +113-121 MiB; the finding: 400-620 MB per 0.5 GB


def test_a_flood_of_made_up_job_ids_costs_the_recorder_little_memory(cluster, attacker):
    c = cluster.client()
    cluster.add_worker("w1")
    rec = cluster.add_recorder()
    evil = attacker("engine")
    n = FRAME_PARTICLES
    ids = np.arange(n, dtype=np.uint32)
    pos = np.random.default_rng(1).random((n, 3)).astype(np.float32)
    before = rss_bytes(rec.proc.pid)
    peak = [before]
    done = threading.Event()

    def watch():
        while not done.wait(0.05):
            peak[0] = max(peak[0], rss_bytes(rec.proc.pid))

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    job_id = submit(c, SHORT_JOB)          # a real job while the flood runs
    sent = k = 0
    while sent < FLOOD_BYTES:
        fake = f"job-{k:012x}"             # a new made-up id for every frame
        payload = codec.encode_frame(fake, k, 0.0, ids, pos, pos, radii=np.ones(n, np.float32))
        evil.put(keys.job_frames(fake), payload)
        sent += len(payload)
        k += 1
    cluster.wait_state(c, job_id, ("finished",), timeout=120)
    rrd = wait_final(cluster, job_id, timeout=120)
    done.set()
    watcher.join(5)
    growth = peak[0] - before
    print(f"flood: {sent / 2**20:.0f} MiB in {k} frames on made-up ids; recorder RSS {before / 2**20:.0f} MiB, "
          f"peak {peak[0] / 2**20:.0f} MiB (+{growth / 2**20:.0f} MiB)")
    assert growth < RSS_GROWTH_BOUND, f"the recorder grew by {growth / 2**20:.0f} MiB"
    assert rec.proc.poll() is None
    # Nothing of the made-up ids was opened; the real job's recording is final and whole.
    assert sorted(p.name for p in (cluster.data / "jobs").iterdir()) == [job_id]
    s = readback.summarize(rrd)
    assert len(s.frame_steps) >= 10 and readback.read_texts(rrd)[-1] == "finished"
