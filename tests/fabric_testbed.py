"""The closed Zenoh fabric for tests: one CA and the role certificates, made once per test
session by the service's own code (frazil_service.fabric_credentials), and the configs
of fabric_config. Security stays on in every test (docs/security.md): harnesses that
build Zenoh configs by hand take them from here.

    listening_config(endpoint)         the service side: TLS listener, mutual TLS, the ACL
    client_config(role, endpoint)      an engine, recorder (or service behind a router)
    anonymous_config(endpoint)         TLS that trusts the CA but shows no certificate
"""
from __future__ import annotations

import atexit
import json
import pathlib
import shutil
import socket
import sys
import tempfile
from typing import Optional

ROOT = pathlib.Path(__file__).resolve().parents[1]
for p in (ROOT / "proto" / "python", ROOT / "service"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from frazil_service import fabric_config  # noqa: E402
from frazil_service.fabric_credentials import FabricCredentials  # noqa: E402

_creds: Optional[FabricCredentials] = None


def credentials() -> FabricCredentials:
    global _creds
    if _creds is None:
        d = pathlib.Path(tempfile.mkdtemp(prefix="frazil-fabric-"))
        atexit.register(shutil.rmtree, d, True)
        _creds = FabricCredentials(d / "fabric").ensure()
    return _creds


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tls_endpoint(port: Optional[int] = None) -> str:
    return f"tls/127.0.0.1:{port or free_port()}"


def listening_config(endpoint: str, creds: Optional[FabricCredentials] = None) -> dict:
    return fabric_config.listening_peer(creds or credentials(), [endpoint])


def client_config(role: str, endpoint: str, creds: Optional[FabricCredentials] = None) -> dict:
    conf = fabric_config.client((creds or credentials()).role(role), [endpoint])
    # Keep retrying while the listening side (re)starts.
    conf["connect"]["retry"] = {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 1.5}
    return conf


def anonymous_config(endpoint: str) -> dict:
    conf = fabric_config.client(credentials().role("engine"), [endpoint])
    tls = conf["transport"]["link"]["tls"]
    del tls["connect_private_key"], tls["connect_certificate"]
    return conf


def zenoh_config(conf: dict):
    import zenoh
    return zenoh.Config.from_json5(json.dumps(conf))


def write(path: pathlib.Path, conf: dict) -> pathlib.Path:
    """0600, as the service writes its own (DATA must stay private, tests/security)."""
    return fabric_config.write_config(path, conf)
