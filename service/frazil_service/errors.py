"""Every error answer of the API in one shape: RFC 9457 problem details.

    HTTP/1.1 422 Unprocessable Content
    Content-Type: application/problem+json

    {"type": "about:blank", "title": "Unprocessable Content", "status": 422,
     "detail": "restitution.points[1]: speeds must increase strictly, ...",
     "instance": "/v1/jobs", "field": "restitution.points[1]",
     "errors": [{"field": "restitution.points[1]", "loc": ["body", "job", "restitution", "points", 1],
                 "msg": "speeds must increase strictly, ...", "type": "job_document"}]}

`field` names the offending field (the engine's name for a job document field, the
dotted location otherwise; null when no one field is at fault), `errors` lists every
problem found (empty for errors that are not about the request's content).
"""
from __future__ import annotations

import http
import logging
from typing import Any, Optional, Sequence

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger("frazil.service")

PROBLEM_JSON = "application/problem+json"
_PLACES = ("body", "query", "path", "header", "cookie")


class ProblemItem(BaseModel):
    field: Optional[str] = Field(None, description="The offending field, dotted (`insertion.grid[1]`).")
    loc: list[Any] = Field(default_factory=list, description="Where in the request: body, query, path, header ...")
    msg: str
    type: str


class Problem(BaseModel):
    """RFC 9457 problem details, the body of every error answer."""
    type: str = Field("about:blank", description="about:blank: the status code says it all (RFC 9457 4.2.1)")
    title: str = Field(description="The status code's phrase")
    status: int
    detail: str = Field(description="What is wrong, for a person")
    instance: Optional[str] = Field(None, description="The request path")
    field: Optional[str] = Field(None, description="The offending field, when one is at fault")
    errors: list[ProblemItem] = Field(default_factory=list)


class ProblemResponse(JSONResponse):
    media_type = PROBLEM_JSON


def dotted_path(parts: Sequence[Any]) -> str:
    """("insertion", "grid", 1) -> "insertion.grid[1]": how every error names a field
    (pydantic's locations here, jsonschema's paths in jobdoc.py); "" for no parts."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out


def field_name(loc: Sequence[Any]) -> Optional[str]:
    """("body", "job", "insertion", "grid", 1) -> "job.insertion.grid[1]"; the place goes."""
    parts = list(loc)
    if parts and parts[0] in _PLACES:
        parts = parts[1:]
    return dotted_path(parts) or None


def problem(status: int, detail: str, *, request: Optional[Request] = None, field: Optional[str] = None,
            errors: Sequence[dict] = (), headers: Optional[dict] = None) -> ProblemResponse:
    try:
        title = http.HTTPStatus(status).phrase
    except ValueError:
        title = "Error"
    body = Problem(title=title, status=status, detail=detail, field=field,
                   instance=request.url.path if request is not None else None,
                   errors=[ProblemItem(**e) for e in errors])
    return ProblemResponse(body.model_dump(mode="json"), status_code=status, headers=headers)


def problem_bytes(status: int, detail: str, instance: Optional[str] = None) -> bytes:
    """For the ASGI middleware, which answers before any route runs."""
    body = Problem(title=http.HTTPStatus(status).phrase, status=status, detail=detail, instance=instance)
    return body.model_dump_json().encode()


def _validation_items(exc: RequestValidationError) -> list[dict]:
    items = []
    for e in exc.errors():
        loc = list(e.get("loc", ()))
        items.append({"field": e.get("field") or field_name(loc), "loc": jsonable_encoder(loc),
                      "msg": str(e.get("msg", "")), "type": str(e.get("type", "invalid"))})
    return items


def install(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        items = _validation_items(exc)
        first = items[0] if items else {"field": None, "msg": "invalid request"}
        detail = f"{first['field']}: {first['msg']}" if first["field"] else first["msg"]
        if len(items) > 1:
            detail += f" (and {len(items) - 1} more)"
        return problem(422, detail, request=request, field=first["field"], errors=items)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        field = getattr(exc, "field", None)
        items = []
        if exc.status_code == 422:  # every 422 lists what is wrong, as a validation error does
            items = [{"field": field, "loc": list(getattr(exc, "loc", ())), "msg": str(exc.detail),
                      "type": getattr(exc, "kind", "invalid")}]
        return problem(exc.status_code, str(exc.detail), request=request, field=field, errors=items,
                       headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem(500, f"internal error ({type(exc).__name__}); the service log has the details",
                       request=request)


class FieldError(StarletteHTTPException):
    """An HTTP error about one part of the request: `field` (None when the whole body is at
    fault), `loc` where it is (["body"], ["query", "name"]), `kind` a short type."""

    def __init__(self, status: int, detail: str, field: Optional[str] = None, loc: Sequence = (),
                 kind: str = "invalid"):
        super().__init__(status, detail)
        self.field, self.loc, self.kind = field, list(loc), kind


def openapi_problem_responses(schema: dict) -> dict:
    """Every operation documents its errors as problem+json (4XX, 5XX)."""
    ref = {"$ref": "#/components/schemas/Problem"}
    for ops in schema.get("paths", {}).values():
        for op in ops.values():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            resp = op["responses"]
            for code in list(resp):
                if code[0] in "45":
                    resp[code] = {"description": resp[code].get("description", "Problem details (RFC 9457)"),
                                  "content": {PROBLEM_JSON: {"schema": ref}}}
            resp.setdefault("4XX", {"description": "Problem details (RFC 9457): what is wrong, and which field",
                                    "content": {PROBLEM_JSON: {"schema": ref}}})
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    for name, model in (("Problem", Problem), ("ProblemItem", ProblemItem)):
        s = model.model_json_schema(ref_template="#/components/schemas/{model}")
        s.pop("$defs", None)
        comps[name] = s
    comps.pop("HTTPValidationError", None)
    comps.pop("ValidationError", None)
    return schema
