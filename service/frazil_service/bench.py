"""frazil-service bench: the figures of docs/service.md, measured on this machine.

1. jobs/s the queue accepts: concurrent POST /v1/jobs (tiny jobs, no worker running).
2. submit -> first frame with an idle worker: a Zenoh subscriber on every job's frames
   and status; time from the POST to the job's first Running status and first frame.
3. simultaneous clients polling status: N clients each GET /v1/jobs/{id} once a second
   (open loop, staggered) for a while; achieved rate, p50/p99 latency, errors; and the
   closed-loop maximum request rate.
4. continuation -> first step (`--only continue`; minutes: it settles a bed first): a
   finished parent (default the paper's 135,000 spheres, 0.5 s) continued over REST; time
   from the POST to the worker's "resuming" status and to its first status with progress
   past the parent's end (one advance: at most 64 steps), checkpoint load included.
5. follow (`--only follow`; issue 28): a job recorded by the service's recorder and followed
   by N clients over `GET /v1/jobs/{id}/recording.rrd?follow=true`. The delay from each
   frame's publication (its arrival at a Zenoh subscriber of the bench, on the same host)
   to the moment a follower holds the first byte count that contains it (found afterwards
   by reading prefixes of the final recording back with rerun's chunk API, in a
   subprocess: the service does not depend on rerun); and the service's CPU per follower
   (utime + stime of its process over a job with N followers, less the same job without).
6. where (`--only where`; issue 29): GET /v1/jobs?where=... over 10,000 synthetic job rows of
   one user (SQLite, the app in-process): ms per query, the count and the first page, for
   numeric, text, array-element, `in` and tag filters (`--where-rows` to change the count).

Each part starts its own service (subprocess, fresh data dir, free ports). Prints figures;
asserts nothing. The load generator runs on the same machine and shares its cores.
"""
from __future__ import annotations

import asyncio
import json
import os
import pathlib
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time

TINY = {"name": "bench", "insertion": {"grid": [4, 4, 3], "base_height": 0.03}, "time": {"duration": 0.02}}


