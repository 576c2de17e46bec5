"""A lab's record of its runs (issue 29): the filled document as the record, `where` queries
in the database, tags and notes, the content hash and dedup, provenance, result.xdmf, the
study summary's axis columns and the members' ETA. The quick cases run the app in-process
(SQLite, the real engine's validator); dedup, provenance and result.xdmf run on the real
service with a real worker. PostgreSQL: test_service_postgres.py. Sharing and its security
cases: tests/security/test_sharing.py."""
from __future__ import annotations

import csv
import io
import json
import re

import pytest

from svc_harness import TINY_JOB


def _users(client, *names):
    from frazil_service.auth import add_user
    db = client.app.state.ctx.db
    return [{"Authorization": f"Bearer {add_user(db, n)}"} for n in names]


# ----------------------------------------------------------------------------- the record and where

def test_the_record_is_the_filled_document_and_where_finds_defaults_never_submitted(app_client):
    c = app_client
    (A,) = _users(c, "alice")
    default = c.post("/v1/jobs", json={"job": TINY_JOB}, headers=A).json()
    explicit = c.post("/v1/jobs", json={"job": {**TINY_JOB, "material": {"friction": 0.0}}}, headers=A).json()
    higa = c.post("/v1/jobs", json={"job": {**TINY_JOB, "restitution": {"model": "higa", "e_max": 0.89, "v_c": 0.5}}},
                  headers=A).json()
    # `job` is what the engine filled in: every default, the seed and schema_version; the
    # submitted document is beside it, as it came.
    assert default["job"]["material"]["friction"] == 0.3 and "material" not in default["submitted"]
    assert default["job"]["insertion"]["seed"] == 1 and default["job"]["schema_version"] == 1
    assert default["submitted"] == TINY_JOB
    assert c.get(f"/v1/jobs/{default['id']}", headers=A).json()["job"] == default["job"]

    def ids(*where, **params):
        r = c.get("/v1/jobs", params={"where": list(where), **params}, headers=A)
        assert r.status_code == 200, r.text
        return r.json()

    got = ids("material.friction==0.3")
    assert sorted(j["id"] for j in got["items"]) == sorted([default["id"], higa["id"]]) and got["total"] == 2
    assert all(j["fields"] == {"material.friction": 0.3} for j in got["items"])
    assert [j["id"] for j in ids("material.friction<0.1")["items"]] == [explicit["id"]]
    assert ids("material.friction>=0.3", "restitution.model==higa")["total"] == 1
    assert ids("restitution.model in higa,constant")["total"] == 3
    assert ids("restitution.e_max == null")["total"] == 2                    # only higa has e_max
    assert ids("insertion.grid.0==4", "insertion.grid.2 <= 3")["total"] == 3
    assert ids("name==tiny")["total"] == 3
    listed = ids("restitution.model==higa", field=["restitution.v_c", "insertion.grid.1"])["items"]
    assert listed[0]["fields"] == {"restitution.model": "higa", "restitution.v_c": 0.5, "insertion.grid.1": 4}


@pytest.mark.parametrize("params, field", [
    ({"where": "material.colour==1"}, "material.colour"),          # no such field in the schema
    ({"where": "material.friction = 0.3"}, "material.friction = 0.3"),  # = is no operator
    ({"where": "material.friction==abc"}, "material.friction"),    # a number field
    ({"where": "insertion.grid==4"}, "insertion.grid"),            # an array: compare its elements
    ({"where": "insertion.grid.7==4"}, "insertion.grid.7"),        # past its three elements
    ({"where": "material..friction==1"}, "material..friction"),
    ({"field": "material.hue"}, "material.hue"),
])
def test_an_unknown_field_or_a_malformed_expression_is_a_422_naming_it(app_client, params, field):
    r = app_client.get("/v1/jobs", params=params)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["field"] == field, r.json()


# ----------------------------------------------------------------------------- the content hash

