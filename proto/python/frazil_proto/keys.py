"""Key expressions of the Frazil v1 wire contract; the grammar is proto/keys.md.

The C++ twin is engine/transport/include/frazil/keys.hpp; keep both in step with keys.md.
"""
from __future__ import annotations

import re

PREFIX = "frazil/v1"

# One Zenoh chunk, no wildcards or verbatim markers: ids end up inside key expressions,
# so '*', '$', '/', '?', '#' would change what a key matches.
ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")

# Every key below frazil/v1/jobs/{id}/ that carries a message; latest_frame is a queryable.
# `files` carries a worker's file offers and `inputs` is the service's queryable of a job's
# input files (proto/keys.md, "Files over the fabric").
JOB_TOPICS = ("frames", "stats", "status", "control", "latest_frame", "files", "inputs")

_JOB_KEY_RE = re.compile(r"^frazil/v1/jobs/([^/]+)/([^/]+)$")
_ENGINE_KEY_RE = re.compile(r"^frazil/v1/engines/([^/]+)(/jobs|/files)?$")


def check_id(value: str) -> str:
    """Returns value if it is a valid job or engine id, else raises ValueError."""
    if not isinstance(value, str) or not ID_RE.match(value):
        raise ValueError(f"invalid frazil id {value!r}: want {ID_RE.pattern}")
    return value


def job(job_id: str, topic: str) -> str:
    if topic not in JOB_TOPICS:
        raise ValueError(f"unknown job topic {topic!r}: one of {JOB_TOPICS}")
    return f"{PREFIX}/jobs/{check_id(job_id)}/{topic}"


def job_frames(job_id: str) -> str:
    return job(job_id, "frames")


def job_stats(job_id: str) -> str:
    return job(job_id, "stats")


def job_status(job_id: str) -> str:
    return job(job_id, "status")


def job_control(job_id: str) -> str:
    return job(job_id, "control")


def job_latest_frame(job_id: str) -> str:
    return job(job_id, "latest_frame")


def job_files(job_id: str) -> str:
    return job(job_id, "files")


def job_inputs(job_id: str) -> str:
    return job(job_id, "inputs")


def job_wildcard(topic: str) -> str:
    """Subscribe to one topic of every job, e.g. the service watching all statuses."""
    if topic not in JOB_TOPICS:
        raise ValueError(f"unknown job topic {topic!r}: one of {JOB_TOPICS}")
    return f"{PREFIX}/jobs/*/{topic}"


def engine(engine_id: str) -> str:
    return f"{PREFIX}/engines/{check_id(engine_id)}"


def engine_jobs(engine_id: str) -> str:
    return f"{engine(engine_id)}/jobs"


def engine_files(engine_id: str) -> str:
    """The worker's queryable of the files it offered (proto/keys.md, "Files over the fabric")."""
    return f"{engine(engine_id)}/files"


ENGINES_WILDCARD = f"{PREFIX}/engines/*"
WORK_REQUEST = f"{PREFIX}/work/request"


def work_request_selector(engine_id: str, secret: str = "", data_id: str = "") -> str:
    """The selector a worker queries to ask for a job (reply: job envelope JSON or empty).
    `secret` (random per worker process) lets the service tell that worker from a peer
    asking under its id; `data_id` is the content of DIR/data-id when the worker's data dir
    has one, so the service sees a shared DATA (proto/keys.md)."""
    sel = f"{WORK_REQUEST}?engine_id={check_id(engine_id)}"
    if secret:
        sel += f";secret={check_id(secret)}"
    if data_id:
        sel += f";data_id={check_id(data_id)}"
    return sel


ANNOUNCE_JOBS = f"{PREFIX}/announce/jobs"
ANNOUNCE_WILDCARD = f"{ANNOUNCE_JOBS}/*"
_ANNOUNCE_KEY_RE = re.compile(r"^frazil/v1/announce/jobs/([^/]+)$")
ANNOUNCE_SUB_TOPICS = ("document", "snapshots")
_ANNOUNCE_SUB_RE = re.compile(r"^frazil/v1/announce/jobs/([^/]+)/(document|snapshots)$")


def announce(job_id: str) -> str:
    """The service's queryable that vouches for a job (reply: frazil_proto.announce JSON)."""
    return f"{ANNOUNCE_JOBS}/{check_id(job_id)}"


