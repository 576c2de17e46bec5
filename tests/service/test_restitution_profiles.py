"""The restitution profiles the service stores, plots and labels with are the engine's
(issue 30): e(v0) is computed by the engine alone.

Every model of the schema is admitted here; the profile stored at admission (what the
plots, the study labels and the recorder's document reply use) is checked against the
engine's impact solver (`frazil-engine impact --restitution`) at 20 speeds. The models'
own arithmetic is tested next to them, in engine/tests/test_restitution.cpp.
"""
from __future__ import annotations

import json
import pathlib
import subprocess

import numpy as np
import pytest

from svc_harness import ENGINE

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCHEMA = json.loads((ROOT / "proto" / "job.schema.json").read_text())
KNOWN = SCHEMA["definitions"]["restitution"]["properties"]["model"]["enum"]

# One document of every model the schema has (a model added without one fails
# test_every_model_is_checked), and a field of another model that it must refuse.
MODELS = {
    "constant": ({"model": "constant", "e": 0.7}, "v_c"),
    "higa": ({"model": "higa", "e_max": 0.89, "v_c": 0.5}, "e"),
    "table": ({"model": "table", "points": [[0.05, 0.95], [0.3, 0.8], [1.0, 0.5], [4.0, 0.25]]}, "e_max"),
    # Bridges, Hatzes & Lin (1984): frost-covered ice at 120-210 K.
    "power_law": ({"model": "power_law", "v_c": 7.7e-5, "p": 0.234}, "e_max"),
}
TINY = {"insertion": {"grid": [2, 2, 2]}, "time": {"duration": 0.001}}
SPEEDS = 20


@pytest.fixture(autouse=True)
def _engine():
    if not ENGINE.is_file():
        pytest.skip("engine not built")


def submit(client, **doc) -> dict:
    r = client.post("/v1/jobs", json={"job": {**TINY, **doc}})
    assert r.status_code == 201, r.text
    return r.json()


def stored(client, job_id: str) -> dict:
    from frazil_service.models import Job
    with client.app.state.ctx.db.read() as s:
        return s.get(Job, job_id).restitution


def impact(model: dict, v: float, pair: str) -> dict:
    r = subprocess.run([str(ENGINE), "impact", "--restitution", json.dumps(model), "--v", repr(v), "--pair", pair,
                        "--steps-per-contact", "400"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_every_model_is_checked():
    assert sorted(MODELS) == sorted(KNOWN)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_the_stored_profile_is_the_impact_solvers(shared_client, name):
    """The profile stored at admission, at 20 of its speeds over 0.01-10 m/s: e is the e
    the engine's impact solver chooses at first touch (to the bit) and measures after the
    rebound (to 2e-3), for the pairs and, with the model on the walls, for the walls."""
    model, _ = MODELS[name]
    job = submit(shared_client, restitution=model, wall={"restitution": {"model": "constant", "e": 0.42}})
    prof = stored(shared_client, job["id"])
    assert prof["pair"]["model"] == name and prof["wall"]["label"] == "e = 0.42"
    v, e = np.asarray(prof["pair"]["speeds"]), np.asarray(prof["pair"]["e"])
    inside = np.flatnonzero((v >= 0.01 * (1 - 1e-12)) & (v <= 10 * (1 + 1e-12)))
    picks = inside[np.round(np.linspace(0, len(inside) - 1, SPEEDS)).astype(int)]
    assert len(set(picks.tolist())) == SPEEDS
    for k in picks:
        got = impact(model, float(v[k]), "sphere-sphere")
        assert got["label"] == prof["pair"]["label"]
        assert got["e_target"] == e[k], (name, v[k])
        assert abs(got["e_measured"] - e[k]) < 2e-3, (name, v[k], got["e_measured"], e[k])
    # The walls' own profile, the same way (a few speeds: the same code path).
    wall = submit(shared_client, wall={"restitution": model})
    wprof = stored(shared_client, wall["id"])["wall"]
    for k in picks[::6]:
        got = impact(model, float(wprof["speeds"][k]), "sphere-wall")
        assert got["e_target"] == wprof["e"][k]
        assert abs(got["e_measured"] - wprof["e"][k]) < 2e-3


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("where", ["restitution", "wall.restitution"])
def test_a_foreign_field_is_refused_naming_it(shared_client, name, where):
    model, foreign = MODELS[name]
    bad = {**model, foreign: 0.5}
    doc = {"restitution": bad} if where == "restitution" else {"wall": {"restitution": bad}}
    r = shared_client.post("/v1/jobs", json={"job": {**TINY, **doc}})
    assert r.status_code == 422, r.text
    assert r.json()["field"] == f"{where}.{foreign}", r.json()


def test_an_unknown_model_is_a_422_listing_the_known_ones(shared_client):
    r = shared_client.post("/v1/jobs", json={"job": {**TINY, "restitution": {"model": "power", "e": 0.5}}})
    assert r.status_code == 422, r.text
    problem = r.json()
    assert problem["field"] == "restitution.model", problem
    for name in KNOWN:
        assert name in problem["detail"], problem


def test_study_labels_and_plots_are_the_engines(shared_client):
    """A restitution axis labels its members with the engine's labels; the COR plots of
    the study and of a member draw the stored profiles."""
    values = [MODELS["constant"][0], MODELS["higa"][0], MODELS["table"][0]]
    r = shared_client.post("/v1/studies", json={"base": TINY, "axes": [
        {"field": "restitution", "values": values}, {"field": "material.friction", "values": [0, 0.3]}]})
    assert r.status_code == 201, r.text
    study = r.json()
    labels = [m["label"] for m in study["members"]]
    engine = [json.loads(subprocess.run([str(ENGINE), "restitution", "-"], input=json.dumps({"restitution": m}),
                                        capture_output=True, text=True, timeout=60).stdout)["pair"]["label"]
              for m in values]
    assert engine == ["e = 0.7", "Higa e_max 0.89, v_c 0.5 m/s", "table (4 points)"]
    assert labels == [f"{lab}, friction {f}" for lab in engine for f in ("0", "0.3")], labels
    png = shared_client.get(f"/v1/studies/{study['id']}/plots/cor_profile.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    member = study["members"][0]["id"]
    assert shared_client.get(f"/v1/jobs/{member}/plots/cor_profile.png").status_code == 200


def test_a_job_admitted_before_0007_gets_the_engines_profile(shared_client):
    """Older rows stored none: the service asks the engine (frazil-engine restitution)."""
    from frazil_service import restitution
    from frazil_service.models import Job
    job = submit(shared_client, restitution=MODELS["higa"][0])
    ctx = shared_client.app.state.ctx
    with ctx.db.write() as s:
        row = s.get(Job, job["id"])
        kept = row.restitution
        row.restitution = None
    with ctx.db.read() as s:
        row = s.get(Job, job["id"])
        assert row.restitution is None
        assert restitution.of_job(ctx.settings, row) == kept
    assert shared_client.get(f"/v1/jobs/{job['id']}/plots/cor_profile.png").status_code == 200