def test_the_canonical_form_does_not_depend_on_key_order_or_number_formatting():
    from frazil_service.content_hash import canonical, commit_of, content_hash
    a = json.loads('{"material": {"friction": 0.3, "density": 917}, "time": {"duration": 1}, "name": "x"}')
    b = json.loads('{"name": "x", "time": {"duration": 1.0}, "material": {"density": 917.0, "friction": 3e-1}}')
    c = json.loads('{"time": {"duration": 1.00}, "name": "x", "material": {"density": 9.17e2, "friction": 0.30}}')
    assert canonical(a) == canonical(b) == canonical(c) == \
        '{"material":{"density":917,"friction":0.3},"name":"x","time":{"duration":1}}'
    assert content_hash(a, "abc1234") == content_hash(b, "abc1234") == content_hash(c, "abc1234")
    assert content_hash(a, "abc1234") != content_hash(a, "abc1235")              # another engine build
    assert content_hash(a, "abc1234") != content_hash({**a, "name": "y"}, "abc1234")
    assert content_hash({"e": 0.1 + 0.2}, "c") != content_hash({"e": 0.3}, "c")  # 0.30000000000000004
    assert canonical({"t": True, "n": None, "s": "é"}) == '{"n":null,"s":"é","t":true}'
    assert commit_of("0.1.0 (git d9599b5; GNU 12.2.0; Release)") == "d9599b5" and commit_of("0.1.0") == ""


def test_the_hash_is_of_the_filled_document_so_a_written_default_is_the_same_job(app_client):
    c = app_client
    a = c.post("/v1/jobs", json={"job": TINY_JOB}).json()
    b = c.post("/v1/jobs", json={"job": {**TINY_JOB, "material": {"friction": 0.30}, "gravity": 9.81}}).json()
    other = c.post("/v1/jobs", json={"job": {**TINY_JOB, "material": {"friction": 0.31}}}).json()
    assert re.fullmatch(r"[0-9a-f]{64}", a["content_hash"])
    assert a["content_hash"] == b["content_hash"] != other["content_hash"]
    # Neither has finished: both were queued (only a finished job answers for another).
    assert a["id"] != b["id"]


# ----------------------------------------------------------------------------- tags and notes

def test_tags_and_notes_of_jobs_and_studies(app_client):
    c = app_client
    (A,) = _users(c, "alice")
    j1 = c.post("/v1/jobs", json={"job": TINY_JOB}, headers=A).json()["id"]
    j2 = c.post("/v1/jobs", json={"job": {**TINY_JOB, "name": "two"}}, headers=A).json()["id"]
    r = c.patch(f"/v1/jobs/{j1}", json={"tags": ["fe-sweep", "paper:fig1", "fe-sweep"], "note": "the first"}, headers=A)
    assert r.status_code == 200 and r.json()["tags"] == ["fe-sweep", "paper:fig1"] and r.json()["note"] == "the first"
    c.patch(f"/v1/jobs/{j2}", json={"tags": ["fe-sweep"]}, headers=A)
    assert c.patch(f"/v1/jobs/{j1}", json={"note": "changed"}, headers=A).json()["tags"] == ["fe-sweep", "paper:fig1"]
    got = c.get(f"/v1/jobs/{j1}", headers=A).json()
    assert got["note"] == "changed" and got["tags"] == ["fe-sweep", "paper:fig1"]

    def tagged(*tags):
        return sorted(j["id"] for j in c.get("/v1/jobs", params={"tag": list(tags)}, headers=A).json()["items"])

    assert tagged("fe-sweep") == sorted([j1, j2])
    assert tagged("fe-sweep", "paper:fig1") == [j1]                        # every tag given
    assert tagged("nope") == []
    assert c.patch(f"/v1/jobs/{j1}", json={"tags": []}, headers=A).json()["tags"] == []
    assert tagged("paper:fig1") == []
    for bad in ({"tags": ["has space"]}, {"tags": ["x" * 65]}, {"tags": [""]}, {"tags": [f"t{i}" for i in range(33)]},
                {"note": "x" * 10001}, {"colour": "red"}):
        assert c.patch(f"/v1/jobs/{j1}", json=bad, headers=A).status_code == 422, bad

    s1 = c.post("/v1/studies", json={"preset": "paper", "size": "tiny"}, headers=A).json()["id"]
    s2 = c.post("/v1/studies", json={"name": "other", "base": TINY_JOB,
                                     "axes": [{"field": "material.friction", "values": [0.1]}]}, headers=A).json()["id"]
    r = c.patch(f"/v1/studies/{s1}", json={"tags": ["paper"], "note": "Figure 1"}, headers=A)
    assert r.status_code == 200 and r.json()["tags"] == ["paper"] and r.json()["note"] == "Figure 1"
    assert [s["id"] for s in c.get("/v1/studies", params={"tag": "paper"}, headers=A).json()["items"]] == [s1]
    assert c.get(f"/v1/studies/{s2}", headers=A).json()["tags"] == []


# ----------------------------------------------------------------------------- the study summary, member ETA

