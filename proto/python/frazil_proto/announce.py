"""A job announced by the service: the reply of its queryable `frazil/v1/announce/jobs/{id}`.

Viewers and recorders (Python) record a job only once the service has vouched for it, and
take the particle count from here, not from the messages, to bound the particle ids they
accept: a frame is display data from an engine, and an id of 2^32-1 would otherwise make a
reader size its per-particle arrays for four billion particles. The engine (C++) neither
sends nor reads this, so it is JSON, not a FlatBuffers message.

    {"job_id": "job-3f9a2c01bb7e", "particles": 8000, "state": "running"}
"""
from __future__ import annotations

import json
from dataclasses import dataclass

from . import keys

MAX_PARTICLES = 2 ** 31 - 1     # the engine's own limit (job.schema.json counts fit an int32)
MAX_BYTES = 1024
MAX_TOKEN_BYTES = 128           # as the envelope's token (proto/keys.md)


@dataclass(frozen=True)
class Announcement:
    job_id: str
    particles: int
    state: str
    engine_id: str = ""
    token: str = ""


def encode(a: Announcement) -> bytes:
    doc = {"job_id": keys.check_id(a.job_id), "particles": int(a.particles), "state": str(a.state)}
    if a.engine_id or a.token:
        doc["engine_id"], doc["token"] = str(a.engine_id), str(a.token)
    return json.dumps(doc).encode()


def decode(data: bytes) -> Announcement:
    """Raises ValueError for anything but a well-formed announcement."""
    if len(data) > MAX_BYTES:
        raise ValueError(f"announcement of {len(data)} bytes (at most {MAX_BYTES})")
    try:
        doc = json.loads(bytes(data).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"announcement is not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ValueError("announcement is not an object")
    job_id, particles, state = doc.get("job_id"), doc.get("particles"), doc.get("state")
    if not isinstance(particles, int) or isinstance(particles, bool) or not 0 <= particles <= MAX_PARTICLES:
        raise ValueError(f"announcement: particles {particles!r} not in [0, {MAX_PARTICLES}]")
    if not isinstance(state, str):
        raise ValueError(f"announcement: state {state!r} is not a string")
    engine_id, token = doc.get("engine_id", ""), doc.get("token", "")
    for name, value in (("engine_id", engine_id), ("token", token)):
        if not isinstance(value, str) or len(value.encode()) > MAX_TOKEN_BYTES:
            raise ValueError(f"announcement: {name} {value!r} is not a string of at most {MAX_TOKEN_BYTES} bytes")
    return Announcement(keys.check_id(job_id), particles, state, engine_id, token)