def add_arguments(p) -> None:
    p.add_argument("--jobs", type=int, default=1000, help="jobs to submit for the accept rate")
    p.add_argument("--concurrency", type=int, default=16, help="concurrent submitters")
    p.add_argument("--latency-runs", type=int, default=5)
    p.add_argument("--clients", default="100,250,500,1000,1500", help="polling client counts to try")
    p.add_argument("--poll-seconds", type=float, default=10.0, help="duration of each polling step")
    p.add_argument("--engine", default=None, help="frazil-engine binary (default build/bin/frazil-engine)")
    p.add_argument("--worker-poll-interval", type=float, default=1.0, help="the worker's --poll-interval")
    p.add_argument("--skip", default="continue,follow,where",
                   help="comma list of parts to skip: accept,latency,polling,continue,follow")
    p.add_argument("--only", default="", help="comma list of the only parts to run (overrides --skip)")
    p.add_argument("--continue-grid", default="75,75,24", help="the continued parent's insertion grid (paper: 75,75,24)")
    p.add_argument("--continue-duration", type=float, default=0.5, help="the parent's duration, s")
    p.add_argument("--continue-threads", type=int, default=0, help="the worker's threads (0: every core)")
    p.add_argument("--followers", type=int, default=20, help="followers of one job (`--only follow`)")
    p.add_argument("--follow-duration", type=float, default=2.0, help="the followed job's simulated time, s")
    p.add_argument("--where-rows", type=int, default=10000, help="synthetic job rows for `--only where`")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Service:
    def __init__(self, root: pathlib.Path, record: bool = False):
        self.data = root / f"data-{_free_port()}"
        self.port, self.zport = _free_port(), _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.endpoint = f"tls/127.0.0.1:{self.zport}"  # the closed fabric (docs/security.md)
        env = {**os.environ, "FRAZIL_RECORD": "true" if record else "false", "FRAZIL_MAX_STREAMS_PER_USER": "1000"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "frazil_service", "serve", "--host", "127.0.0.1", "--port", str(self.port),
             "--data", str(self.data), "--zenoh-listen", self.endpoint, "--log-level", "warning"],
            env=env, stdout=subprocess.DEVNULL, stderr=open(root / f"service-{self.port}.log", "w"))
        import httpx
        end = time.monotonic() + 30
        while time.monotonic() < end:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("service did not start")

    def worker_config(self, role: str = "engine") -> pathlib.Path:
        """The config the service wrote at start, with that role's certificate."""
        return self.data / f"zenoh-{role}.json5"

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def _start_worker(svc: _Service, engine: str, threads: int, poll_interval: float) -> subprocess.Popen:
    """An engine worker on the service's DATA, with the config the service wrote."""
    return subprocess.Popen([engine, "serve", "--zenoh", str(svc.worker_config()), "--data", str(svc.data),
                             "--engine-id", "bench-w1", "--threads", str(threads), "--poll-interval", str(poll_interval)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop_worker(w: subprocess.Popen, wait_s: float = 10) -> None:
    w.send_signal(signal.SIGTERM)
    try:
        w.wait(wait_s)
    except subprocess.TimeoutExpired:
        w.kill()


class _Conn:
    """A minimal HTTP/1.1 keep-alive client on asyncio streams. httpx's async client costs
    several times the service's own CPU per request; on a 2-core machine shared by the
    load generator and the service it, not the service, would set the figures."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        self.r = self.w = None

    async def request(self, method: str, path: str, body: bytes = b"") -> tuple[int, bytes]:
        if self.w is None:
            self.r, self.w = await asyncio.open_connection(self.host, self.port)
        head = (f"{method} {path} HTTP/1.1\r\nHost: {self.host}\r\nContent-Length: {len(body)}\r\n"
                + ("Content-Type: application/json\r\n" if body else "") + "\r\n").encode()
        self.w.write(head + body)
        await self.w.drain()
        status_line = await self.r.readline()
        if not status_line:
            raise ConnectionError("closed")
        status = int(status_line.split()[1])
        length = 0
        while True:
            line = await self.r.readline()
            if line in (b"\r\n", b""):
                break
            k, _, v = line.partition(b":")
            if k.strip().lower() == b"content-length":
                length = int(v.strip())
        data = await self.r.readexactly(length) if length else b""
        return status, data

    def close(self):
        if self.w is not None:
            self.w.close()


def _hostport(url: str) -> tuple[str, int]:
    hp = url.split("//", 1)[1].split("/", 1)[0]
    h, p = hp.rsplit(":", 1)
    return h, int(p)


def _s(seconds) -> str:
    return "(not seen)" if seconds is None else f"{seconds:.2f} s"


def _pct(xs, q):
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


# ----------------------------------------------------------------------------- 1. accept rate

async def _accept(url: str, n: int, conc: int) -> tuple[float, int]:
    host, port = _hostport(url)
    body = json.dumps({"job": TINY}).encode()
    left, errors = n, 0
    conns = [_Conn(host, port) for _ in range(conc)]
    await conns[0].request("POST", "/v1/jobs", body)  # warm-up

    async def one(c):
        nonlocal left, errors
        while left > 0:
            left -= 1
            status, _ = await c.request("POST", "/v1/jobs", body)
            if status != 201:
                errors += 1
    t0 = time.perf_counter()
    await asyncio.gather(*[one(c) for c in conns])
    dt = time.perf_counter() - t0
    for c in conns:
        c.close()
    return (n - errors) / dt, errors


# ----------------------------------------------------------------------------- 2. first frame

def _latency(svc: _Service, engine: str, runs: int, poll_interval: float) -> dict:
    import httpx
    import zenoh
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "proto" / "python"))
    from frazil_proto import codec, keys
    has_serve = subprocess.run([engine, "serve", "--help"], capture_output=True).returncode == 0
    if not has_serve:
        return {"note": f"{engine} has no 'serve' subcommand yet: no worker to measure"}
    first_frame: dict[str, float] = {}
    first_running: dict[str, float] = {}
    lock = threading.Lock()
    # Frames and statuses, as the recorder would take them (its role may subscribe to both).
    z = zenoh.open(zenoh.Config.from_file(str(svc.worker_config("recorder"))))

    def on_frame(s):
        jid = keys.parse_job_key(str(s.key_expr))[0]
        with lock:
            first_frame.setdefault(jid, time.perf_counter())

    def on_status(s):
        st = codec.decode_status(s.payload.to_bytes())
        if st.state == codec.JobState.Running:
            with lock:
                first_running.setdefault(st.job_id, time.perf_counter())

    subs = [z.declare_subscriber(keys.job_wildcard("frames"), on_frame),
            z.declare_subscriber(keys.job_wildcard("status"), on_status)]
    w = _start_worker(svc, engine, threads=1, poll_interval=poll_interval)
    frames, running = [], []
    try:
        c = httpx.Client(base_url=svc.url, timeout=30)
        end = time.monotonic() + 30
        while time.monotonic() < end and not c.get("/v1/engines").json():
            time.sleep(0.1)
        for _ in range(runs):
            time.sleep(poll_interval * 1.5)  # the worker is idle and polling
            t0 = time.perf_counter()
            jid = c.post("/v1/jobs", json={"job": TINY}).json()["id"]
            end = time.monotonic() + 60
            while time.monotonic() < end:
                st = c.get(f"/v1/jobs/{jid}").json()["state"]
                with lock:
                    got = jid in first_frame
                if got and st in ("finished", "failed", "cancelled"):
                    break
                time.sleep(0.05)
            with lock:
                if jid in first_frame:
                    frames.append(first_frame[jid] - t0)
                if jid in first_running:
                    running.append(first_running[jid] - t0)
    finally:
        _stop_worker(w)
        for s in subs:
            s.undeclare()
        z.close()
    return {"first_frame_s": frames, "first_running_s": running, "poll_interval_s": poll_interval}


# ----------------------------------------------------------------------------- 4. continuation

def _continuation(svc: _Service, engine: str, grid: list[int], duration: float, threads: int) -> dict:
    """A parent settled through the stack, then continued by 200 steps: seconds from the
    POST to the continuation's first Running status and to its first progress past the
    parent's end, seen on the status stream as the recorder sees it."""
    import httpx
    import zenoh
    from frazil_proto import codec, file_transfer, keys
    statuses: list[tuple[float, str, float, str]] = []
    lock = threading.Lock()
    z = zenoh.open(zenoh.Config.from_file(str(svc.worker_config("recorder"))))

    def on_status(s):
        st = codec.decode_status(s.payload.to_bytes())
        with lock:
            statuses.append((time.perf_counter(), st.job_id, st.progress, st.message))

    sub = z.declare_subscriber(keys.job_wildcard("status"), on_status)
    w = _start_worker(svc, engine, threads=threads or os.cpu_count(), poll_interval=0.2)
    try:
        c = httpx.Client(base_url=svc.url, timeout=60)
        parent_doc = {"name": "continued parent", "insertion": {"grid": grid}, "time": {"duration": duration}}
        parent = c.post("/v1/jobs", json={"job": parent_doc}).json()
        t_parent = time.perf_counter()
        while c.get(f"/v1/jobs/{parent['id']}").json()["state"] not in ("finished", "failed", "cancelled"):
            time.sleep(1.0)
        parent = c.get(f"/v1/jobs/{parent['id']}").json()
        if parent["state"] != "finished":
            return {"note": f"the parent ended {parent['state']}: {parent.get('message')}"}
        parent_s = time.perf_counter() - t_parent
        dt = 5e-6
        until = duration + 200 * dt  # 200 steps: the continuation ends soon after its first advance
        time.sleep(2.0)  # the worker idle again, polling
        t0 = time.perf_counter()
        r = c.post(f"/v1/jobs/{parent['id']}/continue", json={"until": until})
        t_accepted = time.perf_counter()
        if r.status_code != 201:
            return {"note": f"continue answered {r.status_code}: {r.text[:300]}"}
        jid = r.json()["id"]
        while c.get(f"/v1/jobs/{jid}").json()["state"] not in ("finished", "failed", "cancelled"):
            time.sleep(0.1)
        end_fraction = duration / until
        with lock:
            mine = [(t - t0, p, m) for t, j, p, m in statuses if j == jid]
        running = next((t for t, p, m in mine if m.startswith("resuming")), None)
        stepped = next((t for t, p, m in mine if p > end_fraction + 1e-9), None)
        ckpt = svc.data / "jobs" / parent["id"] / file_transfer.CHECKPOINT_FILE
        return {"particles": parent["particles"], "parent_s": parent_s, "accepted_s": t_accepted - t0,
                "running_s": running, "first_step_s": stepped, "checkpoint_mb": ckpt.stat().st_size / 1e6,
                "threads": threads or os.cpu_count()}
    finally:
        _stop_worker(w, wait_s=30)  # a worker that stops waits for its results to be fetched
        sub.undeclare()
        z.close()


# ----------------------------------------------------------------------------- 3. polling clients

async def _poll(url: str, job_id: str, n: int, seconds: float) -> dict:
    host, port = _hostport(url)
    lat: list[float] = []
    errors = 0
    path = f"/v1/jobs/{job_id}"
    t_end = time.perf_counter() + seconds

    async def client(k):
        nonlocal errors
        c = _Conn(host, port)
        await asyncio.sleep(k / n)  # staggered over the first second
        nxt = time.perf_counter()
        try:
            while nxt <= t_end:
                t0 = time.perf_counter()
                try:
                    status, _ = await asyncio.wait_for(c.request("GET", path), 10)
                    if status != 200:
                        errors += 1
                except (OSError, ConnectionError, asyncio.TimeoutError, asyncio.IncompleteReadError):
                    errors += 1
                    c.close()
                    c = _Conn(host, port)
                lat.append(time.perf_counter() - t0)
                nxt += 1.0
                await asyncio.sleep(max(0.0, nxt - time.perf_counter()))
        finally:
            c.close()

    t0 = time.perf_counter()
    await asyncio.gather(*[client(k) for k in range(n)])
    wall = time.perf_counter() - t0
    # Each client makes one request per started second: the rate asked for is n per second.
    return {"clients": n, "rate": len(lat) / max(seconds, 1e-9), "wall": wall, "p50": _pct(lat, 0.5),
            "p99": _pct(lat, 0.99), "errors": errors, "requests": len(lat)}


async def _closed_loop(url: str, job_id: str, conc: int, seconds: float) -> tuple[float, float, float]:
    host, port = _hostport(url)
    lat: list[float] = []
    path = f"/v1/jobs/{job_id}"
    t_end = time.perf_counter() + seconds

    async def one():
        c = _Conn(host, port)
        try:
            while time.perf_counter() < t_end:
                t0 = time.perf_counter()
                await c.request("GET", path)
                lat.append(time.perf_counter() - t0)
        finally:
            c.close()
    t0 = time.perf_counter()
    await asyncio.gather(*[one() for _ in range(conc)])
    return len(lat) / (time.perf_counter() - t0), _pct(lat, 0.5), _pct(lat, 0.99)


def main(args) -> int:
    try:  # many sockets, here and in the service (inherits the limit)
        import resource
        soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, 65536), hard))
    except (ImportError, ValueError, OSError):
        pass
    root = pathlib.Path(tempfile.mkdtemp(prefix="frazil-bench-"))
    skip = set(filter(None, args.skip.split(",")))
    if args.only:
        skip = {"accept", "latency", "polling", "continue", "follow", "where"} - set(filter(None, args.only.split(",")))
    engine = args.engine or str(pathlib.Path(__file__).resolve().parents[2] / "build" / "bin" / "frazil-engine")
    print(f"frazil-service bench on {os.cpu_count()} cores ({root})")
    try:
        if "accept" not in skip:
            svc = _Service(root)
            try:
                rate, errors = asyncio.run(_accept(svc.url, args.jobs, args.concurrency))
                print(f"accept: {rate:.0f} jobs/s ({args.jobs} POST /v1/jobs, {args.concurrency} concurrent, "
                      f"SQLite WAL, {errors} errors)")
            finally:
                svc.stop()
        if "latency" not in skip:
            svc = _Service(root)
            try:
                res = _latency(svc, engine, args.latency_runs, args.worker_poll_interval)
                if "note" in res:
                    print(f"submit -> first frame: {res['note']}")
                else:
                    fr, ru = res["first_frame_s"], res["first_running_s"]
                    print(f"submit -> first frame (idle worker, poll interval {res['poll_interval_s']} s): "
                          f"median {statistics.median(fr) * 1e3:.0f} ms, min {min(fr) * 1e3:.0f}, max "
                          f"{max(fr) * 1e3:.0f} ({len(fr)} runs)" if fr else "submit -> first frame: no frames seen")
                    if ru:
                        print(f"submit -> status running: median {statistics.median(ru) * 1e3:.0f} ms")
            finally:
                svc.stop()
        if "polling" not in skip:
            svc = _Service(root)
            try:
                import httpx
                jid = httpx.post(svc.url + "/v1/jobs", json={"job": TINY}).json()["id"]
                peak, p50, p99 = asyncio.run(_closed_loop(svc.url, jid, 32, 5.0))
                print(f"status polling, closed loop (32 clients back to back): {peak:.0f} requests/s, "
                      f"p50 {p50 * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms")
                held = 0
                for n in [int(x) for x in args.clients.split(",") if x.strip()]:
                    r = asyncio.run(_poll(svc.url, jid, n, args.poll_seconds))
                    ok = r["errors"] == 0 and r["p99"] < 1.0 and r["rate"] >= 0.9 * n
                    held = n if ok else held
                    print(f"  {n:5d} clients at 1 Hz: {r['rate']:7.0f} req/s, p50 {r['p50'] * 1e3:6.1f} ms, "
                          f"p99 {r['p99'] * 1e3:7.1f} ms, errors {r['errors']}  {'held' if ok else 'NOT held'}")
                    if not ok:
                        break
                print(f"status polling: holds {held} clients polling once a second (p99 < 1 s, no errors)")
            finally:
                svc.stop()
        if "continue" not in skip:
            svc = _Service(root)
            try:
                grid = [int(x) for x in args.continue_grid.split(",")]
                res = _continuation(svc, engine, grid, args.continue_duration, args.continue_threads)
                if "note" in res:
                    print(f"continuation: {res['note']}")
                else:
                    print(f"continuation of a {res['particles']}-sphere parent ({args.continue_duration} s, settled in "
                          f"{res['parent_s']:.0f} s on {res['threads']} threads; checkpoint {res['checkpoint_mb']:.0f} MB): "
                          f"POST answered in {res['accepted_s']:.2f} s, the worker resuming after {_s(res['running_s'])}, "
                          f"first step (progress past the parent's end) after {_s(res['first_step_s'])}")
            finally:
                svc.stop()
        if "follow" not in skip:
            _print_cpu()
            svc = _Service(root, record=True)
            try:
                res = _follow(svc, engine, args.followers, args.follow_duration)
                if "note" in res:
                    print(f"follow: {res['note']}")
                else:
                    d = res["delays"]
                    print(f"follow: {args.followers} followers of one job ({res['frames']} frames, "
                          f"{res['bytes'] / 1e6:.1f} MB recording; the recorder commits every "
                          f"{res['commit_s']:g} s, the service polls the index every {res['poll_s']:g} s)")
                    print(f"  frame published -> its bytes at a follower: median {statistics.median(d) * 1e3:.0f} ms, "
                          f"p99 {_pct(d, 0.99) * 1e3:.0f} ms, max {max(d) * 1e3:.0f} ms "
                          f"({len(d)} frame-follower pairs)")
                    print(f"  service CPU: {res['cpu_base'] * 100:.1f}% of one core without followers, "
                          f"{res['cpu_n'] * 100:.1f}% with {args.followers}: "
                          f"{(res['cpu_n'] - res['cpu_base']) / args.followers * 100:.2f}% per follower")
            finally:
                svc.stop()
        if "where" not in skip:
            _print_cpu()
            _where(root / "where", args.where_rows)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return 0