def announce_document(job_id: str) -> str:
    """The service's queryable of a job's filled document (issue 28: a recorder off the
    server reads no job.json): reply `{"job_id", "document"}` JSON."""
    return f"{announce(job_id)}/document"


def announce_snapshots(job_id: str) -> str:
    """The service's queryable of a finished job's snapshots (issue 28: a recording is filled
    in from result.h5 before it is final): no parameter, the listing JSON; `?step=N`, that
    snapshot as a v1 Frame."""
    return f"{announce(job_id)}/snapshots"


def announce_snapshot_selector(job_id: str, step: int) -> str:
    return f"{announce_snapshots(job_id)}?step={int(step)}"


def parse_announce_sub_key(key: str) -> tuple[str, str]:
    """'frazil/v1/announce/jobs/J/document' -> ('J', 'document'); likewise 'snapshots';
    raises ValueError otherwise."""
    m = _ANNOUNCE_SUB_RE.match(str(key))
    if not m:
        raise ValueError(f"not a frazil v1 announce document or snapshots key: {key!r}")
    return check_id(m.group(1)), m.group(2)


def parse_announce_key(key: str) -> str:
    m = _ANNOUNCE_KEY_RE.match(str(key))
    if not m:
        raise ValueError(f"not a frazil v1 announce key: {key!r}")
    return check_id(m.group(1))


def parse_job_key(key: str) -> tuple[str, str]:
    """'frazil/v1/jobs/J/frames' -> ('J', 'frames'); raises ValueError otherwise."""
    m = _JOB_KEY_RE.match(str(key))
    if not m or m.group(2) not in JOB_TOPICS:
        raise ValueError(f"not a frazil v1 job key: {key!r}")
    return check_id(m.group(1)), m.group(2)


def parse_engine_key(key: str) -> str:
    """'frazil/v1/engines/E' (or .../E/jobs) -> 'E'; raises ValueError otherwise."""
    m = _ENGINE_KEY_RE.match(str(key))
    if not m:
        raise ValueError(f"not a frazil v1 engine key: {key!r}")
    return check_id(m.group(1))


# What each sender of a put key uses, from proto/keys.md's "QoS" column (a test reads
# that table, and engine/transport/include/frazil/keys.hpp's twin, back against this one):
# (congestion control, Zenoh priority 1..7, express). A put with
# Zenoh's defaults (drop, priority 5) can be dropped when the link's queue stays full for
# a millisecond, which a loaded machine does: a lost job envelope or Cancel is a lost
# instruction that nobody retries.
PUT_QOS = {
    "frazil/v1/jobs/{job}/frames": ("drop", 5, False),
    "frazil/v1/jobs/{job}/stats": ("block", 5, False),
    "frazil/v1/jobs/{job}/status": ("block", 4, True),
    "frazil/v1/jobs/{job}/control": ("block", 2, True),
    "frazil/v1/jobs/{job}/files": ("block", 5, False),
    "frazil/v1/engines/{engine}": ("block", 5, False),
    "frazil/v1/engines/{engine}/jobs": ("block", 4, True),
}


def put_qos(key: str) -> dict:
    """Keyword arguments for zenoh's `Session.put` or `declare_publisher` on `key` (a
    concrete key such as `job_control(id)`), as proto/keys.md gives them."""
    import zenoh  # here, so the key grammar itself needs no Zenoh

    job, engine = _JOB_KEY_RE.match(key), _ENGINE_KEY_RE.match(key)
    template = (f"{PREFIX}/jobs/{{job}}/{job.group(2)}" if job else
                f"{PREFIX}/engines/{{engine}}{engine.group(2) or ''}" if engine else None)
    if template not in PUT_QOS:
        raise ValueError(f"{key!r} is not a put key of proto/keys.md (one of {sorted(PUT_QOS)})")
    congestion, priority, express = PUT_QOS[template]
    levels = ("REAL_TIME", "INTERACTIVE_HIGH", "INTERACTIVE_LOW", "DATA_HIGH", "DATA", "DATA_LOW", "BACKGROUND")
    return {"congestion_control": zenoh.CongestionControl.BLOCK if congestion == "block" else zenoh.CongestionControl.DROP,
            "priority": getattr(zenoh.Priority, levels[priority - 1]), "express": express}
