"""Queries on the record (issue 29): `GET /v1/jobs?where=EXPR&field=PATH`.

EXPR is `PATH OP VALUE`, OP one of == != < <= > >= (spaces optional), or `PATH in V1,V2,...`
(spaces around `in`). PATH is a dotted path of the filled document (`material.friction`,
`restitution.model`, `insertion.grid.0` for an array element). VALUE is JSON where it parses
(numbers, true, false, null, "strings"), else the bare text.

The path's type comes from the job schema (proto/job.schema.json): a number field compares
as a number (0.3 == 3e-1), a string field as text, a boolean as a boolean; `== null` and
`!= null` ask whether the field is there. A path the schema does not define, a malformed
expression, or a value of the wrong type for its field is a QueryError (the route's 422
names it). A field that is an object or an array cannot be compared whole: compare its
fields or elements.

Each expression becomes an SQL condition on jobs.filled_document through SQLAlchemy's JSON
path expressions (json_extract on SQLite, #>> on PostgreSQL), so the database filters the
rows: nothing here looks at a row.
"""
from __future__ import annotations

import json
import operator
import re
from dataclasses import dataclass
from typing import Any, Optional

from sqlalchemy import and_, or_

from .models import Job

_OPS = {"==": operator.eq, "!=": operator.ne, "<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}
_PATH = r"[A-Za-z_][A-Za-z0-9_]*(?:\.(?:[A-Za-z_][A-Za-z0-9_]*|[0-9]+))*"
_CMP = re.compile(rf"^\s*({_PATH})\s*(==|!=|<=|>=|<|>)\s*(.*?)\s*$", re.S)
_IN = re.compile(rf"^\s*({_PATH})\s+in\s+(.+?)\s*$", re.S)
_BAD_PATH = re.compile(r"^\s*([^\s=!<>]+)")
MAX_IN = 100


class QueryError(ValueError):
    """`field` is what is at fault: the PATH, or the whole expression when it does not parse."""

    def __init__(self, field: str, msg: str):
        super().__init__(msg)
        self.field, self.msg = field, msg


# ----------------------------------------------------------------------------- the schema's paths

def _resolve(schema: dict, node: Any) -> list[dict]:
    """A schema node with everything that can add to it: its $ref, allOf / anyOf / oneOf,
    and if/then/else branches (a restitution model's fields are in a `then`)."""
    if not isinstance(node, dict):
        return []
    out = [node]
    if "$ref" in node:
        out += _resolve(schema, schema.get("definitions", {}).get(node["$ref"].rsplit("/", 1)[-1], {}))
    for key in ("allOf", "anyOf", "oneOf"):
        for sub in node.get(key, []):
            out += _resolve(schema, sub)
    for key in ("then", "else"):
        if key in node:
            out += _resolve(schema, node[key])
    return out


def _types(node: dict) -> set[str]:
    t = node.get("type")
    out = set([t] if isinstance(t, str) else t or [])
    for v in node.get("enum", []) + ([node["const"]] if "const" in node else []):
        out.add(_json_type(v))
    return {"number" if x == "integer" else x for x in out}


def _json_type(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, (int, float)):
        return "number"
    if isinstance(v, str):
        return "string"
    return "array" if isinstance(v, list) else "object"


def path_types(schema: dict, parts: list) -> Optional[set[str]]:
    """The JSON types the schema allows at this path (a set, maybe empty where the schema
    does not say), or None where the schema defines no such field."""
    nodes = _resolve(schema, schema)
    for part in parts:
        nxt: list[dict] = []
        found = False
        for node in nodes:
            if isinstance(part, int):
                items = node.get("items")
                if isinstance(items, dict):
                    found = True
                    nxt += _resolve(schema, items)
                elif isinstance(items, list) and part < len(items):
                    found = True
                    nxt += _resolve(schema, items[part])
                if isinstance(node.get("maxItems"), int) and part >= node["maxItems"]:
                    return None
            else:
                props = node.get("properties")
                if isinstance(props, dict) and part in props:
                    found = True
                    nxt += _resolve(schema, props[part])
        if not found:
            return None
        nodes = nxt
    out: set[str] = set()
    for node in nodes:
        out |= _types(node)
    return out


def split_path(path: str) -> list:
    return [int(p) if p.isdigit() else p for p in path.split(".")]


def check_path(schema: dict, path: str) -> tuple[list, set[str]]:
    if not re.fullmatch(_PATH, path):
        raise QueryError(path, f"{path!r} is not a dotted path of the job document (e.g. material.friction, "
                               "insertion.grid.0)")
    parts = split_path(path)
    types = path_types(schema, parts)
    if types is None:
        raise QueryError(path, f"no field {path!r} in the job document (proto/job.schema.json, "
                               "docs/job-reference.md)")
    return parts, types


# ----------------------------------------------------------------------------- expressions

@dataclass(frozen=True)
class Condition:
    path: str
    parts: tuple
    op: str                # one of _OPS, or "in"
    values: tuple          # one value, or the `in` list
    kind: str              # number, string, boolean (how the database compares)

    def sql(self):
        elem = Job.filled_document[self.parts]
        if self.values == (None,) and self.op in ("==", "!="):
            text = elem.as_string()
            return text.is_(None) if self.op == "==" else text.is_not(None)
        col = {"number": elem.as_float, "string": elem.as_string, "boolean": elem.as_boolean}[self.kind]()
        if self.op == "in":
            vals = [v for v in self.values if v is not None]
            cond = col.in_(vals) if vals else None
            if None in self.values:
                isnull = elem.as_string().is_(None)
                cond = isnull if cond is None else or_(cond, isnull)
            return cond
        return _OPS[self.op](col, self.values[0])


def _value(text: str) -> Any:
    text = text.strip()
    try:
        return json.loads(text)
    except ValueError:
        return text


def _coerce(path: str, types: set[str], raw: str, value: Any, op: str) -> tuple[str, Any]:
    """(how to compare, the value) for a field of these types."""
    if value is None:
        if op not in ("==", "!=", "in"):
            raise QueryError(path, f"{path}: null only compares with == or != (whether the field is there)")
        return ("string", None)
    scalar = types - {"null"}
    if scalar and scalar <= {"object", "array"}:
        what, how = ("an object", "fields") if "object" in scalar else ("an array", "elements")
        raise QueryError(path, f"{path} is {what}: compare one of its {how} ({path}.{'FIELD' if how == 'fields' else 0})")
    vt = _json_type(value)
    if vt in ("object", "array"):
        raise QueryError(path, f"{path}: compare with a number, a string, true, false or null, not {raw.strip()!r}")
    if "number" in scalar and (vt == "number" or not scalar - {"number", "object", "array"}):
        if vt != "number":
            raise QueryError(path, f"{path} is a number: {raw.strip()!r} is not one")
        return ("number", float(value))
    if "boolean" in scalar and vt == "boolean":
        if op not in ("==", "!=", "in"):
            raise QueryError(path, f"{path} is true or false: compare it with == or !=")
        return ("boolean", value)
    if "boolean" in scalar and not scalar - {"boolean"}:
        raise QueryError(path, f"{path} is true or false: {raw.strip()!r} is neither")
    if "string" in scalar or not scalar:
        # Text compares as text: a bare 7 is "7" for a string field.
        return ("string", value if isinstance(value, str) else raw.strip())
    return (vt, value)


def parse(expr: str, schema: dict) -> Condition:
    m = _IN.match(expr)
    if m:
        path, rest = m.group(1), m.group(2)
        parts, types = check_path(schema, path)
        items = [x for x in rest.split(",")]
        if not items or any(not x.strip() for x in items) or len(items) > MAX_IN:
            raise QueryError(expr, f"{expr!r}: `in` takes 1-{MAX_IN} comma-separated values")
        kinds, vals = set(), []
        for raw in items:
            v = _value(raw)
            kind, v = _coerce(path, types, raw, v, "in")
            if v is not None:
                kinds.add(kind)
            vals.append(v)
        if len(kinds) > 1:
            raise QueryError(path, f"{path}: the values of `in` must be of one type")
        return Condition(path, tuple(parts), "in", tuple(vals), kinds.pop() if kinds else "string")
    m = _CMP.match(expr)
    if not m or not m.group(3):
        bad = _BAD_PATH.match(expr)
        if bad and not re.fullmatch(_PATH, bad.group(1)) and re.search(r"==|!=|<|>|\sin\s", expr):
            raise QueryError(bad.group(1), f"{bad.group(1)!r} is not a dotted path of the job document")
        raise QueryError(expr, f"{expr!r} is not PATH OP VALUE (OP: == != < <= > >=) or PATH in V1,V2,...")
    path, op, raw = m.group(1), m.group(2), m.group(3)
    parts, types = check_path(schema, path)
    kind, v = _coerce(path, types, raw, _value(raw), op)
    return Condition(path, tuple(parts), op, (v,), kind)


def conditions(exprs: list[str], schema: dict) -> list[Condition]:
    return [parse(e, schema) for e in exprs]


def where_clause(conds: list[Condition]):
    return and_(*[c.sql() for c in conds]) if conds else None


def value_at(doc: Any, parts) -> Any:
    """The value at a path of a document (the `fields` of a listed job), or None."""
    node = doc
    for p in parts:
        if isinstance(p, int) and isinstance(node, list) and p < len(node):
            node = node[p]
        elif isinstance(p, str) and isinstance(node, dict) and p in node:
            node = node[p]
        else:
            return None
    return node
