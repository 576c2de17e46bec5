"""The client installs alone (issue 30, "The client installs the server, or nothing"): a
fresh venv, `pip install ./client` with the lockfile's pins as constraints and its other
dependencies from PyPI, as a researcher would on a laptop; then `frazil --help`, and one
`frazil submit --watch` against a real service (the lab fixture). None of the service's
stack may come with it: no FastAPI, SQLAlchemy, alembic, uvicorn, Zenoh, nor the service,
frazil-proto, the viewer or rerun. The job schema must be in the installed package (package
data of frazil_api, no fallback), byte for byte proto/job.schema.json.

This test needs PyPI (pip resolves the client's dependencies there); it fails, rather than
skips, without it, so that a broken install cannot pass unseen."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import shutil

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]

# Distributions the client must not bring, and modules that must not import in its venv.
FORBIDDEN_DISTS = {"fastapi", "sqlalchemy", "alembic", "uvicorn", "eclipse-zenoh", "frazil-service", "frazil-proto",
                   "frazil-viewer", "rerun-sdk", "starlette", "matplotlib", "prometheus-client", "jsonschema"}
FORBIDDEN_MODULES = ["fastapi", "sqlalchemy", "alembic", "uvicorn", "zenoh", "frazil_service", "frazil_proto",
                     "frazil_viewer", "rerun"]


def _run(argv, timeout=600, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, argv))}: exit {r.returncode}\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}"
    return r


def _clean_env(**over) -> dict:
    # Nothing of this checkout's venv or source tree may leak in: no PYTHONPATH, no VIRTUAL_ENV.
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(over)
    return env


def _tree_copy(dest: pathlib.Path) -> pathlib.Path:
    """client/ as git has it, with its symlinks kept as links, and the proto/ files they point
    to at the same relative place: pip builds in the tree it is given, so building this copy
    leaves no build/ or egg-info in the checkout and no earlier build's files can ship."""
    shutil.copytree(ROOT / "client", dest / "client", symlinks=True,
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    for link in (dest / "client").rglob("*"):
        if link.is_symlink():
            target = (ROOT / link.relative_to(dest).parent / link.readlink()).resolve()
            copy = dest / target.relative_to(ROOT)
            copy.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(target, copy)
    return dest / "client"


@pytest.fixture(scope="module")
def client_venv(tmp_path_factory) -> pathlib.Path:
    base = tmp_path_factory.mktemp("standalone")
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], timeout=120)
    py = venv / "bin" / "python"
    # pip builds the wheel from client/ (the git symlink frazil_api/job.schema.json copied
    # as a file), then resolves httpx, pydantic, rich, pandas, h5py, numpy on PyPI.
    _run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "-c", str(ROOT / "requirements.lock"),
          str(_tree_copy(base / "src"))], cwd=base, env=_clean_env())
    return venv


def test_installs_without_the_service(client_venv):
    py = client_venv / "bin" / "python"
    r = _run([str(py), "-m", "pip", "list", "--format", "json", "--disable-pip-version-check"], env=_clean_env())
    dists = {d["name"].lower().replace("_", "-") for d in json.loads(r.stdout)}
    assert "frazil-client" in dists
    assert not dists & FORBIDDEN_DISTS, f"the client pulled in {sorted(dists & FORBIDDEN_DISTS)}"
    probe = ("import importlib.util, json, sys; "
             f"print(json.dumps([m for m in {FORBIDDEN_MODULES!r} if importlib.util.find_spec(m)]))")
    r = _run([str(py), "-c", probe], cwd=client_venv, env=_clean_env())
    assert json.loads(r.stdout) == [], f"importable in the client's venv: {r.stdout}"
    # The schema ships as package data, as a real file (not a link back into a checkout),
    # and is proto's: no {"type": "object"} fallback.
    r = _run([str(py), "-c", "import frazil_api, frazil_client, sys; p = frazil_api.job_schema_path(); "
              "print(p); print(p.is_symlink()); print(sorted(m for m in sys.modules if m.startswith('frazil')))"],
             cwd=client_venv, env=_clean_env())
    path, link, mods = r.stdout.splitlines()
    assert pathlib.Path(path).is_relative_to(client_venv), path
    assert link == "False"
    assert pathlib.Path(path).read_bytes() == (ROOT / "proto" / "job.schema.json").read_bytes()
    assert {m.split(".")[0] for m in eval(mods)} == {"frazil_api", "frazil_client"}, mods


def test_help_and_submit_watch_against_a_real_service(client_venv, lab, job_file):
    frazil = str(client_venv / "bin" / "frazil")
    r = _run([frazil, "--help"], timeout=60, cwd=client_venv, env=_clean_env())
    assert "submit" in r.stdout and "watch" in r.stdout
    env = _clean_env(**{k: v for k, v in lab.env().items() if k.startswith("FRAZIL_") or k == "COLUMNS"})
    r = subprocess.run([frazil, "submit", str(job_file), "--watch", "--poll", "0.2"], capture_output=True, text=True,
                       env=env, timeout=300, cwd=client_venv)
    assert r.returncode == 0, f"exit {r.returncode}\n{r.stdout}\n{r.stderr}\n{lab.cluster.logs()}"
    job_id = r.stdout.strip().splitlines()[0].strip()
    assert job_id.startswith("job-") and f"{job_id} finished" in r.stdout, r.stdout
    # The service agrees: the job the standalone client submitted ran to the end.
    assert lab.client().job(job_id).state == "finished"


def test_no_import_circle_in_the_client():
    """No client module imports one that imports it back, directly or round a longer loop,
    at module level or inside a function (issue 30: api.py and progress.py imported each
    other)."""
    import ast
    pkg = ROOT / "client" / "frazil_client"
    deps = {}
    for p in pkg.glob("*.py"):
        found = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
                found.add(node.module.split(".")[0])
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("frazil_client."):
                found.add(node.module.split(".")[1])
        deps[p.stem] = found
    assert {"api", "progress"} <= deps.keys()

    def reach(start):
        seen, todo = set(), list(deps.get(start, ()))
        while todo:
            m = todo.pop()
            if m not in seen:
                seen.add(m)
                todo.extend(deps.get(m, ()))
        return seen
    circles = sorted(m for m in deps if m in reach(m))
    assert not circles, f"modules on an import circle: {circles} ({deps})"
