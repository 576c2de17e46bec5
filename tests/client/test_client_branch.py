"""A settled bed as a starting point, through the client (issue 26): `frazil continue`,
`frazil branch`, `frazil packings`, `Job.continue_/branch/lineage`, `Study.add_members`
and a sweep from one bed, against a real service and a real engine worker.

The bed is a tiny job (48 spheres) run long enough to settle, with a restitution and a
domain of its own, so that a branch that lost the parent's document would show it."""
from __future__ import annotations

import hashlib
import json
import pathlib
import re

import h5py
import numpy as np
import pytest

from frazil_client import Client, FrazilError, Job
from frazil_client.api import branch_document
from svc_harness import wait_for

BED_JOB = {"name": "bed", "insertion": {"grid": [4, 4, 3], "base_height": 0.03},
           "restitution": {"model": "constant", "e": 0.3}, "domain": {"size_x": 0.144, "size_y": 0.144},
           "time": {"duration": 0.2},
           "output": {"diagnostics_every": 100, "snapshot_interval": 0.05, "checkpoint_interval": 0.05}}
SHORT = {"time": {"duration": 0.02}}


def first_line(text: str) -> str:
    return text.strip().splitlines()[0].strip()


def snapshots(path: pathlib.Path) -> list[dict]:
    """Every snapshot of a result.h5, in time order: time and the particle datasets."""
    with h5py.File(path, "r") as f:
        out = []
        for s in sorted(f["snapshots"], key=int):
            g = f[f"snapshots/{s}"]
            out.append({"time": float(g.attrs["time"]), **{k: g[k][:] for k in g if isinstance(g[k], h5py.Dataset)}})
        return out


def series(path: pathlib.Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {k: f[f"series/{k}"][:] for k in f["series"]}


def leaves(doc, prefix=""):
    """{dotted field: value} of every leaf of a JSON document."""
    if isinstance(doc, dict):
        out = {}
        for k, v in doc.items():
            out.update(leaves(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: doc}


def digest(folder: pathlib.Path) -> dict[str, str]:
    """The job's files by content; not series-stream.jsonl, the service's copy of the live
    stream, which may still take late rows after the job has finished."""
    files = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}
    files.pop("series-stream.jsonl", None)
    assert {"result.h5", "checkpoint.h5", "job.json"} <= set(files), files
    return files


def record(job: Job) -> dict:
    """What a refusal must leave as it was on the service's record of a job."""
    return job.refresh().model_dump(include={"state", "job", "steps", "particles", "finished_at", "lineage",
                                             "study_id", "message"})


@pytest.fixture(scope="module")
def bed(lab) -> Job:
    with lab.client() as c:  # open for the module: the tests call the bed's own methods
        yield c.submit(BED_JOB).wait(poll=0.2, timeout=300)


@pytest.fixture(scope="module")
def bed_result(bed, tmp_path_factory) -> pathlib.Path:
    dest = tmp_path_factory.mktemp("bed") / "result.h5"
    bed.result(dest).close()
    return dest


def test_continue_equals_one_longer_run(lab, tmp_path):
    """`frazil continue` to 0.1 s of a 0.06 s job: bit for bit the job run to 0.1 s at once
    (final state, series, impact counts), linked to its parent."""
    base = {**BED_JOB, "name": "short", "time": {"duration": 0.06},
            "output": {"diagnostics_every": 100, "snapshot_interval": 0.02, "checkpoint_interval": 0.02}}
    with lab.client() as c:
        parent = c.submit(base).wait(poll=0.2)
        r = lab.frazil("continue", parent.id, "--until", "0.1", "--watch", "--poll", "0.2")
        assert r.returncode == 0, r.stdout + r.stderr
        child_id = first_line(r.stdout)
        assert child_id.startswith("job-") and child_id != parent.id and f"{child_id} finished" in r.stdout, r.stdout
        once = c.submit({**base, "name": "once", "time": {"duration": 0.1}}).wait(poll=0.2)
        child = c.job(child_id)
        assert child.lineage == {"kind": "continue", "parent": parent.id, "parent_time": pytest.approx(0.06),
                                 "patch": None}, child.lineage
        assert child.info.job["time"]["duration"] == 0.1 and child.info.owner == parent.info.owner
        assert child.parent().id == parent.id and parent.lineage is None and once.lineage is None
        a, b = child.result(tmp_path / "child.h5"), once.result(tmp_path / "once.h5")
        a.close(), b.close()
        child_impacts, once_impacts = (j.impacts().model_dump(exclude={"job_id"}) for j in (child, once))
    got, want = snapshots(tmp_path / "child.h5")[-1], snapshots(tmp_path / "once.h5")[-1]
    assert got["time"] == want["time"] == pytest.approx(0.1)
    for k in ("positions", "velocities"):
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    sa, sb = series(tmp_path / "child.h5"), series(tmp_path / "once.h5")
    assert set(sa) == set(sb) and sa["time"][0] == 0.0 and len(sb["time"]) > 10  # the whole history, from t = 0
    for k in sb:
        np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)
    assert child_impacts == once_impacts and sum(map(sum, once_impacts["pair"]["speed"])) > 0
    r = lab.frazil("show", child_id)
    assert r.returncode == 0 and json.loads(r.stdout)["lineage"]["parent"] == parent.id, r.stdout
    assert f"{child_id} continues {parent.id} at t = 0.06 s" in r.stderr, r.stderr


