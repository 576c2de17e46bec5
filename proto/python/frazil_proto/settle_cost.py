"""What a settle costs over its steps and per particle-step (proto/settle_cost_profile.json).

One source for the engine's job ETA (engine/src/settle_cost_profile.cpp reads the same
file), the demo's study estimate and the service's order of a study's members."""
from __future__ import annotations

import json
import pathlib

PATH = pathlib.Path(__file__).resolve().parents[2] / "settle_cost_profile.json"
_DOC = json.loads(PATH.read_text())

STEPS_DONE: list[float] = _DOC["steps_done"]
# Share of a case's wall time behind it at each of STEPS_DONE, by friction (True: > 0).
COST_DONE: dict[bool, list[float]] = {True: _DOC["cost_done"]["frictional"], False: _DOC["cost_done"]["frictionless"]}
# A frictional case's wall time per particle-step over a frictionless one's.
COST_PER_PARTICLE_STEP: dict[bool, float] = {True: float(_DOC["cost_per_particle_step"]["frictional"]),
                                              False: float(_DOC["cost_per_particle_step"]["frictionless"])}


def relative_cost(particles: int, steps: int, friction: float) -> float:
    """A job's expected wall time in frictionless particle-steps: enough to put a study's
    members in order, dearest first (the engine's own speed cancels out)."""
    return float(particles) * float(steps) * COST_PER_PARTICLE_STEP[friction > 0]
