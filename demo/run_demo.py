"""`make demo`: the founding paper's study on the embedded stack, end to end.

Starts what a lab server runs, on this machine only: the service (SQLite, Zenoh listening
on loopback, the recorder), and engine workers; submits the paper's study (preset `paper`
at --size reduced by default); shows progress; then writes into --out/SIZE (a folder per
size, so a small run leaves a full study's results alone):

    figure1_<plot>.png        the paper's Figure 1: COR profile, kinetic energy, mean speed,
                              packing fraction over time, every case on one plot
    figure2a/2b_bed_3d.png    the paper's Figure 2a-b: the final bed (e = 0.5) as a 3D view,
                              frictionless and frictional
    figure2c/2d_slices.png    Figure 2c-d: the central slices at 0.2 s of the five restitution
                              cases side by side, frictionless and frictional
    figure3_*.png             Figure 3 (ours): impact speeds of new contacts and the restitution
                              applied, before, during and after the bed forms, all cases
    cases/<case>/*.png        Figure 2 pictures per case: the central slice at 0.2 s, the
                              final bed (slice and top view)
    cases/<case>/recording.rrd  the viewer recording (open with `rerun FILE`)
    summary.md, summary.csv   final figures per case
    data/                     the service's data dir (database, job folders, result.h5)

and stops everything it started.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import os
import pathlib
import re
import shutil
import signal
import socket
import subprocess
import sys
import time

import httpx

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "demo"))
from figure2 import bed_3d, figure2, slice_panel  # noqa: E402
from figure3 import figure3, load as load_impacts  # noqa: E402
from paper_study import conclusions  # noqa: E402
from study_estimate import CaseClock, calibrate, estimate, remaining  # noqa: E402
from study_estimate import duration as long_duration  # noqa: E402

VENV_BIN = pathlib.Path(sys.executable).parent
ENGINE = pathlib.Path(os.environ.get("FRAZIL_ENGINE_BIN", ROOT / "build" / "bin" / "frazil-engine"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def say(msg: str) -> None:
    print(f"[demo] {msg}", flush=True)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "_", text).strip("_") or "case"


def cell(text: str) -> str:
    """A table cell: numbers to 4 significant digits, the rest as it is."""
    try:
        v = float(text)
    except ValueError:
        return text
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else f"{v:.4g}"


def duration(s: float) -> str:
    s = max(0, int(s))
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class Stack:
    """The processes of the embedded stack; stopped in reverse order, always."""

    def __init__(self, out: pathlib.Path):
        self.out = out
        self.procs: list[tuple[str, subprocess.Popen]] = []
        (out / "logs").mkdir(parents=True, exist_ok=True)

    def start(self, name: str, cmd: list[str], env: dict | None = None) -> subprocess.Popen:
        log = open(self.out / "logs" / f"{name}.log", "w")
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, **(env or {})})
        self.procs.append((name, p))
        return p

    def check(self) -> None:
        for name, p in self.procs:
            if p.poll() is not None:
                raise SystemExit(f"[demo] {name} exited early (code {p.returncode}); see {self.out}/logs/{name}.log")

    def stop(self) -> None:
        for name, p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for name, p in reversed(self.procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def study_estimate_line(a):
    """Says how long the study should take here, before it starts (study_estimate.py)."""
    from frazil_service.studies import PAPER_FRICTION, PAPER_RESTITUTION, SIZES

    schema = json.loads((ROOT / "proto" / "job.schema.json").read_text())
    dt = schema["properties"]["time"]["properties"]["dt"]["default"]  # the job's default time step
    size = SIZES[a.size]
    grid = size["insertion"]["grid"]
    particles = grid[0] * grid[1] * grid[2]
    steps = round(size["time"]["duration"] / dt)
    ns = calibrate(str(ENGINE), a.threads)
    if ns is None:
        say("could not calibrate this machine (frazil-engine bench dense135k-moving failed): no estimate")
        return None
    cases = [(particles, steps, mu > 0) for _ in PAPER_RESTITUTION for mu in PAPER_FRICTION]
    est = estimate(cases, a.size, a.workers, ns)
    say(f"expected: about {long_duration(est.seconds)} for {len(cases)} cases of {particles:,} spheres "
        f"x {steps:,} steps ({est.how}, {a.threads} thread(s) each; docs/paper-study.md)")
    return est


def study_figures(finished: list[tuple[str, pathlib.Path]], out: pathlib.Path) -> None:
    """Figures 2a-d and 3 of the whole study (figure2.py, figure3.py)."""
    def restitution(label: str) -> str:
        return label.split(", friction")[0]

    fl = [(restitution(l), p) for l, p in finished if l.endswith("friction 0")]
    fr = [(restitution(l), p) for l, p in finished if not l.endswith("friction 0")]
    for name, cases, what in (("figure2c_slices", fl, "frictionless"), ("figure2d_slices", fr, "frictional (0.3)")):
        if cases:
            slice_panel(cases, out / f"{name}.png", f"Figure 2{name[7]}: {what}, central slice (|y - y_mid| < R)")
    for name, cases, what in (("figure2a_bed_3d", fl, "frictionless"), ("figure2b_bed_3d", fr, "frictional (0.3)")):
        pick = [p for l, p in cases if l == "e = 0.5"] or [p for _, p in cases]
        if pick:
            bed_3d(pick[0], out / f"{name}.png", f"Figure 2{name[7]}: final bed, e = 0.5, {what}")
    impacts = [c for c in (load_impacts(l, not l.endswith("friction 0"), p) for l, p in finished) if c is not None]
    if impacts:
        figure3(impacts, out)
    elif finished:
        say("no impact statistics in these results (an engine from before them): no Figure 3")


def on_sigterm(signum, frame):
    raise KeyboardInterrupt  # so that the stack is stopped on the way out


def main() -> int:
    signal.signal(signal.SIGTERM, on_sigterm)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="reduced", choices=["tiny", "reduced", "paper"])
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "demo-output")
    ap.add_argument("--workers", type=int, default=None, help="engine workers (default: see below)")
    ap.add_argument("--threads", type=int, default=None, help="threads per worker (default: see below)")
    a = ap.parse_args()
    # Measured on 2 cores (docs/paper-study.md, "How long it takes"): 8,000-sphere cases go
    # 13 % faster as two 1-thread workers than one after another on 2 threads (they fit
    # the caches, and need no synchronisation); whole 135,000-sphere cases 11 % slower
    # (Zen 3, 2026-12-25: two beds share the L3 and the memory bus), and a 2-thread worker
    # gives each case's results in half the time. So: one 1-thread worker per core for
    # the small sizes, one 2-thread worker per two cores for the paper's.
    cores = os.cpu_count() or 2
    if a.threads is None:
        a.threads = 2 if a.size == "paper" and cores >= 2 else 1
    if a.workers is None:
        a.workers = max(1, cores // a.threads)
    if not ENGINE.is_file():
        raise SystemExit(f"[demo] {ENGINE} is missing: run `make build` (make demo does it for you)")
    # A folder per size: a tiny or reduced run must not wipe a full study's results.
    out = (a.out / a.size).resolve()
    if (out / "data").exists():
        shutil.rmtree(out / "data")  # a fresh study each time; the figures are overwritten
    out.mkdir(parents=True, exist_ok=True)
    data = out / "data"
    http_port, zenoh_port = free_port(), free_port()
    endpoint = f"tls/127.0.0.1:{zenoh_port}"  # the closed fabric (docs/security.md)
    # Calibrated before the stack starts: the service's and the recorder's start-up take
    # most of a core for a few seconds, and a 2-thread calibration beside them read 3x
    # slow (184 against 61 ns per particle-step).
    expected = study_estimate_line(a)
    stack = Stack(out)
    t0 = time.monotonic()
    try:
        say(f"starting the service on http://127.0.0.1:{http_port} (Zenoh {endpoint}, SQLite in {data})")
        stack.start("service", [str(VENV_BIN / "frazil-service"), "serve", "--host", "127.0.0.1",
                                "--port", str(http_port), "--data", str(data)],
                    env={"FRAZIL_ZENOH_LISTEN": endpoint, "FRAZIL_AUTH": "off", "FRAZIL_RECORD": "true",
                         "PATH": f"{VENV_BIN}:{os.environ.get('PATH', '')}"})
        api = httpx.Client(base_url=f"http://127.0.0.1:{http_port}", timeout=60)
        for _ in range(300):
            stack.check()
            try:
                if api.get("/healthz").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        else:
            raise SystemExit("[demo] the service did not come up; see logs/service.log")
        # The worker config the service wrote, with the engine role's certificate.
        cfg = data / "zenoh-engine.json5"
        for k in range(a.workers):
            stack.start(f"engine-{k}", [str(ENGINE), "serve", "--zenoh", str(cfg), "--data", str(data),
                                        "--engine-id", f"demo-engine-{k}", "--threads", str(a.threads)])
        say(f"started {a.workers} engine worker(s) with {a.threads} threads each")

        r = api.post("/v1/studies", json={"preset": "paper", "size": a.size})
        r.raise_for_status()
        study = r.json()
        sid = study["id"]
        t_run = time.monotonic()
        say(f"submitted study {sid}: the paper's {study['jobs']} cases at size '{a.size}'")

        last_done, last_print = -1, 0.0
        clocks: dict[str, CaseClock] = {}
        while True:
            stack.check()
            s = api.get(f"/v1/studies/{sid}").json()
            jobs = s["members"]
            done = [j for j in jobs if j["state"] in ("finished", "failed", "cancelled")]
            running = [j for j in jobs if j["state"] == "running"]
            frac = sum(1.0 if j in done else j.get("progress", 0.0) for j in jobs) / len(jobs)
            now_t = time.monotonic()
            el = now_t - t0
            if expected is not None:
                # The estimate per case, corrected as cases go (study_estimate.remaining):
                # the steps are no measure of the time (the free fall is cheap).
                for j in jobs:
                    fr = not (j.get("label") or "").endswith("friction 0")
                    c = clocks.setdefault(j["id"], CaseClock(expected.by_friction.get(fr, expected.per_case[0]), fr))
                    c.progress = 1.0 if j["state"] == "finished" else j.get("progress", 0.0)
                    if c.started is None and (j["state"] == "running" or j in done):
                        c.started = now_t
                    if j in done and not c.done:
                        c.done, c.ended = True, now_t
                eta = f", ETA {long_duration(remaining(list(clocks.values()), a.workers, now_t))}"
            else:
                eta = f", ETA {duration(el / frac - el)}" if frac > 0.02 else ""
            now = ", ".join(f"{j.get('label') or j['id']} {100 * j.get('progress', 0):.0f}%" for j in running)
            line = f"{len(done)}/{len(jobs)} cases done, {100 * frac:.0f}% overall{eta}; running: {now or '-'}"
            # A line when a case ends, else every 15 s.
            if len(done) != last_done or time.monotonic() - last_print > 15:
                say(line)
                last_done, last_print = len(done), time.monotonic()
            if len(done) == len(jobs):
                break
            time.sleep(3)
        failed = [j for j in jobs if j["state"] != "finished"]
        if failed:
            for j in failed:
                say(f"case {j.get('label') or j['id']} ended {j['state']}: {api.get('/v1/jobs/' + j['id']).json().get('message') or ''}")

        if expected is not None:
            say(f"the study took {duration(time.monotonic() - t_run)} against the {long_duration(expected.seconds)} expected")
        say("writing the figures")
        for name in ("cor_profile", "kinetic_energy", "mean_speed", "packing_fraction"):
            r = api.get(f"/v1/studies/{sid}/plots/{name}.png")
            r.raise_for_status()
            (out / f"figure1_{name}.png").write_bytes(r.content)
        summary_csv = api.get(f"/v1/studies/{sid}/summary", params={"format": "csv"})
        summary_csv.raise_for_status()
        (out / "summary.csv").write_text(summary_csv.text)
        rows = list(csv.DictReader(io.StringIO(summary_csv.text)))
        if rows:
            cols = list(rows[0])
            md = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
            md += ["| " + " | ".join(cell(r[c]) for c in cols) + " |" for r in rows]
            (out / "summary.md").write_text(f"# The paper's study, size '{a.size}'\n\n" + "\n".join(md) + "\n")
        recordings_seen = None
        for j in jobs:
            if j["state"] != "finished":
                continue
            case = out / "cases" / slug(j.get("label") or j["id"])
            figure2(data / "jobs" / j["id"] / "result.h5", case, j.get("label") or j["id"])
            rrd = None
            # The recorder closes a job's file a moment after the job ends (its index then
            # says final); until then a download is the part complete so far. Wait for
            # final, the first time up to 10 s, then a second per job.
            for _ in range(50 if recordings_seen is None else 5):
                state = api.get(f"/v1/jobs/{j['id']}").json().get("recording") or {}
                if state.get("final"):
                    break
                time.sleep(0.2)
            rrd = api.get(f"/v1/jobs/{j['id']}/recording.rrd")
            recordings_seen = rrd.status_code == 200
            if recordings_seen:
                (case / "recording.rrd").write_bytes(rrd.content)
                if rrd.headers.get("x-frazil-recording-final") != "true":
                    say(f"the recording of {j['id']} was not final yet: copied its complete part")
            else:
                say(f"no recording for {j['id']} (HTTP {rrd.status_code if rrd else '-'}); see logs/service.log")
        finished = [(j.get("label") or j["id"], data / "jobs" / j["id"] / "result.h5") for j in jobs
                    if j["state"] == "finished"]
        study_figures(finished, out)
        if finished:
            (out / "conclusions.md").write_text(conclusions(finished))
        if rows:
            print((out / "summary.md").read_text())
        say(f"done in {duration(time.monotonic() - t0)}; everything is in {out}")
        return 1 if failed else 0
    finally:
        stack.stop()


if __name__ == "__main__":
    sys.exit(main())
