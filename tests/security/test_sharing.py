"""Sharing within the lab (issue 29): a share is read-only, an unshare takes effect at the
next request, a shared study exposes its own members and nothing else of its owner's, and
a job that is not shared is invisible (404) on every route. On the real service (a real
worker where a job must finish); who may do what is decided in one place, sharing.py, and
the operation walk below catches a changing route that would forget to ask it."""
from __future__ import annotations

import re

from svc_harness import TINY_JOB

# A valid request body for each changing operation of a job or study, so that the answer
# is about access, not about the body (FastAPI checks a body before the route runs).
BODIES = {
    "cancel_job": None, "delete_job": None, "patch_job": {"note": "mine now"},
    "put_job_sharing": {"users": [], "everyone": True},
    "cancel_study": None, "delete_study": None, "patch_study": {"tags": ["mine"]},
    "put_study_sharing": {"users": [], "everyone": True},
    "add_study_members": {"members": [{"label": "x", "job": TINY_JOB}]},
}
# Changing operations a reader may call: they make a job of the reader's own.
READER_MAY = {"continue_job"}


def _changing_operations(client, param: str):
    """(operation id, method, path) of every POST/PUT/PATCH/DELETE on /v1/jobs/{job_id}... or
    /v1/studies/{study_id}...: a new one without a BODIES entry fails here, so that it is
    given a thought about sharing."""
    spec = client.get("/openapi.json").json()
    out = []
    for path, ops in spec["paths"].items():
        if "{" + param + "}" not in path:
            continue
        for method, op in ops.items():
            if method in ("post", "put", "patch", "delete") and op["operationId"] not in READER_MAY:
                assert op["operationId"] in BODIES, f"{op['operationId']}: may a reader of a share call it?"
                out.append((op["operationId"], method, path))
    return out


def _read_routes(job_id: str) -> list[str]:
    base = f"/v1/jobs/{job_id}"
    return [base, f"{base}/result.h5", f"{base}/result.xdmf", f"{base}/series", f"{base}/series.csv",
            f"{base}/plots/kinetic_energy.png", f"{base}/plots/cor_profile.png", f"{base}/impacts",
            f"{base}/recording.rrd"]


def _call(c, method, path, op_id):
    body = BODIES.get(op_id)
    return c.request(method.upper(), path, json=body) if body is not None else c.request(method.upper(), path)


def _events_status(c, job_id) -> int:
    with c.stream("GET", f"/v1/jobs/{job_id}/events", timeout=10) as r:
        return r.status_code


