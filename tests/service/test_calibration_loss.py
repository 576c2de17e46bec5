"""The calibration loss on a real run's result.h5 (issue 31; proto/calibration.json "loss",
docs/calibration.md): its own series as the measurement give a loss of zero; a measurement
off by k sigma gives k^2; a curve weighs as one target; the intermediate loss reaches the
final one by the last target's time; the impact statistics are the histograms' (the engine
run here is the real binary, `frazil-engine run`)."""
from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from svc_harness import ENGINE, TINY_JOB

from frazil_proto import impacts as impact_bins
from frazil_service import calibration_loss as cl
from frazil_service.results import read_series


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("loss")
    (d / "job.json").write_text(json.dumps(TINY_JOB))
    subprocess.run([str(ENGINE), "run", str(d / "job.json"), "--out", str(d / "out")], check=True, capture_output=True)
    path = d / "out" / "result.h5"
    return read_series(path), impact_bins.read(path), float(TINY_JOB["time"]["duration"])


def at(series, name, t):
    return float(np.interp(t, series["time"], series[name]))


def test_its_own_series_give_zero_and_k_sigma_gives_k_squared(run):
    series, imp, end = run
    t = 0.02
    ke = at(series, "kinetic_energy", t)
    curve_t = [0.005, 0.01, 0.015, 0.02]
    curve_v = [at(series, "kinetic_energy", x) for x in curve_t]
    exact = [{"name": "p", "series": "kinetic_energy", "time": t, "value": ke, "sigma": 1e-4},
             {"name": "c", "series": "kinetic_energy", "curve": {"time": curve_t, "value": curve_v}, "sigma": 0.05,
              "space": "log"},
             {"name": "i", "impacts": "wall_impacts", "value": cl.impact_statistic("wall_impacts", imp, end), "sigma": 1}]
    loss, values = cl.evaluate(exact, series, imp, end)
    assert loss == pytest.approx(0.0, abs=1e-18) and all(v["within_sigma"] for v in values)
    # 2 sigma off at a point: r^2 = 4, times its weight 3; a whole curve 10 % high in log
    # space with sigma 0.05: each point's r = ln(1.1) / 0.05, the curve's r^2 their mean.
    off = [{**exact[0], "value": ke + 2e-4, "weight": 3.0},
           {**exact[1], "curve": {"time": curve_t, "value": [v * 1.1 for v in curve_v]}}]
    loss, values = cl.evaluate(off, series, imp, end)
    assert values[0]["residual_squared"] == pytest.approx(4.0, rel=1e-9)
    assert values[1]["residual_squared"] == pytest.approx((math.log(1.1) / 0.05) ** 2, rel=1e-9)
    assert loss == pytest.approx(12.0 + (math.log(1.1) / 0.05) ** 2, rel=1e-9)
    assert values[0]["within_sigma"] is False


def test_the_intermediate_loss_foresees_the_final_one(run):
    series, imp, end = run
    curve_t = [0.005, 0.01, 0.015, 0.02]
    tg = [{"name": "c", "series": "kinetic_energy", "curve": {"time": curve_t,
                                                              "value": [2 * at(series, "kinetic_energy", x) for x in curve_t]},
           "sigma": 0.1, "space": "log"},
          {"name": "p", "series": "mean_speed", "time": 0.025, "value": 1.0, "sigma": 0.5}]
    final, _ = cl.evaluate(tg, series, imp, end)
    before, vals = cl.evaluate(tg, series, imp, end, upto=0.001)
    assert before == 0.0 and vals[0]["residual_squared"] is None and vals[1]["simulated"] is None
    # Half the curve seen: its mean so far (every point here is off by the same ln 2).
    half, _ = cl.evaluate(tg, series, imp, end, upto=0.0101)
    assert half == pytest.approx((math.log(2) / 0.1) ** 2, rel=1e-9)
    after, _ = cl.evaluate(tg, series, imp, end, upto=0.026)
    assert after == pytest.approx(final, rel=1e-12)
    with pytest.raises(cl.LossError):
        cl.evaluate([{**tg[1], "time": end + 1.0}], series, imp, end)


def test_impact_statistics_are_the_histograms(run):
    series, imp, end = run
    speeds = imp.pair_speed.sum(axis=0).astype(float) + 0  # every window
    assert cl.impact_statistic("pair_impacts", imp, end) == pytest.approx(speeds.sum())
    e = impact_bins.speed_edges()
    centres = np.concatenate([[e[0]], np.sqrt(e[:-1] * e[1:]), [e[-1]]])
    if speeds.sum() > 0:
        assert cl.impact_statistic("pair_speed_mean", imp, end) == pytest.approx((speeds * centres).sum() / speeds.sum())
        med = cl.impact_statistic("pair_speed_median", imp, end)
        below = speeds[:int(np.searchsorted(e, med, side="right"))].sum()
        assert below >= speeds.sum() / 2 - speeds.max()
    # The constant model chooses e = 0.5 for every contact: its mean is its bin's centre.
    rest = cl.impact_statistic("pair_restitution_mean", imp, end)
    if rest is not None:
        assert rest == pytest.approx(0.525, abs=1e-9)
    # Up to t = 0 only the contacts already in touch at the start count.
    assert cl.impact_statistic("wall_impacts", imp, 0.0) <= cl.impact_statistic("wall_impacts", imp, end)
