"""The job document: validation against proto/job.schema.json, the engine's semantic
checks, defaults, cost (particles x steps) and the restitution profile e(v0).

Validation is the schema itself (jsonschema, draft 7), so the service accepts exactly the
documents the schema accepts, followed by the checks the engine makes before it runs
(engine/src/job.cpp and insertion.cpp, ported: spacing, domain, memory, time step). The
error names the field the way the engine does (`material.colour`, `restitution.points[1]`):
the most specific (deepest) schema error wins.
"""
from __future__ import annotations

import copy
import functools
import json
import math
import pathlib
from dataclasses import dataclass
from typing import Any

import jsonschema
import numpy as np
from frazil_proto import restitution


class JobDocumentError(ValueError):
    def __init__(self, field: str, why: str):
        super().__init__(f"{field}: {why}")
        self.field = field
        self.why = why

    @property
    def loc(self) -> list:
        """'restitution.points[1]' -> ['restitution', 'points', 1] (a pydantic-style loc)."""
        out: list = []
        if self.field == "(document)":
            return out
        for part in self.field.split("."):
            while "[" in part:
                head, rest = part.split("[", 1)
                if head:
                    out.append(head)
                idx, part = rest.split("]", 1)
                out.append(int(idx))
            if part:
                out.append(part)
        return out


# ----------------------------------------------------------------------------- schema

@functools.lru_cache(maxsize=4)
def load_schema(path: str) -> dict:
    return json.loads(pathlib.Path(path).read_text())


@functools.lru_cache(maxsize=4)
def _validator(path: str) -> jsonschema.Draft7Validator:
    schema = load_schema(path)
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema)


def openapi_schema(path: str) -> dict:
    """The job schema rewritten for OpenAPI 3.1 (JSON Schema 2020-12): definitions inlined,
    tuple `items` as `prefixItems`, no $schema/$id. Same documents accepted."""
    schema = load_schema(path)
    defs = schema.get("definitions", {})

    def conv(node):
        if isinstance(node, list):
            return [conv(n) for n in node]
        if not isinstance(node, dict):
            return node
        if "$ref" in node:
            target = conv(defs[node["$ref"].rsplit("/", 1)[-1]])
            rest = {k: conv(v) for k, v in node.items() if k != "$ref"}
            if not rest:
                return target
            return {**rest, "allOf": [target]} if "allOf" not in rest else {**rest, "allOf": rest["allOf"] + [target]}
        out = {}
        for k, v in node.items():
            if k in ("$schema", "$id", "definitions"):
                continue
            if k == "items" and isinstance(v, list):
                out["prefixItems"] = conv(v)
                continue
            if k == "properties":
                out[k] = {name: conv(sub) for name, sub in v.items()}
                continue
            out[k] = conv(v)
        return out

    return conv(schema)


def _field(path) -> str:
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "(document)"


def _num(v) -> str:
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return str(v)


def _describe(err: jsonschema.ValidationError) -> tuple[str, str]:
    path = list(err.absolute_path)
    v, arg = err.validator, err.validator_value
    if v == "additionalProperties":
        allowed = set(err.schema.get("properties", {}))
        extra = sorted(k for k in err.instance if k not in allowed) if isinstance(err.instance, dict) else []
        name = extra[0] if extra else "?"
        return _field(path + [name]), "unknown field (see proto/job.schema.json for the fields allowed here)"
    if v == "required":
        missing = [k for k in arg if isinstance(err.instance, dict) and k not in err.instance]
        name = missing[0] if missing else "?"
        extra = ""
        if isinstance(err.instance, dict) and "model" in err.instance:
            extra = f" (model '{err.instance['model']}')"
        return _field(path), f"field '{name}' is required{extra}"
    msgs = {
        "maximum": lambda: f"must be less than or equal to {_num(arg)}",
        "exclusiveMaximum": lambda: f"must be less than {_num(arg)}",
        "minimum": lambda: f"must be greater than or equal to {_num(arg)}",
        "exclusiveMinimum": lambda: f"must be greater than {_num(arg)}",
        "type": lambda: f"wrong type: must be of type {arg}",
        "enum": lambda: f"{err.instance!r} is not an allowed value (enum: {', '.join(map(str, arg))})",
        "const": lambda: f"must be {arg!r}",
        "minItems": lambda: f"must have at least {arg} items",
        "maxItems": lambda: f"must have at most {arg} items",
        "maxLength": lambda: f"must be at most {arg} characters",
        "minLength": lambda: f"must be at least {arg} characters",
    }
    return _field(path), msgs[v]() if v in msgs else err.message


