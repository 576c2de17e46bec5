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

from frazil_proto import settle_cost

# Whole-case seconds over (particles x steps x calibration ns): the reduced study with
# two 1-thread workers (AMD EPYC Zen 2, AVX2, 2026-12-17, engine e5ba352: frictional
# 45.6-51.7 s, frictionless 28.0-34.5 s at 107 ns); the paper size from the full study
# through the stack with one 2-thread worker (AMD EPYC Zen 3, AVX2, 2026-12-25
# 08:47-09:47 UTC, engine 4d3fe66: frictional 371-486 s, mean 443 s, frictionless
# 220-297 s, mean 266 s, at 52 ns; the shares of 2026-12-17 on Zen 2, 0.79 and 0.51,
# had predicted 1 h 15 min for that 59-minute study).
SHARE = {
    "reduced": {True: 0.58, False: 0.38},
    "paper": {True: 0.63, False: 0.38},
    "tiny": {True: 0.58, False: 0.38},
}


def spread(cases: list[float], load: list[float]) -> list[float]:
    """The workers' loads once `cases` (seconds each) are added, longest first, each to the
    least loaded worker: how the queue hands them out."""
    for c in sorted(cases, reverse=True):
        load[load.index(min(load))] += c
    return load


@dataclass
class Estimate:
    seconds: float            # the whole study, wall time
    per_case: list[float]     # each case, wall time on its worker
    by_friction: dict[bool, float]  # a frictional (True) or frictionless case, wall time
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
    load = spread(per_case, [0.0] * max(1, workers))
    by_friction = {fr: c for (_, _, fr), c in zip(cases, per_case)}
    return Estimate(max(load), per_case, by_friction, ns,
                    f"calibration {ns:.0f} ns per particle-step on the moving bed, "
                    f"{len(cases)} cases over {workers} worker(s)")


# Share of a case's wall time spent by the time it has done a fraction p of its steps, at
# p = 0, 0.1, ..., 1: the free fall costs little, the forming bed most (half the steps
# take a fifth of the time). One source with the engine's job ETA:
# proto/settle_cost_profile.json (measured on the full study of 2026-12-17; the bed forms
# at the same time in every size, so the profile serves them all). A step-count ETA read
# 16 min where 93 were still to come.
COST_PROFILE = settle_cost.COST_DONE
assert settle_cost.STEPS_DONE == [k / 10 for k in range(11)], "cost_done below reads the profile at tenths of the steps"


def cost_done(progress: float, frictional: bool) -> float:
    """The share of a case's wall time behind it at `progress` (its share of steps done)."""
    prof = COST_PROFILE[frictional]
    x = min(max(progress, 0.0), 1.0) * (len(prof) - 1)
    k = min(int(x), len(prof) - 2)
    return prof[k] + (x - k) * (prof[k + 1] - prof[k])


@dataclass
class CaseClock:
    """One case as the study's progress loop sees it."""
    predicted: float                  # s, the estimate's
    frictional: bool
    progress: float = 0.0             # share of its steps done
    started: float | None = None      # when first seen running (monotonic s)
    ended: float | None = None        # when first seen finished
    done: bool = False                # finished, failed or cancelled


def remaining(cases: list[CaseClock], workers: int, now: float) -> float:
    """Seconds until the last case ends: the estimate per case, scaled by how the cases
    so far went against theirs (finished ones, else the running ones once a fifth of
    their cost is behind them), less the cost behind each running case (COST_PROFILE),
    spread over the workers as the queue hands them out."""
    ran = [(c.ended - c.started, c.predicted) for c in cases
           if c.done and c.started is not None and c.ended is not None and c.ended > c.started
           and c.progress >= 1.0]
    if not ran:
        ran = [(now - c.started, c.predicted * cost_done(c.progress, c.frictional)) for c in cases
               if not c.done and c.started is not None and cost_done(c.progress, c.frictional) >= 0.2]
    scale = sum(a for a, _ in ran) / sum(p for _, p in ran) if ran and sum(p for _, p in ran) > 0 else 1.0
    load = sorted(max(0.0, c.predicted * scale * (1 - cost_done(c.progress, c.frictional)))
                  for c in cases if not c.done and c.started is not None)
    load += [0.0] * max(0, workers - len(load))  # idle workers
    load = spread([c.predicted * scale for c in cases if not c.done and c.started is None], load)
    return max(load) if load else 0.0


def duration(s: float) -> str:
    s = max(0, int(math.ceil(s)))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")
