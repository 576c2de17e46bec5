"""Issue 26: a settled bed is a starting point. Continue a finished job, branch from its
final state or from any snapshot (a merge patch on the parent's filled document), sweep a
study from one bed, add members to a study, and the 422s that leave the parent as it was.

Real service, real engine workers on the service's DATA, real SQLite (svc_harness.py).
The beds are small (384 frictional spheres dropped 2 cm: about 600 contacts at 0.3 s),
so the module runs in tens of seconds; one service and one worker serve every test that
needs no worker of its own, and the parents run once (fixture `beds`).
"""
from __future__ import annotations

import hashlib
import json
import os
import pathlib

import h5py
import numpy as np
import pytest

from svc_harness import ENGINE, TINY_JOB, started_cluster, stop_process, wait_for

# A frictional bed: 8 x 8 x 6 spheres 2 cm above the ground, in contact from about 0.06 s.
# dt is the default (5e-6 s): 0.3 s is 60,000 steps, which diagnostics_every = 1000 and the
# snapshot and checkpoint intervals divide, so a continuation's rows fall on the same steps.
BED = {"name": "bed", "material": {"friction": 0.3}, "insertion": {"grid": [8, 8, 6], "base_height": 0.02},
       "time": {"duration": 0.3},
       "output": {"diagnostics_every": 1000, "snapshot_interval": 0.1, "checkpoint_interval": 0.1}}
SHORT = {"time": {"duration": 0.02},
         "output": {"diagnostics_every": 1000, "snapshot_interval": 0.01, "checkpoint_interval": 0.01}}


@pytest.fixture(scope="module")
def lab(tmp_path_factory, real_worker):
    """One service and one worker for the module; alice and bob are users."""
    gen = started_cluster(tmp_path_factory.mktemp("branch"), real_worker)
    cluster = next(gen)
    alice, bob = cluster.client(cluster.add_user("alice")), cluster.client(cluster.add_user("bob"))
    cluster.add_worker("w1", client=alice)
    cluster.alice, cluster.bob = alice, bob
    yield cluster
    gen.close()


@pytest.fixture(scope="module")
def beds(lab):
    """alice's finished beds: `p03` (0.3 s) and `r05` (the same to 0.5 s in one run)."""
    a = lab.alice
    ids = {}
    for key, duration in (("p03", 0.3), ("r05", 0.5)):
        r = a.post("/v1/jobs", json={"job": {**BED, "time": {"duration": duration}}})
        assert r.status_code == 201, r.text
        ids[key] = r.json()["id"]
    for jid in ids.values():
        lab.wait_state(a, jid, timeout=120)
    return ids


# ----------------------------------------------------------------------------- helpers

class ThreadedWorker:
    """A worker on the lab's DATA with `threads` threads (the harness's have one)."""

    def __init__(self, lab, engine_id: str, threads: int):
        import subprocess
        self.engine_id = engine_id
        self.log = lab.data / f"worker-{engine_id}.log"
        argv = [str(ENGINE), "serve", "--zenoh", str(lab.service.client_config()), "--data", str(lab.data),
                "--engine-id", engine_id, "--threads", str(threads), "--poll-interval", "0.2"]
        self.proc = subprocess.Popen(argv, stdout=open(self.log, "a"), stderr=subprocess.STDOUT)
        lab.workers[engine_id] = self  # stopped with the lab
        assert wait_for(lambda: engine_id in [e["engine_id"] for e in lab.alice.get("/v1/engines").json()], 30), \
            self.log.read_text()[-2000:]

    def kill(self, sig=None):
        import signal
        stop_process(self.proc, sig or signal.SIGKILL)


def job_dir(lab, job_id: str) -> pathlib.Path:
    return lab.data / "jobs" / job_id