def test_continue_refusals_name_the_field_and_leave_the_parent(lab, bed):
    folder = lab.cluster.data / "jobs" / bed.id
    before, info = digest(folder), record(bed)
    with lab.client() as c:
        with pytest.raises(FrazilError) as e:
            bed.continue_(0.2)  # not past the end
        assert e.value.status == 422 and e.value.field == "until" and "0.2" in e.value.message, e.value
        r = lab.frazil("continue", bed.id, "--until", "0.1")
        assert r.returncode == 2 and "until" in r.stderr, r.stderr
        long = c.submit({**BED_JOB, "name": "long", "time": {"duration": 20.0}})
        long.cancel()
        with pytest.raises(FrazilError) as e:
            long.continue_(30.0)
        assert e.value.status == 422 and e.value.field == "job" and "cancelled" in e.value.message, e.value
        bob = lab.cluster.add_user("bob-continue")
        with Client(lab.url, bob) as other:
            with pytest.raises(FrazilError) as e:
                Job(other, None, job_id=bed.id).continue_(0.3)
            assert e.value.status == 404, e.value
    r = lab.frazil("continue", bed.id)
    assert r.returncode == 2 and "--until" in r.stderr, r.stderr  # argparse: the flag is required
    assert digest(folder) == before and record(bed) == info


def test_branch_inherits_the_document_and_starts_from_the_bed(lab, bed, bed_result, tmp_path):
    """`frazil branch BED PATCH.json`: the parent's whole document but the patched fields,
    from the bed's final state (its contacts counted in the first window)."""
    patch = {"material": {"friction": 0.1}, "time": {"duration": 0.02}}
    pf = tmp_path / "patch.json"
    pf.write_text(json.dumps(patch))
    r = lab.frazil("branch", bed.id, pf, "--watch", "--poll", "0.2")
    assert r.returncode == 0, r.stdout + r.stderr
    child_id = first_line(r.stdout)
    assert f"{child_id} finished" in r.stdout and f"{child_id} branches from {bed.id}" in r.stderr, r.stdout + r.stderr
    with lab.client() as c:
        child = c.job(child_id)
        assert child.lineage == {"kind": "branch", "parent": bed.id, "parent_time": pytest.approx(0.2),
                                 "patch": patch}, child.lineage
        doc = child.info.job  # the filled document (issue 29); as stored before filling: submitted
        assert child.submitted["insertion"] == {"kind": "hdf5", "from_job": bed.id}, child.submitted
        assert doc["insertion"]["kind"] == "hdf5" and doc["insertion"]["from_job"] == bed.id, doc["insertion"]
        assert doc["material"]["friction"] == 0.1 and doc["time"]["duration"] == 0.02
        # what the bed set itself (its submitted document; the filled one also spells out the
        # wall's defaults, which follow the particles' material: branch.branch_base)
        want = {k: v for k, v in leaves(bed.submitted).items()
                if not k.startswith("insertion.") and k not in ("material.friction", "time.duration")}
        got = leaves(doc)
        assert {k: got.get(k) for k in want} == want  # restitution, domain, output: the bed's
        # what the parent left to defaults is filled in, and the same as the parent's run
        assert doc["restitution"]["model"] == "constant" and doc["restitution"]["e"] == 0.3
        first_window = child.impacts_frame("pair", "speed").iloc[0].sum()
        assert first_window > 0, "the contacts in touch at t = 0 count in the first window"
        child.result(tmp_path / "child.h5").close()
    start, end = snapshots(tmp_path / "child.h5")[0], snapshots(bed_result)[-1]
    assert start["time"] == 0.0
    np.testing.assert_array_equal(start["positions"], end["positions"])
    np.testing.assert_array_equal(start["radii"], end["radii"])
    r = lab.frazil("show", child_id)
    assert r.returncode == 0, r.stderr
    assert f"{child_id} branches from {bed.id} at t = 0.2 s with patch " in r.stderr, r.stderr
    assert '"friction":0.1' in r.stderr and json.loads(r.stdout)["lineage"]["kind"] == "branch"


