"""The service and recorder images are multi-stage (issue 18): a build stage with the
compilers and the project's set-up makes the venv, and the runtime stage holds only that
venv and the app. No Docker engine runs on CI machines, so this checks the Dockerfiles'
text and the runtime requirement lists against requirements.lock and the packages'
metadata in the test venv (made from the same lock)."""
from __future__ import annotations

import pathlib
import re
import tomllib
from importlib import metadata

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = pathlib.Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"

# image -> (its runtime requirement list, the project's packages it installs)
IMAGES = {
    # the client's distribution for frazil_api, the REST models (issue 30)
    "service.Dockerfile": ("requirements-service.txt", ("proto/python", "client", "service")),
    "recorder.Dockerfile": ("requirements-recorder.txt", ("proto/python", "viewer")),
}
# Never in a runtime image: test, fuzzing and notebook tools, and what only they need.
TEST_TOOLS = {"pytest", "iniconfig", "pluggy", "schemathesis", "hypothesis", "hypothesis-graphql", "harfile",
              "pyrate-limiter", "werkzeug", "nbclient", "nbformat", "ipykernel", "ipython", "jupyter-client",
              "jupyter-core", "debugpy"}
# Build tools and compilers: in the build stage only.
BUILD_PACKAGES = ("build-essential", "cmake", "ninja-build", "gcc", "g++", "clang", "pkg-config", "cargo", "rustc",
                  "python3-dev", "python3-venv", "flatbuffers-compiler", "make", "git")


def names(path: pathlib.Path) -> list[str]:
    out = []
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            out.append(line)
    return out


def locked() -> dict[str, str]:
    out = {}
    for line in names(ROOT / "requirements.lock"):
        name, _, version = line.partition("==")
        out[canonicalize_name(name)] = version
    return out


def stages(dockerfile: str) -> list[str]:
    """The Dockerfile's stages, each from its FROM line on."""
    text = (DOCKER / dockerfile).read_text()
    parts = re.split(r"(?m)^(?=FROM )", text)
    return [p for p in parts if p.startswith("FROM ")]


def project_requirements(package_dir: str) -> list[Requirement]:
    meta = tomllib.loads((ROOT / package_dir / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in meta.get("dependencies", [])]
    for extra in meta.get("optional-dependencies", {}).values():  # the service's PostgreSQL driver
        reqs += [Requirement(r) for r in extra]
    return reqs


def requirements_of(dist_name: str) -> list[Requirement]:
    """A distribution's own requirements whose markers hold here without extras."""
    out = []
    for spec in metadata.distribution(dist_name).requires or []:
        req = Requirement(spec)
        if req.marker is None or req.marker.evaluate({"extra": ""}):
            out.append(req)
    return out


@pytest.mark.parametrize("dockerfile", sorted(IMAGES))
def test_runtime_requirements_are_locked_closed_and_free_of_test_tools(dockerfile):
    listing, packages = IMAGES[dockerfile]
    listed = [canonicalize_name(n) for n in names(DOCKER / listing)]
    assert listed and len(listed) == len(set(listed)), f"{listing}: empty or a name twice"
    assert all(re.fullmatch(r"[A-Za-z0-9._-]+", n) for n in names(DOCKER / listing)), \
        f"{listing}: names only (the versions are requirements.lock's)"
    lock = locked()
    assert not set(listed) - set(lock), f"{listing}: not in requirements.lock: {sorted(set(listed) - set(lock))}"
    assert not set(listed) & TEST_TOOLS, f"{listing}: test tools in a runtime image: {sorted(set(listed) & TEST_TOOLS)}"
    # Closed: the project's packages' requirements, and theirs, are all listed (the image
    # installs with --no-deps, and its pip check would fail on a missing one).
    own = {canonicalize_name(tomllib.loads((ROOT / p / "pyproject.toml").read_text())["project"]["name"])
           for p in packages}
    missing = set()
    for p in packages:
        for req in project_requirements(p):
            name = canonicalize_name(req.name)
            if name not in own and name not in listed:
                missing.add(name)
            for extra in req.extras:  # e.g. psycopg[binary]
                missing |= {canonicalize_name(r.name) for r in _extra_requirements(req.name, extra)} - set(listed)
    for name in listed:
        assert metadata.version(name) == lock[name], f"the test venv's {name} is not the locked one"
        missing |= {canonicalize_name(r.name) for r in requirements_of(name)} - set(listed) - own
    assert not missing, f"{listing} lacks what its packages require: {sorted(missing)}"


def _extra_requirements(dist_name: str, extra: str) -> list[Requirement]:
    out = []
    for spec in metadata.distribution(dist_name).requires or []:
        req = Requirement(spec)
        if req.marker is not None and req.marker.evaluate({"extra": extra}) and not req.marker.evaluate({"extra": ""}):
            out.append(req)
    return out


@pytest.mark.parametrize("dockerfile", sorted(IMAGES))
def test_images_build_in_one_stage_and_run_in_another(dockerfile):
    listing, packages = IMAGES[dockerfile]
    build, *rest = stages(dockerfile)
    assert len(rest) == 1, f"{dockerfile}: want a build stage and a runtime stage"
    runtime = rest[0]
    assert re.match(r"FROM debian:12 AS build\n", build), build.splitlines()[0]
    # The build stage: the project's set-up script, then only the runtime list at the locked
    # versions, the project's packages, and pip check.
    assert "bash scripts/setup-system.sh" in build
    assert f"--no-deps -c requirements.lock -r docker/{listing}" in build
    for p in packages:
        assert f"-e {p}" in build, f"{dockerfile}: {p} not installed"
    assert "pip check" in build
    assert "-r requirements.lock" not in build and "make venv" not in build, f"{dockerfile}: the whole lock"
    # The runtime stage: no set-up script, no compilers or build tools, nothing installed
    # with pip; the venv comes from the build stage, the app from the checkout.
    assert runtime.startswith("FROM debian:12\n")
    assert "setup-system.sh" not in runtime and not re.search(r"\b(pip|make|cmake|cargo)\b", runtime)
    apt = " ".join(re.findall(r"apt-get install ([^&\n]*(?:\\\n[^&\n]*)*)", runtime))
    for pkg in BUILD_PACKAGES:
        assert not re.search(rf"(?<![\w.-]){re.escape(pkg)}(?![\w.+-])", apt), f"{dockerfile}: {pkg} at runtime"
    assert not re.search(r"-dev\b", apt), f"{dockerfile}: a -dev package at runtime"
    assert "COPY --from=build /src/.venv /src/.venv" in runtime
    for p in packages:
        top = p.split("/")[0]
        assert f"COPY {top} /src/{top}" in runtime, f"{dockerfile}: {top} not in the runtime image"
    assert "COPY . ." not in runtime
    assert "ENTRYPOINT" in runtime
