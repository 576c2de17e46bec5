"""Fixtures of the service tests; the harness (service and worker processes) is svc_harness.py."""
from __future__ import annotations

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from svc_harness import engine_has_serve, started_cluster  # noqa: E402


@pytest.fixture(scope="session")
def real_worker() -> bool:
    return engine_has_serve()


@pytest.fixture
def cluster(tmp_path, real_worker):
    yield from started_cluster(tmp_path, real_worker)


@pytest.fixture
def app_factory(tmp_path):
    """Builds in-process apps (no Zenoh) on a tmp SQLite file; closes their clients."""
    from fastapi.testclient import TestClient

    from frazil_service.app import create_app
    from frazil_service.settings import Settings

    made = []

    def make(**over):
        over.setdefault("data_dir", tmp_path / "data")
        over.setdefault("zenoh", False)
        over.setdefault("record", False)
        settings = Settings(**over)
        client = TestClient(create_app(settings))
        client.__enter__()
        made.append(client)
        return client, settings

    yield make
    for c in made:
        c.__exit__(None, None, None)


@pytest.fixture(scope="module")
def shared_client(tmp_path_factory):
    """One in-process app for a whole module (tests that need no fresh database)."""
    from fastapi.testclient import TestClient

    from frazil_service.app import create_app
    from frazil_service.settings import Settings
    settings = Settings(data_dir=tmp_path_factory.mktemp("shared") / "data", zenoh=False, record=False)
    with TestClient(create_app(settings)) as client:
        yield client


@pytest.fixture
def app_client(app_factory):
    client, _ = app_factory()
    return client