def test_a_share_is_read_only_and_an_unshare_takes_effect_at_once(cluster):
    admin = cluster.client(cluster.add_user("root", admin=True))
    alice = cluster.client(cluster.add_user("alice"))
    bob = cluster.client(cluster.add_user("bob"))
    carol = cluster.client(cluster.add_user("carol"))
    cluster.add_worker("w-share", client=admin)
    job = alice.post("/v1/jobs", json={"job": TINY_JOB}).json()
    jid = job["id"]
    cluster.wait_state(alice, jid)
    alice.patch(f"/v1/jobs/{jid}", json={"tags": ["alice"], "note": "alice's note"})
    result = alice.get(f"/v1/jobs/{jid}/result.h5").content

    # Not shared: nothing of it exists for bob, on any route; his submission of the same
    # document runs (another user's unshared job never answers for his).
    for path in _read_routes(jid) + [f"/v1/jobs/{jid}/sharing"]:
        assert bob.get(path).status_code == 404, path
    assert _events_status(bob, jid) == 404
    ops = _changing_operations(alice, "job_id")
    assert {o for o, _, _ in ops} >= {"cancel_job", "delete_job", "patch_job", "put_job_sharing"}
    for op_id, method, path in ops:
        assert _call(bob, method, path.replace("{job_id}", jid), op_id).status_code == 404, op_id
    assert bob.get("/v1/jobs", params={"shared": "true"}).json()["total"] == 0
    mine = bob.post("/v1/jobs", json={"job": TINY_JOB})
    assert mine.status_code == 201 and mine.json()["id"] != jid
    assert bob.post(f"/v1/jobs/{mine.json()['id']}/cancel").status_code == 200

    # Shared with bob: he sees, fetches, plots and follows it, and may branch and rerun it.
    r = alice.put(f"/v1/jobs/{jid}/sharing", json={"users": ["bob"], "everyone": False})
    assert r.status_code == 200 and r.json() == {"users": ["bob"], "everyone": False}
    assert alice.get(f"/v1/jobs/{jid}").json()["sharing"] == {"users": ["bob"], "everyone": False}
    for path in _read_routes(jid):
        # The same answer as alice's: 200, or for the recording (this cluster records none)
        # the same 404 of a file that is not there.
        want = alice.get(path).status_code
        assert bob.get(path).status_code == want and (want == 200 or path.endswith(".rrd")), path
    assert _events_status(bob, jid) == 200
    seen = bob.get(f"/v1/jobs/{jid}").json()
    assert seen["owner"] == "alice" and seen["sharing"] is None and seen["tags"] == ["alice"]
    assert bob.get(f"/v1/jobs/{jid}/result.h5").content == result
    assert [j["id"] for j in bob.get("/v1/jobs", params={"shared": "true", "state": "finished"}).json()["items"]] \
        == [jid]
    assert bob.get("/v1/jobs", params={"state": "finished"}).json()["total"] == 0   # his own only, by default
    same = bob.post("/v1/jobs", json={"job": seen["submitted"]})                   # a rerun: the same job
    assert same.status_code == 200 and same.json()["id"] == jid
    branch = bob.post("/v1/jobs", json={"job": {"insertion": {"kind": "hdf5", "from_job": jid},
                                               "material": {"friction": 0.1}, "time": {"duration": 0.01}}})
    assert branch.status_code == 201, branch.text
    assert branch.json()["owner"] == "bob" and branch.json()["lineage"]["parent"] == jid
    bob.post(f"/v1/jobs/{branch.json()['id']}/cancel")
    cont = bob.post(f"/v1/jobs/{jid}/continue", json={"until": 0.04})             # a job of his own
    assert cont.status_code == 201, cont.text
    assert cont.json()["owner"] == "bob" and cont.json()["lineage"]["parent"] == jid
    bob.post(f"/v1/jobs/{cont.json()['id']}/cancel")

    # ... but a share never lets him change it: cancel, delete, patch, re-share (403: he
    # knows it exists), nor read whom it is shared with.
    for op_id, method, path in ops:
        r = _call(bob, method, path.replace("{job_id}", jid), op_id)
        assert r.status_code == 403, (op_id, r.status_code, r.text)
        assert "read-only" in r.json()["detail"]
    assert bob.get(f"/v1/jobs/{jid}/sharing").status_code == 403
    assert carol.get(f"/v1/jobs/{jid}").status_code == 404                         # shared with bob only
    after = alice.get(f"/v1/jobs/{jid}").json()
    assert after["state"] == "finished" and after["note"] == "alice's note" and after["tags"] == ["alice"]
    assert after["sharing"] == {"users": ["bob"], "everyone": False}
    assert alice.get(f"/v1/jobs/{jid}/result.h5").content == result

    # With everyone, carol sees it too; unshared, the very next request is a 404 for both.
    alice.put(f"/v1/jobs/{jid}/sharing", json={"users": [], "everyone": True})
    assert carol.get(f"/v1/jobs/{jid}").status_code == 200 and bob.get(f"/v1/jobs/{jid}").status_code == 200
    assert alice.put(f"/v1/jobs/{jid}/sharing", json={"users": [], "everyone": False}).status_code == 200
    for reader in (bob, carol):
        for path in _read_routes(jid):
            assert reader.get(path).status_code == 404, path
    r = bob.post("/v1/jobs", json={"job": seen["submitted"]})                      # no longer answers for him
    assert r.status_code == 201 and r.json()["id"] != jid
    bob.post(f"/v1/jobs/{r.json()['id']}/cancel")
    r = alice.put(f"/v1/jobs/{jid}/sharing", json={"users": ["bob", "mallory"]})
    assert r.status_code == 422 and r.json()["field"] == "users[1]" and "mallory" in r.json()["detail"]
    assert bob.get(f"/v1/jobs/{jid}").status_code == 404                          # the refused share changed nothing


