"""/v1/packings: upload an HDF5 packing (checked on upload), list, get, delete. A job
names one by id (insertion.packing); docs/service.md, "Initial particles from a file"."""
from __future__ import annotations

import datetime as dt

from fastapi import APIRouter, HTTPException, Query, Request, Response
from starlette.concurrency import run_in_threadpool
from typing_extensions import Annotated

from ... import packings
from ...errors import FieldError
from ...schemas import PackingOut
from ..deps import CurrentUser, SettingsDep

router = APIRouter(prefix="/v1/packings", tags=["packings"])


def _out(meta: dict) -> PackingOut:
    return PackingOut(id=meta["id"], name=meta.get("name", ""), particles=meta["particles"],
                      datasets=meta.get("datasets", ["positions"]), bytes=meta.get("bytes", 0),
                      created_at=dt.datetime.fromtimestamp(meta.get("created_at", 0), dt.timezone.utc))


@router.post("", operation_id="upload_packing", status_code=201, response_model=PackingOut, summary="Upload a packing (the body is the HDF5 file itself)",
             openapi_extra={"requestBody": {"required": True, "content": {
                 "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}},
             responses={422: {"description": "Not a usable packing: the message says why"},
                        413: {"description": "Larger than max_upload_bytes"}})
async def upload_packing(request: Request, user: CurrentUser, response: Response, settings: SettingsDep,
                         name: Annotated[str, Query(max_length=200)] = "packing"):
    path = packings.upload_path(settings, user.id)
    try:
        with open(path, "wb") as f:
            async for chunk in request.stream():
                f.write(chunk)
        meta = await run_in_threadpool(packings.store_upload, settings, user.id, path, name)
    except packings.PackingError as e:
        raise FieldError(422, f"not a usable packing: {e}", loc=["body"], kind="packing") from None
    finally:
        path.unlink(missing_ok=True)
    out = _out(meta)
    response.headers["Location"] = f"/v1/packings/{out.id}"
    return out


@router.get("", operation_id="list_packings", response_model=list[PackingOut], summary="Your packings")
def list_packings(user: CurrentUser, settings: SettingsDep):
    return [_out(m) for m in packings.list_meta(settings, user.id)]


@router.get("/{packing_id}", operation_id="get_packing", response_model=PackingOut, summary="One of your packings")
def get_packing(packing_id: str, user: CurrentUser, settings: SettingsDep):
    meta = packings.get_meta(settings, user.id, packing_id)
    if meta is None:
        raise HTTPException(404, f"no packing '{packing_id}'")
    return _out(meta)


@router.delete("/{packing_id}", operation_id="delete_packing", status_code=204, summary="Delete a packing (jobs that use it keep their copy)")
def delete_packing(packing_id: str, user: CurrentUser, settings: SettingsDep):
    if not packings.delete(settings, user.id, packing_id):
        raise HTTPException(404, f"no packing '{packing_id}'")
    return Response(status_code=204)
