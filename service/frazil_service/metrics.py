"""Prometheus metrics (one registry per app, so tests can build several apps)."""
from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram
from prometheus_client.core import GaugeMetricFamily
from sqlalchemy import func, select

from .db import Database
from .models import Job
from .queue import STATES


class _JobStates:
    def __init__(self, db: Database):
        self.db = db

    def collect(self):
        g = GaugeMetricFamily("frazil_jobs", "Jobs by state", labels=["state"])
        try:
            with self.db.read() as s:
                counts = dict(s.execute(select(Job.state, func.count()).group_by(Job.state)).all())
        except Exception:  # noqa: BLE001 - a scrape must not fail on a busy database
            counts = {}
        for st in STATES:
            g.add_metric([st], counts.get(st, 0))
        yield g


# The label values a request may add: a fixed set, so that no client can grow /metrics
# (issue 15, finding 6: odd method strings each made a new series). Routes are the app's
# own templates (or "unmatched"); statuses the service answers with are kept, any other
# is counted by its class.
HTTP_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS")
OTHER = "other"


def method_label(method: str) -> str:
    return method if method in HTTP_METHODS else OTHER


HTTP_STATUSES = frozenset({200, 201, 204, 206, 304, 400, 401, 403, 404, 405, 409, 413, 416, 422, 429, 500, 503})


def status_label(code: int) -> str:
    if code in HTTP_STATUSES:
        return str(code)
    return f"{code // 100}xx" if 100 <= code <= 599 else OTHER


class Metrics:
    def __init__(self, db: Database):
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter("frazil_http_requests", "HTTP requests", ["method", "route", "status"], registry=r)
        self.latency = Histogram("frazil_http_request_seconds", "HTTP request latency", ["method", "route"],
                                 buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5),
                                 registry=r)
        self.jobs_submitted = Counter("frazil_jobs_submitted", "Jobs accepted", registry=r)
        # Submissions answered with a finished job of the same content hash (issue 29).
        self.jobs_deduplicated = Counter("frazil_jobs_deduplicated", "Submissions answered with the same finished "
                                         "job (content hash): nothing ran", registry=r)
        self.dispatch_events = Counter("frazil_dispatch_events", "Dispatcher events", ["event"], registry=r)
        self.engines_alive = Gauge("frazil_engines_alive", "Engine workers with a liveliness token", registry=r)
        r.register(_JobStates(db))
        # Statuses and statistics the dispatcher dropped (docs/security.md), by a fixed set of
        # reasons, all exported from the start so a scrape can alert on any increase.
        from .dispatch import DROP_REASONS
        self.fabric_dropped = Counter("frazil_fabric_dropped_messages",
                                      "Zenoh status and statistics messages dropped: wrong key, engine or token, "
                                      "job not running, undecodable", ["reason"], registry=r)
        for reason in DROP_REASONS:
            self.fabric_dropped.labels(reason)
