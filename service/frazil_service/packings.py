"""Uploaded packings and "start from my job X": the only ways a service job gets initial
particles from a file (issue 15, finding 4: insertion.path named any file of the server).

Layout (no database table): DATA/packings/{owner id}/{packing id}.h5 and its
{packing id}.json, each written under a temporary name and renamed into place. The
snapshot of a job that a branch starts from is cached at
DATA/packings/{owner id}/from-job/{job id}@{step}.h5 (branch.py; a branch from the final
state links the job's final checkpoint.h5 instead). A job that uses either gets its own
copy (a hard link) at DATA/jobs/{job id}/input.h5, which is where the worker reads it
(proto/keys.md, "Job files"); deleting the packing later leaves the job intact.

An upload is checked before it is kept: the datasets `positions` (N x 3), optional
`radii` (N), `velocities` (N x 3) and `angular_velocities` (N x 3), each stored in the
file itself (no soft or external links, no external storage, no virtual datasets), real
numbers, finite, radii positive, N at most max_packing_particles, every shape read
before any data. The file kept is a new one holding just those datasets, so nothing else
of the upload (links, attributes, other objects) ever reaches the engine.
"""
from __future__ import annotations

import json
import os
import pathlib
import re
import secrets
import shutil
import time
from typing import Optional

import numpy as np
from frazil_proto import file_transfer as ft

from . import untrusted_files
from .jobdoc import JobDocumentError

JOB_INPUT_FILE = ft.INPUT_FILE  # proto/keys.md, "Job files"
PACKING_ID = re.compile(r"^pk-[0-9a-f]{16}$")
# name -> columns (0: one-dimensional): a particle file of docs/engine.md (insertion.path)
DATASETS = {"positions": 3, "radii": 0, "velocities": 3, "angular_velocities": 3}


class PackingError(ValueError):
    """An upload that is not a usable packing: the message says what is wrong."""


def new_packing_id() -> str:
    return f"pk-{secrets.token_hex(8)}"


def owner_dir(settings, owner_id: int) -> pathlib.Path:
    return settings.packings_dir / str(int(owner_id))


