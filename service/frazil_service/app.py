"""The FastAPI application: create_app(settings) wires the database, auth, the Zenoh
dispatcher, the recorder (into a Context, context.py) and the API's routers
(api/main.py)."""
from __future__ import annotations

import contextlib
import logging
import os
import pathlib
import shutil
import subprocess
import sys
import threading
import time
from typing import Optional

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from . import __version__, errors, private_data_dir
from .auth import Authenticator
from .calibration_driver import CalibrationDriver
from .context import Context
from .db import Database
from .dispatch import Dispatcher
from .job_files import EngineStops
from .metrics import Metrics, method_label, status_label
from .settings import Settings

log = logging.getLogger("frazil.service")


class BodyTooLarge(Exception):
    pass


class LimitsAndMetrics:
    """ASGI middleware: request body limit (413) and per-route request metrics."""

    def __init__(self, app, max_bytes: int, metrics: Metrics, upload_bytes: int = 0):
        self.app, self.max_bytes, self.metrics = app, max_bytes, metrics
        self.upload_bytes = max(upload_bytes, max_bytes)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        # A packing upload is a file, not a JSON request: its own limit.
        upload = scope["method"] == "POST" and scope.get("path") == "/v1/packings"
        limit = self.upload_bytes if upload else self.max_bytes
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    too_big = int(value) > limit
                except ValueError:
                    too_big = False
                if too_big:
                    return await self._reject(send, limit, scope.get("path"))
        seen = 0

        async def limited():
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    raise BodyTooLarge()
            return msg

        status = {"code": 500}
        started = False

        async def tracked(msg):
            nonlocal started
            if msg["type"] == "http.response.start":
                status["code"] = msg["status"]
                started = True
            await send(msg)

        t0 = time.perf_counter()
        try:
            await self.app(scope, limited, tracked)
        except BodyTooLarge:
            if not started:
                await self._reject(send, limit, scope.get("path"))
            status["code"] = 413
        finally:
            route = scope.get("route")
            path = getattr(route, "path", "unmatched")
            method = method_label(scope["method"])
            self.metrics.requests.labels(method, path, status_label(status["code"])).inc()
            self.metrics.latency.labels(method, path).observe(time.perf_counter() - t0)

    async def _reject(self, send, limit: int, path: str):
        name = "max_upload_bytes" if limit != self.max_bytes else "max_request_bytes"
        body = errors.problem_bytes(413, f"request body too large ({name} = {limit})", path)
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", errors.PROBLEM_JSON.encode()),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


def _die_with_parent() -> None:
    """The recorder must not outlive a killed service (a restart would start a second one);
    and what it writes under DATA is private (umask 077, docs/security.md)."""
    os.umask(private_data_dir.UMASK)
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, 15)  # PR_SET_PDEATHSIG, SIGTERM
    except (OSError, AttributeError):  # not Linux
        pass


def recorder_argv(settings: Settings, dispatcher: Dispatcher) -> Optional[list[str]]:
    # On PATH, or beside this interpreter (the venv's bin, when run as .venv/bin/frazil-service).
    cmd = shutil.which(settings.record_command) or shutil.which(settings.record_command,
                                                                path=os.path.dirname(sys.executable))
    if cmd is None:
        log.warning("recording is on but '%s' is not installed: no .rrd recordings (install the viewer package, "
                    "or set FRAZIL_RECORD=false)", settings.record_command)
        return None
    cfg = dispatcher.client_config_path("recorder")
    return [cmd, "--zenoh", str(cfg), "--all", "--data", str(settings.data_dir.resolve())]


