"""Helpers of the viewer-bridge tests: the real engine, the commands, free ports, the checks.

The engine binary is $FRAZIL_ENGINE_BIN, else build/bin/frazil-engine (`make build`); a
missing binary skips the tests that need a real run unless the variable is set.
"""
from __future__ import annotations

import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys

import h5py
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
for p in (ROOT / "proto" / "python", ROOT / "viewer", pathlib.Path(__file__).parent):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from frazil_viewer import layout, readback  # noqa: E402  (importable once the paths are in)

# The tiny job of the tests: 48 particles, 0.02 s, a snapshot every 0.005 s (5 frames),
# diagnostics every 200 steps (21 rows).
TINY_JOB = {"name": "viewer-tiny", "insertion": {"grid": [4, 4, 3]}, "time": {"duration": 0.02},
            "output": {"snapshot_interval": 0.005}}


def engine_bin() -> pathlib.Path:
    env = os.environ.get("FRAZIL_ENGINE_BIN")
    if env:
        p = pathlib.Path(env)
        assert p.is_file(), f"FRAZIL_ENGINE_BIN={env} does not exist"
        return p
    p = ROOT / os.environ.get("FRAZIL_BUILD_DIR", "build") / "bin" / "frazil-engine"
    if not p.is_file():
        pytest.skip(f"{p} not built (make build, or set FRAZIL_ENGINE_BIN)")
    return p


def record_cmd() -> list:
    """The frazil-record command of this checkout (the console script if installed)."""
    exe = shutil.which("frazil-record", path=str(pathlib.Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "frazil_viewer"]


def rerun_cli() -> list:
    """rerun's own CLI, from the rerun-sdk wheel of this interpreter."""
    exe = shutil.which("rerun", path=str(pathlib.Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "rerun"]


def subprocess_env() -> dict:
    env = dict(os.environ)
    extra = os.pathsep.join(str(p) for p in (ROOT / "proto" / "python", ROOT / "viewer"))
    env["PYTHONPATH"] = extra + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def run_engine(job: dict, out: pathlib.Path) -> pathlib.Path:
    exe = engine_bin()
    out.mkdir(parents=True, exist_ok=True)
    job_path = out / "job-input.json"
    job_path.write_text(json.dumps(job))
    v = subprocess.run([str(exe), "validate", str(job_path)], capture_output=True, text=True)
    assert v.returncode == 0, f"the test job does not validate: {v.stderr}"
    r = subprocess.run([str(exe), "run", str(job_path), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"frazil-engine run failed ({r.returncode}): {r.stderr}"
    return out / "result.h5"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def expected_from_result(path: pathlib.Path):
    with h5py.File(path, "r") as f:
        series = {n: f["series"][n][:] for n in f["series"]}
        snaps = []
        for key in sorted(f["snapshots"], key=int):
            s = f["snapshots"][key]
            snaps.append((float(s.attrs["time"]), int(s.attrs["step"]), s["positions"][:].astype(np.float32)))
        job = json.loads(f.attrs["job"])
    return series, snaps, job


def check_recording(rrd: pathlib.Path, result: pathlib.Path, recording_id: str) -> readback.Summary:
    """The checks shared by convert and live recordings: paths, frames, timelines, series."""
    series, snaps, job = expected_from_result(result)
    s = readback.summarize(rrd)
    assert s.application_id == layout.APPLICATION_ID
    assert s.recording_id == recording_id
    for ent in (layout.PARTICLES, layout.SLICE, layout.STATUS, layout.JOB, layout.COR_PROFILE, layout.COLORBAR,
                layout.DOMAIN):
        assert ent in s.entities, f"{ent} missing from {sorted(s.entities)}"
    assert {layout.JOB, layout.COR_PROFILE, layout.COLORBAR, layout.DOMAIN} <= s.static_entities
    assert "Position3D" in s.entities[layout.PARTICLES] and "Radius" in s.entities[layout.PARTICLES]
    assert "Text" in s.entities[layout.STATUS]

    # Frames: one per snapshot, at the snapshot's time and step, positions in float32.
    assert len(s.frame_times) == len(snaps)
    np.testing.assert_allclose(s.frame_times, [t for t, _, _ in snaps], rtol=0, atol=1e-9)
    assert list(s.frame_steps) == [st for _, st, _ in snaps]
    frames = readback.read_frames(rrd)
    assert len(frames) == len(snaps)
    for (t, step, pos), (t_exp, step_exp, pos_exp) in zip(frames, snaps):
        assert step == step_exp
        np.testing.assert_array_equal(pos, pos_exp)

    # Series: every /series name but the two timelines, row for row, values exact.
    names = sorted(n for n in series if n not in layout.INDEX_NAMES)
    assert sorted(s.series) == names
    for n in names:
        t, v = s.series[n]
        np.testing.assert_allclose(t, series["time"], rtol=0, atol=1e-9, err_msg=n)
        np.testing.assert_array_equal(v, series[n], err_msg=n)
        assert f"series/{n}" in s.entities

    # The job document (all defaults filled in) is the static `job` text.
    text = readback.read_component(rrd, layout.JOB, "Text", static=True)[-1][0]
    block = text.split("```json\n", 1)[1].split("\n```", 1)[0]
    assert json.loads(block) == job
    return s
