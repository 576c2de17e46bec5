"""Files that come from outside the service: uploads of users (packings.py) and every file a
worker writes (result.h5, snapshots, checkpoints), whether it travelled over the fabric
(file_transfer.py) or sits in DATA. Issue 27, findings 2, 3 and 5: a worker holds only the
engine certificate, which hosts we may not fully trust hold too, so its files are input
to check, not output to believe.

What an opened file may hold (`open_file`, `member`, `check_dataset`):

- objects reached by hard links only: a soft or external link (a dataset of another
  user's result.h5, finding 2), a user-defined link or a named datatype is refused;
- datasets whose bytes are in the file itself: no external raw-data files, no virtual
  datasets;
- real numbers only (the engine writes float64, float32, uint32, uint8, int64 and uint64,
  little-endian); no strings, compounds, references or variable-length data;
- every shape read before any data, with a bound on the bytes a read makes (rows times
  columns times the item size) checked before reading;
- filters: none in a worker's file (the engine compresses nothing, so a gzip-filtered
  dataset is no engine output: finding 3's bomb), and every dataset's storage allocated
  in full, so a read never makes more bytes than the file holds (a dataset that was never
  written reads as its fill value, a bomb without compression). An upload may use
  deflate, shuffle, Fletcher-32 and LZF, as h5py writes them; the shape bound (its N is
  bounded) is then what bounds the read, and a chunk is at most MAX_CHUNK_BYTES (a
  filtered chunk is decompressed whole).

`check_worker_file` checks a whole file of a worker before it is renamed into DATA: all of
the above for every object, and against `OutputBounds`, what the job can produce (finding
5): no more rows than its steps and diagnostics make, no more snapshots than its
snapshot interval makes, no more particles than it has.
"""
from __future__ import annotations

import json
import math
import os
import re
import stat
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from frazil_proto import file_transfer as ft


class UntrustedFileError(ValueError):
    """A file that is not what its sender says it is: the message names the object and why."""


# What the engine writes (engine/src/io/h5_file.cpp): native types of an x86-64 build.
ENGINE_DTYPES = frozenset(np.dtype(t) for t in ("<f8", "<f4", "<u4", "<u1", "<i8", "<u8"))
# HDF5 filter ids an upload may use: deflate (1), shuffle (2), Fletcher-32 (3), h5py's LZF.
UPLOAD_FILTERS = frozenset({1, 2, 3, 32000})
FILTER_NAMES = {1: "gzip", 2: "shuffle", 3: "fletcher32", 4: "szip", 5: "nbit", 6: "scaleoffset", 32000: "lzf"}
# A filtered chunk is decompressed whole, whatever part of it is read.
MAX_CHUNK_BYTES = 64 << 20
# Objects a whole-file walk visits at most (a result of 10^4 snapshots has 5 x 10^4).
MAX_OBJECTS = 1_000_000


