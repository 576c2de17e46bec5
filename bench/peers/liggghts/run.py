#!/usr/bin/env python3
"""Run a LIGGGHTS peer case and print its throughput.

One line per run on stdout:

    liggghts CASE RANKS particles steps seconds particle_steps_per_second

`seconds` is LIGGGHTS's own "Loop time of T on P procs for S steps with N atoms"
(the time-stepping loop only: no start-up, no read_data, no MPI launch);
particle_steps_per_second = particles * steps / seconds. The wall time of the whole
process (launch to exit) goes to stderr as `# wall CASE RANKS SECONDS`.

Cases (each also as CASE-frictionless: `tangential no_history`, friction 0):
  settle8k     8,000-sphere grid cloud, full 0.5 s settling (100,000 steps), writes the
               time series and the final state (see --reference)
  dilute135k   135,000-sphere grid cloud, a few hundred steps right after the start
  dense135k    settled periodic bed of 128,000 spheres, a few hundred steps
  dense135k-moving  the engine's settle8k at 0.3 s tiled 4 x 4 with its velocities (a bed
               that still moves, as most of a settle is), a few hundred steps

Examples:
  python3 run.py dilute135k --ranks 2
  python3 run.py settle8k settle8k-frictionless --ranks 2 --reference
  python3 run.py all --ranks 1 2 --repeat 2
  python3 run.py dense135k --ranks 2 --vs-engine     # adds the frazil-engine ratio

Needs: Debian's liggghts + openmpi-bin (mpirun), python3 with numpy and h5py (for the
input generators only). Inputs are generated on first use into cache/ (git-ignored).
"""
from __future__ import annotations

import argparse
import csv
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
CACHE = HERE / "cache"
WORK = HERE / "work"
REFERENCE = HERE / "reference"

BASE_CASES = {
    # name: (input script, data file in cache/, default steps)
    "settle8k": ("settle.in", "settle8k.data", 100_000),
    "dilute135k": ("bench.in", "dilute135k.data", 300),
    "dense135k": ("bench.in", "dense135k.data", 300),
    "dense135k-moving": ("bench.in", "dense135k-moving.data", 300),
}
MOVING_BED = HERE.parents[1] / "data" / "settle8k_moving_0.3s.h5"
VARIANTS = {"": ("history", "0.3"), "-frictionless": ("no_history", "0.0")}
CASES = [b + v for b in BASE_CASES for v in VARIANTS]

LOOP_RE = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")

SERIES_HEADER = ["step", "time_s", "ke_trans_J", "ke_rot_J", "mean_speed_m_s",
                 "max_speed_m_s", "zmax_plus_R_m", "packing_fraction", "coordination"]


@dataclass
class Result:
    case: str
    ranks: int
    particles: int
    steps: int
    seconds: float
    wall: float

    @property
    def rate(self) -> float:
        return self.particles * self.steps / self.seconds

    def line(self) -> str:
        return (f"liggghts {self.case} {self.ranks} {self.particles} {self.steps} "
                f"{self.seconds:.4f} {self.rate:.6g}")


def split_case(case: str) -> tuple[str, str]:
    for v in ("-frictionless", ""):
        if case.endswith(v) and case[: len(case) - len(v)] in BASE_CASES:
            return case[: len(case) - len(v)], v
    raise SystemExit(f"unknown case {case!r}; known: {', '.join(CASES)}")


def python_with_h5() -> str:
    """The interpreter for the generators (needs numpy + h5py)."""
    return os.environ.get("FRAZIL_PEER_PYTHON", sys.executable)


def ensure_input(base: str) -> Path:
    data = CACHE / BASE_CASES[base][1]
    if data.exists():
        return data
    if base == "dense135k":
        cmd = [python_with_h5(), str(HERE / "make_dense.py")]
    elif base == "dense135k-moving":
        cmd = [python_with_h5(), str(HERE / "make_dense.py"), "--source", str(MOVING_BED),
               "--keep-velocities", "--name", base]
    else:
        cmd = [python_with_h5(), str(HERE / "gen_cloud.py"), base]
    print("# generating " + " ".join(cmd), file=sys.stderr)
    subprocess.run(cmd, check=True, cwd=HERE)
    return data