# ----------------------------------------------------------------------------- 6. where (issue 29)

WHERE_QUERIES = [
    {"where": ["material.friction==0.3"]},
    {"where": ["restitution.model==higa", "material.friction<0.1"]},
    {"where": ["insertion.grid.0>=18"]},
    {"where": ["restitution.e in 0.5,0.7"], "field": ["time.duration"]},
    {"where": ["name==bench-7"]},
    {"tag": ["rare"]},
]


def _where(root: pathlib.Path, rows: int, repeats: int = 20) -> None:
    """GET /v1/jobs?where=... over `rows` synthetic jobs of one user: ms per request (the
    count and the first page of 50), median of `repeats`, through the app in-process."""
    import random

    from fastapi.testclient import TestClient
    from sqlalchemy import insert

    from .app import create_app
    from .auth import add_user
    from .jobdoc import with_defaults
    from .models import Job, JobTag, User
    from .settings import Settings

    settings = Settings(data_dir=root, zenoh=False, record=False)
    rnd = random.Random(29)
    with TestClient(create_app(settings)) as client:
        db = client.app.state.ctx.db
        headers = {"Authorization": f"Bearer {add_user(db, 'bench')}"}
        with db.read() as s:
            from sqlalchemy import select
            uid = s.execute(select(User.id).where(User.name == "bench")).scalar_one()
        schema = str(settings.job_schema)
        frictions, models = [0.0, 0.1, 0.3, 0.5], [{"model": "constant", "e": 0.5}, {"model": "constant", "e": 0.7},
                                                   {"model": "constant", "e": 0.9},
                                                   {"model": "higa", "e_max": 0.89, "v_c": 0.5}]
        now = time.time()
        batch, tags = [], []
        for k in range(rows):
            n = rnd.choice([4, 8, 12, 16, 20])
            doc = {"name": f"bench-{k % 100}", "material": {"friction": rnd.choice(frictions)},
                   "restitution": rnd.choice(models), "insertion": {"grid": [n, n, rnd.choice([4, 8, 12])]},
                   "time": {"duration": rnd.choice([0.1, 0.25, 0.5])}}
            jid = f"job-{k:012x}"
            batch.append(dict(id=jid, owner_id=uid, name=doc["name"], state=rnd.choice(["finished", "failed"]),
                              priority=0, document=doc, filled_document=with_defaults(doc, schema), particles=n * n * 8,
                              steps=100000, cost=1.0, created_at=now - k, updated_at=now, attempt=1, lost=0,
                              requeues=0, progress=1.0, eta_s=0.0, message="", summary_step=-1, note="",
                              shared_everyone=False))
            if k % 100 == 0:
                tags.append({"job_id": jid, "tag": "rare"})
        with db.write() as s:
            for i in range(0, len(batch), 1000):
                s.execute(insert(Job), batch[i:i + 1000])
            s.execute(insert(JobTag), tags)
        with db.engine.connect() as conn:  # as a server that ran a while: the WAL checkpointed
            conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
            conn.exec_driver_sql("ANALYZE")
        print(f"where: {rows} synthetic job rows of one user (SQLite WAL); "
              f"GET /v1/jobs, in-process, the count and a page of 50, median of {repeats}:")
        from . import crud, record_query
        from .auth import Principal
        from .jobdoc import load_schema
        user = Principal(uid, "bench", False)
        for params in WHERE_QUERIES:
            times, total = [], 0
            for _ in range(repeats):
                t0 = time.perf_counter()
                r = client.get("/v1/jobs", params=params, headers=headers)
                times.append(time.perf_counter() - t0)
                if r.status_code != 200:
                    print(f"  {params}: {r.status_code} {r.text[:200]}")
                    break
                total = r.json()["total"]
            # The database's part alone: the same count and page through crud.list_jobs.
            conds = record_query.conditions(params.get("where", []), load_schema(schema))
            db_times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                with db.read() as s:
                    crud.list_jobs(s, user, None, None, None, 50, 0, where=record_query.where_clause(conds),
                                   tags=params.get("tag"))
                db_times.append(time.perf_counter() - t0)
            q = "&".join(f"{k}={v}" for k, vs in params.items() for v in vs)
            print(f"  {q:60s} {statistics.median(times) * 1e3:6.1f} ms (database {statistics.median(db_times) * 1e3:5.1f} ms)"
                  f"  {total} match")


