"""Files over the fabric through a router: throughput, time to a served result, and what
shipping checkpoints costs the time loop (docs/performance.md, "Files over the fabric").

    sudo .venv/bin/python bench/file_transfer.py [--grid 60 75 30] [--threads 2] [--repeat 2]

Builds the lab of tests/multihost (zenohd 1.10.2, the service and workers in network
namespaces of their own, QUIC with mutual TLS) and runs, one after the other:
  1. a result of grid-many spheres with five snapshots, on a worker with a data dir of
     its own: prints the size of result.h5, the seconds and MB/s of its transfer (the
     service's log), and the seconds from the worker's last file written to the job being
     finished (REST finished_at minus the mtime of the worker's result.xdmf);
  2. a short run with a checkpoint every 0.0002 s of simulated time, alternately on a worker that
     shares the service's DATA (nothing shipped) and on one with its own (every checkpoint
     and snapshot shipped), --repeat times each: prints each time loop (the worker's own
     figure) and the slowdown of shipping.
Needs root (ip netns). It asserts nothing; it prints figures.
"""
from __future__ import annotations

import argparse
import datetime as dt
import os
import pathlib
import re
import signal
import statistics
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "multihost"))

import lab as lab_mod  # noqa: E402


def cpu() -> str:
    model = flags = ""
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name") and not model:
            model = line.split(":", 1)[1].strip()
        if line.startswith("flags") and not flags:
            have = set(line.split(":", 1)[1].split())
            flags = " ".join(f for f in ("avx2", "fma", "avx512f") if f in have)
    return f"{model} ({os.cpu_count()} cores; {flags})"


def job(grid, steps_duration, snapshots, checkpoint_interval):
    return {"name": "transfer-bench", "insertion": {"grid": list(grid), "base_height": 0.03},
            "time": {"duration": steps_duration},
            "output": {"diagnostics_every": 100, "snapshot_interval": steps_duration / snapshots,
                       "checkpoint_interval": checkpoint_interval}}


def loop_seconds(log: pathlib.Path, job_id: str) -> float:
    m = re.findall(rf"job {re.escape(job_id)}: finished; .* of the time loop's ([0-9.]+) s", log.read_text())
    return float(m[-1])


def offer_cost(log: pathlib.Path, job_id: str) -> tuple[int, float]:
    m = re.findall(rf"job {re.escape(job_id)}: finished; .* ([0-9]+) files offered in ([0-9.]+) s of the time loop",
                   log.read_text())
    return int(m[-1][0]), float(m[-1][1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grid", type=int, nargs=3, default=[60, 75, 30])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--pin", action="store_true", help="worker on core 0, router and service on core 1")
    ap.add_argument("--duration", type=float, default=0.002, help="s simulated in the time-loop comparison")
    ap.add_argument("--checkpoint-interval", type=float, default=0.0002,
                    help="s simulated between checkpoints there (the paper's study: 0.02)")
    ap.add_argument("--skip-result", action="store_true", help="only the time-loop comparison")
    args = ap.parse_args()
    why = lab_mod.have_root_and_netns()
    if why:
        raise SystemExit(f"bench/file_transfer.py {why}")
    n = args.grid[0] * args.grid[1] * args.grid[2]
    print(f"CPU: {cpu()}; load average {os.getloadavg()[0]:.1f}; {n:,} spheres, {args.threads} threads per worker")
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="frazil-transfer-bench-"))
    lab = lab_mod.Lab(tmp, workers=1)
    if args.pin:
        # The worker on core 0 (its threads, the shelf and Zenoh's), the router and the
        # service on core 1: the loop then pays only for the worker's own side of shipping,
        # as when the service is on another host.
        lab.cpus = {"w1": "0", "r": "1", "s": "1"}
    try:
        lab.build().prepare()
        lab.start_router()
        lab.start_service()
        w = lab.workers[0]
        shared_log = lab.service.dir / "shared-worker.log"
        # The shared worker's own engine credentials, in the service's folder, dialling the
        # router from the service's namespace.
        shared_fabric = lab.service.dir / "shared-engine"
        lab.service_cli("fabric", "issue", "engine", "--out", str(shared_fabric), "--connect", lab.service.endpoint)

        def only(name):
            """One worker at a time, so each job runs where the figure needs it."""
            for p in list(lab.worker_procs.values()):
                lab_mod.svc_harness.stop_process(p, signal.SIGTERM, timeout=60)
            lab.worker_procs.clear()
            if name == "fabric":
                lab.start_worker(w, threads=args.threads)
                eid = "w1"
            else:  # in the service's namespace, on DATA itself: nothing is shipped
                pin = ["taskset", "-c", lab.cpus["w1"]] if args.pin else []  # the fabric worker's core
                lab.worker_procs["shared"] = lab.service.popen(
                    [*pin, str(lab_mod.ENGINE), "serve", "--zenoh", str(shared_fabric / "zenoh-engine.json5"),
                     "--data", str(lab.service_data), "--engine-id", "shared", "--threads", str(args.threads),
                     "--poll-interval", "0.2"], shared_log)
                eid = "shared"
            assert lab_mod.wait_for(lambda: eid in {e["engine_id"] for e in c.get("/v1/engines").json()}, 60)

        with lab.http() as c:
            # 1. one result through the router
            only("fabric")
            job_id = c.post("/v1/jobs", json={"job": job(args.grid, 0.0005, 5, 0.0)}).json()["id"]
            j = lab.wait_state(c, job_id, timeout=1800)
            size, secs = re.findall(rf"job {job_id}: result\.h5 from engine w1 \(([0-9]+) bytes, ([0-9.]+) s\)",
                                    lab.service_log.read_text())[-1]
            size, secs = int(size), float(secs)
            last = lab.worker_file(w, job_id, "result.xdmf").stat().st_mtime
            fin = dt.datetime.fromisoformat(j["finished_at"].replace("Z", "+00:00"))
            fin = fin if fin.tzinfo else fin.replace(tzinfo=dt.timezone.utc)
            print(f"result.h5 of {n:,} spheres (5 snapshots): {size / 1e6:.1f} MB in {secs:.2f} s = "
                  f"{size / 1e6 / max(secs, 1e-9):.0f} MB/s through the router")
            print(f"last file written on the worker -> job finished in the service: {fin.timestamp() - last:.2f} s")

            # 2. the time loop with and without shipping, alternately
            loops = {"shared": [], "fabric": []}
            probe = job(args.grid, args.duration, 2, args.checkpoint_interval)
            for _ in range(args.repeat):
                for mode in ("shared", "fabric"):
                    only(mode)
                    jid = c.post("/v1/jobs", json={"job": probe}).json()["id"]
                    lab.wait_state(c, jid, timeout=1800)
                    loops[mode].append(loop_seconds(shared_log if mode == "shared" else w.dir / "worker.log", jid))
                    if mode == "fabric":
                        files, secs = offer_cost(w.dir / "worker.log", jid)
                        print(f"fabric run: {files} files offered, {secs * 1e3:.2f} ms of its time loop "
                              f"({100 * secs / loops[mode][-1]:.3f} %)")
            for mode, xs in loops.items():
                print(f"time loop, {args.duration} s simulated, a checkpoint every {args.checkpoint_interval} s, {mode:6s}: "
                      + ", ".join(f"{x:.2f}" for x in xs) + " s")
            a_, b_ = statistics.median(loops["shared"]), statistics.median(loops["fabric"])
            print(f"slowdown while checkpoints and snapshots are shipped: {100 * (b_ - a_) / a_:+.1f} % (medians)")
            print(f"load average at the end {os.getloadavg()[0]:.1f}")
    finally:
        lab.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