def test_the_summary_has_a_numeric_column_per_swept_axis(app_client):
    c = app_client
    st = c.post("/v1/studies", json={"name": "sweep", "base": TINY_JOB, "axes": [
        {"field": "material.friction", "values": [0, 0.3]},
        {"field": "restitution", "values": [{"model": "constant", "e": 0.5}, {"model": "higa", "e_max": 0.89, "v_c": 0.5}]},
    ]}).json()
    s = c.get(f"/v1/studies/{st['id']}/summary").json()
    assert s["axes"] == ["material.friction", "restitution.model", "restitution.e", "restitution.e_max", "restitution.v_c"]
    rows = s["rows"]
    assert [r["material.friction"] for r in rows] == [0, 0, 0.3, 0.3]
    assert all(isinstance(r["material.friction"], (int, float)) for r in rows)
    assert [r["restitution.model"] for r in rows] == ["constant", "higa"] * 2
    assert [r["restitution.e"] for r in rows] == [0.5, None] * 2 and [r["restitution.v_c"] for r in rows] == [None, 0.5] * 2
    text = c.get(f"/v1/studies/{st['id']}/summary", params={"format": "csv"}).text
    table = list(csv.DictReader(io.StringIO(text)))
    assert [float(r["material.friction"]) for r in table] == [0, 0, 0.3, 0.3]
    assert [r["restitution.e_max"] for r in table] == ["", "0.89", "", "0.89"]


def test_each_study_member_carries_its_eta(app_client):
    from frazil_service.models import Job
    c = app_client
    st = c.post("/v1/studies", json={"preset": "paper", "size": "tiny"}).json()
    first = st["members"][0]["id"]
    assert all(m["eta_s"] is None for m in st["members"])   # nothing is known before a run
    with c.app.state.ctx.db.write() as s:
        job = s.get(Job, first)
        job.state, job.eta_s, job.progress = "running", 12.5, 0.4
    members = c.get(f"/v1/studies/{st['id']}").json()["members"]
    assert members[0]["eta_s"] == 12.5 and members[1]["eta_s"] is None


# ----------------------------------------------------------------------------- real service, real worker

def _metric(client, name: str, label: str = "") -> float:
    text = client.get("/metrics").text
    m = re.search(rf"^{re.escape(name)}(?:{{[^}}]*{re.escape(label)}[^}}]*}})? ([0-9.e+-]+)$", text, re.M)
    return float(m.group(1)) if m else 0.0


def _datasets(path) -> dict:
    import h5py
    import numpy as np
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = np.asarray(obj[()])
        f.visititems(visit)
    return out


def test_the_same_job_is_answered_without_running_and_rerun_gives_the_same_bits(cluster, tmp_path):
    import h5py
    import numpy as np
    c = cluster.client()
    cluster.add_worker("w-rec", client=c)
    first = c.post("/v1/jobs", json={"job": TINY_JOB})
    assert first.status_code == 201
    jid = first.json()["id"]
    done = cluster.wait_state(c, jid)
    dispatched = _metric(c, "frazil_dispatch_events_total", 'event="dispatched"')
    assert dispatched == 1
    work_log = cluster.workers["w-rec"].log.read_text()

    # The same job written otherwise: keys in another order, numbers formatted otherwise,
    # a default spelt out. The answer is the finished job; nothing is dispatched.
    again = {"output": {"checkpoint_interval": 1e-2, "snapshot_interval": 0.010, "diagnostics_every": 100},
             "time": {"duration": 3e-2}, "insertion": {"base_height": 0.030, "grid": [4, 4, 3]}, "name": "tiny",
             "material": {"friction": 0.3, "density": 917.0}, "gravity": 981e-2}
    r = c.post("/v1/jobs", json={"job": again})
    assert r.status_code == 200, r.text
    assert r.json()["id"] == jid and r.headers["content-location"] == f"/v1/jobs/{jid}"
    assert r.json()["state"] == "finished" and r.json()["content_hash"] == done["content_hash"]
    assert _metric(c, "frazil_jobs_deduplicated_total") == 1
    assert c.get("/v1/jobs").json()["total"] == 1
    import time
    time.sleep(1.0)  # a work request would reach the idle worker (it polls every 0.2 s)
    assert _metric(c, "frazil_dispatch_events_total", 'event="dispatched"') == dispatched
    assert cluster.workers["w-rec"].log.read_text() == work_log

    # rerun: true runs it, and the engine gives the same bits.
    r = c.post("/v1/jobs", json={"job": again, "rerun": True})
    assert r.status_code == 201 and r.json()["id"] != jid
    cluster.wait_state(c, r.json()["id"])
    assert _metric(c, "frazil_dispatch_events_total", 'event="dispatched"') == dispatched + 1
    paths = []
    for k, j in enumerate((jid, r.json()["id"])):
        p = tmp_path / f"r{k}.h5"
        p.write_bytes(c.get(f"/v1/jobs/{j}/result.h5").content)
        paths.append(p)
    a, b = _datasets(paths[0]), _datasets(paths[1])
    assert a.keys() == b.keys() and any(k.startswith("snapshots/") for k in a)
    for k in a:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), k
    with h5py.File(paths[0]) as f:
        assert json.loads(f.attrs["job"]) == done["job"]   # the record is what the engine ran


