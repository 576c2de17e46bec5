"""A recorder on another host (issue 28): everything a recording holds comes over the fabric.

The lab of lab.py (a router, the service and two workers, each in a network namespace of
its own, no shared filesystem). The recorder runs in a worker's namespace with a data dir
of its own; the service's DATA is covered there (Node.popen), so the job document, and
the snapshots that complete the recording, can only come from the service's queryables
through the router.
"""
from __future__ import annotations

import json
import sys

import h5py

from lab import wait_for
from test_lab import QUICK, submit

from frazil_proto import recording_index
from frazil_viewer import layout, readback


def test_a_recorder_on_another_host_records_the_job_document_and_every_snapshot(lab):
    host = lab.workers[1]
    conf = json.loads((lab.root / "recorder" / "zenoh-recorder.json5").read_text())
    conf["connect"]["endpoints"] = [host.endpoint]
    (host.dir / "recorder.json5").write_text(json.dumps(conf))
    out = host.dir / "recordings"
    out.mkdir()
    log = host.dir / "recorder.log"
    # Slowed (the test setting FRAZIL_RECORD_DELAY_S), so that the live stream may drop
    # frames and the fill, over the router, has work to do.
    host.popen([sys.executable, "-m", "frazil_viewer", "--zenoh", str(host.dir / "recorder.json5"),
                "--all", "--data", str(out)], log, env={"FRAZIL_RECORD_DELAY_S": "0.005"})
    assert wait_for(lambda: "subscribed to" in log.read_text(), 60, 0.2), log.read_text()
    with lab.http() as c:
        job_id = submit(c, QUICK)
        lab.wait_state(c, job_id, timeout=180)
    rrd = out / "jobs" / job_id / "recording.rrd"

    def final():
        try:
            index = recording_index.read_index(rrd)
        except ValueError:
            return False
        return index is not None and index.final

    assert wait_for(final, 120, 0.2), log.read_text()[-3000:]
    idx = recording_index.read_index(rrd)
    assert idx.complete is True, (idx, log.read_text()[-3000:])
    # Nothing of the server's DATA was there to read: the recorder's folder holds only its own files.
    assert sorted(p.name for p in rrd.parent.iterdir()) == ["recording.json", "recording.rrd"]

    s = readback.summarize(rrd, with_series=False)
    assert {layout.JOB, layout.COR_PROFILE, layout.DOMAIN} <= s.static_entities, sorted(s.static_entities)
    text = readback.read_component(rrd, layout.JOB, "Text", static=True)[-1][0]
    doc = json.loads(text.split("```json\n", 1)[1].split("\n```", 1)[0])
    assert doc["name"] == QUICK["name"] and "size_x" in doc["domain"] and "restitution" in doc, doc
    with h5py.File(lab.service_file(job_id), "r") as f:
        snaps = {int(f["snapshots"][k].attrs["step"]) for k in f["snapshots"]}
    frames = {int(x) for x in s.frame_steps}
    assert snaps and snaps <= frames, (sorted(snaps - frames), idx)
    assert set(idx.frame_steps) == frames
