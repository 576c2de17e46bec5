"""The access-control rules generated from fabric_config.TRAFFIC grant each role what
docs/security.md says and nothing more (the attack tests check the same on the wire)."""
from __future__ import annotations

import json
import stat

import pytest

from frazil_service import fabric_config
from frazil_service.fabric_credentials import FabricCredentials


def test_roles_get_only_their_permissions():
    perm = fabric_config.permissions()
    rec_in, eng_in = perm["recorder"]["ingress"], perm["engine"]["ingress"]
    # The recorder may only subscribe, query latest_frame and put on control (SendRadii).
    assert set(rec_in) == {"declare_subscriber", "query", "put"}
    assert rec_in["put"] == {"frazil/v1/jobs/*/control"}
    assert rec_in["query"] == {"frazil/v1/jobs/*/latest_frame", "frazil/v1/announce/**"}
    assert perm["recorder"]["egress"]["reply"] == {"frazil/v1/jobs/*/latest_frame", "frazil/v1/announce/**"}
    assert "frazil/v1/announce/**" in perm["service"]["ingress"]["declare_queryable"]
    assert rec_in["declare_subscriber"] == {"frazil/v1/jobs/*/frames", "frazil/v1/jobs/*/stats",
                                            "frazil/v1/jobs/*/status", "frazil/v1/announce/**"}
    # An engine may not read other jobs' data, put control or push jobs, or answer work requests.
    assert "frazil/v1/jobs/*/frames" not in eng_in["declare_subscriber"]
    assert "query" in eng_in and eng_in["query"] == {"frazil/v1/work/request"}
    assert not {"frazil/v1/jobs/*/control", "frazil/v1/engines/*/jobs"} & eng_in["put"]
    assert "frazil/v1/work/request" not in eng_in.get("declare_queryable", set())
    assert "frazil/v1/work/request" not in eng_in.get("reply", set())
    # Nobody but the service may put jobs on an engine's key.
    for role in ("engine", "recorder", "router"):
        assert "frazil/v1/engines/*/jobs" not in perm[role]["ingress"].get("put", set())
    acl = fabric_config.access_control(("engine", "recorder"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert [s["cert_common_names"] for s in acl["subjects"]] == [["frazil-engine"], ["frazil-recorder"]]


def test_credentials_are_private_and_configs_tls_only(tmp_path):
    creds = FabricCredentials(tmp_path / "fabric").ensure(["localhost", "127.0.0.1"])
    assert stat.S_IMODE((tmp_path / "fabric").stat().st_mode) == 0o700
    for p in (tmp_path / "fabric").iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
    conf = fabric_config.listening_peer(creds, ["tls/127.0.0.1:7447"])
    assert conf["transport"]["link"]["tls"]["enable_mtls"] is True
    with pytest.raises(ValueError, match="mutual TLS only"):
        fabric_config.tls_endpoints(["tcp/127.0.0.1:7447"], "FRAZIL_ZENOH_LISTEN")
    path = fabric_config.write_config(tmp_path / "c.json5", fabric_config.client(creds.role("engine"),
                                                                                 ["tls/127.0.0.1:7447"]))
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    tls = json.loads(path.read_text())["transport"]["link"]["tls"]
    assert tls["connect_certificate"].endswith("engine.pem") and tls["verify_name_on_connect"] is True
    # Keeps what exists; rotate makes a new CA.
    ca = creds.ca_certificate.read_bytes()
    assert creds.ensure().ca_certificate.read_bytes() == ca
    assert creds.rotate().ca_certificate.read_bytes() != ca


def test_fabric_cli_issues_private_working_configs(tmp_path):
    """`frazil-service fabric issue ROLE` (a worker or router elsewhere): key, certificate, CA and
    a config that Zenoh accepts, all 0600, the certificate naming the machine."""
    import subprocess

    import zenoh
    from frazil_service.cli import main
    data, out = tmp_path / "data", tmp_path / "w7"
    assert main(["fabric", "issue", "engine", "--data", str(data), "--out", str(out), "--name", "w7.example",
                 "--connect", "tls/router.example:7447"]) == 0
    assert main(["fabric", "issue", "router", "--data", str(data), "--out", str(tmp_path / "r"),
                 "--name", "router.example"]) == 0
    for f in [*out.iterdir(), *(tmp_path / "r").iterdir()]:
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    zenoh.Config.from_file(str(out / "zenoh-engine.json5"))
    zenoh.Config.from_file(str(tmp_path / "r" / "zenoh-router.json5"))
    assert json.loads((out / "zenoh-engine.json5").read_text())["connect"]["endpoints"] == ["tls/router.example:7447"]
    text = subprocess.run(["openssl", "x509", "-in", str(tmp_path / "r" / "router.pem"), "-noout", "-subject",
                           "-ext", "subjectAltName"], capture_output=True, text=True, check=True).stdout
    assert "CN = frazil-router" in text and "DNS:router.example" in text


def test_only_the_recorder_may_ask_the_service_to_vouch_for_a_job():
    """frazil/v1/announce/jobs/{id}: the recorder's query reaches the service's queryable and
    its answer comes back; an engine's query gets nothing."""
    import time

    import zenoh

    import fabric_testbed as fb
    ep = fb.tls_endpoint()
    svc = zenoh.open(fb.zenoh_config(fb.listening_config(ep)))
    try:
        q = svc.declare_queryable("frazil/v1/announce/jobs/*", lambda q: q.reply(str(q.key_expr), b"vouched"))
        rec = zenoh.open(fb.zenoh_config(fb.client_config("recorder", ep)))
        eng = zenoh.open(fb.zenoh_config(fb.client_config("engine", ep)))
        time.sleep(0.5)

        def ask(s):
            return [r.ok.payload.to_bytes() for r in s.get("frazil/v1/announce/jobs/job-1", timeout=3.0)
                    if r.ok is not None]

        assert ask(rec) == [b"vouched"]
        assert ask(eng) == []
        for s in (rec, eng):
            s.close()
        q.undeclare()
    finally:
        svc.close()