def open_file(path):
    """An h5py File of a regular file (not a link), read-only; UntrustedFileError if it is
    not HDF5."""
    import h5py
    try:
        st = os.lstat(path)
    except OSError as e:
        raise UntrustedFileError(f"cannot read {os.path.basename(str(path))}: {e.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise UntrustedFileError(f"{os.path.basename(str(path))} is not a regular file")
    try:
        return h5py.File(path, "r", locking=False)
    except OSError:
        raise UntrustedFileError(f"{os.path.basename(str(path))} is not an HDF5 file") from None


def member(group, name: str, what: Optional[str] = None):
    """The object at `name` (slash-separated, relative to group) if every link on the way is
    a hard link; None if it does not exist. `what` names it in errors."""
    import h5py
    obj = group
    for part in [p for p in name.split("/") if p]:
        if not isinstance(obj, h5py.Group):
            raise UntrustedFileError(f"'{what or name}': {obj.name} is not a group")
        try:
            link = obj.get(part, getlink=True)
        except (KeyError, OSError, TypeError):
            raise UntrustedFileError(f"'{what or name}': the link {part!r} is of a kind HDF5 cannot read "
                                     "(a user-defined link?); store the data in the file itself") from None
        if link is None:
            return None
        if not isinstance(link, h5py.HardLink):
            kind = "an external link" if isinstance(link, h5py.ExternalLink) else "a soft link"
            raise UntrustedFileError(f"'{what or name}' is {kind}; store the data in the file itself")
        try:
            obj = obj[part]
        except (KeyError, OSError) as e:
            raise UntrustedFileError(f"'{what or name}': cannot open {part!r}: {e}") from None
    return obj


def nbytes(ds) -> int:
    """The bytes a full read of the dataset makes, from its shape (no data read)."""
    shape = ds.shape
    if shape is None:  # a null dataspace
        return 0
    return math.prod(int(d) for d in shape) * int(ds.dtype.itemsize)


def check_dataset(ds, what: str, *, max_bytes: Optional[int], filters: frozenset = frozenset(),
                  dtypes: Optional[frozenset] = ENGINE_DTYPES) -> int:
    """The checks of the module docstring for one dataset, before any of its data is read;
    returns the bytes a full read makes. `dtypes` None: any real number (an upload)."""
    import h5py
    if not isinstance(ds, h5py.Dataset):
        raise UntrustedFileError(f"'{what}' must be a dataset")
    if ds.is_virtual:
        raise UntrustedFileError(f"'{what}' is a virtual dataset (its data live in other files); "
                                 "store it in the file itself")
    if ds.external:
        raise UntrustedFileError(f"'{what}' keeps its data in other files; store it in the file itself")
    dt = ds.dtype
    if dtypes is None:
        if dt.kind not in "fiu" or dt.itemsize > 8:
            raise UntrustedFileError(f"'{what}' must hold real numbers, not {dt}")
    elif dt not in dtypes:
        raise UntrustedFileError(f"'{what}' holds {dt}, which the engine does not write")
    dcpl = ds.id.get_create_plist()
    used = [dcpl.get_filter(k)[0] for k in range(dcpl.get_nfilters())]
    for fid in used:
        if fid not in filters:
            name = FILTER_NAMES.get(fid, f"filter {fid}")
            raise UntrustedFileError(f"'{what}' is {name}-filtered, which " +
                                     ("the engine never writes (it compresses nothing)" if not filters
                                      else "is not among deflate, shuffle, fletcher32 and lzf"))
    size = nbytes(ds)
    if max_bytes is not None and size > max_bytes:
        raise UntrustedFileError(f"'{what}' of shape {ds.shape} would take {size} bytes to read, more than the "
                                 f"{max_bytes} it may")
    if ds.chunks is not None:
        chunk = math.prod(int(c) for c in ds.chunks) * dt.itemsize
        if chunk > MAX_CHUNK_BYTES:
            raise UntrustedFileError(f"'{what}' has chunks of {chunk} bytes (at most {MAX_CHUNK_BYTES})")
    if not used and size and ds.id.get_storage_size() < size:
        # Unfiltered data are stored as they are: less storage than data means fill values
        # stand for some of it, which a read would make out of nothing.
        raise UntrustedFileError(f"'{what}' is not stored in full ({ds.id.get_storage_size()} of {size} bytes)")
    return size


def read_dataset(group, name: str, *, max_bytes: Optional[int], dtype=np.float64, what: Optional[str] = None,
                 filters: frozenset = frozenset(), dtypes: Optional[frozenset] = ENGINE_DTYPES) -> Optional[np.ndarray]:
    """The dataset at `name` as an array of `dtype`, checked before it is read; None if it
    does not exist."""
    ds = member(group, name, what)
    if ds is None:
        return None
    check_dataset(ds, what or name, max_bytes=max_bytes, filters=filters, dtypes=dtypes)
    return np.asarray(ds[()], dtype=dtype)


def read_scalar_attr(obj, name: str) -> Optional[float]:
    """A numeric scalar attribute, or None (missing, or not one number)."""
    try:
        if name not in obj.attrs:
            return None
        aid = obj.attrs.get_id(name)
        if aid.shape not in ((), (1,)) or aid.dtype not in ENGINE_DTYPES:
            return None
        return float(np.asarray(obj.attrs[name]).reshape(-1)[0])
    except (OSError, KeyError, TypeError, ValueError):
        return None


def walk(f, on_dataset: Callable[[str, object], None], on_group: Optional[Callable[[str, object], None]] = None) -> None:
    """Every object of the file, reached by hard links only (anything else is refused), each
    once (a group hard-linked into itself is not a loop)."""
    import h5py
    seen = {f.id}
    todo = [("", f)]
    visited = 0
    while todo:
        path, g = todo.pop()
        if on_group is not None:
            on_group(path or "/", g)
        for name in list(g.keys()):
            visited += 1
            if visited > MAX_OBJECTS:
                raise UntrustedFileError(f"more than {MAX_OBJECTS} objects")
            sub = f"{path}/{name}"
            obj = member(g, name, sub)
            if isinstance(obj, h5py.Dataset):
                on_dataset(sub, obj)
            elif isinstance(obj, h5py.Group):
                if obj.id in seen:
                    continue
                seen.add(obj.id)
                todo.append((sub, obj))
            else:
                raise UntrustedFileError(f"'{sub}' is a named datatype, which the engine never writes")


# ----------------------------------------------------------------------------- what a job can produce

# Bytes per particle of a snapshot: positions, velocities, angular velocities (3 x 8 each), radii.
SNAPSHOT_BYTES_PER_PARTICLE = 80
# A checkpoint: the particle state (at most 32 doubles and an id: ParticleState has 26) and
# its contacts with their history (a pair: two uint32 and 8 doubles, 72 B; a wall contact
# 69 B), for up to 32 pair and 8 wall contacts per particle (a dense monodisperse bed has
# 6 pairs per particle; polydisperse beds more).
CHECKPOINT_BYTES_PER_PARTICLE = 32 * 8 + 4 + 32 * 72 + 8 * 69
# A series row: up to 64 diagnostics (proto/diagnostics.json has 32), and the impact
# statistics of its window (2 kinds x (52 + 20) uint64 counts, and its time).
SERIES_ROW_BYTES = 64 * 8 + 2 * (52 + 20) * 8 + 8
# HDF5's own structures per object and per file, and the attributes (the job document).
FILE_OVERHEAD_BYTES = 1 << 20
SNAPSHOT_OVERHEAD_BYTES = 16 << 10
XDMF_BYTES_PER_SNAPSHOT = 2 << 10
# The documented margin (docs/security.md): twice the estimate, plus FILE_OVERHEAD_BYTES.
MARGIN = 2


@dataclass(frozen=True)
class OutputBounds:
    """What one job can write (issue 27, finding 5), from its particles, steps, diagnostics
    interval and snapshot interval (docs/engine.md: a row every diagnostics_every steps and
    at the first and the last; a snapshot every round(snapshot_interval / dt) steps and at
    the first and the last, also of a continuation's start)."""
    particles: int
    rows: int
    snapshots: int
    document_bytes: int

    @classmethod
    def of_job(cls, particles: int, steps: int, document: Optional[dict]) -> "OutputBounds":
        doc = document if isinstance(document, dict) else {}
        t = doc.get("time") if isinstance(doc.get("time"), dict) else {}
        out = doc.get("output") if isinstance(doc.get("output"), dict) else {}
        dt = _positive(t.get("dt"))
        duration = _positive(t.get("duration"))
        if dt and duration:
            steps = max(int(steps), int(math.ceil(duration / dt)))  # a continuation counts from t = 0
        steps = max(int(steps), 1)
        diag = out.get("diagnostics_every")
        diag = int(diag) if isinstance(diag, int) and not isinstance(diag, bool) and diag >= 1 else 1
        interval = _positive(out.get("snapshot_interval"))
        snap_every = max(1, round(interval / dt)) if interval and dt else (0 if dt else 1)
        return cls(particles=max(int(particles), 1), rows=steps // diag + 2,
                   snapshots=(steps // snap_every if snap_every else 0) + 2,
                   document_bytes=len(json.dumps(doc)))

    def _series_bytes(self) -> int:
        return self.rows * SERIES_ROW_BYTES

    def _snapshot_bytes(self) -> int:
        return self.particles * SNAPSHOT_BYTES_PER_PARTICLE + SNAPSHOT_OVERHEAD_BYTES

    def file_bytes(self, name: str) -> int:
        """The largest offer of `name` this job can make: MARGIN x the estimate, plus
        FILE_OVERHEAD_BYTES (and twice the job document, which files carry as an attribute)."""
        if ft.NAME_RE.match(name) and name.startswith("snapshots/"):
            estimate = self._snapshot_bytes()
        elif name == ft.CHECKPOINT_FILE:
            estimate = self.particles * CHECKPOINT_BYTES_PER_PARTICLE + self._series_bytes()
        elif name == "result.h5":
            estimate = self._series_bytes() + self.snapshots * self._snapshot_bytes()
        elif name == "result.xdmf":
            estimate = self.snapshots * XDMF_BYTES_PER_SNAPSHOT
        else:
            return 0  # no other file is a worker's to offer (input.h5, job.json are the service's)
        return MARGIN * estimate + FILE_OVERHEAD_BYTES + 2 * self.document_bytes


def _positive(x) -> Optional[float]:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0 else None


# The names a worker offers (engine/src/run_driver.cpp, on_file).
WORKER_FILES = re.compile(r"^(checkpoint\.h5|result\.h5|result\.xdmf|snapshots/step_[0-9]{12}\.h5)$")
_XDMF_DATA = re.compile(rb"Format=\"HDF\">([^<]*)</DataItem>")


def check_worker_file(path, name: str, bounds: OutputBounds) -> None:
    """A worker's file as it arrived, before it is renamed into DATA: UntrustedFileError
    saying what is wrong, or None. Reads shapes, links and layouts only, never data."""
    if not WORKER_FILES.match(name):
        raise UntrustedFileError(f"{name} is not a file a worker writes")
    size = os.path.getsize(path)
    if size > bounds.file_bytes(name):
        raise UntrustedFileError(f"{name} is {size} bytes, more than this job can produce "
                                 f"({bounds.file_bytes(name)})")
    if name == "result.xdmf":
        text = open(path, "rb").read()
        if not text.startswith(b"<?xml"):
            raise UntrustedFileError("result.xdmf is not XDMF")
        for ref in _XDMF_DATA.findall(text):
            if not ref.startswith(b"result.h5:/snapshots/"):
                raise UntrustedFileError(f"result.xdmf refers to {ref[:80]!r}, not to its own result.h5")
        return
    total = 0

    def on_dataset(sub: str, ds) -> None:
        nonlocal total
        total += check_dataset(ds, sub, max_bytes=size)
        first = ds.shape[0] if ds.shape else 0
        top = sub.split("/")[1]
        if top in ("series", "impacts") and first > bounds.rows:
            raise UntrustedFileError(f"'{sub}' has {first} rows; this job makes at most {bounds.rows}")
        if (top in ("snapshots", "particles") or name.startswith("snapshots/")) and first > bounds.particles:
            raise UntrustedFileError(f"'{sub}' has {first} particles; this job has {bounds.particles}")

    def on_group(sub: str, g) -> None:
        if sub == "/snapshots" and len(g) > bounds.snapshots:
            raise UntrustedFileError(f"'/snapshots' has {len(g)} snapshots; this job makes at most "
                                     f"{bounds.snapshots}")

    with open_file(path) as f:
        walk(f, on_dataset, on_group)
    if total > size:
        raise UntrustedFileError(f"{name}'s datasets hold {total} bytes, more than the file's {size}")
