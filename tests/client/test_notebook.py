"""docs/notebooks/paper_study.ipynb run end to end (nbclient, a real kernel) against a real
service and a real engine worker: the tiny paper study submitted, watched, Figure 1 drawn
from its series, a slice shown and that bed branched without friction, the branch
viewed live (`branch.view()`) by a viewer command that saves what it reads (headless)."""
from __future__ import annotations

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

from svc_harness import wait_for

NOTEBOOK = pathlib.Path(__file__).resolve().parents[2] / "docs" / "notebooks" / "paper_study.ipynb"


def outputs(cell, kind: str) -> list:
    return [o for o in cell.get("outputs", []) if kind in o.get("data", {})]


def test_paper_study_notebook_runs_end_to_end(lab, tmp_path, monkeypatch):
    for k, v in lab.env().items():
        if k.startswith("FRAZIL_"):
            monkeypatch.setenv(k, v)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    lab.cluster.add_recorder()
    views = tmp_path / "views"
    views.mkdir()
    # The viewer of branch.view(): headless, it keeps the live stream it is given (issue 28).
    monkeypatch.setenv("FRAZIL_RERUN", f"sh -c 'cat > \"$(mktemp {views}/view-XXXXXX.rrd)\"'")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert nb.cells[1].metadata["tags"] == ["parameters"] and 'SIZE = "tiny"' in nb.cells[1].source
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    nbformat.write(nb, tmp_path / "paper_study.executed.ipynb")  # to look at when this fails
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert not [o for c in code for o in c.outputs if o.get("output_type") == "error"]
    summary = code[2].outputs[-1]["data"]["text/plain"]
    assert summary.count("finished") == 10 and "Higa" in summary, summary
    assert outputs(code[3], "image/png"), "the COR profile"
    assert len(outputs(code[4], "image/png")) == 1, "Figure 1, once"
    assert outputs(code[5], "image/png"), "the slice"
    assert outputs(code[6], "image/png"), "the branch's kinetic energy after its parent's"
    # the study the notebook made is on the service, finished
    with lab.client() as c:
        (study,) = [s for s in c.studies().items if s.preset == "paper"]
        assert study.state == "finished" and study.size == "tiny"
        # the branch: a job of its own, from the slice's bed, with the patch on record
        (branch,) = [j for j in c.iter_jobs() if j.lineage is not None]
        assert branch.state.value == "finished" and branch.study_id is None
        assert branch.lineage.parent == c.get_study(study.id).members[1].id
        assert branch.lineage.kind == "branch" and branch.lineage.patch["material"] == {"friction": 0.0}
    # the branch's live view (the notebook waits for it): its whole final recording
    (seen,) = views.iterdir()
    got = seen.read_bytes()
    with lab.client() as c:
        assert wait_for(lambda: (rec := c.job(branch.id).info.recording) is not None and rec.final, 60), \
            f"{branch.id}: no final recording ({len(got)} bytes viewed)\n{lab.cluster.logs()}"
    final = (lab.cluster.data / "jobs" / branch.id / "recording.rrd").read_bytes()
    assert got[:4] == b"RRF2" and len(got) > 1000 and got == final, (len(got), len(final))
    # the slice came from the member's real result.h5 (downloaded into the cache)
    assert list((tmp_path / "cache" / "frazil" / "jobs").glob("*/result.h5"))


CALIBRATION = NOTEBOOK.parent / "calibration.ipynb"


def test_calibration_notebook_runs_end_to_end(lab, tmp_path, monkeypatch):
    """docs/notebooks/calibration.ipynb (issue 31) at a smaller size: the hidden run, the
    calibration watched to its end, the trial table, both plots and the sensitivity table."""
    for k, v in lab.env().items():
        if k.startswith("FRAZIL_"):
            monkeypatch.setenv(k, v)
    nb = nbformat.read(CALIBRATION, as_version=4)
    assert nb.cells[1].metadata["tags"] == ["parameters"] and "TRIALS = 12" in nb.cells[1].source
    nb.cells[1].source = "GRID = [8, 8, 5]\nHIDDEN_E = 0.62\nTRIALS = 4\nPARALLEL = 2\n"
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    nbformat.write(nb, tmp_path / "calibration.executed.ipynb")
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert not [o for c in code for o in c.outputs if o.get("output_type") == "error"]
    assert "finished best" in "".join(o.get("text", "") for o in code[2].outputs), code[2].outputs
    table = code[3].outputs[-1]["data"]["text/plain"]
    assert table.count("complete") + table.count("pruned") == 4, table
    assert len(outputs(code[4], "image/png")) == 2
    assert "sigmas_per_step" in code[5].outputs[-1]["data"]["text/plain"]
