"""The job document: validation against proto/job.schema.json, the engine's checks,
defaults, cost (particles x steps); the restitution profile e(v0) is the engine's.

Validation is the schema itself (jsonschema, draft 7), so the service accepts exactly the
documents the schema accepts, followed by the checks the engine makes before it runs,
made by the engine itself (`frazil-engine validate --batch --particles`: spacing, domain,
bounds, memory with the cell grid, time step), never a copy of them that could drift
(issue 15). The error names the field the way the engine does (`material.colour`,
`restitution.points[1]`): the most specific (deepest) schema error wins.
"""
from __future__ import annotations

import copy
import functools
import json
import math
import pathlib
import subprocess
from dataclasses import dataclass
from typing import Any, Optional

import jsonschema

from .errors import dotted_path


class JobDocumentError(ValueError):
    def __init__(self, field: str, why: str):
        super().__init__(f"{field}: {why}")
        self.field = field
        self.why = why
        self.index = 0  # which document of a batch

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


def _field(path) -> str:
    return dotted_path(path) or "(document)"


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


# ----------------------------------------------------------------------------- the engine's checks

@dataclass
class JobFacts:
    """What the service needs to know about a valid job."""
    document: dict          # as submitted
    full: dict              # with defaults, as the engine reads it
    particles: int
    steps: int
    input_file: Optional[pathlib.Path] = None  # the staged HDF5 input (packing or from_job)
    # A continuation's start: the parent's final checkpoint, placed as the job's own
    # checkpoint.h5, which the worker continues from (docs/service.md, "Continue and branch").
    checkpoint_file: Optional[pathlib.Path] = None
    lineage: Optional[dict] = None  # the job record's lineage (models.Job.lineage)
    # The neighbour-search grid's cells, as the engine's cost estimate counts them: a
    # step's time follows them too (issue 27, finding 13).
    cells: float = 0.0
    # The engine's restitution profiles and labels (engine_restitution has the format).
    restitution: Optional[dict] = None
    # sha256 of the canonical filled document and the engine commit (content_hash.py; set
    # by the admission): the dedup key of issue 29.
    content_hash: Optional[str] = None
    # Set by the admission (api/admission.py, charge): what the quotas count of this job.
    charged_cost: Optional[float] = None   # particle-steps, the cell grid's included
    output_bytes: float = 0.0              # the files it is expected to leave in DATA

    @property
    def particle_steps(self) -> float:
        return float(self.particles) * float(self.steps)

    @property
    def relative_cost(self) -> float:
        """Expected wall time in frictionless particle-steps (proto/settle_cost_profile.json):
        what puts a study's members in order, dearest first."""
        from frazil_proto import settle_cost
        friction = float(self.full.get("material", {}).get("friction", 0.0))
        return settle_cost.relative_cost(self.particles, self.steps, friction)


class ValidatorUnavailable(RuntimeError):
    """The engine's validator could not be run: a server fault (503), not the user's."""


SERVER_PATH_REFUSED = ("the service reads no file of the server: upload the file (POST /v1/packings) and give "
                       "insertion.packing, or start from a finished job with insertion.from_job")


def refuse_server_paths(doc: dict) -> None:
    """insertion.path names a file of the server: refused before any filesystem access, with
    one message whatever the path is (issue 15, finding 4)."""
    ins = doc.get("insertion")
    if isinstance(ins, dict) and "path" in ins:
        raise JobDocumentError("insertion.path", SERVER_PATH_REFUSED)


