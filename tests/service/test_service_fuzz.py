"""A short schemathesis run of the whole API from its OpenAPI schema: no 5xx, and every
error answer (4xx) is RFC 9457 problem details (application/problem+json, one shape).

The app runs in-process on a tmp SQLite file with Zenoh off (nothing is dispatched), in
the open single-user mode, so every operation is reachable. Deterministic (derandomized
Hypothesis), about 30 examples per operation, no deadlines.
"""
from __future__ import annotations

import atexit
import pathlib
import shutil
import tempfile

import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from frazil_service.app import create_app
from frazil_service.settings import Settings

_DATA = pathlib.Path(tempfile.mkdtemp(prefix="frazil-fuzz-"))
atexit.register(shutil.rmtree, _DATA, True)
app = create_app(Settings(data_dir=_DATA / "data", zenoh=False, record=False, max_study_jobs=50))
schema = schemathesis.openapi.from_asgi("/openapi.json", app)
PROBLEM_KEYS = {"type", "title", "status", "detail", "instance", "field", "errors"}


@schema.parametrize()
@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_server_errors_and_every_error_is_a_problem(case):
    response = case.call()
    what = f"{case.method} {case.formatted_path} -> {response.status_code}: {response.text[:500]}"
    assert response.status_code < 500, what
    if response.status_code >= 400:
        assert response.headers.get("content-type") == ["application/problem+json"], what
        body = response.json()
        assert set(body) == PROBLEM_KEYS and body["status"] == response.status_code, what
        assert isinstance(body["detail"], str) and body["detail"], what
        if response.status_code == 422:  # a validation error names the field at fault
            assert body["errors"] and all(e["msg"] for e in body["errors"]), what
