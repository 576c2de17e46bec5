"""Issue 27, findings 14 and 15: deleting jobs against the worker and the recorder.

14. Deleting a running job: either the worker re-created the job's folder with its last
    checkpoint (particles owned by no job), or the recorder died. Now DELETE cancels, waits
    for the engine's last status, then removes the folder; the recorder lets a recording
    whose folder went end and records on.
15. Deleting a job just after it finished killed the recorder (FileNotFoundError writing its
    index), and nobody restarted it. Now the recorder survives it, and the service
    supervises the recorder: killed, it records again within 5 s.

The real service with its own supervised recorder (as `serve` runs by default), a real
worker, real files."""
from __future__ import annotations

import time

import pytest

from fabric_attacks import LONG_JOB, progress_advances, submit
from recorder_support import SHORT_JOB, kill, recording, recording_cluster, service_recorder, wait_final
from svc_harness import wait_for

from frazil_proto.recording_index import read_index

RESTART_BOUND_S = 5.0


@pytest.fixture
def lab(tmp_path):
    yield from recording_cluster(tmp_path)


def test_deleting_a_running_job_waits_for_its_worker_and_spares_the_recorder(lab):
    c = lab.client()
    lab.add_worker("w1")
    recorder = service_recorder(lab)
    job_id = submit(c, LONG_JOB)
    lab.wait_state(c, job_id, ("running",))
    assert progress_advances(c, job_id)
    jdir = lab.data / "jobs" / job_id
    assert wait_for(lambda: recording(lab, job_id).is_file(), 30)
    t0 = time.monotonic()
    r = c.delete(f"/v1/jobs/{job_id}")
    took = time.monotonic() - t0
    assert r.status_code == 204, r.text
    assert not jdir.exists()
    time.sleep(3.0)            # the worker's checkpoint and the recorder's last commit would come now
    assert not jdir.exists(), f"{sorted(p.name for p in jdir.iterdir())} re-created after DELETE"
    assert c.get(f"/v1/jobs/{job_id}").status_code == 404
    print(f"DELETE of a running job took {took:.2f} s")
    # The recorder lives on (the same process) and the worker takes the next job.
    assert service_recorder(lab) == recorder
    nxt = submit(c, SHORT_JOB)
    lab.wait_state(c, nxt, ("finished",))
    wait_final(lab, nxt)


def test_deleting_a_finished_job_at_once_and_killing_the_recorder(lab):
    c = lab.client()
    lab.add_worker("w1")
    recorder = service_recorder(lab)
    for _ in range(3):         # the race of the finding: DELETE within about 1 s of the end
        job_id = submit(c, SHORT_JOB)
        lab.wait_state(c, job_id, ("finished",))
        assert c.delete(f"/v1/jobs/{job_id}").status_code == 204
        time.sleep(1.5)        # the recorder's linger and close happen on a removed folder
        assert not (lab.data / "jobs" / job_id).exists()
        assert service_recorder(lab) == recorder, "the recorder died"

    # Killed outright: the service starts it again, and it records a running job again
    # (a new segment of its recording) within RESTART_BOUND_S.
    job_id = submit(c, LONG_JOB)
    lab.wait_state(c, job_id, ("running",))
    rrd = recording(lab, job_id)
    assert wait_for(lambda: rrd.is_file() and (read_index(rrd) or None) is not None, 30)
    killed_at = time.monotonic()
    kill(recorder)
    again = service_recorder(lab, timeout=RESTART_BOUND_S, not_pid=recorder)

    def new_segment():
        idx = read_index(rrd)
        return idx is not None and idx.segments >= 2
    assert wait_for(new_segment, RESTART_BOUND_S, 0.05), f"not recording again:\n{lab.logs()}"
    took = time.monotonic() - killed_at
    print(f"recording again {took:.2f} s after the recorder was killed")
    assert took < RESTART_BOUND_S
    assert c.post(f"/v1/jobs/{job_id}/cancel").status_code == 200
    rrd_final = wait_final(lab, job_id)
    assert read_index(rrd_final).segments == 2
    assert service_recorder(lab) == again
