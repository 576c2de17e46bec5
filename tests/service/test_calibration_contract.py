"""proto/calibration.json is the one definition of a calibration's choices (issue 31): the
REST models take their names from it, the loss module computes each impact statistic it
lists, and docs/calibration.md explains each sampler, pruner and statistic."""
from __future__ import annotations

import json
import pathlib

import numpy as np

import frazil_api
from frazil_api import calibration as api
from frazil_proto import impacts as impact_bins
from frazil_service import calibration_loss

ROOT = pathlib.Path(__file__).resolve().parents[2]
CONTRACT = json.loads((ROOT / "proto" / "calibration.json").read_text())


def test_the_rest_models_read_the_contract():
    assert (pathlib.Path(frazil_api.__file__).parent / "calibration.json").resolve() == \
        (ROOT / "proto" / "calibration.json").resolve()
    assert [s.value for s in api.Sampler] == [s["name"] for s in CONTRACT["samplers"]]
    assert [s.value for s in api.Pruner] == [s["name"] for s in CONTRACT["pruners"]]
    assert list(api.IMPACT_STATISTICS) == [s["name"] for s in CONTRACT["impact_statistics"]]
    assert [s.value for s in api.Scale] == CONTRACT["parameter"]["scales"]
    assert list(api.CALIBRATION_STATES) == CONTRACT["states"]["calibration"]


def test_every_impact_statistic_is_computed():
    w = 3
    data = impact_bins.Impacts(time=np.array([0.0, 0.1, 0.2]),
                               pair_speed=np.ones((w, 52), np.uint64), pair_restitution=np.ones((w, 20), np.uint64),
                               wall_speed=np.ones((w, 52), np.uint64), wall_restitution=np.ones((w, 20), np.uint64))
    for s in CONTRACT["impact_statistics"]:
        v = calibration_loss.impact_statistic(s["name"], data, 0.2)
        assert v is not None and np.isfinite(v), s["name"]


def test_the_docs_explain_every_choice():
    text = (ROOT / "docs" / "calibration.md").read_text()
    for key in ("samplers", "pruners", "impact_statistics"):
        for s in CONTRACT[key]:
            assert f"`{s['name']}`" in text, f"docs/calibration.md does not explain {key[:-1]} {s['name']}"
    assert "sum_k w_k r_k^2" in text