# ----------------------------------------------------------------------------- 5. follow

FOLLOW_JOB = {"name": "follow", "insertion": {"grid": [10, 10, 8], "base_height": 0.03},
              "output": {"diagnostics_every": 200, "snapshot_interval": 0.02, "checkpoint_interval": 0.5}}


def _print_cpu() -> None:
    model, flags = "?", []
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name") and model == "?":
                model = line.split(":", 1)[1].strip()
            elif line.startswith(("flags", "Features")) and not flags:
                flags = line.split(":", 1)[1].split()
    except OSError:
        pass
    vec = [f for f in flags if f.startswith(("sse", "ssse", "avx", "fma", "neon", "asimd", "sve", "amx"))]
    print(f"CPU: {model}, {os.cpu_count()} cores; vector flags: {' '.join(vec) or '(none listed)'}")


def _cpu_s(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")   # utime + stime


async def _follower(host: str, port: int, path: str, marks: list) -> None:
    """Reads a chunked answer to its end; `marks` gets (time, body bytes so far) per chunk."""
    r, w = await asyncio.open_connection(host, port)
    w.write(f"GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
    head = await r.readuntil(b"\r\n\r\n")
    if not head.startswith(b"HTTP/1.1 200"):
        raise RuntimeError(f"follow answered {head[:200]!r}")
    total = 0
    while True:
        size = int((await r.readline()).split(b";")[0], 16)
        if size == 0:
            break
        await r.readexactly(size)
        await r.readline()
        total += size
        marks.append((time.perf_counter(), total))
    w.close()


_PREFIX_STEPS = """
import json, pathlib, sys, tempfile
from frazil_viewer import readback
src, lengths = pathlib.Path(sys.argv[1]), json.loads(sys.argv[2])
data, out = src.read_bytes(), {}
with tempfile.TemporaryDirectory() as d:
    p = pathlib.Path(d) / "prefix.rrd"
    for n in lengths:
        p.write_bytes(data[:n])
        try:
            out[n] = [int(s) for s in readback.summarize(p, with_series=False).frame_steps]
        except Exception:
            out[n] = []
print(json.dumps(out))
"""


def _follow(svc: _Service, engine: str, n: int, duration: float) -> dict:
    import httpx
    import zenoh
    from frazil_proto import codec, keys
    from frazil_proto.recording_index import read_index
    from . import follow
    if subprocess.run([engine, "serve", "--help"], capture_output=True).returncode != 0:
        return {"note": f"{engine} has no 'serve' subcommand: no worker to measure"}
    published: dict[tuple[str, int], float] = {}
    lock = threading.Lock()
    z = zenoh.open(zenoh.Config.from_file(str(svc.worker_config("recorder"))))

    def on_frame(sample):
        f = codec.decode_frame(sample.payload.to_bytes())
        with lock:
            published.setdefault((f.job_id, int(f.step)), time.perf_counter())

    sub = z.declare_subscriber(keys.job_wildcard("frames"), on_frame)
    w = _start_worker(svc, engine, threads=1, poll_interval=0.2)
    c = httpx.Client(base_url=svc.url, timeout=30)
    host, port = _hostport(svc.url)
    job = {**FOLLOW_JOB, "time": {"duration": duration}}
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end and not c.get("/v1/engines").json():
            time.sleep(0.1)

        def run(followers: int):
            jid = c.post("/v1/jobs", json={"job": job}).json()["id"]
            marks: list[list] = [[] for _ in range(followers)]

            async def main():
                tasks = [asyncio.create_task(_follower(host, port, f"/v1/jobs/{jid}/recording.rrd?follow=true", m))
                         for m in marks]
                while c.get(f"/v1/jobs/{jid}").json()["state"] == "queued":
                    await asyncio.sleep(0.05)
                cpu0, t0 = _cpu_s(svc.proc.pid), time.perf_counter()
                while c.get(f"/v1/jobs/{jid}").json()["state"] == "running":
                    await asyncio.sleep(0.2)
                cpu = (_cpu_s(svc.proc.pid) - cpu0) / (time.perf_counter() - t0)
                if tasks:
                    await asyncio.wait_for(asyncio.gather(*tasks), 120)
                return cpu
            cpu = asyncio.run(main())
            return jid, marks, cpu

        _, _, cpu_base = run(0)
        jid, marks, cpu_n = run(n)
        rec = svc.data / "jobs" / jid / "recording.rrd"
        end = time.monotonic() + 60
        while time.monotonic() < end and not ((read_index(rec) or None) and read_index(rec).final):
            time.sleep(0.2)
        lengths = sorted({b for _, b in marks[0]})
        out = subprocess.run([sys.executable, "-c", _PREFIX_STEPS, str(rec), json.dumps(lengths)],
                             capture_output=True, text=True, timeout=600)
        if out.returncode != 0:
            return {"note": f"cannot read the recording back (the viewer package, rerun-sdk): {out.stderr[-500:]}"}
        steps_at = {int(k): set(v) for k, v in json.loads(out.stdout).items()}
        first_len: dict[int, int] = {}
        for length in lengths:
            for s in steps_at.get(length, ()):
                first_len.setdefault(s, length)
        delays = []
        with lock:
            pub = {s: t for (j, s), t in published.items() if j == jid}
        for m in marks:
            for step, length in first_len.items():
                if step not in pub:
                    continue
                t = next((t for t, b in m if b >= length), None)
                if t is not None:
                    delays.append(t - pub[step])
        if not delays:
            return {"note": "no frame was seen both published and followed"}
        return {"delays": delays, "frames": len(first_len), "bytes": rec.stat().st_size, "cpu_base": cpu_base,
                "cpu_n": cpu_n, "commit_s": 0.1, "poll_s": follow.POLL_S}
    finally:
        _stop_worker(w)
        sub.undeclare()
        z.close()
        c.close()
