"""The calibration benchmark (issue 31): the recovery case of docs/calibration.md through the
whole stack, timed, with its figures printed.

Starts a service (SQLite, Zenoh on loopback with mutual TLS) and WORKERS one-thread engine
workers on this machine, runs the hidden bed (about 2,000 spheres, e = 0.62), then the
calibration of e in [0.3, 0.95] against its kinetic-energy curve and final packing fraction
(12 trials, 2 at a time, the median pruner), and prints:
- the CPU model and its vector flags;
- the wall time of the calibration (creation to finished) and of the whole run;
- the trials run, pruned and failed, the best e and its error;
- the loss against trial (and the best so far);
- the share of the workers' time that went to pruned trials;
- the sensitivity table (one step of 0.1 of the range either way from the best e).

    .venv/bin/python bench/calibration.py [--workers 2] [--trials 12] [--parallel 2] [--seed 0]
"""
from __future__ import annotations

import argparse
import os
import pathlib
import signal
import socket
import subprocess
import sys
import tempfile
import time

import httpx
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
VENV_BIN = pathlib.Path(sys.executable).parent
ENGINE = pathlib.Path(os.environ.get("FRAZIL_ENGINE_BIN", ROOT / "build" / "bin" / "frazil-engine"))
HIDDEN_E = 0.62


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cpu() -> str:
    model, flags = "?", []
    for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name") and model == "?":
            model = line.split(":", 1)[1].strip()
        if line.startswith("flags") and not flags:
            have = set(line.split(":", 1)[1].split())
            flags = [f for f in ("avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl") if f in have]
    return f"{model}, {os.cpu_count()} CPUs, flags {' '.join(flags)}"


def base_job(e: float) -> dict:
    return {"name": "calibration bed", "restitution": {"model": "constant", "e": e},
            "insertion": {"grid": [20, 20, 5], "base_height": 0.02}, "time": {"duration": 0.25},
            "output": {"diagnostics_every": 200, "snapshot_interval": 0.25, "checkpoint_interval": 0.25}}


def wait(api: httpx.Client, path: str, done, timeout: float = 1800.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r = api.get(path).json()
        if done(r):
            return r
        time.sleep(0.2)
    raise SystemExit(f"[bench] {path} did not end in {timeout:.0f} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--parallel", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pruner", default="median")
    a = ap.parse_args()
    data = pathlib.Path(tempfile.mkdtemp(prefix="frazil-calibration-bench-"))
    http_port, zenoh_port = free_port(), free_port()
    procs: list[subprocess.Popen] = []
    t_all = time.monotonic()
    try:
        log = open(data / "service.log", "w")
        procs.append(subprocess.Popen(
            [str(VENV_BIN / "frazil-service"), "serve", "--host", "127.0.0.1", "--port", str(http_port),
             "--data", str(data), "--no-record"], stdout=log, stderr=subprocess.STDOUT,
            env={**os.environ, "FRAZIL_ZENOH_LISTEN": f"tls/127.0.0.1:{zenoh_port}", "FRAZIL_AUTH": "off",
                 "PATH": f"{VENV_BIN}:{os.environ.get('PATH', '')}"}))
        api = httpx.Client(base_url=f"http://127.0.0.1:{http_port}", timeout=60)
        for _ in range(300):
            try:
                if api.get("/healthz").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        for k in range(a.workers):
            procs.append(subprocess.Popen(
                [str(ENGINE), "serve", "--zenoh", str(data / "zenoh-engine.json5"), "--data", str(data),
                 "--engine-id", f"bench-{k}", "--threads", "1"],
                stdout=open(data / f"engine-{k}.log", "w"), stderr=subprocess.STDOUT))
        wait(api, "/v1/engines", lambda r: len(r) >= a.workers, 60)

        hidden = api.post("/v1/jobs", json={"job": base_job(HIDDEN_E)}).json()
        wait(api, f"/v1/jobs/{hidden['id']}", lambda r: r["state"] in ("finished", "failed"))
        s = api.get(f"/v1/jobs/{hidden['id']}/series").json()["series"]
        t = np.array(s["time"], float)
        times = np.round(np.arange(0.08, 0.1101, 0.005), 4)
        ke = np.interp(times, t, np.array(s["kinetic_energy"], float))
        pf = float(np.interp(0.12, t, np.array(s["packing_fraction"], float)))
        csv = "time,kinetic_energy\n" + "".join(f"{x},{v}\n" for x, v in zip(times, ke))
        spec = {"parameters": [{"field": "restitution.e", "low": 0.3, "high": 0.95}],
                "targets": [{"series": "kinetic_energy", "curve": {"csv": csv}, "sigma": 0.05, "space": "log"},
                            {"series": "packing_fraction", "time": 0.12, "value": pf, "sigma": 0.02}],
                "trials": a.trials, "parallel": a.parallel, "seed": a.seed, "pruner": a.pruner, "sensitivity": 0.1}
        t0 = time.monotonic()
        study = api.post("/v1/studies", json={"name": "recover e", "base": base_job(0.5), "calibrate": spec}).json()
        out = wait(api, f"/v1/studies/{study['id']}", lambda r: r["state"] in ("finished", "failed", "cancelled"))
        wall = time.monotonic() - t0
        cal = out["calibration"]
        print(f"cpu: {cpu()}")
        print(f"workers: {a.workers} x 1 thread; trials {a.trials}, {a.parallel} at a time, seed {a.seed}, "
              f"pruner {a.pruner}")
        print(f"calibration wall time: {wall:.1f} s (the whole benchmark, stack start and hidden run included: "
              f"{time.monotonic() - t_all:.1f} s)")
        states = [x["state"] for x in cal["trials"]]
        print(f"trials: {len(states)} run, {states.count('pruned')} pruned, {states.count('fail')} failed")
        e = (cal["best_params"] or {}).get("restitution.e")
        print(f"best e: {e:.4f} (hidden {HIDDEN_E}, error {abs(e - HIDDEN_E):.4f}); loss {cal['best_loss']:.4g}"
              if e is not None else "best e: none")
        print("loss against trial:")
        best = float("inf")
        for x in cal["trials"]:
            if x["state"] == "complete":
                best = min(best, x["loss"])
            loss = "" if x["loss"] is None else f"{x['loss']:.4g}"
            print(f"  {x['number']:3d}  e {x['params']['restitution.e']:.4f}  {x['state']:8s}  loss {loss:>10s}"
                  f"  best so far {best:.4g}")
        w = cal["worker_seconds"]
        trial_s = w.get("complete", 0) + w.get("pruned", 0) + w.get("fail", 0)
        print(f"worker time: trials {trial_s:.1f} s, of which pruned {w.get('pruned', 0):.1f} s "
              f"({100 * w.get('pruned', 0) / max(trial_s, 1e-9):.0f} %); calibrated run {w.get('calibrated', 0):.1f} s")
        print("calibrated run:")
        for v in cal["calibrated"]:
            print(f"  {v['name']}: r^2 {v['residual_squared']:.3g}, within sigma: {v['within_sigma']}")
        print("sensitivity (one step either way from the best e):")
        for r in cal["sensitivity"]:
            print(f"  {r['target']:24s} step {r['step']:.4f}  minus {r['value_minus']:.4g}  best {r['value_best']:.4g}"
                  f"  plus {r['value_plus']:.4g}  sigmas per step {r['sigmas_per_step']:.3g}")
        return 0 if out["state"] == "finished" else 1
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == "__main__":
    sys.exit(main())
