"""One contract: the job states and the diagnostics are defined once in proto/, and the
engine, the service, the viewer, the client and the demo all use those definitions."""
from __future__ import annotations

import json
import pathlib
import re
import subprocess

import h5py
import numpy as np

from frazil_proto import codec, diagnostics, impacts
from svc_harness import ENGINE, TINY_JOB

ROOT = pathlib.Path(__file__).resolve().parents[2]


def fbs_enum(path: pathlib.Path, name: str) -> list[str]:
    body = re.search(rf"enum {name}\s*:\s*\w+\s*{{([^}}]*)}}", path.read_text()).group(1)
    return [m.group(1) for m in re.finditer(r"^\s*(\w+)\s*=\s*\d+", body, re.M)]


def test_job_states_are_common_fbs_everywhere(shared_client):
    from frazil_client.api import STUDY_TERMINAL, TERMINAL
    from frazil_service import queue, schemas
    names = [n.lower() for n in fbs_enum(ROOT / "proto" / "v1" / "common.fbs", "JobState")]
    assert names == ["queued", "running", "finished", "failed", "cancelled"]
    assert list(codec.JOB_STATES) == names
    # frazil_api (the client's distribution) reads the same generated enum, without frazil_proto (issue 30)
    import frazil_api
    assert list(frazil_api.JOB_STATES) == names
    assert list(queue.STATES) == [s.value for s in schemas.State] == names
    assert set(queue.TERMINAL) == set(TERMINAL) == {"finished", "failed", "cancelled"}
    assert set(STUDY_TERMINAL) > set(TERMINAL)
    spec = shared_client.get("/openapi.json").json()
    assert spec["components"]["schemas"]["State"]["enum"] == names


def test_the_engine_writes_exactly_the_diagnostics_of_proto(tmp_path):
    job = tmp_path / "job.json"
    job.write_text(json.dumps(TINY_JOB))
    r = subprocess.run([str(ENGINE), "run", str(job), "--out", str(tmp_path / "run")], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "run" / "result.h5", "r") as f:
        written = set(f["series"])
        rows = {len(f["series"][k]) for k in written}
        # Impact statistics: the engine's bins are proto/impacts.json's, to the bit.
        g = f["impacts"]
        assert np.array_equal(g.attrs["speed_edges"], impacts.speed_edges())
        assert np.array_equal(g.attrs["restitution_edges"], impacts.restitution_edges())
        assert g.attrs["definition"] in ("proto/impacts.json", b"proto/impacts.json")
        for kind in impacts.KINDS:
            for q in impacts.QUANTITIES:
                assert g[f"{kind}/{q}"].dtype == np.uint64
                assert g[f"{kind}/{q}"].shape == (len(f["series/time"]), impacts.columns(q))
        assert np.array_equal(g["time"][:], f["series/time"][:])
    listed = diagnostics.series()
    assert written == set(listed), (written ^ set(listed))
    assert len(rows) == 1  # one row per diagnostics step in every dataset
    for s in listed.values():
        assert s.unit in {"s", "1", "J", "m", "m/s", "N"} and s.description, s


def test_service_viewer_and_demo_use_the_listed_names():
    from frazil_service import plots, results, schemas
    from frazil_viewer import layout
    listed = set(diagnostics.series())
    assert {p.value for p in schemas.PlotName} == (listed - {"time"}) | {"cor_profile"}
    assert set(results.SUMMARY_FIELDS) <= listed
    assert set(plots.TITLES) - {"cor_profile"} <= listed
    assert set(layout.UNITS) == listed - set(layout.INDEX_NAMES)
    assert {n for _, names in layout.PANELS for n in names} <= listed
    # Every series name the demo reads is one the engine writes.
    prefixes = ("kinetic_", "potential_", "elastic_", "total_", "mean_", "max_", "bed_", "packing_", "contacts",
                "wall_contacts", "coordination", "ground_", "work_", "dissipated_", "energy_", "neighbor_", "pairs_")
    for src in ("paper_study.py", "run_demo.py"):
        text = (ROOT / "demo" / src).read_text()
        used = {m.group(1) for m in re.finditer(r"[\"'](\w+)[\"']", text) if m.group(1).startswith(prefixes)}
        assert used and used <= listed | {"cor_profile"}, (src, used - listed)


def test_the_service_never_opens_the_engines_checkpoint():
    """checkpoint.h5 is the engine's private resume format: the service stores it, hands it
    back for a resume, and links a finished job's to its continuations and branches
    (file_transfer.py, job_files.py, branch.py: the modules that name it, through
    frazil_proto.file_transfer.CHECKPOINT_FILE). Its looks inside are branch.final_checkpoint,
    which reads two root attributes (format, finished) to know it holds a finished run's
    final state, and untrusted_files.check_worker_file, which checks the links, layouts and
    shapes of one that a worker sent before it is kept (issue 27, findings 2, 3, 5), never its data; series come from result.h5 or the service's record of
    the statistics stream (the behaviour: test_service_api, test_service_e2e)."""
    import ast
    import inspect

    from frazil_service import branch
    naming = set()
    for path in (ROOT / "service" / "frazil_service").rglob("*.py"):
        tree = ast.parse(path.read_text())
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                      and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        literal = any(isinstance(n, ast.Constant) and isinstance(n.value, str) and "checkpoint.h5" in n.value
                      and id(n) not in docstrings for n in ast.walk(tree))
        assert not literal, f"{path.name} spells checkpoint.h5 out: use frazil_proto.file_transfer.CHECKPOINT_FILE"
        if any(isinstance(n, ast.Attribute) and n.attr == "CHECKPOINT_FILE" for n in ast.walk(tree)):
            naming.add(path.relative_to(ROOT / "service").as_posix())
    # bench.py only reads the size of the checkpoint it measured a continuation from.
    assert naming == {"frazil_service/file_transfer.py", "frazil_service/job_files.py", "frazil_service/branch.py",
                      "frazil_service/untrusted_files.py", "frazil_service/bench.py"}, naming
    look = inspect.getsource(branch.final_checkpoint)
    assert "f.attrs" in look and "f[" not in look and ".keys()" not in look, look