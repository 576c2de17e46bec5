"""Files over the fabric (proto/keys.md, "Files over the fabric"): what a worker without
the service's DATA and the service exchange, so that a worker needs nothing but the
Zenoh router.

- A worker **offers** each file it writes (snapshots, intermediate checkpoints, then
  result.h5 and result.xdmf) with a put on `frazil/v1/jobs/{job}/files`:

      {"schema_version": 1, "job_id": "...", "engine_id": "...", "token": "...",
       "name": "checkpoint.h5", "size": 123456, "sha256": "<64 hex>", "seq": 7}

  The service **fetches** it from the worker's queryable `frazil/v1/engines/{engine}/files`
  with `?job=J;seq=N;offset=O;length=L`, one chunk at a time, at its own pace.
- A job handed to such a worker carries `"transfer": "fabric"` and `"files"` in its
  envelope (input.h5, and the checkpoint and snapshots a resumed job continues from),
  which the worker fetches from the service's queryable `frazil/v1/jobs/{job}/inputs`
  with `?engine_id=E;token=T;name=N;offset=O;length=L`.
- Every chunk reply is the chunk's SHA-256 (32 bytes) followed by the chunk; the whole
  file's SHA-256 is in the offer (or the envelope) and is checked before the file is
  renamed into place.
- A worker whose data dir holds the service's `data-id` (the same DATA, mounted) says so
  in its work requests (`data_id=...`), and then nothing is copied (`"transfer": "shared"`).

The C++ side is engine/worker/file_shelf.cpp (offers) and input_fetch.cpp (inputs).
"""
from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass

from . import keys

DATA_ID_FILE = "data-id"
CHUNK_BYTES = 1 << 20          # what the service asks for (the worker serves up to 4 MiB)
MAX_CHUNK_BYTES = 4 << 20
DIGEST_BYTES = 32
MAX_OFFER_BYTES = 2048

# The only names a file may have on the fabric, relative to its job folder.
NAME_RE = re.compile(r"^(job\.json|input\.h5|checkpoint\.h5|result\.h5|result\.xdmf|snapshots/step_[0-9]{12}\.h5)$")
SHA256_RE = re.compile(r"^[0-9a-f]{64}$")
# Two of those names, which the service places itself (proto/keys.md, "Job files"): a job's
# initial particles (an upload, a parent's state) and the engine's own resume format.
INPUT_FILE = "input.h5"
CHECKPOINT_FILE = "checkpoint.h5"
# The files a finished run must have delivered before the service counts it finished.
RESULT_FILES = ("result.h5", "result.xdmf")


def check_name(name: str) -> str:
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ValueError(f"{name!r} is not the name of a job's file (see proto/keys.md, files over the fabric)")
    return name


@dataclass(frozen=True)
class Offer:
    job_id: str
    engine_id: str
    token: str
    name: str
    size: int
    sha256: str
    seq: int


def encode_offer(o: Offer) -> bytes:
    return json.dumps({"schema_version": 1, "job_id": keys.check_id(o.job_id), "engine_id": keys.check_id(o.engine_id),
                       "token": o.token, "name": check_name(o.name), "size": int(o.size), "sha256": o.sha256,
                       "seq": int(o.seq)}).encode()


def decode_offer(data: bytes) -> Offer:
    """Raises ValueError for anything but a well-formed offer."""
    if len(data) > MAX_OFFER_BYTES:
        raise ValueError(f"offer of {len(data)} bytes (at most {MAX_OFFER_BYTES})")
    try:
        doc = json.loads(bytes(data).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"offer is not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("schema_version") != 1:
        raise ValueError("offer: want a JSON object with schema_version 1")
    want = {"schema_version", "job_id", "engine_id", "token", "name", "size", "sha256", "seq"}
    if set(doc) != want:
        raise ValueError(f"offer: fields {sorted(set(doc) ^ want)} unexpected or missing")
    for f in ("size", "seq"):
        if not isinstance(doc[f], int) or isinstance(doc[f], bool) or not 0 <= doc[f] < 2 ** 63:
            raise ValueError(f"offer: {f} must be a non-negative integer")
    if not isinstance(doc["token"], str) or len(doc["token"]) > 128:
        raise ValueError("offer: token must be a string of at most 128 bytes")
    if not isinstance(doc["sha256"], str) or not SHA256_RE.match(doc["sha256"]):
        raise ValueError("offer: sha256 must be 64 lower-case hex digits")
    return Offer(keys.check_id(doc["job_id"]), keys.check_id(doc["engine_id"]), doc["token"],
                 check_name(doc["name"]), doc["size"], doc["sha256"], doc["seq"])


def pack_chunk(body: bytes) -> bytes:
    return hashlib.sha256(body).digest() + bytes(body)


def unpack_chunk(payload: bytes, length: int) -> bytes:
    """The chunk of a reply, checked against its digest and the length asked for."""
    payload = bytes(payload)
    if len(payload) != DIGEST_BYTES + length:
        raise ValueError(f"chunk of {len(payload) - DIGEST_BYTES} bytes, asked for {length}")
    body = payload[DIGEST_BYTES:]
    if hashlib.sha256(body).digest() != payload[:DIGEST_BYTES]:
        raise ValueError("chunk does not match its SHA-256")
    return body


def offer_chunk_selector(o: Offer, offset: int, length: int) -> str:
    return f"{keys.engine_files(o.engine_id)}?job={o.job_id};seq={o.seq};offset={offset};length={length}"


def hash_file(path, h=None):
    """h (a new SHA-256 by default) updated with the file's bytes, read 1 MiB at a time."""
    h = hashlib.sha256() if h is None else h
    with open(path, "rb") as f:
        for b in iter(lambda: f.read(1 << 20), b""):
            h.update(b)
    return h


def sha256_file(path) -> str:
    return hash_file(path).hexdigest()