def test_branch_at_a_snapshot_and_the_refusals(lab, bed, bed_result, tmp_path):
    folder = lab.cluster.data / "jobs" / bed.id
    before, info = digest(folder), record(bed)
    with lab.client() as c:
        child = bed.branch(SHORT, at=0.1).wait(poll=0.2)
        assert child.lineage["parent_time"] == pytest.approx(0.1) and child.lineage["patch"] == SHORT
        child.result(tmp_path / "at.h5").close()
        snap = [s for s in snapshots(bed_result) if abs(s["time"] - 0.1) < 1e-9]
        assert snap, "the bed has a snapshot at 0.1 s"
        np.testing.assert_array_equal(snapshots(tmp_path / "at.h5")[0]["positions"], snap[0]["positions"])
        # a time with no snapshot: the nearest ones are named
        with pytest.raises(FrazilError) as e:
            bed.branch(SHORT, at=0.123)
        assert e.value.status == 422 and e.value.field == "insertion.at", e.value
        assert "0.1" in e.value.message and "0.15" in e.value.message, e.value.message
        # a patch that makes the job invalid names the field
        with pytest.raises(FrazilError) as e:
            bed.branch({"material": {"friction": -1}})
        assert e.value.status == 422 and e.value.field == "material.friction", e.value
        # the insertion is the parent's: refused before anything is sent
        with pytest.raises(FrazilError) as e:
            bed.branch({"insertion": {"grid": [2, 2, 2]}})
        assert e.value.status == 0 and e.value.field == "insertion" and "parent's particles" in e.value.message
        with pytest.raises(FrazilError, match="at must be"):
            bed.branch(SHORT, at=-1)
        # an unfinished parent, another user's job
        long = c.submit({**BED_JOB, "name": "long", "time": {"duration": 20.0}})
        long.cancel()
        with pytest.raises(FrazilError) as e:
            long.branch(SHORT)
        assert e.value.status == 422 and e.value.field == "insertion.from_job" and "cancelled" in e.value.message
        bob = lab.cluster.add_user("bob-branch")
        with Client(lab.url, bob) as other:
            with pytest.raises(FrazilError) as e:
                other.submit(branch_document(bed.id, SHORT))
            assert e.value.status == 422 and e.value.field == "insertion.from_job", e.value
    bad = tmp_path / "bad.json"
    bad.write_text('{"material": ')
    r = lab.frazil("branch", bed.id, bad)
    assert r.returncode == 2 and "is not JSON" in r.stderr, r.stderr
    bad.write_text(json.dumps({"time": {"duration": -1}}))
    r = lab.frazil("branch", bed.id, bad)
    assert r.returncode == 2 and "time.duration" in r.stderr, r.stderr
    r = lab.frazil("branch", bed.id, "--at", "0.123")
    assert r.returncode == 2 and "insertion.at" in r.stderr, r.stderr
    assert digest(folder) == before and record(bed) == info  # nothing of the parent changed


