"""Issue 15, finding 6: /metrics grew without bound (no token needed): each new HTTP
method string became a label, 300 odd methods grew it from 8 kB to 11 MB. The label set
is now fixed. Real service over HTTP on loopback."""
from __future__ import annotations

import httpx

from inputs_support import cluster  # noqa: F401


def test_odd_methods_and_paths_add_no_series(cluster):
    c = cluster.client()
    assert c.get("/v1/me").status_code == 200
    before = c.get("/metrics").text
    with httpx.Client(base_url=cluster.service.url, timeout=30) as raw:
        for k in range(300):
            # httptools (uvicorn[standard]) refuses a made-up method with a 400 before the app
            # sees it; a real method outside the seven (PROPFIND) reaches the app as "other".
            raw.request(f"X{k:04d}WITHALONGMETHODNAME", f"/v1/jobs/nothing-{k}?q={k}")
            raw.request("PROPFIND", f"/v1/jobs/nothing-{k}?q={k}")
            raw.get(f"/no/such/route/{k}")
    after = c.get("/metrics").text
    assert "X0001WITHALONGMETHODNAME" not in after and "nothing-1" not in after and "/no/such" not in after
    # Bounded: the 900 requests add a handful of series (method "other", route
    # "unmatched"), not one per request.
    series = lambda text: {l.split(" ")[0] for l in text.splitlines() if l and not l.startswith("#")}  # noqa: E731
    grown = series(after) - series(before)
    assert len(grown) < 60, sorted(grown)
    assert len(after) < 2 * len(before) + 20000, (len(before), len(after))
    # Legitimate traffic is still counted, by route template and status.
    assert c.get("/v1/jobs/job-000000000000").status_code == 404
    m = c.get("/metrics").text
    assert 'frazil_http_requests_total{method="GET",route="/v1/me",status="200"}' in m
    assert 'frazil_http_requests_total{method="GET",route="/v1/jobs/{job_id}",status="404"}' in m
    assert 'method="other"' in m
