"""A short schemathesis run of the whole API from its OpenAPI schema: no 5xx.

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


@pytest.mark.filterwarnings("ignore")
@schema.parametrize()
@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_server_errors(case):
    response = case.call()
    assert response.status_code < 500, f"{case.method} {case.formatted_path} -> {response.status_code}: {response.text[:500]}"
