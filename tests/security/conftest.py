"""Fixtures of the attack tests (issue 15): the real service and real workers of the service
suite's harness (tests/service/svc_harness.py) on a closed fabric, and attacker sessions
opened with each kind of credential (tests/fabric_testbed.py).

Files: test_fabric_*.py (the Zenoh fabric), test_inputs_*.py (job inputs and bounds)."""
from __future__ import annotations

import pathlib
import sys

import pytest

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "service"))

from svc_harness import engine_has_serve, started_cluster  # noqa: E402


@pytest.fixture
def cluster(tmp_path):
    yield from started_cluster(tmp_path, engine_has_serve())


@pytest.fixture
def attacker(cluster):
    """attacker(role) opens a Zenoh session on the cluster's fabric with the service's own CA's
    certificate of that role (recorder or engine); closed at teardown."""
    import zenoh

    import fabric_testbed
    opened = []

    def open_as(role: str):
        conf = fabric_testbed.client_config(role, cluster.service.endpoint, cluster.service.credentials())
        s = zenoh.open(fabric_testbed.zenoh_config(conf))
        opened.append(s)
        return s

    yield open_as
    for s in opened:
        s.close()
