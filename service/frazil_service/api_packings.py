"""/v1/packings: upload an HDF5 packing (checked on upload), list, get, delete. A job
names one by id (insertion.packing); docs/service.md, "Initial particles from a file"."""
from __future__ import annotations

import datetime as dt

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool
from typing_extensions import Annotated

from . import packings
from .deps import UserDep, get_ctx
from .errors import FieldError

router = APIRouter(prefix="/v1/packings", tags=["packings"])


class PackingOut(BaseModel):
    id: str
    name: str
    particles: int
    datasets: list[str] = Field(description="positions, and radii and velocities where the upload had them")
    bytes: int
    created_at: dt.datetime


def _out(meta: dict) -> PackingOut:
    return PackingOut(id=meta["id"], name=meta.get("name", ""), particles=meta["particles"],
                      datasets=meta.get("datasets", ["positions"]), bytes=meta.get("bytes", 0),
                      created_at=dt.datetime.fromtimestamp(meta.get("created_at", 0), dt.timezone.utc))


@router.post("", operation_id="upload_packing", status_code=201, response_model=PackingOut, summary="Upload a packing (the body is the HDF5 file itself)",
             openapi_extra={"requestBody": {"required": True, "content": {
                 "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}},
             responses={422: {"description": "Not a usable packing: the message says why"},
                        413: {"description": "Larger than max_upload_bytes"}})
async def upload_packing(request: Request, user: UserDep, response: Response, ctx=Depends(get_ctx),
                         name: Annotated[str, Query(max_length=200)] = "packing"):
    path = packings.upload_path(ctx.settings, user.id)
    try:
        with open(path, "wb") as f:
            async for chunk in request.stream():
                f.write(chunk)
        meta = await run_in_threadpool(packings.store_upload, ctx.settings, user.id, path, name)
    except packings.PackingError as e:
        raise FieldError(422, f"not a usable packing: {e}", loc=["body"], kind="packing") from None
    finally:
        path.unlink(missing_ok=True)
    out = _out(meta)
    response.headers["Location"] = f"/v1/packings/{out.id}"
    return out


@router.get("", operation_id="list_packings", response_model=list[PackingOut], summary="Your packings")
def list_packings(user: UserDep, ctx=Depends(get_ctx)):
    return [_out(m) for m in packings.list_meta(ctx.settings, user.id)]


@router.get("/{packing_id}", operation_id="get_packing", response_model=PackingOut, summary="One of your packings")
def get_packing(packing_id: str, user: UserDep, ctx=Depends(get_ctx)):
    meta = packings.get_meta(ctx.settings, user.id, packing_id)
    if meta is None:
        raise HTTPException(404, f"no packing '{packing_id}'")
    return _out(meta)


@router.delete("/{packing_id}", operation_id="delete_packing", status_code=204, summary="Delete a packing (jobs that use it keep their copy)")
def delete_packing(packing_id: str, user: UserDep, ctx=Depends(get_ctx)):
    if not packings.delete(ctx.settings, user.id, packing_id):
        raise HTTPException(404, f"no packing '{packing_id}'")
    return Response(status_code=204)
