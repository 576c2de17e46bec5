"""Parameter studies: a base job plus sweep axes, expanded into member jobs; presets.

An axis sets one field (dotted path, e.g. `material.friction` or `restitution`, whose
value then replaces the whole sub-document) to each of its values; members are the
Cartesian product, first axis outermost. Member ids are `<study id>.<nn>`.
"""
from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass
from typing import Any, Callable, Optional


PAPER_RESTITUTION = [
    {"model": "constant", "e": 0.9},
    {"model": "constant", "e": 0.7},
    {"model": "constant", "e": 0.5},
    {"model": "constant", "e": 0.3},
    {"model": "higa", "e_max": 0.89, "v_c": 0.5},
]
PAPER_FRICTION = [0.0, 0.3]

SIZES = {
    # The founding paper's bed: 75 x 75 x 24 = 135,000 spheres, 0.5 s.
    "paper": {"insertion": {"grid": [75, 75, 24]}, "time": {"duration": 0.5}},
    # About 8,000 spheres per case: 20 x 20 x 20, 0.5 s (about a minute each on 2 cores).
    "reduced": {"insertion": {"grid": [20, 20, 20]}, "time": {"duration": 0.5}},
    # For tests: 144 spheres dropped from 3 cm, 0.15 s (the bed lands); a study takes seconds.
    "tiny": {"insertion": {"grid": [6, 6, 4], "base_height": 0.03}, "time": {"duration": 0.15},
             "output": {"diagnostics_every": 100, "snapshot_interval": 0.02, "checkpoint_interval": 0.02}},
}

PRESETS = {
    "paper": {
        "description": "The founding paper's study (its Figure 1): restitution e in {0.9, 0.7, 0.5, 0.3} and the "
                       "Higa profile (e_max 0.89, v_c 0.5 m/s), each frictionless (friction 0, walls too) and "
                       "frictional (0.3): 10 jobs.",
        "sizes": list(SIZES),
        "default_size": "reduced",
    },
}


class StudyError(ValueError):
    def __init__(self, loc: list, msg: str):
        super().__init__(msg)
        self.loc = loc
        self.msg = msg


@dataclass
class Member:
    index: int
    label: str
    document: dict


def set_field(doc: dict, path: str, value: Any) -> None:
    parts = path.split(".")
    node = doc
    for p in parts[:-1]:
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            nxt = {}
            node[p] = nxt
        node = nxt
    node[parts[-1]] = copy.deepcopy(value)


def deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def value_label(field: str, value: Any, model_label: Optional[str] = None) -> str:
    if isinstance(value, dict) and "model" in value and field.endswith("restitution"):
        # The engine's label of the model (issue 30: it describes itself); its name until
        # the engine has seen it.
        return model_label or str(value["model"])
    if isinstance(value, float):
        return f"{value:g}"
    return str(value) if not isinstance(value, (dict, list)) else str(value)[:60]


def expand(base: dict, axes: list[dict],
           model_label: Optional[Callable[[int, str], Optional[str]]] = None) -> list[Member]:
    """axes: [{"field": str, "values": [...], "labels": optional [...]}]. model_label(member
    index, field): the engine's label of the restitution model that member's axis sets."""
    if not axes:
        return [Member(0, "base", copy.deepcopy(base))]
    for i, ax in enumerate(axes):
        labels = ax.get("labels")
        if labels is not None and len(labels) != len(ax["values"]):
            raise StudyError(["body", "axes", i, "labels"], "needs one label per value")
    members = []
    for idx, combo in enumerate(itertools.product(*[range(len(ax["values"])) for ax in axes])):
        doc = copy.deepcopy(base)
        parts = []
        for ax, k in zip(axes, combo):
            value = ax["values"][k]
            set_field(doc, ax["field"], value)
            labels = ax.get("labels")
            short = ax["field"].rsplit(".", 1)[-1]
            lab = labels[k] if labels else value_label(ax["field"], value,
                                                       model_label(idx, ax["field"]) if model_label else None)
            parts.append(lab if short == "restitution" and not labels else f"{short} {lab}")
        members.append(Member(idx, ", ".join(parts), doc))
    return members


def preset_spec(preset: str, size: str) -> dict:
    if preset not in PRESETS:
        raise StudyError(["body", "preset"], f"unknown preset '{preset}' (have: {', '.join(PRESETS)})")
    if size not in SIZES:
        raise StudyError(["body", "size"], f"unknown size '{size}' (have: {', '.join(SIZES)})")
    base = deep_merge({"name": f"paper ({size})"}, SIZES[size])
    return {
        "base": base,
        "axes": [
            {"field": "restitution", "values": PAPER_RESTITUTION},
            # The wall material takes the particles' values, so this sets the walls too.
            {"field": "material.friction", "values": PAPER_FRICTION},
        ],
    }


def member_id(study_id: str, index: int, count: int) -> str:
    width = max(2, len(str(count - 1)))
    return f"{study_id}.{index:0{width}d}"


def study_state(counts: dict[str, int]) -> str:
    total = sum(counts.values())
    if total == 0:
        return "empty"
    if counts.get("running", 0):
        return "running"
    if counts.get("queued", 0):
        return "running" if total > counts["queued"] else "queued"
    if counts.get("finished", 0) == total:
        return "finished"
    if counts.get("failed", 0):
        return "failed"
    if counts.get("cancelled", 0) == total:
        return "cancelled"
    return "finished_partly"


def job_name(study_name: str, label: str) -> str:
    return f"{study_name}: {label}"[:200]


def summary_row(job, owner: Optional[str] = None) -> dict:
    s = job.summary or {}
    return {
        "job_id": job.id,
        "label": job.label,
        "state": job.state,
        "particles": job.particles,
        "steps": job.steps,
        "time": s.get("time"),
        "kinetic_energy": s.get("kinetic_energy"),
        "mean_speed": s.get("mean_speed"),
        "packing_fraction": s.get("packing_fraction"),
        "packing_fraction_p99": s.get("packing_fraction_p99"),
        "coordination_number": s.get("coordination_number"),
        "wall_seconds": job.wall_seconds,
    }


# ----------------------------------------------------------------------------- the summary's axes (issue 29)

def _leaves(prefix: str, value: Any, out: list[str]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _leaves(f"{prefix}.{k}", v, out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _leaves(f"{prefix}.{i}", v, out)
    elif prefix not in out:
        out.append(prefix)


def axis_columns(spec: dict) -> list[str]:
    """The summary's columns of the swept axes: each axis' PATH, or for an axis whose values
    are sub-documents (restitution) or arrays (insertion.grid) each leaf any value sets
    (restitution.model, restitution.e, ...), so that every cell is a number or a string."""
    out: list[str] = []
    for ax in (spec or {}).get("axes") or []:
        for v in ax.get("values", []):
            _leaves(ax["field"], v, out)
    return out


def axis_values(job, columns: list[str]) -> dict[str, Any]:
    """A member's value in each axis column, from its filled document (what it ran)."""
    doc = job.filled_document if isinstance(job.filled_document, dict) else job.document
    out = {}
    for col in columns:
        node = doc
        for p in col.split("."):
            if isinstance(node, list) and p.isdigit() and int(p) < len(node):
                node = node[int(p)]
            elif isinstance(node, dict) and p in node:
                node = node[p]
            else:
                node = None
                break
        out[col] = node if not isinstance(node, (dict, list)) else None
    return out