def folder_state(path: pathlib.Path) -> dict:
    """Every file under path: size, modification time, inode and SHA-256."""
    out = {}
    for p in sorted(path.rglob("*")):
        if p.is_file():
            st = p.stat()
            out[str(p.relative_to(path))] = (st.st_size, st.st_mtime_ns, st.st_ino,
                                             hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def datasets(group: h5py.Group, prefix: str = "") -> dict[str, np.ndarray]:
    out = {}
    for name, item in group.items():
        if isinstance(item, h5py.Dataset):
            out[prefix + name] = item[()]
        else:
            out.update(datasets(item, f"{prefix}{name}/"))
    return out


def filled_job(result: pathlib.Path) -> dict:
    """The engine's own filled document of a run (result.h5 attribute job)."""
    with h5py.File(result, "r") as f:
        raw = f.attrs["job"]
    return json.loads(raw.decode() if isinstance(raw, bytes) else raw)


def flat(doc, prefix: str = "") -> dict:
    if isinstance(doc, dict):
        out = {}
        for k, v in doc.items():
            out.update(flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: doc}


def differing(a: dict, b: dict) -> set[str]:
    fa, fb = flat(a), flat(b)
    return {k for k in fa.keys() | fb.keys() if fa.get(k, "<absent>") != fb.get(k, "<absent>")}


def snapshot(result: pathlib.Path, which: str = "last") -> dict[str, np.ndarray]:
    with h5py.File(result, "r") as f:
        keys = sorted(f["snapshots"].keys(), key=int)
        key = keys[-1] if which == "last" else keys[0] if which == "first" else which
        return {n: f[f"snapshots/{key}/{n}"][()] for n in f[f"snapshots/{key}"].keys()}


def first_window(result: pathlib.Path) -> dict[str, int]:
    """Contacts in touch at t = 0 (series row 0) and those the first impact window counted
    as new (the t = 0 row of /impacts), pair and wall."""
    with h5py.File(result, "r") as f:
        return {"pairs_touching": int(f["series/contacts"][0]), "walls_touching": int(f["series/wall_contacts"][0]),
                "pairs_new": int(f["impacts/pair/speed"][0].sum()), "walls_new": int(f["impacts/wall/speed"][0].sum())}


def worst_residual(result: pathlib.Path) -> float:
    with h5py.File(result, "r") as f:
        return float(np.abs(f["series/energy_residual"][()]).max())


def refused(r, field: str) -> str:
    """The 422's message, after checking it names `field` (problem details, the one shape)."""
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers
    body = r.json()
    assert body["field"] == field and body["errors"][0]["field"] == field, body
    return body["errors"][0]["msg"]


def branch_doc(parent: str, at=None, **patch) -> dict:
    ins = {"kind": "hdf5", "from_job": parent, **({"at": at} if at is not None else {})}
    return {**SHORT, **patch, "insertion": ins}


# ----------------------------------------------------------------------------- no worker needed

def test_merge_patch_is_rfc_7396_with_the_model_and_wall_rules():
    from frazil_service.branch import branch_base, merge_patch
    # RFC 7396, appendix A (a selection).
    assert merge_patch({"a": "b"}, {"a": "c"}) == {"a": "c"}
    assert merge_patch({"a": "b"}, {"b": "c"}) == {"a": "b", "b": "c"}
    assert merge_patch({"a": "b", "b": "c"}, {"a": None}) == {"b": "c"}
    assert merge_patch({"a": [{"b": "c"}]}, {"a": [1]}) == {"a": [1]}
    assert merge_patch({"a": {"b": "c"}}, {"a": {"b": "d", "c": None}}) == {"a": {"b": "d"}}
    assert merge_patch({"e": None}, {"a": 1}) == {"e": None, "a": 1}
    assert merge_patch({}, {"a": {"bb": {"ccc": None}}}) == {"a": {"bb": {}}}
    # A changed model replaces its object: the old model's parameters would mean nothing.
    higa = {"model": "higa", "e_max": 0.89, "v_c": 0.5, "e_min": 0.01}
    assert merge_patch({"restitution": higa}, {"restitution": {"model": "constant", "e": 0.5}}) == \
        {"restitution": {"model": "constant", "e": 0.5}}
    assert merge_patch({"restitution": higa}, {"restitution": {"e_max": 0.7}})["restitution"] == {**higa, "e_max": 0.7}
    # The walls keep only what the parent set for them itself.
    filled = {"material": {"friction": 0.3}, "wall": {"material": {"friction": 0.3}}, "insertion": {"kind": "grid_cloud"}}
    assert branch_base(filled, {"material": {"friction": 0.3}}) == {"material": {"friction": 0.3}}
    assert branch_base(filled, {"wall": {"material": {"friction": 0.5}}}) == \
        {"material": {"friction": 0.3}, "wall": {"material": {"friction": 0.5}}}


def test_migrations_reach_0003(app_client):
    from frazil_service.migrations import current
    assert current(app_client.app.state.ctx.db.engine) >= "0003"  # 0003: lineage, filled documents (and later ones)


def test_a_packing_keeps_its_angular_velocities(app_client, tmp_path):
    n = 6
    rng = np.random.default_rng(3)
    arrays = {"positions": rng.uniform(0.02, 0.1, (n, 3)), "radii": np.full(n, 0.01),
              "velocities": rng.normal(size=(n, 3)), "angular_velocities": rng.normal(size=(n, 3))}
    path = tmp_path / "spin.h5"
    with h5py.File(path, "w") as f:
        for k, v in arrays.items():
            f.create_dataset(k, data=v)
    r = app_client.post("/v1/packings?name=spin", content=path.read_bytes())
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["datasets"] == sorted(arrays)
    settings = app_client.app.state.ctx.settings
    kept = next(settings.packings_dir.rglob(f"{meta['id']}.h5"))
    with h5py.File(kept) as f:
        assert np.array_equal(f["angular_velocities"][()], arrays["angular_velocities"])
    with h5py.File(path, "w") as f:
        for k, v in {**arrays, "angular_velocities": np.zeros((n, 2))}.items():
            f.create_dataset(k, data=v)
    r = app_client.post("/v1/packings", content=path.read_bytes())
    assert r.status_code == 422 and "'angular_velocities' must be N x 3" in r.json()["detail"], r.text


# ----------------------------------------------------------------------------- continue

def test_a_continuation_equals_one_run_to_the_new_end_bit_for_bit(lab, beds):
    """The beds ran on one thread; the continuation runs on a worker with two."""
    import signal
    a = lab.alice
    lab.workers.pop("w1").kill(signal.SIGTERM)
    ThreadedWorker(lab, "w2", threads=2)
    parent = job_dir(lab, beds["p03"])
    before = folder_state(parent)
    record = a.get(f"/v1/jobs/{beds['p03']}").json()
    r = a.post(f"/v1/jobs/{beds['p03']}/continue", json={"until": 0.5})
    assert r.status_code == 201, r.text
    cont = r.json()
    assert r.headers["location"] == f"/v1/jobs/{cont['id']}"
    assert cont["lineage"] == {"kind": "continue", "parent": beds["p03"], "parent_time": pytest.approx(0.3),
                               "patch": None}
    assert cont["job"]["time"]["duration"] == 0.5 and cont["owner"] == "alice"
    assert lab.wait_state(a, cont["id"], timeout=120)["engine_id"] == "w2"
    assert a.get(f"/v1/jobs/{beds['r05']}").json()["engine_id"] == "w1"
    got, want = job_dir(lab, cont["id"]) / "result.h5", job_dir(lab, beds["r05"]) / "result.h5"
    with h5py.File(got) as fg, h5py.File(want) as fw:
        series_g, series_w = datasets(fg["series"]), datasets(fw["series"])
        impacts_g, impacts_w = datasets(fg["impacts"]), datasets(fw["impacts"])
    assert series_g.keys() == series_w.keys() and len(series_w["time"]) == 101  # 100,000 steps / 1000, and t = 0
    for name in series_w:
        assert np.array_equal(series_g[name], series_w[name], equal_nan=True), name
    assert impacts_g.keys() == impacts_w.keys() and impacts_w
    for name in impacts_w:
        assert np.array_equal(impacts_g[name], impacts_w[name]), name
    # It ran on from the parent's final checkpoint (not again from t = 0): its first
    # snapshot is the parent's last state.
    with h5py.File(got) as fg:
        first = min(fg["snapshots"].keys(), key=int)
        assert int(first) == 60000 and fg["snapshots"][first].attrs["time"] == pytest.approx(0.3)
    assert np.array_equal(snapshot(got, "first")["positions"], snapshot(parent / "result.h5")["positions"])
    last_g, last_w = snapshot(got), snapshot(want)
    for name in ("positions", "velocities", "angular_velocities", "radii"):
        assert np.array_equal(last_g[name], last_w[name]), name
    # The parent is as it was: its files (the continuation's checkpoint was a link to its
    # final one, and the engine replaced it by rename) and its record.
    assert folder_state(parent) == before
    assert a.get(f"/v1/jobs/{beds['p03']}").json() == record


def test_continuation_refusals_name_the_field_and_change_nothing(lab, beds):
    a, b = lab.alice, lab.bob
    pid = beds["p03"]
    before, record = folder_state(job_dir(lab, pid)), a.get(f"/v1/jobs/{pid}").json()
    total = a.get("/v1/jobs").json()["total"]
    assert "later than the end" in refused(a.post(f"/v1/jobs/{pid}/continue", json={"until": 0.2}), "until")
    refused(a.post(f"/v1/jobs/{pid}/continue", json={"until": 0.3}), "until")
    assert b.post(f"/v1/jobs/{pid}/continue", json={"until": 0.5}).status_code == 404  # not bob's
    assert a.post("/v1/jobs/job-000000000000/continue", json={"until": 0.5}).status_code == 404
    r = a.post(f"/v1/jobs/{pid}/continue", json={"until": 0.5, "colour": 1})
    assert r.status_code == 422, r.text
    # A job still running (or queued) is not a starting point.
    slow = a.post("/v1/jobs", json={"job": {**BED, "time": {"duration": 20.0}}}).json()["id"]
    msg = refused(a.post(f"/v1/jobs/{slow}/continue", json={"until": 30.0}), "job")
    assert "has not finished" in msg
    assert "has not finished" in refused(a.post("/v1/jobs", json={"job": branch_doc(slow)}), "insertion.from_job")
    assert a.post(f"/v1/jobs/{slow}/cancel").status_code == 200
    assert a.get("/v1/jobs").json()["total"] == total + 1  # the slow job, nothing else
    assert folder_state(job_dir(lab, pid)) == before and a.get(f"/v1/jobs/{pid}").json() == record


def test_a_job_without_a_final_checkpoint_is_branched_from_its_final_snapshot(lab):
    """A job that finished before this service version (no final checkpoint, no filled
    document on its record): no continuation, and a branch starts from its final
    snapshot, merged on the engine's filled document in its result.h5."""
    import sqlite3
    a = lab.alice
    jid = a.post("/v1/jobs", json={"job": TINY_JOB}).json()["id"]
    lab.wait_state(a, jid)
    (job_dir(lab, jid) / "checkpoint.h5").unlink()
    with sqlite3.connect(lab.data / "frazil.db", timeout=30) as db:
        assert db.execute("UPDATE jobs SET filled_document = NULL WHERE id = ?", (jid,)).rowcount == 1
    assert "no final checkpoint" in refused(a.post(f"/v1/jobs/{jid}/continue", json={"until": 0.05}), "job")
    r = a.post("/v1/jobs", json={"job": branch_doc(jid)})
    assert r.status_code == 201, r.text
    bid = r.json()["id"]
    with h5py.File(job_dir(lab, bid) / "input.h5") as f:
        assert sorted(f) == ["angular_velocities", "positions", "radii", "velocities"]
        staged = {k: f[k][()] for k in f}
    final = snapshot(job_dir(lab, jid) / "result.h5")
    for name, value in staged.items():
        assert np.array_equal(value, final[name]), name
    lab.wait_state(a, bid)
    changed = differing(filled_job(job_dir(lab, jid) / "result.h5"), filled_job(job_dir(lab, bid) / "result.h5"))
    assert {k for k in changed if not k.startswith("insertion.")} == {"time.duration", "output.diagnostics_every"}


# ----------------------------------------------------------------------------- branch

def test_a_branch_inherits_the_parents_filled_document_but_the_patch(lab, beds):
    a = lab.alice
    pid = beds["p03"]
    r = a.post("/v1/jobs", json={"job": branch_doc(pid, material={"friction": 0.1})})
    assert r.status_code == 201, r.text
    br = r.json()
    assert br["lineage"] == {"kind": "branch", "parent": pid, "parent_time": pytest.approx(0.3),
                             "patch": {**SHORT, "material": {"friction": 0.1}}}
    assert a.get(f"/v1/jobs/{br['id']}").json()["lineage"] == br["lineage"]
    listed = {j["id"]: j for j in a.get("/v1/jobs").json()["items"]}
    assert listed[br["id"]]["lineage"]["parent"] == pid and listed[pid]["lineage"] is None
    # Its input is the parent's final checkpoint itself (a hard link: contact history kept).
    assert os.stat(job_dir(lab, br["id"]) / "input.h5").st_ino == os.stat(job_dir(lab, pid) / "checkpoint.h5").st_ino
    lab.wait_state(a, br["id"])
    parent_doc = filled_job(job_dir(lab, pid) / "result.h5")
    branch = filled_job(job_dir(lab, br["id"]) / "result.h5")
    changed = {k for k in differing(parent_doc, branch) if not k.startswith("insertion.")}
    # The walls took the particles' friction, and still do.
    assert changed == {"material.friction", "wall.material.friction", "time.duration", "output.snapshot_interval",
                       "output.checkpoint_interval"}, changed
    assert branch["material"]["friction"] == 0.1 and branch["wall"]["material"]["friction"] == 0.1
    assert branch["insertion"]["kind"] == "hdf5" and branch["insertion"]["from_job"] == pid
    assert branch["domain"] == parent_doc["domain"] and branch["restitution"] == parent_doc["restitution"]
    # A new friction: the contacts in touch start fresh, and the first window counts them;
    # the energy ledger closes as in a fresh run (the parent's own residual).
    win = first_window(job_dir(lab, br["id"]) / "result.h5")
    assert win["pairs_touching"] > 300 and win["walls_touching"] > 30, win
    assert win["pairs_new"] == win["pairs_touching"] and win["walls_new"] == win["walls_touching"], win
    assert worst_residual(job_dir(lab, br["id"]) / "result.h5") < 2 * worst_residual(job_dir(lab, pid) / "result.h5")


def test_a_branch_from_a_snapshot_time_runs(lab, beds):
    a = lab.alice
    pid = beds["p03"]
    r = a.post("/v1/jobs", json={"job": branch_doc(pid, at=0.1)})
    assert r.status_code == 201, r.text
    br = r.json()
    assert br["lineage"]["parent_time"] == pytest.approx(0.1) and br["job"]["insertion"]["at"] == 0.1
    with h5py.File(job_dir(lab, pid) / "result.h5") as f:
        step = next(k for k in f["snapshots"] if abs(f["snapshots"][k].attrs["time"] - 0.1) < 2.5e-6)
    want = snapshot(job_dir(lab, pid) / "result.h5", step)
    with h5py.File(job_dir(lab, br["id"]) / "input.h5") as f:
        staged = {k: f[k][()] for k in f}
    assert sorted(staged) == ["angular_velocities", "positions", "radii", "velocities"]
    for name, value in staged.items():
        assert np.array_equal(value, want[name]), name
    lab.wait_state(a, br["id"])
    first = snapshot(job_dir(lab, br["id"]) / "result.h5", "first")
    assert np.array_equal(first["positions"], want["positions"])
    # at = the parent's end is its final state: the final checkpoint, history and all.
    r = a.post("/v1/jobs", json={"job": branch_doc(pid, at=0.3)})
    assert r.status_code == 201, r.text
    end = r.json()["id"]
    assert os.stat(job_dir(lab, end) / "input.h5").st_ino == os.stat(job_dir(lab, pid) / "checkpoint.h5").st_ino
    # A branch of a branch: the lineage names its own parent; the patch carries down.
    r = a.post("/v1/jobs", json={"job": branch_doc(br["id"], time={"duration": 0.01})})
    assert r.status_code == 201, r.text
    grand = r.json()
    # `submitted`: the merged document as stored; `job` is it filled by the engine (issue 29).
    assert grand["lineage"]["parent"] == br["id"] and grand["submitted"]["insertion"] == {"kind": "hdf5",
                                                                                          "from_job": br["id"]}
    assert grand["job"]["insertion"]["from_job"] == br["id"]
    assert grand["job"]["material"] == br["job"]["material"] and grand["job"]["time"]["duration"] == 0.01
    lab.wait_state(a, end)
    lab.wait_state(a, grand["id"])


def test_branch_refusals_name_the_field_and_change_nothing(lab, beds):
    a, b = lab.alice, lab.bob
    pid = beds["p03"]
    before, record = folder_state(job_dir(lab, pid)), a.get(f"/v1/jobs/{pid}").json()
    total = a.get("/v1/jobs").json()["total"]
    # Another user's job is one bob does not have.
    assert "no job" in refused(b.post("/v1/jobs", json={"job": branch_doc(pid)}), "insertion.from_job")
    # No snapshot at 0.13 s: the message lists the nearest times.
    msg = refused(a.post("/v1/jobs", json={"job": branch_doc(pid, at=0.13)}), "insertion.at")
    assert "no snapshot at 0.13 s" in msg and "0.1, 0.2" in msg, msg
    refused(a.post("/v1/jobs", json={"job": branch_doc(pid, at=0.5)}), "insertion.at")
    # A patch that makes the job invalid: the schema's field, and the engine's.
    r = a.post("/v1/jobs", json={"job": branch_doc(pid, material={"friction": -1})})
    assert refused(r, "material.friction") and r.json()["errors"][0]["loc"] == ["body", "job", "material", "friction"]
    refused(a.post("/v1/jobs", json={"job": branch_doc(pid, time={"duration": 0.02, "dt": 1e-3})}), "time.dt")
    # at without from_job means nothing.
    refused(a.post("/v1/jobs", json={"job": {**TINY_JOB, "insertion": {**TINY_JOB["insertion"], "at": 0.1}}}),
            "insertion.at")
    assert a.get("/v1/jobs").json()["total"] == total
    assert folder_state(job_dir(lab, pid)) == before and a.get(f"/v1/jobs/{pid}").json() == record


def test_a_settled_bed_runs_as_a_packing(lab, beds, tmp_path):
    """The parent's final state, touching spheres and all, uploaded and run; the same bed
    squeezed past the overlap bound is refused naming the pair and the figure."""
    a = lab.alice
    final = snapshot(job_dir(lab, beds["p03"]) / "result.h5")
    path = tmp_path / "bed.h5"
    with h5py.File(path, "w") as f:
        for name in ("positions", "radii", "velocities", "angular_velocities"):
            f.create_dataset(name, data=final[name])
    r = a.post("/v1/packings?name=bed", content=path.read_bytes())
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["datasets"] == ["angular_velocities", "positions", "radii", "velocities"]
    domain = filled_job(job_dir(lab, beds["p03"]) / "result.h5")["domain"]
    doc = {**SHORT, "material": {"friction": 0.3}, "domain": domain,
           "insertion": {"kind": "hdf5", "packing": meta["id"]}}
    r = a.post("/v1/jobs", json={"job": doc})
    assert r.status_code == 201, r.text
    lab.wait_state(a, r.json()["id"])
    squeezed = final["positions"].copy()
    low = squeezed[:, 2].min()
    squeezed[:, 2] = low + 0.95 * (squeezed[:, 2] - low)  # layers 5 % closer, the lowest where it was
    with h5py.File(path, "w") as f:
        f.create_dataset("positions", data=squeezed)
        f.create_dataset("radii", data=final["radii"])
    meta2 = a.post("/v1/packings?name=squeezed", content=path.read_bytes()).json()
    r = a.post("/v1/jobs", json={"job": {**doc, "insertion": {"kind": "hdf5", "packing": meta2["id"]}}})
    msg = refused(r, "insertion.packing")
    assert msg.startswith("particles ") and "overlap by" in msg and "0.01 R" in msg, msg


# ----------------------------------------------------------------------------- studies

def test_a_sweep_from_one_bed_and_members_added_later(lab, beds):
    a, b = lab.alice, lab.bob
    pid = beds["p03"]
    base = branch_doc(pid)
    r = a.post("/v1/studies", json={"name": "from the bed", "base": base,
                                     "axes": [{"field": "material.friction", "values": [0.0, 0.3]}]})
    assert r.status_code == 201, r.text
    study = r.json()
    sid = study["id"]
    members = [m["id"] for m in study["members"]]
    checkpoint = os.stat(job_dir(lab, pid) / "checkpoint.h5").st_ino
    for jid, friction in zip(members, (0.0, 0.3)):
        assert os.stat(job_dir(lab, jid) / "input.h5").st_ino == checkpoint  # every member: the one bed
        j = a.get(f"/v1/jobs/{jid}").json()
        assert j["lineage"]["parent"] == pid and j["job"]["material"]["friction"] == friction
    # Members added to the study: a branch from the bed at 0.1 s, and a fresh job.
    add = {"members": [{"label": "friction 0.1 from 0.1 s",
                        "job": branch_doc(pid, at=0.1, material={"friction": 0.1})},
                       {"label": "fresh", "job": TINY_JOB}]}
    assert b.post(f"/v1/studies/{sid}/members", json=add).status_code == 404
    bad = {"members": [{"label": "bad", "job": branch_doc(pid, material={"friction": -1})}]}
    r = a.post(f"/v1/studies/{sid}/members", json=bad)
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "members", 0, "job", "material", "friction"]
    assert len(a.get(f"/v1/studies/{sid}").json()["members"]) == 2
    r = a.post(f"/v1/studies/{sid}/members", json=add)
    assert r.status_code == 201, r.text
    assert r.headers["location"] == f"/v1/studies/{sid}"
    added = r.json()
    assert [m["label"] for m in added["members"]] == ["friction 0", "friction 0.3", "friction 0.1 from 0.1 s", "fresh"]
    assert added["jobs"] == 4
    new_ids = [m["id"] for m in added["members"][2:]]
    assert new_ids == [f"{sid}.02", f"{sid}.03"]
    assert a.get(f"/v1/jobs/{new_ids[0]}").json()["lineage"]["parent_time"] == pytest.approx(0.1)
    for jid in members + new_ids:
        lab.wait_state(a, jid)
    # Friction 0 is a new material: every contact starts fresh and the first window counts
    # it. Friction 0.3 is the parent's own document: the contacts keep their history, and
    # none is new.
    fresh, carried = (first_window(job_dir(lab, jid) / "result.h5") for jid in members)
    assert fresh["pairs_touching"] == carried["pairs_touching"] > 300, (fresh, carried)
    assert fresh["pairs_new"] == fresh["pairs_touching"] and fresh["walls_new"] == fresh["walls_touching"], fresh
    assert carried["pairs_new"] == 0 and carried["walls_new"] == 0, carried
    # A continuation of a member joins the study.
    r = a.post(f"/v1/jobs/{members[0]}/continue", json={"until": 0.04})
    assert r.status_code == 201, r.text
    cont = r.json()
    assert cont["study_id"] == sid and cont["id"] == f"{sid}.04" and cont["label"] == "friction 0 to 0.04 s"
    assert cont["lineage"]["kind"] == "continue" and cont["lineage"]["parent"] == members[0]
    lab.wait_state(a, cont["id"])
    summary = a.get(f"/v1/studies/{sid}/summary").json()
    assert [row["job_id"] for row in summary["rows"]] == members + new_ids + [cont["id"]]
    assert all(row["state"] == "finished" for row in summary["rows"])
    assert a.get(f"/v1/studies/{sid}").json()["state"] == "finished"
    assert a.get(f"/v1/studies/{sid}/plots/kinetic_energy.png").status_code == 200