def _write_json_atomically(path: pathlib.Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _write_packing(path: pathlib.Path, arrays: dict[str, np.ndarray]) -> None:
    import h5py
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        with h5py.File(tmp, "w") as f:
            for name, a in arrays.items():
                f.create_dataset(name, data=a)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_upload(path: pathlib.Path, max_particles: int) -> dict[str, np.ndarray]:
    """The checked arrays of an uploaded HDF5 file, or PackingError. The file is opened as
    any file from outside is (untrusted_files.py, shared with the workers' results: issue
    27, finding 2); an upload may be compressed (deflate, shuffle, fletcher32, lzf), and
    its bounded N is what bounds the bytes its datasets decompress to."""
    try:
        f = untrusted_files.open_file(path)
    except untrusted_files.UntrustedFileError:
        raise PackingError("not an HDF5 file") from None
    try:
        with f:
            if "positions" not in f.keys():
                raise PackingError("no dataset 'positions' (N x 3, m)")
            shapes: dict[str, tuple] = {}
            found = {}
            for name in DATASETS:
                if name not in f.keys():
                    continue
                ds = untrusted_files.member(f, name)
                # The layout first, the size after N is checked (the message names the bound).
                untrusted_files.check_dataset(ds, name, max_bytes=None, filters=untrusted_files.UPLOAD_FILTERS,
                                              dtypes=None)
                shapes[name], found[name] = ds.shape, ds
            n = shapes["positions"][0] if len(shapes["positions"]) == 2 else -1
            if len(shapes["positions"]) != 2 or shapes["positions"][1] != 3:
                raise PackingError(f"dataset 'positions' must be N x 3, not {' x '.join(map(str, shapes['positions']))}")
            if n < 1:
                raise PackingError("dataset 'positions' holds no particles")
            if n > max_particles:
                raise PackingError(f"{n} particles are more than max_packing_particles = {max_particles}")
            if "radii" in shapes and shapes["radii"] != (n,):
                raise PackingError(f"dataset 'radii' must have N = {n} entries")
            for name in ("velocities", "angular_velocities"):
                if name in shapes and shapes[name] != (n, 3):
                    raise PackingError(f"dataset '{name}' must be N x 3 with N = {n}, not "
                                       f"{' x '.join(map(str, shapes[name]))}")
            arrays = {name: np.asarray(ds[()], dtype=np.float64) for name, ds in found.items()}
    except untrusted_files.UntrustedFileError as e:
        raise PackingError(str(e).replace("which the engine does not write", "not real numbers")) from None
    except OSError as e:
        raise PackingError(f"cannot read the file: {e}") from None
    for name, a in arrays.items():
        bad = np.flatnonzero(~np.isfinite(a).reshape(n, -1).all(axis=1))
        if bad.size:
            raise PackingError(f"'{name}' of particle {int(bad[0])} is not a finite number")
    if "radii" in arrays:
        bad = np.flatnonzero(~(arrays["radii"] > 0))
        if bad.size:
            raise PackingError(f"particle {int(bad[0])} has a non-positive radius")
    return arrays


def meta_of(arrays: dict[str, np.ndarray], packing_id: str, name: str, source: str) -> dict:
    return {"id": packing_id, "name": name, "particles": int(arrays["positions"].shape[0]),
            "datasets": sorted(arrays), "source": source, "created_at": time.time()}


def store_upload(settings, owner_id: int, upload: pathlib.Path, name: str) -> dict:
    """Checks an upload and keeps it; returns its meta data. The upload file is removed."""
    try:
        arrays = read_upload(upload, settings.max_packing_particles)
    finally:
        upload.unlink(missing_ok=True)
    d = owner_dir(settings, owner_id)
    d.mkdir(parents=True, exist_ok=True)
    pid = new_packing_id()
    meta = meta_of(arrays, pid, name, "upload")
    _write_packing(d / f"{pid}.h5", arrays)
    meta["bytes"] = (d / f"{pid}.h5").stat().st_size
    _write_json_atomically(d / f"{pid}.json", meta)
    return meta


def upload_path(settings, owner_id: int) -> pathlib.Path:
    d = owner_dir(settings, owner_id)
    d.mkdir(parents=True, exist_ok=True)
    return d / f".upload-{secrets.token_hex(8)}"


def get_meta(settings, owner_id: int, packing_id: str) -> Optional[dict]:
    if not PACKING_ID.match(packing_id):
        return None
    path = owner_dir(settings, owner_id) / f"{packing_id}.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def list_meta(settings, owner_id: int) -> list[dict]:
    d = owner_dir(settings, owner_id)
    out = []
    for p in sorted(d.glob("pk-*.json")) if d.is_dir() else []:
        try:
            out.append(json.loads(p.read_text()))
        except (OSError, ValueError):
            continue
    return sorted(out, key=lambda m: (m.get("created_at", 0), m.get("id", "")))


def delete(settings, owner_id: int, packing_id: str) -> bool:
    if get_meta(settings, owner_id, packing_id) is None:
        return False
    d = owner_dir(settings, owner_id)
    (d / f"{packing_id}.json").unlink(missing_ok=True)
    (d / f"{packing_id}.h5").unlink(missing_ok=True)
    return True


def snapshot_state(result: pathlib.Path, step: Optional[int] = None) -> dict[str, np.ndarray]:
    """positions, radii, velocities, angular_velocities of one snapshot of a result.h5
    (docs/engine.md; the last one when step is None)."""
    # A worker wrote it: read as untrusted (issue 27, finding 2), no read past the file's size.
    with untrusted_files.open_file(result) as f:
        snaps = untrusted_files.member(f, "snapshots")
        if snaps is None:
            raise untrusted_files.UntrustedFileError(f"{result.name} has no snapshots")
        key = max((k for k in snaps.keys() if k.isdigit()), key=int) if step is None else str(int(step))
        g = untrusted_files.member(snaps, key, f"/snapshots/{key}")
        if g is None:
            raise KeyError(f"no snapshot at step {key}")
        budget = result.stat().st_size
        return {name: untrusted_files.read_dataset(g, name, max_bytes=budget, what=f"/snapshots/{key}/{name}")
                for name in DATASETS if name in g}


def final_state(result: pathlib.Path) -> dict[str, np.ndarray]:
    return snapshot_state(result)


def from_job_file(settings, owner_id: int, job_id: str, result: pathlib.Path,
                  step: Optional[int] = None) -> pathlib.Path:
    """A finished job's snapshot (its final state when step is None) as a checked particle
    file, cached per job and step."""
    d = owner_dir(settings, owner_id) / "from-job"
    # Named by step: a file cached before angular velocities were kept has another name.
    path = d / (f"{job_id}@final.h5" if step is None else f"{job_id}@{int(step)}.h5")
    if path.is_file():
        return path
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".{job_id}.{secrets.token_hex(4)}.src"
    _write_packing(tmp, snapshot_state(result, step))
    # The engine wrote it, but it goes through the same checks as an upload.
    arrays = read_upload(tmp, max(settings.max_packing_particles, 1))
    tmp.unlink(missing_ok=True)
    _write_packing(path, arrays)
    return path


def stage_input(settings, session, user, doc: dict) -> Optional[pathlib.Path]:
    """The packing file a job's insertion.packing names, for this user, or None;
    JobDocumentError if it names nothing of theirs. (insertion.from_job is a branch:
    branch.py stages it.)"""
    ins = doc.get("insertion") if isinstance(doc, dict) else None
    if not isinstance(ins, dict) or ins.get("kind") != "hdf5":
        return None
    if "packing" in ins:
        pid = ins["packing"]
        if not isinstance(pid, str) or get_meta(settings, user.id, pid) is None:
            raise JobDocumentError("insertion.packing", f"you have no packing '{pid}' (POST /v1/packings uploads one)")
        return owner_dir(settings, user.id) / f"{pid}.h5"
    return None


def place_input(settings, job_id: str, source: pathlib.Path, name: str = JOB_INPUT_FILE) -> None:
    """DATA/jobs/{job_id}/{name} (input.h5, or a continuation's checkpoint.h5): a hard link
    to the staged file (a copy across filesystems). A link shares the parent's bytes and
    the engine only ever replaces a job's files by rename, so the parent's stay as they are."""
    d = settings.job_dir(job_id)
    d.mkdir(parents=True, exist_ok=True)
    target = d / name
    target.unlink(missing_ok=True)
    try:
        os.link(source, target)
    except OSError:
        tmp = d / f".{name}.{secrets.token_hex(4)}.tmp"
        try:
            shutil.copyfile(source, tmp)
            os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)
