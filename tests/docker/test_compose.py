"""What can be checked of docker/ without a Docker engine (none runs on CI machines):
the compose file is well formed and consistent with the images, the images build with the
project's own set-up script (the one `make setup` runs, so CI exercises their steps), and
every command and setting they use exists."""
from __future__ import annotations

import pathlib
import re
import subprocess

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"


def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def test_compose_has_the_lab_server_stack():
    c = compose()
    services = c["services"]
    assert {"zenohd", "postgres", "service", "engine", "recorder"} <= set(services)
    for name, svc in services.items():
        if "build" in svc:
            dockerfile = ROOT / svc["build"]["dockerfile"]
            assert dockerfile.is_file(), f"{name}: {dockerfile} missing"
            assert (DOCKER / svc["build"]["context"]).resolve() == ROOT
        for vol in svc.get("volumes", []):
            named = vol.split(":")[0]
            assert named in c["volumes"], f"{name}: volume {named} not declared"
        for dep in svc.get("depends_on", []):
            assert dep in services, f"{name} depends on unknown {dep}"
    # The recorder shares the results volume with the service; workers have volumes of
    # their own (files over the fabric) and only the engines' credentials, read-only.
    mounts = {n: {v.split(":")[0] for v in s.get("volumes", [])} for n, s in services.items()}
    assert "results" in mounts["service"] & mounts["recorder"]
    assert mounts["engine"] == {"engine-fabric"} and all(v.endswith(":ro") for v in services["engine"]["volumes"])
    assert mounts["zenohd"] == {"router-fabric"}
    assert "VOLUME /data" in (DOCKER / "engine.Dockerfile").read_text()
    # The router version matches the zenoh crate and eclipse-zenoh (1.10 line).
    assert services["zenohd"]["image"].endswith(":1.10.2")
    lock = (ROOT / "requirements.lock").read_text()
    assert "eclipse-zenoh==1.10.2" in lock


def test_images_build_with_the_project_setup_script():
    for f in ("engine.Dockerfile", "service.Dockerfile", "recorder.Dockerfile"):
        text = (DOCKER / f).read_text()
        assert text.startswith("#") and "FROM debian:12" in text, f
        assert "bash scripts/setup-system.sh" in text, f"{f} must install with the project's own script"


def test_the_service_settings_used_by_compose_exist():
    from frazil_service.settings import Settings
    fields = {f"FRAZIL_{name.upper()}" for name in Settings.model_fields}
    env = compose()["services"]["service"]["environment"]
    unknown = set(env) - fields
    assert not unknown, f"compose sets unknown service settings {unknown}; known: {sorted(fields)}"


def test_the_entrypoints_are_real_commands():
    engine = ROOT / "build" / "bin" / "frazil-engine"
    help_text = subprocess.run([str(engine), "serve", "--help"], capture_output=True, text=True, check=True).stdout
    ep = (DOCKER / "engine.Dockerfile").read_text()
    for opt in re.findall(r'"(--[a-z-]+)"', ep):
        assert opt in help_text, f"engine.Dockerfile uses {opt}, which `frazil-engine serve` does not have"
    # The closed fabric (docs/security.md): mutual TLS over QUIC through the router, each
    # container with its own role's config.
    assert not (DOCKER / "zenoh-client.json5").exists()
    text = (DOCKER / "compose.yaml").read_text()
    assert "tcp/" not in text and "tls/" not in text and "quic/zenohd:7447" in text
    assert '"/fabric/engine/zenoh-engine.json5"' in ep
    assert '"/data/zenoh-recorder.json5"' in (DOCKER / "recorder.Dockerfile").read_text()
    c = compose()["services"]
    assert c["zenohd"]["command"] == ["-c", "/fabric/router/zenoh-router.json5"]
    assert c["zenohd"]["depends_on"]["fabric"]["condition"] == "service_completed_successfully"
    from frazil_service.cli import build_parser
    fabric = " ".join(c["fabric"]["command"])
    for sub in ("issue router", "issue engine", "configs"):
        assert f"frazil-service fabric {sub}" in fabric
    # Each command of the fabric container parses as the CLI's own (split at the &&s).
    for command in fabric.split("&&"):
        words = command.split()
        assert words[:2] == ["frazil-service", "fabric"], command
        build_parser().parse_args(words[1:])
