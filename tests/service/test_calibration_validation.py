"""A calibration study's bad input (issue 31): each is a 422 naming the parameter or target,
or a 429 for a budget above the quota, and nothing is stored or queued. In-process service on
a real SQLite file; the engine's validator checks the base job and the box's corners."""
from __future__ import annotations

import json

import pytest

from svc_harness import TINY_JOB

PARAM = {"field": "restitution.e", "low": 0.3, "high": 0.95}
TARGET = {"series": "kinetic_energy", "time": 0.02, "value": 1e-3, "sigma": 1e-4}


def body(**over) -> dict:
    spec = {"parameters": [PARAM], "targets": [TARGET], "trials": 4, "parallel": 2}
    spec.update(over)
    return {"name": "cal", "base": TINY_JOB, "calibrate": spec}


def assert_nothing_stored(client):
    assert client.get("/v1/studies").json()["total"] == 0
    assert client.get("/v1/jobs").json()["total"] == 0


CASES = [
    ("not a field", {"parameters": [{**PARAM, "field": "restitution.colour"}]}, "parameters[0].field", "restitution.colour"),
    ("not a number field", {"parameters": [{**PARAM, "field": "insertion.grid"}]}, "parameters[0].field", "insertion.grid"),
    ("another model's field", {"parameters": [{**PARAM, "field": "restitution.v_c"}]}, "parameters[0].field", "v_c"),
    ("inverted bounds", {"parameters": [{**PARAM, "low": 0.9, "high": 0.3}]}, "parameters[0]", "inverted"),
    ("empty bounds", {"parameters": [{**PARAM, "low": 0.5, "high": 0.5}]}, "parameters[0]", "empty"),
    ("e above 1", {"parameters": [{**PARAM, "high": 1.2}]}, "parameters[0]", "maximum 1"),
    ("negative friction", {"parameters": [{"field": "material.friction", "low": -0.1, "high": 0.5}]}, "parameters[0]",
     "minimum 0"),
    ("log scale from 0", {"parameters": [{"field": "material.friction", "low": 0, "high": 0.5, "scale": "log"}]},
     "parameters[0]", "low > 0"),
    ("unknown series", {"targets": [{**TARGET, "series": "temperature"}]}, "targets[0].series", "temperature"),
    ("time past the end", {"targets": [{**TARGET, "time": 5.0}]}, "targets[0].time", "outside the job's duration"),
    ("curve past the end", {"targets": [{"series": "kinetic_energy", "curve": {"time": [0.01, 9.0], "value": [1, 2]},
                                         "sigma": 0.1}]}, "targets[0].curve.time[1]", "outside"),
    ("non-increasing curve", {"targets": [{"series": "kinetic_energy", "curve": {"time": [0.02, 0.01], "value": [1, 2]},
                                           "sigma": 0.1}]}, "targets[0].curve", "increase"),
    ("one-point curve", {"targets": [{"series": "kinetic_energy", "curve": {"csv": "time,value\n0.01,1\n"},
                                      "sigma": 0.1}]}, "targets[0].curve", "at least two points"),
    ("bad CSV", {"targets": [{"series": "kinetic_energy", "curve": {"csv": "t,v\n0.01,1\n0.02,x\n"}, "sigma": 0.1}]},
     "targets[0].curve", "CSV line 3"),
    ("unknown impact statistic", {"targets": [{"impacts": "pair_temperature", "value": 1, "sigma": 1}]}, "targets[0]",
     "pair_temperature"),
    ("no quantity", {"targets": [{"value": 1, "sigma": 1}]}, "targets[0]", "one quantity"),
    ("zero sigma", {"targets": [{**TARGET, "sigma": 0}]}, "targets[0].sigma", ""),
    ("log of a negative", {"targets": [{**TARGET, "value": -1, "space": "log"}]}, "targets[0]", "positive"),
    ("no trials", {"trials": 0}, "trials", ""),
    ("unknown sampler", {"sampler": "grid"}, "sampler", ""),
    ("twice the same parameter", {"parameters": [PARAM, PARAM]}, "calibrate", "twice"),
]


@pytest.mark.parametrize("why,over,field,words", CASES, ids=[c[0] for c in CASES])
def test_bad_calibration_is_a_422_naming_the_field(app_client, why, over, field, words):
    r = app_client.post("/v1/studies", json=body(**over))
    assert r.status_code == 422, r.text
    problem = r.json()
    assert problem["field"].startswith(f"calibrate.{field}" if field != "calibrate" else "calibrate"), problem
    assert words in problem["detail"], problem
    assert_nothing_stored(app_client)