def test_a_shared_study_exposes_its_members_and_nothing_else(cluster):
    alice = cluster.client(cluster.add_user("alice"))
    bob = cluster.client(cluster.add_user("bob"))
    st = alice.post("/v1/studies", json={"name": "sweep", "base": TINY_JOB,
                                         "axes": [{"field": "material.friction", "values": [0.1, 0.2]}]}).json()
    sid, members = st["id"], [m["id"] for m in st["members"]]
    other = alice.post("/v1/jobs", json={"job": {**TINY_JOB, "name": "private"}}).json()["id"]
    other_study = alice.post("/v1/studies", json={"name": "private", "base": TINY_JOB,
                                                  "axes": [{"field": "material.friction", "values": [0.4]}]}).json()
    assert bob.get(f"/v1/studies/{sid}").status_code == 404
    assert all(bob.get(f"/v1/jobs/{m}").status_code == 404 for m in members)

    assert alice.put(f"/v1/studies/{sid}/sharing", json={"users": ["bob"]}).status_code == 200
    assert alice.get(f"/v1/studies/{sid}/sharing").json() == {"users": ["bob"], "everyone": False}
    got = bob.get(f"/v1/studies/{sid}")
    assert got.status_code == 200 and got.json()["sharing"] is None
    assert [m["id"] for m in got.json()["members"]] == members
    assert bob.get(f"/v1/studies/{sid}/summary").status_code == 200
    assert all(bob.get(f"/v1/jobs/{m}").status_code == 200 for m in members)
    # Nothing else of alice's: her other job and study stay 404, and listings hold only these.
    assert bob.get(f"/v1/jobs/{other}").status_code == 404
    assert bob.get(f"/v1/studies/{other_study['id']}").status_code == 404
    assert bob.get(f"/v1/jobs/{other_study['members'][0]['id']}").status_code == 404
    assert sorted(j["id"] for j in bob.get("/v1/jobs", params={"shared": "true"}).json()["items"]) == sorted(members)
    assert [s["id"] for s in bob.get("/v1/studies", params={"shared": "true"}).json()["items"]] == [sid]
    assert bob.get("/v1/studies").json()["total"] == 0

    # Read-only: the study and each member.
    for op_id, method, path in _changing_operations(alice, "study_id"):
        r = _call(bob, method, path.replace("{study_id}", sid), op_id)
        assert r.status_code == 403, (op_id, r.status_code, r.text)
    for m in members:
        for op_id, method, path in _changing_operations(alice, "job_id"):
            assert _call(bob, method, path.replace("{job_id}", m), op_id).status_code == 403, (op_id, m)
    assert bob.get(f"/v1/studies/{sid}/sharing").status_code == 403
    detail = alice.get(f"/v1/studies/{sid}").json()
    assert detail["jobs"] == 2 and detail["tags"] == [] and detail["counts"]["cancelled"] == 0

    # Unshared: the study and its members are gone for bob at the next request.
    alice.put(f"/v1/studies/{sid}/sharing", json={"users": []})
    assert bob.get(f"/v1/studies/{sid}").status_code == 404
    assert all(bob.get(f"/v1/jobs/{m}").status_code == 404 for m in members)
    assert bob.get("/v1/jobs", params={"shared": "true"}).json()["total"] == 0
    assert re.fullmatch(r"st-[0-9a-f]{12}", sid)
