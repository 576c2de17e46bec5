"""`frazil-engine validate` and `run` agree (issue 30): validate makes every check run makes,
the stability limit of dt included, and `--quiet` silences progress, never the refusal."""
from __future__ import annotations

import json
import subprocess

from conftest import engine_bin

OK_JOB = {"name": "ok", "insertion": {"grid": [4, 4, 3], "base_height": 0.03}, "time": {"duration": 0.002}}
# dt far above the Rayleigh-time limit of 1.5 mm ice spheres (5e-6 s): run refuses it.
BIG_DT = {**OK_JOB, "name": "big-dt", "time": {"duration": 0.03, "dt": 1e-3}}


def engine(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([str(engine_bin()), *map(str, args)], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_validate_refuses_the_dt_that_run_refuses_with_the_same_words(tmp_path):
    job = tmp_path / "big-dt.json"
    job.write_text(json.dumps(BIG_DT))
    v = engine("validate", job)
    r = engine("run", job, "--out", tmp_path / "out", "--quiet")
    assert v.returncode == 2 and r.returncode == 2, (v, r)
    assert "time.dt" in v.stderr and "exceeds the stability limit" in v.stderr, v.stderr
    assert v.stderr.strip() == r.stderr.strip(), (v.stderr, r.stderr)   # one function, one message
    assert not (tmp_path / "out").exists()                              # refused before anything is written
    # the older flag is accepted and changes nothing
    assert engine("validate", job, "--particles").stderr == v.stderr
    # the service's validator gives the same verdict
    b = subprocess.run(
        [str(engine_bin()), "validate", "-", "--batch"], input=json.dumps([{"job": BIG_DT}, {"job": OK_JOB}]),
        capture_output=True, text=True, timeout=120)
    verdicts = json.loads(b.stdout)
    assert b.returncode == 0 and verdicts[0]["ok"] is False and verdicts[0]["field"] == "time.dt", verdicts
    assert verdicts[1]["ok"] is True and verdicts[1]["particles"] == 48, verdicts


def test_validate_passes_a_job_that_runs_and_quiet_run_says_nothing_but_errors(tmp_path):
    job = tmp_path / "ok.json"
    job.write_text(json.dumps(OK_JOB))
    v = engine("validate", job)
    assert v.returncode == 0 and json.loads(v.stdout)["time"]["duration"] == 0.002, v.stderr
    r = engine("run", job, "--out", tmp_path / "out", "--quiet", "--threads", "1")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert (tmp_path / "out" / "result.h5").is_file()


def test_result_names_every_segment_that_ran_it(tmp_path):
    """Issue 29, provenance: a run stopped at step 200 and resumed on another instruction-set
    path and thread count keeps both segments (carried in its checkpoint), and the result's
    plain attributes name the one that finished it. The record never changes the bits."""
    import socket

    import h5py
    import numpy as np
    job = tmp_path / "ok.json"
    job.write_text(json.dumps(OK_JOB))
    out, whole = tmp_path / "split", tmp_path / "whole"
    r = engine("run", job, "--out", out, "--quiet", "--threads", "1", "--stop-at-step", "200")
    assert r.returncode == 3, r.stderr
    r = engine("resume", out, "--quiet", "--threads", "2", "--simd", "scalar")
    assert r.returncode == 0, r.stderr
    assert engine("run", job, "--out", whole, "--quiet").returncode == 0
    with h5py.File(out / "result.h5") as f, h5py.File(whole / "result.h5") as g:
        prov = json.loads(f.attrs["provenance"])
        segs = prov["segments"]
        assert [(s["kind"], s["first_step"], s["last_step"], s["threads"], s["simd"]) for s in segs][1] == \
            ("resume", 200, 400, 2, "scalar"), segs
        assert (segs[0]["kind"], segs[0]["first_step"], segs[0]["last_step"],
                segs[0]["threads"]) == ("run", 0, 200, 1), segs
        assert all(s["host"] == socket.gethostname() and s["worker_id"] == "" and s["started"].endswith("Z")
                   for s in segs), segs
        assert f.attrs["simd_path"].decode() == "scalar" and int(f.attrs["threads"]) == 2
        assert int(f.attrs["segments"]) == 2 and f.attrs["host"].decode() == socket.gethostname()
        assert abs(float(f.attrs["wall_seconds"]) - sum(s["wall_seconds"] for s in segs)) < 1e-12
        last = max(f["snapshots"], key=int)
        for name in ("positions", "velocities"):
            assert np.array_equal(f["snapshots"][last][name][:], g["snapshots"][last][name][:])
