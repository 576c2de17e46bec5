"""The COR profile the recorder draws, and the speed colour scale.

The recorder has no e(v0) of its own (issue 30): it draws the profiles the engine sampled
(`frazil-engine restitution`, the restitution.json of a run, or the service's document
reply); the models themselves are tested next to them, in engine/tests/test_restitution.cpp.
"""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from viewer_support import engine_bin

from frazil_viewer import colormap, layout, readback
from frazil_viewer.recording import JobRecording


def engine_profiles(job: dict) -> dict:
    out = subprocess.run([str(engine_bin()), "restitution", "-"], input=json.dumps(job), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_the_recorder_draws_the_engines_profiles_and_labels(tmp_path):
    """Pairs and walls each drawn as the engine sampled them (up to the axis' 3 m/s), each
    labelled with the engine's own label; nothing drawn without the engine's profiles."""
    job = {"restitution": {"model": "higa", "e_max": 0.89, "v_c": 0.5},
           "wall": {"restitution": {"model": "constant", "e": 0.3}}}
    profiles = engine_profiles(job)
    rec = JobRecording("cor", tmp_path / "cor.rrd")
    rec.log_job(job, profiles)
    bare = JobRecording("bare", tmp_path / "bare.rrd")
    bare.log_job(job)
    rec.close()
    bare.close()
    for path, prof in ((layout.COR_PROFILE, profiles["pair"]), (f"{layout.COR_PROFILE}/wall", profiles["wall"])):
        strips = readback.read_component(tmp_path / "cor.rrd", path, "LineStrip2D", static=True)
        drawn = np.asarray(strips[-1][0], dtype=float)
        v, e = np.asarray(prof["speeds"]), np.asarray(prof["e"])
        np.testing.assert_array_equal(drawn[:, 0], v[v <= 3.0].astype(np.float32))
        np.testing.assert_array_equal(drawn[:, 1], e[v <= 3.0].astype(np.float32))
    legend = readback.read_component(tmp_path / "cor.rrd", f"{layout.COR_PROFILE}/legend", "Text",
                                     static=True)[-1]
    assert legend == [f"particle-particle: {profiles['pair']['label']}", f"particle-wall: {profiles['wall']['label']}"]
    assert legend[0].endswith("Higa e_max 0.89, v_c 0.5 m/s") and legend[1].endswith("e = 0.3")
    assert layout.COR_PROFILE not in readback.summarize(tmp_path / "bare.rrd").static_entities


def test_speed_colours_are_viridis_clipped():
    vel = np.array([[0, 0, 0], [0, 0, -0.75], [3, 0, 0], [0.9, 1.2, 0]], np.float32)   # 0, 0.75, 3, 1.5 m/s
    idx = colormap.speed_index(vel, 1.5)
    assert list(idx) == [0, 127, 255, 255]
    c = colormap.speed_colors(vel, 1.5)
    assert c.dtype == np.uint32
    assert c[0] == 0x440154FF and c[2] == 0xFDE725FF      # viridis ends, opaque
    # The table rises in luminance from slow to fast (a perceptually ordered map), up to
    # the 8-bit rounding of neighbouring entries.
    lum = colormap.VIRIDIS_RGB.astype(float) @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(lum) > -0.5) and np.all(np.diff(lum[::8]) > 0)