def _check_finite(node, path=()):
    if isinstance(node, float) and not math.isfinite(node):
        raise JobDocumentError(_field(list(path)), "must be a finite number")
    if isinstance(node, dict):
        for k, v in node.items():
            _check_finite(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_finite(v, path + (i,))


def validate_schema(doc: Any, schema_path: str) -> None:
    if not isinstance(doc, dict):
        raise JobDocumentError("(document)", "a job must be a JSON object")
    _check_finite(doc)
    best = None
    for err in _validator(schema_path).iter_errors(doc):
        if best is None or len(err.absolute_path) > len(best.absolute_path):
            best = err
    if best is not None:
        raise JobDocumentError(*_describe(best))


# ----------------------------------------------------------------------------- defaults

def _resolve(schema: dict, node: dict) -> dict:
    if "$ref" in node:
        return schema["definitions"][node["$ref"].rsplit("/", 1)[-1]]
    return node


def _fill(schema: dict, node: dict, doc: dict) -> None:
    node = _resolve(schema, node)
    if "properties" not in node or not isinstance(doc, dict):
        return
    for key, sub_raw in node["properties"].items():
        if key == "wall":  # the wall takes the particles' values, not the schema's
            continue
        sub = _resolve(schema, sub_raw)
        if key not in doc:
            if "default" in sub_raw:
                doc[key] = copy.deepcopy(sub_raw["default"])
            elif "default" in sub:
                doc[key] = copy.deepcopy(sub["default"])
            elif "properties" in sub:
                doc[key] = {}
            else:
                continue
        _fill(schema, sub_raw, doc[key])


def with_defaults(doc: dict, schema_path: str) -> dict:
    """The document with every schema default filled in (as the engine does; wall excluded)."""
    schema = load_schema(schema_path)
    out = copy.deepcopy(doc)
    _fill(schema, schema, out)
    return out


def restitution_with_defaults(model: dict, schema_path: str) -> dict:
    return with_defaults({"restitution": model}, schema_path)["restitution"]


# ----------------------------------------------------------------------------- semantic checks

@dataclass
class JobFacts:
    """What the service needs to know about a valid job."""
    document: dict          # as submitted
    full: dict              # with defaults (wall filled from the particles)
    particles: int
    steps: int

    @property
    def particle_steps(self) -> float:
        return float(self.particles) * float(self.steps)


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def _check_restitution(r: dict, where: str) -> None:
    if r["model"] == "constant" and r["e"] < r["e_min"]:
        raise JobDocumentError(f"{where}.e", f"e = {r['e']} is below the floor e_min = {r['e_min']}; lower e_min")
    if r["model"] == "table":
        pts = r["points"]
        for k in range(1, len(pts)):
            if not pts[k][0] > pts[k - 1][0]:
                raise JobDocumentError(f"{where}.points[{k}]",
                                       f"speeds must increase strictly, but point {k} has v = {pts[k][0]} "
                                       f"after v = {pts[k - 1][0]}")


def _mix_e_star(a: dict, b: dict) -> float:
    return 1.0 / ((1 - a["poisson_ratio"] ** 2) / a["youngs_modulus"] + (1 - b["poisson_ratio"] ** 2) / b["youngs_modulus"])


def estimated_bytes(n: int) -> float:
    # The engine's estimate: ~210 B of particle state and ~8 listed pairs of ~140 B each.
    return float(n) * (210.0 + 8 * 140.0)


def _hdf5_count(path: str) -> int:
    try:
        import h5py
        with h5py.File(path, "r") as f:
            return int(f["positions"].shape[0])
    except Exception as e:  # noqa: BLE001 - any unreadable file is the user's input error
        raise JobDocumentError("insertion.path", f"the service cannot read '{path}': {e}") from None


def analyse(doc: Any, schema_path: str, worker_memory_bytes: int) -> JobFacts:
    """Validates a job document; returns its facts or raises JobDocumentError."""
    validate_schema(doc, schema_path)
    full = with_defaults(doc, schema_path)
    _check_restitution(full["restitution"], "restitution")
    wall = copy.deepcopy(doc.get("wall", {}))
    wall_mat = {**full["material"], **wall.get("material", {})}
    wall_res = restitution_with_defaults(wall["restitution"], schema_path) if "restitution" in wall else full["restitution"]
    if "restitution" in wall:
        _check_restitution(wall_res, "wall.restitution")
    full["wall"] = {"material": wall_mat, "restitution": wall_res}

    damping = full["contact"]["damping"]
    if damping["model"] == "generalised" and "b" not in damping:
        raise JobDocumentError("contact.damping.b", "required when contact.damping.model is 'generalised'")
    if damping["model"] != "generalised" and "b" in damping:
        raise JobDocumentError("contact.damping.b",
                               f"only allowed with model 'generalised' (model '{damping['model']}' fixes b)")

    ins = full["insertion"]
    radius = ins["radius"]
    radius_max = ins.get("radius_max", radius)
    if radius_max < radius:
        raise JobDocumentError("insertion.radius_max", f"must be at least insertion.radius ({_fmt(radius)} m)")
    grid = ins["kind"] == "grid_cloud"
    nx = ny = nz = 0
    if not grid:
        if "path" not in ins:
            raise JobDocumentError("insertion.path", "required when insertion.kind is 'hdf5'")
    else:
        if "grid" in ins:
            nx, ny, nz = (int(v) for v in ins["grid"])
            count = nx * ny * nz
        else:
            count = int(ins.get("count", 8000))
            nx = ny = int(math.ceil(count ** (1.0 / 3.0) - 1e-9))
            nz = (count + nx * ny - 1) // (nx * ny)
            ins["count"] = count
        if count > 10 ** 12:  # far past any memory; keeps the float arithmetic below finite
            field = "insertion.grid" if "grid" in ins else "insertion.count"
            raise JobDocumentError(field, f"{count} particles need about {estimated_bytes(10 ** 12) / (1 << 30):.3g}+ GiB; "
                                   "use fewer particles")
        spacing = ins.get("spacing", 2.4 * radius_max)
        ins["spacing"] = spacing
        if not spacing > 2 * radius_max:
            raise JobDocumentError("insertion.spacing", f"{_fmt(spacing)} m must exceed 2 x radius_max = "
                                   f"{_fmt(2 * radius_max)} m, or the grid spheres overlap")

    dom = full["domain"]
    if not grid:
        for side in ("size_x", "size_y"):
            if side not in dom:
                raise JobDocumentError(f"domain.{side}", "required when insertion.kind is 'hdf5'")
    size_x = dom.get("size_x", nx * ins.get("spacing", 0) if grid else 1.0)
    size_y = dom.get("size_y", ny * ins.get("spacing", 0) if grid else 1.0)
    dom["size_x"], dom["size_y"] = size_x, size_y
    skin = full["neighbor"]["skin"]
    min_side = 2 * (2 * radius_max + skin * radius_max)
    for name, size in (("domain.size_x", size_x), ("domain.size_y", size_y)):
        if size < min_side:
            raise JobDocumentError(name, f"{_fmt(size)} m is too small: a side must be at least {_fmt(min_side)} m "
                                   "(two neighbour-search cells)")
    if grid:
        s = ins["spacing"]
        if nx * s > size_x * (1 + 1e-12):
            raise JobDocumentError("domain.size_x", f"{_fmt(size_x)} m cannot hold {nx} grid nodes at spacing {_fmt(s)} m")
        if ny * s > size_y * (1 + 1e-12):
            raise JobDocumentError("domain.size_y", f"{_fmt(size_y)} m cannot hold {ny} grid nodes at spacing {_fmt(s)} m")
        if ins["base_height"] < radius_max:
            raise JobDocumentError("insertion.base_height", f"{_fmt(ins['base_height'])} m puts the lowest spheres "
                                   f"into the ground; use at least radius_max = {_fmt(radius_max)} m")

    particles = count if grid else _hdf5_count(ins["path"])
    field = "insertion.count" if grid else "insertion.path"
    if particles < 1:
        raise JobDocumentError(field, "no particles to simulate")
    need = estimated_bytes(particles)
    if need > 0.8 * worker_memory_bytes:
        raise JobDocumentError(field, f"{particles} particles need about {need / (1 << 30):.3g} GiB, more than 80% "
                               f"of a worker's {worker_memory_bytes / (1 << 30):.3g} GiB; use fewer particles")

    t = full["time"]
    dt, duration = t["dt"], t["duration"]
    if grid:
        # The engine checks against the drawn cloud; the service uses the undisturbed grid top
        # and the largest initial speed (sqrt 3 x velocity). The engine's check is final.
        top = ins["base_height"] + (nz - 1) * ins["spacing"]
        impact = math.sqrt(2 * full["gravity"] * top) + math.sqrt(3) * ins["velocity"]
        limit = stable_dt_limit(full, radius, impact)
        if dt > limit * (1 + 1e-9):
            raise JobDocumentError("time.dt", f"{dt:.3g} s exceeds the stability limit {limit:.3g} s; use dt <= {limit:.3g}")
    steps_f = duration / dt
    if not math.isfinite(steps_f) or steps_f > 1e15:
        raise JobDocumentError("time.duration", f"{_fmt(steps_f)} steps is too many")
    steps = max(int(round(steps_f)), 0)
    return JobFacts(document=doc, full=full, particles=int(particles), steps=steps)


def stable_dt_limit(full: dict, r_min: float, impact_speed: float) -> float:
    m = full["material"]
    g_mod = m["youngs_modulus"] / (2.0 * (1.0 + m["poisson_ratio"]))
    t_r = math.pi * r_min * math.sqrt(m["density"] / g_mod) / (0.1631 * m["poisson_ratio"] + 0.8766)
    mass = m["density"] * 4.0 / 3.0 * math.pi * r_min ** 3
    v = max(impact_speed, 1e-3)

    def t_c(m_star, r_star, e_star):
        return 2.87 * (m_star * m_star / (r_star * e_star * e_star * v)) ** 0.2

    tc = min(t_c(mass / 2, r_min / 2, _mix_e_star(m, m)), t_c(mass, r_min, _mix_e_star(m, full["wall"]["material"])))
    return full["time"]["max_dt_fraction"] * min(t_r, tc)


# ----------------------------------------------------------------------------- restitution profile

def cor_profile(model: dict, v0) -> np.ndarray:
    """e(v0) of a restitution model, floors included (frazil_proto.restitution, shared with the viewer)."""
    return restitution.restitution(model, v0)


def restitution_label(model: dict) -> str:
    kind = model["model"]
    if kind == "constant":
        return f"e = {model['e']:g}"
    if kind == "higa":
        return f"Higa e_max {model['e_max']:g}, v_c {model['v_c']:g} m/s"
    return f"table ({len(model['points'])} points)"
