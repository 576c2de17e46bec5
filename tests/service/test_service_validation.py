"""The job model accepts exactly the documents of proto/job.schema.json: every valid
example is accepted, every invalid one rejected with 422 naming the field."""
from __future__ import annotations

import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "proto" / "examples"
EXPECTED = json.loads((EXAMPLES / "invalid" / "expected_errors.json").read_text())
VALID = sorted((EXAMPLES / "valid").glob("*.json"))
INVALID = sorted(p for p in (EXAMPLES / "invalid").glob("*.json") if p.name != "expected_errors.json")


def test_every_invalid_example_is_listed():
    assert {p.name for p in INVALID} == set(EXPECTED) - {"$comment"}


@pytest.mark.parametrize("path", VALID, ids=lambda p: p.name)
def test_valid_examples_are_accepted(shared_client, path):
    doc = json.loads(path.read_text())
    r = shared_client.post("/v1/jobs", json={"job": doc})
    assert r.status_code == 201, r.text
    body = r.json()
    # issue 29: `submitted` is the document as it came, `job` the engine's filled one
    assert body["state"] == "queued" and body["submitted"] == doc and body["job"]["schema_version"] == 1
    assert body["particles"] > 0 and body["steps"] > 0


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.name)
def test_invalid_examples_are_rejected_naming_the_field(shared_client, path):
    doc = json.loads(path.read_text())
    r = shared_client.post("/v1/jobs", json={"job": doc})
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == "application/problem+json", r.headers
    problem = r.json()
    err = problem["errors"][0]
    want = EXPECTED[path.name]
    assert err["field"] == want["field"] == problem["field"], problem
    assert problem["detail"].startswith(f"{want['field']}: ") and problem["status"] == 422, problem
    assert want["contains"] in err["msg"], err
    # loc is pydantic style: body, job, then the path of the field
    from frazil_service.jobdoc import JobDocumentError
    assert err["loc"] == ["body", "job", *JobDocumentError(want["field"], "").loc]


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.name)
def test_invalid_examples_are_rejected_as_study_base(shared_client, path):
    r = shared_client.post("/v1/studies", json={"base": json.loads(path.read_text()),
                                              "axes": [{"field": "name", "values": ["a", "b"]}]})
    assert r.status_code == 422, r.text
    assert r.json()["field"] == r.json()["errors"][0]["field"] == EXPECTED[path.name]["field"]


def test_the_examples_match_the_engine(shared_client):
    """The service's field and the engine's (frazil-engine validate / run) agree."""
    from svc_harness import ENGINE
    import subprocess
    if not ENGINE.is_file():
        pytest.skip("engine not built")
    for path in INVALID:
        r = subprocess.run([str(ENGINE), "run", str(path), "--out", "/nonexistent/none"], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2, (path.name, r.stderr)
        assert EXPECTED[path.name]["field"] in r.stderr, (path.name, r.stderr)


@pytest.mark.parametrize("doc,field", [
    ({"time": {"duration": float("nan")}}, "time.duration"),
    ({"insertion": {"grid": [10 ** 30, 2, 2]}}, "insertion.grid[0]"),  # past int64: a JSON number, not an integer
    ({"insertion": {"grid": [2147483648, 1, 1]}}, "insertion.grid"),  # wrapped to a negative count before
    ({"time": {"duration": 1e300, "dt": 1e-300}}, "time.duration"),
    ({"contact": {"damping": {"model": "generalised"}}}, "contact.damping.b"),
    ({"contact": {"damping": {"model": "tsuji", "b": 0.3}}}, "contact.damping.b"),
    ({"insertion": {"radius": 0.02, "radius_max": 0.01}}, "insertion.radius_max"),
    ({"insertion": {"kind": "hdf5"}}, "insertion.path"),
    ({"domain": {"size_x": 0.01}}, "domain.size_x"),
    ({"insertion": {"grid": [4, 4, 4]}, "domain": {"size_y": 0.1}}, "domain.size_y"),
    ({"insertion": {"base_height": 0.001}}, "insertion.base_height"),
    ({"restitution": {"model": "constant", "e": 0.005}}, "restitution.e"),
    ({"wall": {"restitution": {"model": "table", "points": [[1, 0.5], [1, 0.4]]}}}, "wall.restitution.points[1]"),
    ({"schema_version": 2}, "schema_version"),
    ({"insertion": {"grid": [1, 2]}}, "insertion.grid"),
])
def test_engine_checks(shared_client, doc, field):
    import math
    body = json.dumps({"job": doc}, allow_nan=True)
    r = shared_client.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    got = r.json()["errors"][0]
    assert got.get("field") == field or (math.isnan(doc.get("time", {}).get("duration", 0) or 0)), got


def test_not_an_object(shared_client):
    for bad in ([], "x", 3, None):
        assert shared_client.post("/v1/jobs", json={"job": bad}).status_code == 422
    assert shared_client.post("/v1/jobs", json={"job": {}, "extra": 1}).status_code == 422
    assert shared_client.post("/v1/jobs", content=b"{not json", headers={"content-type": "application/json"}).status_code == 422


def test_request_size_limit(app_factory):
    client, _ = app_factory(max_request_bytes=2000)
    r = client.post("/v1/jobs", json={"job": {"name": "x" * 150}, "priority": 0})
    assert r.status_code == 201
    r = client.post("/v1/jobs", content=b'{"job": {"name": "' + b"x" * 5000 + b'"}}',
                    headers={"content-type": "application/json"})
    assert r.status_code == 413 and r.headers["content-type"] == "application/problem+json"
    assert r.json()["detail"] == "request body too large (max_request_bytes = 2000)" and r.json()["status"] == 413


def test_openapi_carries_the_job_schema(shared_client):
    spec = shared_client.get("/openapi.json").json()
    job = spec["components"]["schemas"]["JobCreate"]["properties"]["job"]
    assert job["additionalProperties"] is False and "restitution" in job["properties"]
    assert "$ref" not in json.dumps(job)  # definitions inlined for OpenAPI
    assert shared_client.get("/docs").status_code == 200