def engine_verdicts(items: list[tuple[dict, Optional[pathlib.Path]]], engine_bin: str,
                    worker_memory_bytes: int, timeout_s: float = 300.0) -> list[dict]:
    """The engine's own checks (`frazil-engine validate --batch --particles`: the one
    implementation of the semantic checks, bounds and memory estimate; docs/engine.md
    "Bounds") for documents that passed the schema. `input` is a file the service staged
    itself (a packing or a job's final state), never one named by the user."""
    batch = [{"job": doc, **({"input": str(path)} if path is not None else {})} for doc, path in items]
    argv = [engine_bin, "validate", "-", "--batch", "--particles", "--memory-bytes", str(int(worker_memory_bytes))]
    try:
        r = subprocess.run(argv, input=json.dumps(batch), capture_output=True, text=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise ValidatorUnavailable(f"cannot run the engine's validator {engine_bin}: {e}") from None
    if r.returncode != 0:
        raise ValidatorUnavailable(f"the engine's validator failed (rc {r.returncode}): {r.stderr.strip()[-500:]}")
    try:
        out = json.loads(r.stdout)
    except ValueError:
        raise ValidatorUnavailable("the engine's validator printed no verdicts") from None
    if not isinstance(out, list) or len(out) != len(items):
        raise ValidatorUnavailable("the engine's validator gave the wrong number of verdicts")
    return out


# docs/engine.md, "Bounds": estimated_bytes = particles x (210 + 8 x 140) B + 8 B x cells.
_PARTICLE_BYTES, _CELL_BYTES = 210.0 + 8 * 140.0, 8.0


def verdict_cells(v: dict) -> float:
    """The cells of a verdict's cost estimate: its `cells`, or (an engine built before
    issue 27 reports none) what its estimated_bytes holds beyond the particles'."""
    if "cells" in v:
        return float(v["cells"])
    return max(0.0, (float(v.get("estimated_bytes", 0)) - _PARTICLE_BYTES * float(v.get("particles", 0))) / _CELL_BYTES)


def analyse_many(items: list[tuple[dict, Optional[pathlib.Path]]], schema_path: str, engine_bin: str,
                 worker_memory_bytes: int) -> list[JobFacts]:
    """Validates job documents (each with its staged input file, or None): the schema here,
    everything else by the engine. Raises JobDocumentError (with .index) for the first bad one."""
    for k, (doc, _) in enumerate(items):
        try:
            validate_schema(doc, schema_path)
            refuse_server_paths(doc)
        except JobDocumentError as e:
            e.index = k
            raise
    facts = []
    for k, ((doc, path), v) in enumerate(zip(items, engine_verdicts(items, engine_bin, worker_memory_bytes))):
        if not v.get("ok"):
            e = JobDocumentError(str(v.get("field", "(document)")), str(v.get("error", "rejected by the engine")))
            e.index = k
            raise e
        facts.append(JobFacts(document=doc, full=v["job"], particles=int(v["particles"]), steps=int(v["steps"]),
                              input_file=path, cells=verdict_cells(v), restitution=v.get("restitution")))
    return facts


def analyse(doc: Any, schema_path: str, engine_bin: str, worker_memory_bytes: int,
            input_file: Optional[pathlib.Path] = None) -> JobFacts:
    """Validates one job document; returns its facts or raises JobDocumentError."""
    return analyse_many([(doc, input_file)], schema_path, engine_bin, worker_memory_bytes)[0]


# ----------------------------------------------------------------------------- restitution profile
# The engine is the only implementation of e(v0) (issue 30): its validator reports each
# job's profiles and labels ({"pair": {model, label, speeds, e}, "wall": ... where the walls'
# model differs}), stored with the job at admission (Job.restitution, migration 0007) and
# drawn and quoted from there, never recomputed here.

def engine_restitution(doc: dict, engine_bin: str, timeout_s: float = 60.0) -> dict:
    """The restitution profiles of a filled job document, from `frazil-engine restitution`
    (for jobs admitted before migration 0007, which stored none)."""
    try:
        r = subprocess.run([engine_bin, "restitution", "-"], input=json.dumps(doc), capture_output=True, text=True,
                           timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise ValidatorUnavailable(f"cannot run the engine {engine_bin}: {e}") from None
    if r.returncode != 0:
        raise ValidatorUnavailable(f"the engine gave no restitution profile (rc {r.returncode}): {r.stderr.strip()[-500:]}")
    return json.loads(r.stdout)


def wall_profile(profiles: dict) -> dict:
    """The walls' profile: the pairs' where the walls take the particles' model."""
    return profiles.get("wall") or profiles["pair"]