# ----------------------------------------------------------------------------- over the fabric

def test_the_final_checkpoint_comes_over_the_fabric_and_a_continuation_runs_there(tmp_path, real_worker):
    """A worker with a data dir of its own offers the final checkpoint.h5 just before
    result.h5; the service keeps it, and a continuation runs from it on that worker."""
    gen = started_cluster(tmp_path, real_worker)
    cluster = next(gen)
    try:
        c = cluster.client()
        cluster.add_worker("remote", client=c, data=tmp_path / "remote")
        short = c.post("/v1/jobs", json={"job": TINY_JOB}).json()["id"]
        whole = c.post("/v1/jobs", json={"job": {**TINY_JOB, "time": {"duration": 0.05}}}).json()["id"]
        # A status lost in transit (a link reset) leaves a job running until its idle worker
        # asks for work, a minute after it stopped waiting for its result to be fetched;
        # then it is handed out again and its result assembled from the shipped final
        # checkpoint (engine test Continue.AFinishedCheckpointWithoutItsResultGetsItsResultAgain).
        cluster.wait_state(c, short, timeout=180)
        cluster.wait_state(c, whole, timeout=180)
        # Here once the job counts as finished: the service waits for it as for result.h5.
        checkpoint = cluster.data / "jobs" / short / "checkpoint.h5"
        assert checkpoint.is_file(), cluster.logs()
        with h5py.File(checkpoint) as f:
            assert f.attrs["finished"]
        r = c.post(f"/v1/jobs/{short}/continue", json={"until": 0.05})
        assert r.status_code == 201, r.text
        cont = r.json()["id"]
        cluster.wait_state(c, cont)
        assert c.get(f"/v1/jobs/{cont}").json()["engine_id"] == "remote"
        with h5py.File(cluster.data / "jobs" / cont / "result.h5") as f:  # ran on from 0.03 s
            assert min(int(k) for k in f["snapshots"].keys()) == 6000
        assert c.get(f"/v1/jobs/{cont}/series").json()["series"] == c.get(f"/v1/jobs/{whole}/series").json()["series"]
        assert c.get(f"/v1/jobs/{cont}/impacts").json() == {**c.get(f"/v1/jobs/{whole}/impacts").json(), "job_id": cont}
    finally:
        gen.close()
