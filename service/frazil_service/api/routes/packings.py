"""/v1/packings: upload an HDF5 packing (checked on upload), list, get, delete. A job
names one by id (insertion.packing); docs/service.md, "Initial particles from a file"."""
from __future__ import annotations

import datetime as dt
import threading

from fastapi import APIRouter, HTTPException, Query, Request, Response
from starlette.concurrency import run_in_threadpool
from typing_extensions import Annotated

from ... import packings
from ...errors import FieldError
from ...schemas import PackingOut
from ..deps import CurrentUser, SettingsDep

router = APIRouter(prefix="/v1/packings", tags=["packings"])

# One upload is read at a time: the arrays of one packing are what reading costs the
# service, whatever the number of requests (issue 27, finding 11: three uploads at once
# took it from 0.2 to 1.9 GB). The lock also makes a user's quota check and the write one step.
_reading = threading.Lock()


def _declared(path) -> tuple[int, int]:
    """(N, bytes of the float64 arrays a packing of the upload would keep), from the
    shapes alone: no data is read, no link followed (packings.read_upload checks the rest,
    and refuses what is not stored in the file itself)."""
    import h5py
    try:
        with h5py.File(path, "r") as f:
            shapes = {}
            for name in packings.DATASETS:
                if isinstance(f.get(name, getlink=True), h5py.HardLink) and isinstance(f[name], h5py.Dataset):
                    shapes[name] = f[name].shape
    except OSError:
        return 0, 0  # not HDF5: read_upload says so
    pos = shapes.get("positions", ())
    n = int(pos[0]) if len(pos) == 2 else 0
    return n, sum(8 * n * max(1, packings.DATASETS[name]) for name in shapes)


def _admit(settings, owner_id: int, path) -> None:
    """Before any data is read: the packing kept may be at most max_packing_expansion
    times the upload, and the user's packings together at most max_packing_bytes."""
    upload_bytes = path.stat().st_size
    n, data_bytes = _declared(path)
    if n > settings.max_packing_particles:
        return  # packings.read_upload refuses it on its shapes, naming max_packing_particles
    if data_bytes > settings.max_packing_expansion * upload_bytes:
        raise FieldError(422, f"not a usable packing: its {n} particles would be kept as {data_bytes} bytes, "
                         f"{data_bytes / max(upload_bytes, 1):.3g} times the {upload_bytes} bytes uploaded; at most "
                         f"max_packing_expansion = {settings.max_packing_expansion:g} times: store the datasets with "
                         "their data (uncompressed, or compressed less)", loc=["body"], kind="packing")
    used = sum(int(m.get("bytes", 0)) for m in packings.list_meta(settings, owner_id))
    if used + data_bytes > settings.max_packing_bytes:
        raise FieldError(429, f"quota: your packings take {used} bytes; this one ({n} particles) would add "
                         f"{data_bytes}, past max_packing_bytes = {settings.max_packing_bytes:.0f}; delete packings "
                         "you no longer need (DELETE /v1/packings/{id})", loc=["body"], kind="quota")


def _store(settings, owner_id: int, path, name: str) -> dict:
    with _reading:
        _admit(settings, owner_id, path)
        return packings.store_upload(settings, owner_id, path, name)


def _out(meta: dict) -> PackingOut:
    return PackingOut(id=meta["id"], name=meta.get("name", ""), particles=meta["particles"],
                      datasets=meta.get("datasets", ["positions"]), bytes=meta.get("bytes", 0),
                      created_at=dt.datetime.fromtimestamp(meta.get("created_at", 0), dt.timezone.utc))


@router.post("", operation_id="upload_packing", status_code=201, response_model=PackingOut, summary="Upload a packing (the body is the HDF5 file itself)",
             openapi_extra={"requestBody": {"required": True, "content": {
                 "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}},
             responses={422: {"description": "Not a usable packing: the message says why"},
                        413: {"description": "Larger than max_upload_bytes"},
                        429: {"description": "Past max_packing_bytes, the user's packing quota"}})
async def upload_packing(request: Request, user: CurrentUser, response: Response, settings: SettingsDep,
                         name: Annotated[str, Query(max_length=200)] = "packing"):
    path = packings.upload_path(settings, user.id)
    try:
        with open(path, "wb") as f:
            async for chunk in request.stream():
                f.write(chunk)
        meta = await run_in_threadpool(_store, settings, user.id, path, name)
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