def test_provenance_and_result_xdmf_of_a_finished_job(cluster, tmp_path):
    import subprocess

    import h5py
    from xml.etree import ElementTree

    from svc_harness import ENGINE
    c = cluster.client()
    cluster.add_worker("w-prov", client=c, threads=2)
    jid = c.post("/v1/jobs", json={"job": TINY_JOB}).json()["id"]
    assert c.get(f"/v1/jobs/{jid}").json()["provenance"] is None      # nothing ran yet
    done = cluster.wait_state(c, jid)
    prov = done["provenance"]
    version = subprocess.run([str(ENGINE), "--version"], capture_output=True, text=True).stdout
    assert prov["commit"] and prov["commit"] in version and prov["engine_version"] in version
    assert f"git {prov['commit']}" in prov["build_info"]
    assert prov["worker_id"] == "w-prov" and prov["threads"] == 2 and prov["host"] and prov["simd_path"]
    assert prov["wall_seconds"] > 0
    seg = prov["segments"]
    assert len(seg) == 1 and seg[0]["worker_id"] == "w-prov" and seg[0]["threads"] == 2 and seg[0]["simd"]
    assert seg[0]["last_step"] == done["steps"]

    # result.xdmf next to the fetched result.h5: every DataItem path resolves in it.
    (tmp_path / "result.h5").write_bytes(c.get(f"/v1/jobs/{jid}/result.h5").content)
    r = c.get(f"/v1/jobs/{jid}/result.xdmf")
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/xml")
    (tmp_path / "result.xdmf").write_bytes(r.content)
    items = ElementTree.parse(tmp_path / "result.xdmf").getroot().iter("DataItem")
    refs = [i.text.strip() for i in items]
    assert refs and len(refs) % 4 == 0   # positions, velocities, angular velocities, radii per snapshot
    with h5py.File(tmp_path / "result.h5") as f:
        for ref in refs:
            name, _, path = ref.partition(":")
            assert name == "result.h5", ref
            assert (tmp_path / name).is_file() and path in f, ref
            dims = [int(x) for x in next(i for i in ElementTree.parse(tmp_path / "result.xdmf").getroot()
                                         .iter("DataItem") if i.text.strip() == ref).get("Dimensions").split()]
            assert list(f[path].shape) == dims, ref
    assert c.get("/v1/jobs/job-000000000000/result.xdmf").status_code == 404


def test_a_study_member_that_already_ran_is_finished_from_its_twin(cluster):
    c = cluster.client()
    cluster.add_worker("w-twin", client=c)
    base = {**TINY_JOB, "name": "twin"}
    jid = c.post("/v1/jobs", json={"job": {**base, "material": {"friction": 0.3}}}).json()["id"]
    cluster.wait_state(c, jid)
    st = c.post("/v1/studies", json={"name": "twins", "base": base,
                                     "axes": [{"field": "material.friction", "values": [0.3, 0.2]}]}).json()
    twin, fresh = st["members"]
    assert twin["state"] == "finished" and fresh["state"] == "queued"
    got = c.get(f"/v1/jobs/{twin['id']}").json()
    assert jid in got["message"] and got["summary"] == c.get(f"/v1/jobs/{jid}").json()["summary"]
    assert c.get(f"/v1/jobs/{twin['id']}/result.h5").content == c.get(f"/v1/jobs/{jid}/result.h5").content
    cluster.wait_state(c, fresh["id"])
    assert _metric(c, "frazil_dispatch_events_total", 'event="dispatched"') == 2  # the first job and `fresh`
    assert c.get(f"/v1/studies/{st['id']}/summary").json()["rows"][0]["kinetic_energy"] is not None
