"""Cost of publishing over Zenoh, and what a Python subscriber receives.

    .venv/bin/python bench/worker_publishing.py [--grid 75 75 24] [--duration 0.02] [--threads 2]

Runs the same job three times on this machine, one after the other:
  1. `frazil-engine run` (no transport at all);
  2. `frazil-engine serve --once` at the default frame interval (0.01 s of simulated time),
     with a Python eclipse-zenoh subscriber on loopback taking frames, stats and status;
  3. the same with a frame every 100 steps, to see how much a subscriber can take.
Prints the engine's wall time of each (result.h5 attribute wall_seconds), the slowdown of
2 and 3 against 1, and the frames, MB and MB/s the subscriber received.

Zenoh runs as in production: the closed fabric (docs/security.md), mutual TLS with
certificates made by the service's own code and its access control on the listening side.
"""
from __future__ import annotations

import argparse
import resource
import json
import os
import pathlib
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import h5py
import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "proto" / "python"))
sys.path.insert(0, str(ROOT / "service"))
from frazil_proto import codec, keys  # noqa: E402
from frazil_service import fabric_config  # noqa: E402
from frazil_service.fabric_credentials import FabricCredentials  # noqa: E402

ENGINE = ROOT / "build" / "bin" / "frazil-engine"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


CPU: dict[str, list[float]] = {"plain": [], "default": [], "fast": []}


def cpu_children() -> float:
    """CPU seconds (user + system, all threads) of the finished child processes so far: the
    work a run costs, which unlike wall time barely depends on what else the machine runs."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def job_doc(grid, duration):
    return {"insertion": {"grid": grid}, "time": {"duration": duration},
            "output": {"diagnostics_every": 200, "snapshot_interval": 0, "checkpoint_interval": 0}}


def wall_seconds(result: pathlib.Path) -> float:
    with h5py.File(result, "r") as f:
        return float(f.attrs["wall_seconds"])


def run_plain(tmp: pathlib.Path, job: dict, threads: int) -> float:
    path = tmp / "job.json"
    path.write_text(json.dumps(job))
    before = cpu_children()
    subprocess.run([str(ENGINE), "run", str(path), "--out", str(tmp / "plain"), "--threads", str(threads), "--quiet"],
                   check=True)
    CPU["plain"].append(cpu_children() - before)
    return wall_seconds(tmp / "plain" / "result.h5")


def run_served(tmp: pathlib.Path, job: dict, threads: int, frame_interval: float | None, tag: str):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    creds = FabricCredentials(tmp.parent / "fabric").ensure()
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(fabric_config.listening_peer(creds, [endpoint]))))
    got = {"frames": 0, "bytes": 0, "first": None, "last": None, "stats": 0}
    done = threading.Event()

    def on_frame(sample):
        data = sample.payload.to_bytes()
        codec.decode_frame(data)  # a real subscriber decodes what it takes
        now = time.perf_counter()
        got["frames"] += 1
        got["bytes"] += len(data)
        got["first"] = got["first"] or now
        got["last"] = now

    def on_stats(sample):
        codec.decode_stats(sample.payload.to_bytes())
        got["stats"] += 1

    def on_status(sample):
        if codec.decode_status(sample.payload.to_bytes()).state_name in ("finished", "failed", "cancelled"):
            done.set()

    job_id = f"bench-{tag}"
    subs = [session.declare_subscriber(keys.job_frames(job_id), on_frame),
            session.declare_subscriber(keys.job_stats(job_id), on_stats),
            session.declare_subscriber(keys.job_status(job_id), on_status)]
    cfg = tmp / f"zenoh-{tag}.json5"
    fabric_config.write_config(cfg, fabric_config.client(creds.role("engine"), [endpoint]))
    cmd = [str(ENGINE), "serve", "--zenoh", str(cfg), "--data", str(tmp / tag), "--engine-id", f"bench-{tag}",
           "--threads", str(threads), "--poll-interval", "0.2", "--once"]
    if frame_interval:
        cmd += ["--frame-interval", str(frame_interval)]
    before = cpu_children()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)
    session.put(keys.engine_jobs(f"bench-{tag}"), json.dumps({"schema_version": 1, "job_id": job_id, "job": job}).encode())
    done.wait(timeout=1800)
    log = proc.stderr.read()
    proc.wait(timeout=60)
    CPU[tag].append(cpu_children() - before)
    for s in subs:
        s.undeclare()
    session.close()
    wall = wall_seconds(tmp / tag / "jobs" / job_id / "result.h5")
    span = (got["last"] - got["first"]) if got["frames"] > 1 else 0.0
    dropped = [line for line in log.splitlines() if "publishing took" in line]
    return wall, got, span, dropped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grid", type=int, nargs=3, default=[75, 75, 24])
    ap.add_argument("--duration", type=float, default=0.02)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repetitions; medians are printed")
    a = ap.parse_args()
    job = job_doc(a.grid, a.duration)
    n = a.grid[0] * a.grid[1] * a.grid[2]
    steps = round(a.duration / 5e-6)
    walls = {"plain": [], "default": [], "fast": []}
    last = {}
    with tempfile.TemporaryDirectory() as d:
        for r in range(a.repeat):
            tmp = pathlib.Path(d) / f"r{r}"
            tmp.mkdir()
            walls["plain"].append(run_plain(tmp, job, a.threads))
            for tag, interval in (("default", None), ("fast", 100 * 5e-6)):
                wall, got, span, dropped = run_served(tmp, job, a.threads, interval, tag)
                walls[tag].append(wall)
                last[tag] = (got, span, dropped)
    med = {k: statistics.median(v) for k, v in walls.items()}
    print(f"particles {n}  steps {steps}  threads {a.threads}  repeats {a.repeat} (interleaved; medians)  "
          f"load average before: {os.getloadavg()[0]:.2f}")
    cpu = {k: statistics.median(v) for k, v in CPU.items()}
    print(f"no transport        : {med['plain']:8.2f} s  {n * steps / med['plain'] / 1e6:6.2f} M particle-steps/s  "
          f"(all: {', '.join(f'{w:.2f}' for w in walls['plain'])}); CPU {cpu['plain']:.2f} s")
    for tag, label in (("default", "serve, 0.01 s frames"), ("fast", "serve, frame/100 st")):
        got, span, dropped = last[tag]
        rate = f"{got['frames'] / span:6.2f} frames/s  {got['bytes'] / span / 1e6:7.1f} MB/s" if span > 0 else "-"
        print(f"{label:20s}: {med[tag]:8.2f} s  slowdown {100 * (med[tag] / med['plain'] - 1):+5.1f} %  "
              f"(all: {', '.join(f'{w:.2f}' for w in walls[tag])}); CPU {cpu[tag]:.2f} s "
              f"({100 * (cpu[tag] / cpu['plain'] - 1):+.1f} %, start-up included); last run received {got['frames']} frames, "
              f"{got['bytes'] / 1e6:.1f} MB, {got['stats']} stats; {rate}; "
              f"{dropped[0].split('; ', 1)[-1] if dropped else ''}")


if __name__ == "__main__":
    main()