class RecorderSupervisor:
    """Runs the recorder and starts it again whenever it exits (issue 27, finding 15: a
    recorder that died was not restarted, and from then on nobody's jobs were recorded).

    A recorder that exits after running a while is started again RESTART_DELAY_S later (it
    records again within a few seconds: it opens each running job at its next message and
    appends a segment to its recording). One that keeps exiting at once (a broken install)
    is started with a delay that doubles up to MAX_RESTART_DELAY_S, and each exit is logged
    with its exit status."""

    RESTART_DELAY_S = 0.5
    MAX_RESTART_DELAY_S = 30.0
    HEALTHY_AFTER_S = 30.0     # a recorder that ran this long resets the delay
    WATCH_S = 0.2

    def __init__(self, argv: list[str]):
        self.argv = argv
        self.proc: Optional[subprocess.Popen] = None
        self.restarts = 0
        self._started_at = 0.0
        self._delay = self.RESTART_DELAY_S
        self._quick_exits = 0       # exits in a row, each before HEALTHY_AFTER_S
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="frazil-recorder-supervisor", daemon=True)

    def start(self) -> "RecorderSupervisor":
        self._spawn()
        self._thread.start()
        return self

    def _spawn(self) -> None:
        log.info("recorder: %s", " ".join(self.argv))
        self._started_at = time.monotonic()
        try:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        except OSError as e:
            log.warning("cannot start the recorder %s: %s (trying again)", self.argv[0], e)
            self.proc = None

    def _watch(self) -> None:
        while not self._stop.wait(self.WATCH_S):
            proc = self.proc
            if proc is not None and proc.poll() is None:
                continue
            ran = time.monotonic() - self._started_at
            if ran >= self.HEALTHY_AFTER_S or not self._quick_exits:
                self._delay = self.RESTART_DELAY_S
            else:
                self._delay = min(self.MAX_RESTART_DELAY_S, 2 * self._delay)
            self._quick_exits = 0 if ran >= self.HEALTHY_AFTER_S else self._quick_exits + 1
            log.warning("the recorder exited (status %s) after %.1f s; starting it again in %.1f s",
                        None if proc is None else proc.returncode, ran, self._delay)
            if self._stop.wait(self._delay):
                return
            self.restarts += 1
            self._spawn()

    def poll(self) -> Optional[int]:
        return None if self.proc is None else self.proc.poll()

    @property
    def pid(self) -> Optional[int]:
        return None if self.proc is None else self.proc.pid

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2 * self.WATCH_S + 1)
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def start_recorder(settings: Settings, dispatcher: Dispatcher) -> Optional[RecorderSupervisor]:
    argv = recorder_argv(settings, dispatcher)
    return None if argv is None else RecorderSupervisor(argv).start()


def create_app(settings: Optional[Settings] = None) -> FastAPI:
    settings = settings or Settings()
    sqlite_file = None
    if settings.db_url.startswith("sqlite:///") and settings.db_url.split("///", 1)[1] not in ("", ":memory:"):
        sqlite_file = pathlib.Path(settings.db_url.split("///", 1)[1])
    private_data_dir.prepare(settings.data_dir, sqlite_file)
    db = Database(settings.db_url)
    db.migrate()
    auth = Authenticator(db, settings.auth)
    auth.start()
    metrics = Metrics(db)
    ctx = Context(settings=settings, db=db, auth=auth, metrics=metrics)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        if settings.zenoh:
            ctx.dispatcher = Dispatcher(settings, db, metrics)
            ctx.dispatcher.start()
            ctx.dispatcher.client_config_path("engine")
            ctx.dispatcher.client_config_path("recorder")
            # Before anything can be deleted: DELETE waits for the engine's last word
            # (issue 27, finding 14; job_files.EngineStops).
            ctx.engine_stops = EngineStops(ctx.dispatcher.session)
            if settings.record:
                ctx.recorder = start_recorder(settings, ctx.dispatcher)
        # After the dispatcher: a pruned trial's cancel goes out through it.
        ctx.calibrations = CalibrationDriver(ctx).start()
        try:
            yield
        finally:
            ctx.calibrations.stop()
            if ctx.recorder is not None:
                ctx.recorder.stop()
            if ctx.engine_stops is not None:
                ctx.engine_stops.close()
            if ctx.dispatcher is not None:
                ctx.dispatcher.stop()
            db.dispose()

    app = FastAPI(
        title="Frazil job service",
        version=__version__,
        description=("Jobs, parameter studies, results and plots of the Frazil DEM engine for a shared lab server. "
                     "Every /v1 route needs `Authorization: Bearer <token>` once users exist "
                     "(`frazil-service users add NAME`). See docs/service.md."),
        lifespan=lifespan,
    )
    app.state.ctx = ctx
    errors.install(app)

    def openapi() -> dict:
        # Every error is problem details (errors.py): the schema says so for every operation.
        if app.openapi_schema is None:
            app.openapi_schema = errors.openapi_problem_responses(get_openapi(
                title=app.title, version=app.version, description=app.description, routes=app.routes))
        return app.openapi_schema

    app.openapi = openapi

    from .api.main import api_router
    app.include_router(api_router)
    app.add_middleware(LimitsAndMetrics, max_bytes=settings.max_request_bytes, metrics=metrics,
                       upload_bytes=settings.max_upload_bytes)
    return app
