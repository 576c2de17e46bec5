"""The API's conventions: every error RFC 9457 problem details naming the field, 201
answers with Location, explicit operation ids, an ETag on GET /v1/jobs/{id}, a plot for
every series. In-process app (tmp SQLite, no Zenoh); the real-service side is in
tests/client and test_service_fuzz.py (every error schemathesis provokes is a problem)."""
from __future__ import annotations

import re

import h5py
import numpy as np
import pytest

from frazil_proto import diagnostics

PROBLEM_KEYS = {"type", "title", "status", "detail", "instance", "field", "errors"}


def assert_problem(r, status: int, field=None, detail_has: str = ""):
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json", r.headers
    p = r.json()
    assert set(p) == PROBLEM_KEYS, p
    assert p["status"] == status and p["type"] == "about:blank" and p["title"], p
    assert p["field"] == field, p
    assert detail_has in p["detail"], p
    return p


def test_errors_are_problem_details(app_client):
    c = app_client
    p = assert_problem(c.get("/v1/jobs/job-000000000000"), 404, None, "no job 'job-000000000000'")
    assert p["instance"] == "/v1/jobs/job-000000000000" and p["errors"] == []
    p = assert_problem(c.get("/v1/jobs", params={"limit": 0}), 422, "limit", "limit: ")
    assert p["errors"][0]["loc"] == ["query", "limit"]
    assert_problem(c.post("/v1/jobs", json={"job": {"insertion": {"grid": [4, 0, 3]}}}), 422,
                   "insertion.grid[1]")
    assert_problem(c.post("/v1/jobs", json={"job": {}, "priority": 11}), 422, "priority")
    assert_problem(c.post("/v1/studies", json={"preset": "paper", "size": "huge"}), 422, "size", "huge")
    assert_problem(c.get("/v1/nothing"), 404, None, "Not Found")
    assert_problem(c.put("/v1/jobs"), 405, None)
    assert_problem(c.get("/v1/jobs/job-1/plots/no_such_series.png"), 422, "name")
    job = c.post("/v1/jobs", json={"job": {}}).json()
    c.post(f"/v1/jobs/{job['id']}/cancel")
    assert_problem(c.post(f"/v1/jobs/{job['id']}/cancel"), 409, None, "already cancelled")
    assert_problem(c.get(f"/v1/jobs/{job['id']}/result.h5"), 404, None, "no result")


def test_auth_errors_are_problem_details(app_factory):
    c, _ = app_factory(auth="on")
    r = c.get("/v1/jobs")
    assert_problem(r, 401, None, "authentication required")
    assert r.headers["www-authenticate"] == "Bearer"
    assert_problem(c.get("/v1/me", headers={"Authorization": "Bearer nope"}), 401, None, "invalid token")


def test_created_answers_carry_location(app_client, tmp_path):
    c = app_client
    r = c.post("/v1/jobs", json={"job": {"insertion": {"grid": [4, 4, 3]}}})
    assert r.status_code == 201 and r.headers["location"] == f"/v1/jobs/{r.json()['id']}"
    assert c.get(r.headers["location"]).json()["id"] == r.json()["id"]
    r = c.post("/v1/studies", json={"preset": "paper", "size": "tiny"})
    assert r.status_code == 201 and r.headers["location"] == f"/v1/studies/{r.json()['id']}"
    assert c.get(r.headers["location"]).json()["jobs"] == 10
    bed = tmp_path / "bed.h5"
    with h5py.File(bed, "w") as f:
        f["positions"] = np.array([[0.01, 0.01, 0.01], [0.03, 0.01, 0.01]])
    r = c.post("/v1/packings?name=bed", content=bed.read_bytes(),
               headers={"content-type": "application/octet-stream"})
    assert r.status_code == 201, r.text
    assert r.headers["location"] == f"/v1/packings/{r.json()['id']}"
    assert c.get(r.headers["location"]).json()["particles"] == 2


def test_operation_ids_are_explicit_and_unique(app_client):
    spec = app_client.get("/openapi.json").json()
    ids = [op["operationId"] for ops in spec["paths"].values() for op in ops.values()]
    # 33, and issue 29's seven: patch_job, get/put_job_sharing, get_job_result_xdmf, patch_study,
    # get/put_study_sharing; issue 31's three: get_calibration_trials and the convergence and
    # targets plots.
    assert len(ids) == len(set(ids)) == 43
    for i in ids:  # FastAPI's generated ids look like create_job_v1_jobs_post
        assert re.fullmatch(r"(get|list|create|cancel|delete|upload|continue|add|patch|put)_[a-z_]+", i) \
            and "_v1_" not in i, i
    assert {"create_job", "get_job", "list_jobs", "get_job_plot", "create_study", "get_study_plot", "patch_job",
            "put_job_sharing", "get_job_sharing", "get_job_result_xdmf", "patch_study", "put_study_sharing",
            "get_study_sharing"} <= set(ids)


def test_every_operation_documents_problem_details(app_client):
    spec = app_client.get("/openapi.json").json()
    assert "Problem" in spec["components"]["schemas"] and "HTTPValidationError" not in spec["components"]["schemas"]
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            errors = {k: v for k, v in op["responses"].items() if k[0] in "45"}
            assert "4XX" in errors, (method, path)
            for v in errors.values():
                assert list(v["content"]) == ["application/problem+json"], (method, path, v)


def test_get_job_has_an_etag_and_answers_304_while_unchanged(app_client):
    c = app_client
    job = c.post("/v1/jobs", json={"job": {}}).json()
    r = c.get(f"/v1/jobs/{job['id']}")
    etag = r.headers["etag"]
    assert re.fullmatch(r'"[0-9a-f]{24}"', etag) and r.headers["cache-control"] == "no-cache"
    for inm in (etag, f"W/{etag}", f'"x", {etag}', "*"):
        r = c.get(f"/v1/jobs/{job['id']}", headers={"If-None-Match": inm})
        assert r.status_code == 304 and r.content == b"" and r.headers["etag"] == etag, inm
    assert c.get(f"/v1/jobs/{job['id']}", headers={"If-None-Match": '"x"'}).status_code == 200
    c.post(f"/v1/jobs/{job['id']}/cancel")
    r = c.get(f"/v1/jobs/{job['id']}", headers={"If-None-Match": etag})
    assert r.status_code == 200 and r.json()["state"] == "cancelled" and r.headers["etag"] != etag


def test_a_plot_for_every_series(app_client):
    spec = app_client.get("/openapi.json").json()
    for path in ("/v1/jobs/{job_id}/plots/{name}.png", "/v1/studies/{study_id}/plots/{name}.png"):
        (param,) = [p for p in spec["paths"][path]["get"]["parameters"] if p["name"] == "name"]
        ref = param["schema"]["$ref"].rsplit("/", 1)[-1]
        names = spec["components"]["schemas"][ref]["enum"]
        assert names == [n for n in diagnostics.series() if n != "time"] + ["cor_profile"]
    job = app_client.post("/v1/jobs", json={"job": {}}).json()
    assert job["links"]["plots"] == f"/v1/jobs/{job['id']}/plots/{{name}}.png"
    r = app_client.get(f"/v1/jobs/{job['id']}/plots/cor_profile.png")
    assert r.status_code == 200 and r.content.startswith(b"\x89PNG")
    assert_problem(app_client.get(f"/v1/jobs/{job['id']}/plots/coordination_number.png"), 404, None,
                   "no series yet")
