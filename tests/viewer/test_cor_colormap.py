"""The COR profile the recorder draws, and the speed colour scale."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from viewer_support import engine_bin

from frazil_proto import restitution as cor
from frazil_viewer import colormap


def test_constant_and_floors():
    v = np.array([0.0, 1e-6, 0.5, 3.0])
    np.testing.assert_array_equal(cor.restitution({"model": "constant", "e": 0.5}, v), 0.5)
    # e_min floors any model; e is clamped to at most 1.
    np.testing.assert_array_equal(cor.restitution({"model": "constant", "e": 0.005}, v), 0.01)
    np.testing.assert_array_equal(cor.restitution({"model": "constant", "e": 0.005, "e_min": 0.002}, v), 0.005)


def test_higa_closed_form():
    m = {"model": "higa", "e_max": 0.89, "v_c": 0.5}
    v = np.array([0.0, 0.1, 0.5, 5.0, 50.0])
    e = cor.restitution(m, v)
    # e_max up to v_c; (v/v_c)^(-log10(v/v_c)) = 10^-1 at 10 v_c, 10^-4 at 100 v_c (then the floor).
    np.testing.assert_allclose(e, [0.89, 0.89, 0.89, 0.089, 0.01], rtol=1e-12)
    assert np.all(np.diff(cor.restitution(m, np.linspace(0.5, 10, 200))) <= 0)


@pytest.mark.parametrize("v0", [0.3, 0.7, 1.3, 2.5])
def test_higa_matches_the_engine(v0):
    """The engine's own e_target for one impact (frazil-engine impact) is the same profile."""
    out = subprocess.run([str(engine_bin()), "impact", "--v", str(v0), "--model", "higa", "--e-max", "0.89",
                          "--v-c", "0.5", "--pair", "sphere-wall"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    e_engine = json.loads(out.stdout)["e_target"]
    e_here = float(cor.restitution({"model": "higa", "e_max": 0.89, "v_c": 0.5}, v0))
    assert e_here == pytest.approx(e_engine, rel=1e-12)


def test_table_is_monotone_pchip_in_log_v_and_clamped():
    pts = [[0.1, 0.9], [0.5, 0.85], [1.0, 0.6], [3.0, 0.3]]
    m = {"model": "table", "points": pts}
    # Through the points, clamped outside them.
    np.testing.assert_allclose(cor.restitution(m, [p[0] for p in pts]), [p[1] for p in pts], rtol=1e-12)
    np.testing.assert_allclose(cor.restitution(m, [0.01, 10.0]), [0.9, 0.3])
    v = np.geomspace(0.1, 3.0, 500)
    e = cor.restitution(m, v)
    assert np.all(np.diff(e) <= 1e-15), "PCHIP keeps monotone data monotone"
    assert e.max() <= 0.9 + 1e-12 and e.min() >= 0.3 - 1e-12
    # Two points: a straight line in log v.
    two = {"model": "table", "points": [[0.1, 0.8], [10.0, 0.4]]}
    np.testing.assert_allclose(cor.restitution(two, 1.0), 0.6, rtol=1e-12)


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
