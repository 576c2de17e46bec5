"""What a calibration's parameters and targets must be, against the job (issue 31): the
checks that need the job schema and the base job's filled document. The shape of the spec
(bounds in order, a curve's times increasing, one quantity per target) is checked by the
REST models (frazil_api.calibration); every error here is a StudyError whose loc names the
parameter or target, and the route answers it as a 422 before anything is queued.

A parameter is a dotted path to a field of type number in proto/job.schema.json. A
restitution block is one model's fields (the schema's allOf: if model is X then X's
fields), so `restitution.e` is a field of the constant model only: the path is resolved
for the model the base job uses. Its bounds must lie inside the schema's (e in (0, 1],
friction >= 0, ...).

A trial's document is the base job as submitted with each parameter set; where the base
has no block on the path (no `restitution` at all), the filled document's block is taken
first, so that the model the parameter belongs to stays the one the base ran with.
"""
from __future__ import annotations

import copy
from typing import Any, Optional

from frazil_api import CalibrationSpec
from frazil_proto import diagnostics

from .studies import StudyError

SERIES_EXCLUDED = ("time", "step")


def _resolve(schema: dict, node: dict) -> dict:
    while isinstance(node, dict) and "$ref" in node:
        ref = node["$ref"].rsplit("/", 1)[-1]
        node = {**schema["definitions"][ref], **{k: v for k, v in node.items() if k != "$ref"}}
    return node


def _properties(schema: dict, node: dict, doc: Any) -> dict[str, dict]:
    """A schema object's properties, those of its allOf branches whose `if` the document
    (the filled one, at this level) meets included (the model's own fields)."""
    node = _resolve(schema, node)
    props = dict(node.get("properties") or {})
    for branch in node.get("allOf") or []:
        cond = (branch.get("if") or {}).get("properties") or {}
        if isinstance(doc, dict) and all(doc.get(k) == c.get("const") for k, c in cond.items() if "const" in c):
            for k, v in ((branch.get("then") or {}).get("properties") or {}).items():
                if v or k not in props:
                    props[k] = v
    return props


def number_field(schema: dict, path: str, filled: dict) -> tuple[Optional[dict], str]:
    """(the leaf's schema, "") for a number field, else (None, why)."""
    node: dict = {"properties": schema["properties"]}
    doc: Any = filled
    parts = path.split(".")
    for depth, part in enumerate(parts):
        props = _properties(schema, node, doc)
        where = ".".join(parts[:depth]) or "the job"
        if part not in props:
            model = f" (restitution model {doc.get('model')!r})" if isinstance(doc, dict) and "model" in doc else ""
            return None, f"{where}{model} has no field {part!r} (it has: {', '.join(sorted(props))})"
        node = _resolve(schema, props[part])
        doc = doc.get(part) if isinstance(doc, dict) else None
    if node.get("type") != "number":
        kind = node.get("type") or ("a block" if "properties" in node else "not a number")
        return None, f"{path} is not a number field of the job schema (it is {kind})"
    return node, ""


def check_bounds(leaf: dict, low: float, high: float) -> str:
    """Why [low, high] is not inside the schema's range of the field, or ""."""
    lo, hi = leaf.get("minimum"), leaf.get("maximum")
    xlo, xhi = leaf.get("exclusiveMinimum"), leaf.get("exclusiveMaximum")
    if lo is not None and low < lo:
        return f"low {low:g} is below the schema's minimum {lo:g}"
    if xlo is not None and low <= xlo:
        return f"low {low:g} must be above {xlo:g} (the schema's exclusive minimum)"
    if hi is not None and high > hi:
        return f"high {high:g} is above the schema's maximum {hi:g}"
    if xhi is not None and high >= xhi:
        return f"high {high:g} must be below {xhi:g} (the schema's exclusive maximum)"
    return ""


def duration_of(filled: dict) -> float:
    return float((filled.get("time") or {}).get("duration", 0.0))


def check(spec: CalibrationSpec, schema: dict, filled: dict, loc: tuple = ("body", "calibrate")) -> dict:
    """The spec as the driver keeps it (JSON, curves parsed), or StudyError naming what is wrong."""
    for i, p in enumerate(spec.parameters):
        leaf, why = number_field(schema, p.field, filled)
        if leaf is None:
            raise StudyError([*loc, "parameters", i, "field"], f"parameter {p.field}: {why}")
        why = check_bounds(leaf, p.low, p.high)
        if why:
            raise StudyError([*loc, "parameters", i], f"parameter {p.field}: {why}")
    names = [n for n in diagnostics.series() if n not in SERIES_EXCLUDED]
    end = duration_of(filled)
    for i, t in enumerate(spec.targets):
        where = [*loc, "targets", i]
        if t.series is not None and t.series not in names:
            raise StudyError([*where, "series"], f"target {i}: unknown series {t.series!r} (have: {', '.join(names)})")
        times = t.curve.time if t.curve is not None else ([t.time] if t.time is not None else [])
        for k, x in enumerate(times):
            if not 0.0 <= x <= end:
                field = [*where, "curve", "time", k] if t.curve is not None else [*where, "time"]
                raise StudyError(field, f"target {i} ({t.label()}): time {x:g} s is outside the job's duration "
                                        f"[0, {end:g}] s")
    out = spec.model_dump(mode="json", exclude_none=True)
    for t, row in zip(spec.targets, out["targets"]):
        row["name"] = t.label()
    return out


def trial_document(base: dict, filled: dict, params: dict[str, float], patch: Optional[dict] = None) -> dict:
    """The base job with each parameter set (module docstring), then the trials' patch."""
    from .studies import deep_merge
    doc = copy.deepcopy(base)
    for path, value in params.items():
        parts = path.split(".")
        node, full = doc, filled
        for part in parts[:-1]:
            full = full.get(part) if isinstance(full, dict) else None
            if not isinstance(node.get(part), dict):
                node[part] = copy.deepcopy(full) if isinstance(full, dict) else {}
            node = node[part]
        node[parts[-1]] = float(value)
    return deep_merge(doc, patch) if patch else doc
