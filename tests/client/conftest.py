"""Fixtures of the client tests: one real cluster per module (the service as a process on
free ports, Zenoh over mutual TLS on loopback, a real `frazil-engine serve` worker, SQLite)
with one user, whose token the client uses: auth is on, as on a lab server."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "service"))
sys.path.insert(0, str(ROOT / "client"))
from svc_harness import TINY_JOB, engine_has_serve, started_cluster, venv_command  # noqa: E402


class Lab:
    def __init__(self, cluster, token: str):
        self.cluster, self.token = cluster, token
        self.url = cluster.service.url

    def env(self, **over) -> dict:
        env = {k: v for k, v in os.environ.items() if not k.startswith("FRAZIL_")}
        env.update({"FRAZIL_URL": self.url, "FRAZIL_TOKEN": self.token, "FRAZIL_CONFIG": os.devnull,
                    "COLUMNS": "200", "PYTHONUNBUFFERED": "1"})
        env.update({k: v for k, v in over.items() if v is not None})
        for k in [k for k, v in over.items() if v is None]:
            env.pop(k, None)
        return env

    def frazil(self, *args, env: dict | None = None, timeout: float = 180, cwd=None) -> subprocess.CompletedProcess:
        """Runs the `frazil` command line as a user would; past `timeout` the failure carries
        the cluster's logs (a job that never ends says why)."""
        try:
            return subprocess.run([*venv_command("frazil", "frazil_client"), *map(str, args)], capture_output=True,
                                  text=True, env=env or self.env(), timeout=timeout, cwd=cwd)
        except subprocess.TimeoutExpired as exc:
            raise AssertionError(f"frazil {' '.join(map(str, args))}: no end after {timeout} s; stdout "
                                 f"{exc.stdout!r}, stderr {exc.stderr!r}\n{self.cluster.logs()}") from None

    def client(self, **kw):
        from frazil_client import Client
        return Client(self.url, self.token, **kw)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    assert engine_has_serve(), "build/bin/frazil-engine with a 'serve' command is needed: run `make build`"
    gen = started_cluster(tmp_path_factory.mktemp("client"), True)
    cluster = next(gen)
    try:
        token = cluster.add_user("ada")
        cluster.add_worker("w1", client=cluster.client(token))
        yield Lab(cluster, token)
    finally:
        gen.close()


@pytest.fixture
def job_file(tmp_path) -> pathlib.Path:
    p = tmp_path / "tiny.json"
    p.write_text(json.dumps(TINY_JOB))
    return p