def test_nan_in_a_curve_is_a_422(app_client):
    text = json.dumps(body(targets=[{"series": "kinetic_energy", "curve": {"time": [0.01, 0.02], "value": [1.0, "NAN"]},
                                     "sigma": 0.1}])).replace('"NAN"', "NaN")
    r = app_client.post("/v1/studies", content=text, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    assert "finite" in r.json()["detail"] and r.json()["field"].startswith("calibrate.targets[0].curve")
    assert_nothing_stored(app_client)


def test_a_calibration_takes_no_preset_or_axes(app_client):
    b = body()
    b["axes"] = [{"field": "material.friction", "values": [0, 0.3]}]
    r = app_client.post("/v1/studies", json=b)
    assert r.status_code == 422 and r.json()["field"] == "axes"
    assert_nothing_stored(app_client)


def test_a_budget_above_the_quota_is_refused_before_anything_is_queued(app_factory):
    from frazil_service.auth import add_user
    # A tiny trial charges about 3e5 particle-steps: 400 of them are over 1e7, 3 are not.
    client, settings = app_factory(max_particle_steps=1e7)
    token = add_user(client.app.state.ctx.db, "carol")
    h = {"Authorization": f"Bearer {token}"}
    r = client.post("/v1/studies", json=body(trials=400, parallel=2), headers=h)
    assert r.status_code == 429, r.text
    assert "max_particle_steps" in r.json()["detail"]
    assert client.get("/v1/studies", headers=h).json()["total"] == 0
    assert client.get("/v1/jobs", headers=h, params={"state": ["queued", "running"]}).json()["total"] == 0
    # A budget inside the quota is taken; the driver queues at most `parallel` trials.
    ok = client.post("/v1/studies", json=body(trials=3, parallel=2), headers=h)
    assert ok.status_code == 201, ok.text


def test_trials_are_queued_as_members_parallel_at_a_time_and_members_cannot_be_added(app_client):
    from svc_harness import wait_for
    r = app_client.post("/v1/studies", json=body(trials=5, parallel=2))
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["state"] == "running" and r.json()["calibration"]["state"] == "running"
    assert wait_for(lambda: len(app_client.get(f"/v1/studies/{sid}").json()["members"]) == 2, 30)
    detail = app_client.get(f"/v1/studies/{sid}").json()
    assert [m["label"].split(":")[0] for m in detail["members"]] == ["trial 0", "trial 1"]
    assert all(m["state"] == "queued" for m in detail["members"])  # no worker here: they wait their turn
    jobs = app_client.get("/v1/jobs", params={"study": sid}).json()
    assert jobs["total"] == 2  # ordinary jobs, in `frazil list`
    add = app_client.post(f"/v1/studies/{sid}/members", json={"members": [{"label": "x", "job": TINY_JOB}]})
    assert add.status_code == 422 and "its trials" in add.json()["detail"]
    assert app_client.get(f"/v1/studies/{sid}/trials").json()["trials_planned"] == 5
    # Deleting the study takes its calibration and Optuna's journal with it.
    assert app_client.delete(f"/v1/studies/{sid}").status_code == 204
    from sqlalchemy import func, select

    from frazil_service.models import Calibration, CalibrationLog
    db = app_client.app.state.ctx.db
    with db.read() as s:
        assert s.execute(select(func.count()).select_from(Calibration)).scalar_one() == 0
        assert s.execute(select(func.count()).select_from(CalibrationLog)).scalar_one() == 0
    assert app_client.get(f"/v1/studies/{sid}/trials").status_code == 404


def test_another_users_calibration_is_not_there(app_factory):
    """Nothing of one user's calibration reaches another (docs/security.md): its detail, its
    trials and plots are a 404, its cancel too; the owner's own requests still work."""
    from frazil_service.auth import add_user
    client, _ = app_factory()
    db = client.app.state.ctx.db
    a = {"Authorization": f"Bearer {add_user(db, 'ann')}"}
    b = {"Authorization": f"Bearer {add_user(db, 'ben')}"}
    sid = client.post("/v1/studies", json=body(trials=2), headers=a).json()["id"]
    for path in (f"/v1/studies/{sid}", f"/v1/studies/{sid}/trials", f"/v1/studies/{sid}/plots/calibration/convergence.png",
                 f"/v1/studies/{sid}/plots/calibration/targets.png"):
        assert client.get(path, headers=b).status_code == 404, path
        assert client.get(path, headers=a).status_code == 200, path
    assert client.post(f"/v1/studies/{sid}/cancel", headers=b).status_code == 404
    assert client.get("/v1/studies", headers=b).json()["total"] == 0
    assert client.post(f"/v1/studies/{sid}/cancel", headers=a).json()["state"] == "cancelled"


def test_cmaes_over_two_parameters_runs_its_trials(app_factory, tmp_path):
    """The cmaes sampler over two parameters (one on a log scale): after its two startup
    trials CMA-ES proposes the rest, each inside the box; every trial runs (the real engine,
    on the service's DATA) and is told its loss; the study ends with the calibrated run."""
    import time

    from frazil_service.dispatch import Dispatcher
    from svc_harness import run_one_handed_out
    client, _ = app_factory()
    ctx = client.app.state.ctx
    params = [{"field": "material.friction", "low": 0.05, "high": 0.6, "scale": "log"},
              {"field": "restitution.e", "low": 0.3, "high": 0.9}]
    r = client.post("/v1/studies", json=body(parameters=params, trials=5, parallel=1, sampler="cmaes",
                                             startup_trials=2, pruner="none"))
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    d = Dispatcher(ctx.settings, ctx.db)
    end = time.monotonic() + 120
    while client.get(f"/v1/studies/{sid}").json()["state"] == "running" and time.monotonic() < end:
        if not run_one_handed_out(ctx, d, "cmaes-w", tmp_path):
            time.sleep(0.05)
    cal = client.get(f"/v1/studies/{sid}").json()["calibration"]
    assert cal["state"] == "finished", cal
    assert [t["state"] for t in cal["trials"]] == ["complete"] * 5
    for t in cal["trials"]:
        assert 0.05 <= t["params"]["material.friction"] <= 0.6 and 0.3 <= t["params"]["restitution.e"] <= 0.9
    assert len({(t["params"]["material.friction"], t["params"]["restitution.e"]) for t in cal["trials"]}) == 5
    assert cal["best_loss"] == min(t["loss"] for t in cal["trials"])