def liggghts_cmd(ranks: int, extra_mpi: list[str]) -> list[str]:
    exe = os.environ.get("LIGGGHTS", shutil.which("liggghts") or "liggghts")
    if ranks == 1 and not extra_mpi:
        return [exe]
    return ["mpirun", "--allow-run-as-root", "-np", str(ranks), *extra_mpi, exe]


def run_case(case: str, ranks: int, steps: int | None, extra_mpi: list[str],
             reference: bool = False, skin: float = 0.0025) -> Result:
    base, variant = split_case(case)
    script, _, default_steps = BASE_CASES[base]
    tmodel, mu = VARIANTS[variant]
    nsteps = steps if steps is not None else default_steps
    data = ensure_input(base)
    wd = WORK / f"{case}-np{ranks}"
    wd.mkdir(parents=True, exist_ok=True)
    var = {"setup": HERE / "setup.in", "data": data, "tmodel": tmodel, "mu": mu,
           "steps": nsteps, "every": 200, "series": "series.txt", "final": "final.txt", "skin": skin}
    cmd = liggghts_cmd(ranks, extra_mpi) + ["-in", str(HERE / script), "-log", "log.liggghts",
                                             "-screen", "screen.txt", "-nocite"]
    for k, v in var.items():
        cmd += ["-var", k, str(v)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=wd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wall = time.perf_counter() - t0
    log = (wd / "log.liggghts").read_text(errors="replace") if (wd / "log.liggghts").exists() else ""
    m = None
    for m in LOOP_RE.finditer(log):
        pass
    if proc.returncode != 0 or m is None:
        tail = "\n".join((log or proc.stdout).splitlines()[-20:])
        raise SystemExit(f"LIGGGHTS failed for {case} (rc {proc.returncode}) in {wd}:\n{tail}\n{proc.stdout[-2000:]}")
    seconds, procs, nst, natoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    assert procs == ranks and nst == nsteps, (procs, nst)
    res = Result(case, ranks, natoms, nst, seconds, wall)
    if base == "settle8k":
        series_to_csv(wd / "series.txt", wd / "series.csv")
        if reference:
            REFERENCE.mkdir(exist_ok=True)
            shutil.copy(wd / "series.csv", REFERENCE / f"{case}_series.csv")
            gzip_copy(wd / "final.txt", REFERENCE / f"{case}_final.txt.gz")
    return res


def series_to_csv(src: Path, dst: Path) -> None:
    rows = [ln.split() for ln in src.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    with open(dst, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SERIES_HEADER)
        w.writerows(rows)


def gzip_copy(src: Path, dst: Path) -> None:
    import gzip
    # mtime=0 keeps the .gz byte-identical between identical runs
    with open(src, "rb") as fi, open(dst, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as fo:
        shutil.copyfileobj(fi, fo)


# ---------------------------------------------------------------------------------
# The ratio against our engine. `frazil-engine bench CASE --threads N --input
# cache/BASECASE.h5 --model liggghts` runs the same case from the same initial state
# (the file LIGGGHTS's data file was written with), with LIGGGHTS's contact model
# (normal force kept, tangential dashpot), and prints
#     frazil CASE THREADS particles steps seconds particle_steps_per_s ...
# where `seconds` is its stepping loop only, as LIGGGHTS's "Loop time". The engine
# binary is $FRAZIL_ENGINE, else build/ or build-speed/ of this checkout, else
# `frazil-engine` on PATH.
# ---------------------------------------------------------------------------------
ROOT = HERE.parents[2]


def engine_exe() -> str | None:
    exe = os.environ.get("FRAZIL_ENGINE")
    if exe:
        return exe
    for d in ("build", "build-speed"):
        cand = ROOT / d / "bin" / "frazil-engine"
        if cand.exists():
            return str(cand)
    return shutil.which("frazil-engine")


@dataclass
class EngineResult:
    case: str
    threads: int
    particles: int
    steps: int
    seconds: float
    rate: float
    wall: float


def run_engine(case: str, threads: int, steps: int | None) -> EngineResult | None:
    exe = engine_exe()
    if not exe:
        return None
    base, _ = split_case(case)
    data = ensure_input(base)
    wd = WORK / f"{case}-frazil-t{threads}"
    wd.mkdir(parents=True, exist_ok=True)
    cmd = [exe, "bench", case, "--threads", str(threads), "--input", str(data.with_suffix(".h5")),
           "--model", "liggghts"]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    if base == "settle8k":
        cmd += ["--series", str(wd / "series.csv"), "--save-final", str(wd / "final.h5")]
    # mpirun binds each rank to a core (Open MPI's default for 2 ranks or fewer: "MCW rank 1
    # bound to socket 0[core 1]" with --report-bindings), so our threads are bound the same
    # way; a variable already set in the environment wins.
    env = dict(os.environ)
    env.setdefault("OMP_PROC_BIND", "close")
    env.setdefault("OMP_PLACES", "cores")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    wall = time.perf_counter() - t0
    (wd / "stdout.txt").write_text(proc.stdout)
    (wd / "stderr.txt").write_text(proc.stderr)
    if proc.returncode != 0:
        raise SystemExit(f"frazil-engine failed for {case} (rc {proc.returncode}):\n{proc.stderr[-2000:]}")
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("frazil ")][-1].split()
    return EngineResult(case, threads, int(float(line[3])), int(line[4]), float(line[5]), float(line[6]), wall)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cases", nargs="+", help=f"case names, or 'all': {', '.join(CASES)}")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1], help="MPI rank counts (default 1)")
    ap.add_argument("--steps", type=int, default=None, help="override the case's step count")
    ap.add_argument("--repeat", type=int, default=1, help="run each case/ranks this many times")
    ap.add_argument("--reference", action="store_true",
                    help="settle8k: copy the series CSV and final state into reference/")
    ap.add_argument("--vs-engine", action="store_true",
                    help="after each LIGGGHTS run, run frazil-engine on the same case with as many "
                         "threads as ranks, and end with one line per case and count: "
                         "ratio CASE THREADS FRAZIL_OVER_LIGGGHTS (median over --repeat)")
    ap.add_argument("--mpi-arg", action="append", default=[], help="extra mpirun argument (repeatable)")
    ap.add_argument("--skin", type=float, default=0.0025,
                    help="LIGGGHTS neighbour skin in m (default 0.0025, its fastest on settle8k: README)")
    a = ap.parse_args()
    cases = CASES if a.cases == ["all"] else a.cases
    for c in cases:
        split_case(c)
    ratios: dict[tuple[str, int], list[float]] = {}
    for c in cases:
        for r in a.ranks:
            for _ in range(a.repeat):
                res = run_case(c, r, a.steps, a.mpi_arg, a.reference, a.skin)
                print(res.line(), flush=True)
                print(f"# wall {res.case} {res.ranks} {res.wall:.2f}", file=sys.stderr, flush=True)
                if a.vs_engine:
                    eng = run_engine(c, r, a.steps)
                    if eng is None:
                        print(f"# frazil-engine unavailable for {c}", flush=True)
                        continue
                    ratio = eng.rate / res.rate
                    ratios.setdefault((c, r), []).append(ratio)
                    print(f"frazil {c} {r} {eng.particles} {eng.steps} {eng.seconds:.4f} {eng.rate:.6g}", flush=True)
                    print(f"# {c} {r}: liggghts {res.rate:.6g} frazil {eng.rate:.6g} particle-steps/s; "
                          f"process wall liggghts {res.wall:.2f} s frazil {eng.wall:.2f} s "
                          f"(wall ratio {res.wall / eng.wall:.3f})", flush=True)
    for (c, r), vals in ratios.items():
        vals = sorted(vals)
        print(f"ratio {c} {r} {vals[len(vals) // 2]:.3f}", flush=True)


if __name__ == "__main__":
    main()
