"""Issue 29, "silent drops": a series name that does not exist is a 422 that names the query
field and lists every series (proto/diagnostics.json), on JSON and CSV alike; known names
still reach the series (here a queued job's: no series yet, 404)."""
from __future__ import annotations

from frazil_proto import diagnostics
from svc_harness import TINY_JOB


def test_an_unknown_series_name_is_refused_with_the_names_there_are(app_factory):
    client, _ = app_factory()
    r = client.post("/v1/jobs", json={"job": TINY_JOB})
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]
    for path in (f"/v1/jobs/{job_id}/series", f"/v1/jobs/{job_id}/series.csv"):
        r = client.get(path, params={"names": "kinetic_energy,packing_fracton"})
        assert r.status_code == 422, r.text
        assert r.headers["content-type"].startswith("application/problem+json")
        body = r.json()
        assert body["field"] == "names", body
        msg = body["errors"][0]["msg"]
        assert "'packing_fracton'" in msg and "'kinetic_energy'" not in msg, msg
        assert all(name in msg for name in diagnostics.series()), msg
        # Known names go on to the series, which a queued job does not have yet.
        r = client.get(path, params={"names": "kinetic_energy,packing_fraction"})
        assert r.status_code == 404, r.text
    # A job that does not exist is a 404 whatever the names.
    assert client.get("/v1/jobs/job-000000000000/series", params={"names": "nope"}).status_code == 404