def test_sweep_from_one_bed_members_added_and_a_continuation_joins(lab, bed, bed_result, tmp_path):
    """A study whose base is a branch: every member starts from the bed; then a member
    added to it, and a member's continuation, appear in its summary."""
    with lab.client() as c:
        study = c.study(base=bed.branch_document(SHORT), axes={"material.friction": [0.0, 0.3]}, name="mu from bed")
        study.wait(poll=0.2, timeout=300)
        assert study.state == "finished", study.info
        jobs = study.jobs()
        assert [j.info.job["material"]["friction"] for j in jobs] == [0.0, 0.3]
        assert all(j.lineage["parent"] == bed.id and j.lineage["kind"] == "branch" for j in jobs), [j.lineage for j in jobs]
        end = snapshots(bed_result)[-1]["positions"]
        for j in jobs:
            j.result(tmp_path / f"{j.id}.h5").close()
            np.testing.assert_array_equal(snapshots(tmp_path / f"{j.id}.h5")[0]["positions"], end)
            assert j.info.job["restitution"]["e"] == 0.3  # the bed's model, not the default

        added = study.add_members({"friction 0.1": bed.branch_document({**SHORT, "material": {"friction": 0.1}})})
        assert [m.label for m in added] == ["friction 0.1"] and len(study.members) == 3
        with pytest.raises(FrazilError) as e:
            study.add_members([{"label": "bad", "job": {"material": {"friction": -1}}}])
        assert e.value.status == 422 and "material.friction" in (e.value.field or "") + e.value.message, e.value
        more = jobs[0].continue_(0.04)
        assert more.info.study_id == study.id
        study.wait(poll=0.2, timeout=300)
        assert study.state == "finished" and len(study.members) == 4, study.info
        summary = study.summary()
        assert added[0].id in summary.index and more.id in summary.index and (summary["state"] == "finished").all()
    r = lab.frazil("list", "--study", study.id)
    assert r.returncode == 0 and more.id in r.stdout and added[0].id in r.stdout, r.stdout


def write_packing(path: pathlib.Path, snap: dict, scale: float = 1.0) -> pathlib.Path:
    with h5py.File(path, "w") as f:
        f["positions"] = snap["positions"]
        f["radii"] = snap["radii"] * scale
        f["velocities"] = snap["velocities"]
    return path


def test_packings_upload_list_run_and_rm(lab, bed, bed_result, tmp_path):
    """The settled bed's final snapshot, uploaded with `frazil packings upload`, runs; the
    same bed with its radii 5 % larger overlaps past the bound and is refused, naming it."""
    snap = snapshots(bed_result)[-1]
    r = lab.frazil("packings", "upload", write_packing(tmp_path / "settled.h5", snap))
    assert r.returncode == 0, r.stderr
    pid, name = first_line(r.stdout).split()[:2]
    assert pid.startswith("pk-") and name == "settled" and "(48 particles, positions, radii, velocities)" in r.stdout
    r = lab.frazil("packings", "list")
    assert r.returncode == 0 and pid in r.stdout and "settled" in r.stdout, r.stdout
    with lab.client() as c:
        assert [p.id for p in c.packings()] == [pid]
        job = c.submit({"name": "from packing", "insertion": {"kind": "hdf5", "packing": pid},
                        "domain": BED_JOB["domain"], "time": {"duration": 0.02}}).wait(poll=0.2)
        assert job.info.particles == 48

        swollen = write_packing(tmp_path / "swollen.h5", snap, scale=1.05)
        try:
            p2 = c.upload_packing(swollen, name="swollen")
        except FrazilError as e:  # refused on upload, or (below) when a job uses it
            refusal = e
        else:
            with pytest.raises(FrazilError) as e:
                c.submit({"insertion": {"kind": "hdf5", "packing": p2.id}, "domain": BED_JOB["domain"]})
            refusal = e.value
            assert refusal.field.startswith("insertion"), refusal
            c.delete_packing(p2.id)
        msg = refusal.message  # the worst pair or particle, its overlap as a fraction of R, and the bound
        figure = re.search(r"overlaps? (?:the ground |a wall )?by (\d\.\d+) of", msg)
        assert refusal.status == 422 and figure and float(figure.group(1)) > 0.04, msg  # 5 % of R swollen
        assert "at most 0.01 R" in msg, msg

    r = lab.frazil("packings", "rm", pid)
    assert r.returncode == 0 and f"{pid} deleted" in r.stdout, r.stderr
    r = lab.frazil("packings", "list")
    assert r.returncode == 0 and pid not in r.stdout, r.stdout
    r = lab.frazil("packings", "rm", pid)
    assert r.returncode == 2 and "no packing" in r.stderr and "frazil packings list" in r.stderr, r.stderr
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    r = lab.frazil("packings", "upload", junk)
    assert r.returncode == 2 and "not a usable packing" in r.stderr, r.stderr
    r = lab.frazil("packings", "upload", tmp_path / "missing.h5")
    assert r.returncode == 2 and "cannot read the packing file" in r.stderr, r.stderr
    r = lab.frazil("packings", "upload")
    assert r.returncode == 2 and "FILE.h5" in r.stderr, r.stderr
