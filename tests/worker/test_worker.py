"""The engine worker (`frazil-engine serve`) against real Zenoh sessions on loopback:
push and pull, frames and statistics equal to result.h5, cancel, SIGTERM then resume
(bitwise equal to an uninterrupted run), and malformed input."""
from __future__ import annotations

import copy
import json
import subprocess
import time

import h5py
import numpy as np
import pytest

from frazil_proto import codec, keys

from conftest import SMALL_JOB, engine_bin, envelope, wait_for


def result_of(data, job_id):
    return h5py.File(data / "jobs" / job_id / "result.h5", "r")


def test_pushed_job_streams_frames_and_stats_equal_to_its_result(hub, workers, tmp_path):
    w = workers("w-push")
    hub.push(w.engine_id, envelope("job-push", SMALL_JOB))
    hub.wait_state("job-push", "finished")
    assert hub.states("job-push")[0] == "running"

    with result_of(tmp_path / "data", "job-push") as f:
        # Provenance (issue 29): the worker that ran it, by its engine id.
        assert f.attrs["worker_id"].decode() == w.engine_id == json.loads(f.attrs["provenance"])["segments"][0]["worker_id"]
        series = {k: f["series"][k][:] for k in f["series"]}
        # The status is express and of a higher priority: "finished" may overtake the last
        # statistics and frames (proto/keys.md, "Ordering"), so a reader counts them.
        stats = wait_for(lambda: len(hub.stats.get("job-push", [])) >= len(series["step"]) and hub.stats["job-push"],
                         10, "every statistic")
        frames = wait_for(lambda: len(hub.frames.get("job-push", [])) >= 5 and hub.frames["job-push"], 10, "every frame")
        # Every statistic, every diagnostics row, same names, same values (float64 on the wire).
        assert [s.step for s in stats] == list(series["step"].astype(int))
        for s in stats:
            row = int(np.searchsorted(series["step"], s.step))
            assert set(s.values) == set(series), "statistics must carry every diagnostic of /series"
            for name, value in s.values.items():
                assert value == series[name][row], f"{name} at step {s.step}"
            # The window's impact statistics: the row of /impacts (proto/impacts.json).
            assert s.impacts is not None, f"no impact statistics at step {s.step}"
            for name, counts in s.impacts.items():
                kind, q = name.split("_", 1)
                np.testing.assert_array_equal(counts, f["impacts"][kind][q][row], err_msg=f"{name} at step {s.step}")
        # Frames every 0.01 s of simulated time = the snapshots: equal to float32 precision.
        assert [fr.step for fr in frames] == [0, 2000, 4000, 6000, 8000]
        assert frames[0].radii is not None and all(fr.radii is None for fr in frames[1:])
        for fr in frames:
            snap = f["snapshots"][str(fr.step)]
            assert fr.time == pytest.approx(snap.attrs["time"], abs=1e-15)
            np.testing.assert_array_equal(fr.ids, np.arange(48))
            np.testing.assert_array_equal(fr.positions, snap["positions"][:].astype(np.float32))
            np.testing.assert_array_equal(fr.velocities, snap["velocities"][:].astype(np.float32))
            np.testing.assert_array_equal(fr.angular_velocities, snap["angular_velocities"][:].astype(np.float32))
        np.testing.assert_array_equal(frames[0].radii, f["snapshots/0/radii"][:].astype(np.float32))
    # The engine says who it is.
    ann = [codec.decode_announcement(r.ok.payload.to_bytes())
           for r in hub.session.get(keys.engine(w.engine_id), timeout=5.0) if r.ok is not None]
    assert ann and ann[0].engine_id == "w-push" and ann[0].threads == 1


def test_idle_worker_pulls_work_and_each_job_runs_once(hub, workers, tmp_path):
    job_a, job_b = copy.deepcopy(SMALL_JOB), copy.deepcopy(SMALL_JOB)
    job_b["time"]["duration"] = 0.02
    hub.work = [json.dumps(envelope("job-a", job_a)).encode(), json.dumps(envelope("job-b", job_b)).encode()]
    workers("w-pull")
    hub.wait_state("job-a", "finished")
    hub.wait_state("job-b", "finished")
    assert all("engine_id=w-pull" in p for p in hub.work_requests)
    assert hub.states("job-a").count("finished") == 1
    with result_of(tmp_path / "data", "job-b") as f:
        assert f.attrs["steps"] == 4000


def test_cancel_stops_the_job_and_latest_frame_serves_late_subscribers(hub, workers):
    long_job = copy.deepcopy(SMALL_JOB)
    long_job["time"]["duration"] = 5.0
    w = workers("w-cancel")
    hub.push(w.engine_id, envelope("job-long", long_job))
    wait_for(lambda: len(hub.frames.get("job-long", [])) >= 2, 60, "two frames")
    # A late subscriber asks for the newest frame: it always carries radii.
    replies = [r for r in hub.session.get(keys.job_latest_frame("job-long"), timeout=5.0) if r.ok is not None]
    latest = codec.decode_frame(replies[0].ok.payload.to_bytes())
    assert latest.radii is not None and len(latest.ids) == 48 and latest.step > 0
    # An unverifiable control buffer is answered on the status key and changes nothing.
    hub.session.put(keys.job_control("job-long"), b"FZCT but not a FlatBuffer", **keys.put_qos(keys.job_control("job-long")))
    wait_for(lambda: any("ignored a control message" in s.message for s in hub.status["job-long"]), 30,
             "the answer to a bad control buffer")
    assert hub.last_status("job-long").state_name == "running"
    hub.session.put(keys.job_control("job-long"), codec.encode_control("job-long", codec.control_command_from_name("cancel"), "test"),
                    **keys.put_qos(keys.job_control("job-long")))
    status = hub.wait_state("job-long", "cancelled", timeout=30)
    assert "cancelled" in status.message
    # The worker serves on: the next job runs.
    hub.push(w.engine_id, envelope("job-after-cancel", SMALL_JOB))
    hub.wait_state("job-after-cancel", "finished")


