"""How long the paper's study will take on this machine, said before it starts.

A half-second calibration, `frazil-engine bench dense135k-moving --steps 30` with the
workers' thread count, gives this machine's nanoseconds per particle-step on a bed that
still moves (where a settle spends most of its time). Each case then costs

    particles x steps x ns_per_particle_step x SHARE[size][frictional]

where SHARE is a case's whole-run cost over the calibration's, measured once on the
development machine (docs/paper-study.md, "How long it takes"): it folds in the cheap
free fall, the dearer bed, and how the case fits the caches. The cases are spread over
the workers longest first, as the queue hands them out.
"""
from __future__ import annotations

import math
import subprocess
from dataclasses import dataclass

# Whole-case seconds over (particles x steps x calibration ns), 2026-12-17, AMD EPYC
# (Zen 2, AVX2), engine e5ba352: reduced study with two 1-thread workers (frictional
# 45.6-51.7 s, frictionless 28.0-34.5 s at 107 ns), the paper case with one 2-thread
# worker (`frazil-engine bench paper135k[-frictionless] --threads 2`: frictional 569 s,
# frictionless 294 s, at 57 ns).
SHARE = {
    "reduced": {True: 0.58, False: 0.38},
    "paper": {True: 0.74, False: 0.38},
    "tiny": {True: 0.58, False: 0.38},
}


@dataclass
class Estimate:
    seconds: float            # the whole study, wall time
    per_case: list[float]     # each case, wall time on its worker
    ns_per_particle_step: float
    how: str                  # one line on where the figure comes from


def calibrate(engine: str, threads: int) -> float | None:
    """ns per particle-step of the moving bed on this machine now, or None."""
    try:
        p = subprocess.run([engine, "bench", "dense135k-moving", "--steps", "30", "--threads", str(threads)],
                           capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return None
    lines = [ln.split() for ln in p.stdout.splitlines() if ln.startswith("frazil ")]
    if p.returncode != 0 or not lines:
        return None
    return float(lines[-1][7])


def estimate(cases: list[tuple[int, int, bool]], size: str, workers: int, ns: float) -> Estimate:
    """cases: (particles, steps, frictional) per case."""
    share = SHARE.get(size, SHARE["reduced"])
    per_case = [n * steps * ns * 1e-9 * share[fr] for n, steps, fr in cases]
    load = [0.0] * max(1, workers)
    for c in sorted(per_case, reverse=True):
        load[load.index(min(load))] += c
    return Estimate(max(load), per_case, ns,
                    f"calibration {ns:.0f} ns per particle-step on the moving bed, "
                    f"{len(cases)} cases over {workers} worker(s)")


def duration(s: float) -> str:
    s = max(0, int(math.ceil(s)))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")