def test_sigterm_checkpoints_and_another_worker_resumes_bitwise(hub, workers, tmp_path):
    job = copy.deepcopy(SMALL_JOB)
    job["time"]["duration"] = 0.4
    job["output"]["checkpoint_interval"] = 0.0  # only the SIGTERM checkpoint
    data = tmp_path / "shared"
    first = workers("w-first", data)
    hub.push(first.engine_id, envelope("job-term", job))
    # Statistics, not frames: frames may be dropped on a loaded machine (keys.md), and then
    # this waited out a job that had ended before three of them came.
    wait_for(lambda: len(hub.stats.get("job-term", [])) >= 3, 60, "three statistics")
    assert first.terminate() == 0, first.output()
    status = hub.wait_state("job-term", "queued", timeout=10)
    assert status.message.startswith("interrupted:")
    assert not (data / "jobs/job-term/result.h5").exists()

    second = workers("w-second", data)
    hub.push(second.engine_id, envelope("job-term", job))
    hub.wait_state("job-term", "finished")
    assert "resuming from checkpoint" in [s.message for s in hub.status["job-term"]]

    # The same job run uninterrupted by the CLI.
    job_file = tmp_path / "job.json"
    job_file.write_text(json.dumps(job))
    subprocess.run([str(engine_bin()), "run", str(job_file), "--out", str(tmp_path / "straight"),
                    "--threads", "1", "--quiet"], check=True)
    with result_of(data, "job-term") as a, h5py.File(tmp_path / "straight/result.h5", "r") as b:
        for name in ("time", "kinetic_energy", "packing_fraction", "energy_residual", "dissipated_friction_slip"):
            assert a["series"][name][:].tobytes() == b["series"][name][:].tobytes(), name
        assert sorted(a["snapshots"]) == sorted(b["snapshots"])
        last = sorted(a["snapshots"], key=int)[-1]
        for ds in ("positions", "velocities", "angular_velocities"):
            assert a[f"snapshots/{last}/{ds}"][:].tobytes() == b[f"snapshots/{last}/{ds}"][:].tobytes(), ds


def test_malformed_input_fails_with_a_message_and_the_worker_serves_on(hub, workers):
    w = workers("w-bad")
    hub.push(w.engine_id, b"{not json")  # no id to answer on: logged, nothing else
    status = hub.push_until_state(w, {"schema_version": 1, "job_id": "job-badfield",
                                      "job": {"restitution": {"model": "constant", "e": 1.5}}}, "failed")
    assert "restitution.e" in status.message
    status = hub.push_until_state(w, {"schema_version": 2, "job_id": "job-badversion", "job": {}}, "failed")
    assert "schema_version" in status.message
    status = hub.push_until_state(w, {"schema_version": 1, "job_id": "job-unknown", "job": {"bogus": 1}}, "failed")
    assert "bogus" in status.message
    # Whoever sees a job's final status may hand the worker the next one at once: it is
    # queued, never refused as busy (the worker stops being busy before that status goes).
    for k in range(10):
        status = hub.push_until_state(w, {"schema_version": 2, "job_id": f"job-next-{k}", "job": {}}, "failed")
        assert "schema_version" in status.message, status.message
    hub.push_until_state(w, envelope("job-good", SMALL_JOB), "finished", timeout=90)
    assert "not JSON" in w.output() and "busy" not in w.output()
    assert w.proc.poll() is None


def test_worker_keeps_computing_without_the_network_and_reconnects(tmp_path):
    from conftest import Hub, Worker
    first = Hub()
    endpoint = first.endpoint
    job = copy.deepcopy(SMALL_JOB)
    job["time"]["duration"] = 20.0
    w = Worker(first, tmp_path, tmp_path / "data", "w-net")
    try:
        first.push(w.engine_id, envelope("job-net", job))
        w.wait(lambda: len(first.frames.get("job-net", [])) >= 2, 60, "frames before the outage",
               context=lambda: f"(states so far: {first.states('job-net')})")
        step_before = first.frames["job-net"][-1].step
        first.close()  # the service side goes away
        time.sleep(2.0)
        second = Hub(endpoint=endpoint)  # and comes back on the same endpoint
        try:
            # A C++ host of Zenoh dies of SIGPIPE when a link is written after its peer went
            # away, unless the transport layer ignores it (engine/transport/src/session.rs):
            # w.wait fails at once, with the exit status, if the worker died.
            w.wait(lambda: second.frames.get("job-net"), 60, "frames after reconnecting")
            frame = second.frames["job-net"][-1]
            # It went on computing meanwhile: the first frame after the outage is well ahead.
            assert frame.step > step_before + 2000
            second.session.put(keys.job_control("job-net"),
                               codec.encode_control("job-net", codec.control_command_from_name("cancel"), "test"),
                               **keys.put_qos(keys.job_control("job-net")))
            second.wait_state("job-net", "cancelled", timeout=30)
        finally:
            second.close()
    finally:
        w.kill()
