"""Encode and decode the Frazil v1 wire messages (proto/v1/*.fbs).

Decoding is zero-copy: the numpy arrays are read-only views into the received buffer
(FlatBuffers ...AsNumpy), so a 3 MB frame costs no copy; keep the buffer alive while you
use them (the arrays hold a reference, so this is automatic) and .copy() to mutate.

Encoding follows the canonical build order of proto/README.md, the same order as the C++
encoders in engine/transport/include/frazil/wire.hpp, so both produce identical bytes for
identical content (tests/proto/test_wire_examples.py and the C++ wire test check it).
"""
from __future__ import annotations

import hashlib
import hmac
import struct
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Optional, Union

import flatbuffers
import numpy as np

from .v1 import ControlCommand as _cc
from .v1 import EngineAnnouncement as _ea
from .v1 import ImpactCounts as _ic
from .v1 import JobControl as _jc
from .v1 import JobState as _js
from .v1 import JobStatus as _st
from .v1 import NamedValue as _nv
from .v1 import ParticleFrame as _pf
from .v1 import Statistics as _stats

SCHEMA_VERSION = 1

FRAME_ID = b"FZFR"
STATS_ID = b"FZST"
STATUS_ID = b"FZJS"
ENGINE_ID = b"FZEA"
CONTROL_ID = b"FZCT"

JobState = _js.JobState
ControlCommand = _cc.ControlCommand

# The job states are defined once, by the JobState enum of common.fbs (generated into
# v1/JobState.py and the engine's headers); their JSON names (job API, service database,
# examples) are the enum names in lower case, in enum order.
JOB_STATE_NAMES = {value: name.lower() for name, value in sorted(
    ((k, v) for k, v in vars(JobState).items() if not k.startswith("_") and isinstance(v, int)),
    key=lambda kv: kv[1])}
JOB_STATES = tuple(JOB_STATE_NAMES.values())
CONTROL_COMMAND_NAMES = {
    ControlCommand.None_: "none",
    ControlCommand.Cancel: "cancel",
    ControlCommand.SendRadii: "send_radii",
}

Buffer = Union[bytes, bytearray, memoryview]


class WireError(ValueError):
    """A buffer is not a valid v1 message of the expected type."""


# ----------------------------------------------------------------------------- messages

@dataclass
class Frame:
    job_id: str
    step: int
    time: float
    ids: np.ndarray                          # (N,) uint32
    positions: np.ndarray                    # (N, 3) float32
    velocities: np.ndarray                   # (N, 3) float32
    radii: Optional[np.ndarray] = None       # (N,) float32, first frame / on request only
    angular_velocities: Optional[np.ndarray] = None  # (N, 3) float32
    engine_id: str = ""                      # the sender and its assignment's token (keys.md)
    token: str = ""

    @property
    def count(self) -> int:
        return int(self.ids.shape[0])


@dataclass
class Stats:
    job_id: str
    step: int
    time: float
    # Insertion order is the engine's order; names are unique by convention.
    values: dict = field(default_factory=dict)
    engine_id: str = ""
    token: str = ""
    # Impact statistics of the window ending here (proto/impacts.json): None, or
    # {"pair_speed": (52,) uint64, "pair_restitution": (20,), "wall_speed", "wall_restitution"}.
    impacts: Optional[dict] = None
    mac: bytes = b""                         # stats_mac of the fields (proto/keys.md, "Message MACs")


@dataclass
class Status:
    job_id: str
    state: int = JobState.Queued
    progress: float = 0.0
    eta_s: float = -1.0                      # -1 = unknown
    message: str = ""
    engine_id: str = ""
    token: str = ""
    mac: bytes = b""                         # status_mac of the fields (proto/keys.md, "Message MACs")

    @property
    def state_name(self) -> str:
        return JOB_STATE_NAMES[self.state]


@dataclass
class Announcement:
    engine_id: str
    version: str
    threads: int
    host: str
    commit: str = ""            # the engine's git commit ("" from engines built before it)


@dataclass
class Control:
    job_id: str
    command: int
    reason: str = ""
    token: str = ""                          # the job's control token (a Cancel needs it)


# ----------------------------------------------------------------------------- helpers

def _check(buf: Buffer, ident: bytes, what: str) -> bytes:
    data = bytes(buf) if not isinstance(buf, (bytes, bytearray)) else buf
    if len(data) < 8 or not flatbuffers.util.BufferHasIdentifier(data, 0, ident):
        raise WireError(f"not a {what} buffer (want file identifier {ident.decode()})")
    return data


def _check_version(version: int, what: str) -> None:
    if version != SCHEMA_VERSION:
        raise WireError(f"{what}: schema_version {version}, this reader speaks {SCHEMA_VERSION}")


def _str(value: Optional[bytes]) -> str:
    return value.decode("utf-8") if value is not None else ""


def _opt_str(b: flatbuffers.Builder, value: str):
    # engine_id and token (added in v1) are written only when non-empty, so a message
    # without them keeps the bytes it had before they existed (proto/README.md).
    return b.CreateString(value) if value else None


def _vec3(flat: np.ndarray, n: int, what: str) -> np.ndarray:
    if flat.shape[0] != 3 * n:
        raise WireError(f"{what}: {flat.shape[0]} floats for {n} particles (want 3N)")
    return flat.reshape(n, 3)  # a view, still zero-copy


def _f32(a, n_expected: Optional[int] = None, what: str = "") -> np.ndarray:
    # '<f4' contiguous 1-D: what CreateNumpyVector writes verbatim.
    out = np.ascontiguousarray(a, dtype="<f4").reshape(-1)
    if n_expected is not None and out.shape[0] != n_expected:
        raise ValueError(f"{what}: {out.shape[0]} values, want {n_expected}")
    return out


# ----------------------------------------------------------------------------- frames

def encode_frame(job_id: str, step: int, time: float, ids, positions, velocities,
                 radii=None, angular_velocities=None, builder: Optional[flatbuffers.Builder] = None,
                 engine_id: str = "", token: str = "") -> bytes:
    ids = np.ascontiguousarray(ids, dtype="<u4").reshape(-1)
    n = ids.shape[0]
    pos = _f32(positions, 3 * n, "positions")
    vel = _f32(velocities, 3 * n, "velocities")
    rad = None if radii is None else _f32(radii, n, "radii")
    ang = None if angular_velocities is None else _f32(angular_velocities, 3 * n, "angular_velocities")

    b = builder or flatbuffers.Builder(64 + 4 * (n * 11))
    # Canonical order: children in field order, then the table's fields in field order.
    job = b.CreateString(job_id)
    ids_off = b.CreateNumpyVector(ids)
    rad_off = b.CreateNumpyVector(rad) if rad is not None else None
    pos_off = b.CreateNumpyVector(pos)
    vel_off = b.CreateNumpyVector(vel)
    ang_off = b.CreateNumpyVector(ang) if ang is not None else None
    eid_off, tok_off = _opt_str(b, engine_id), _opt_str(b, token)
    _pf.Start(b)
    _pf.AddSchemaVersion(b, SCHEMA_VERSION)
    _pf.AddJobId(b, job)
    _pf.AddStep(b, int(step))
    _pf.AddTime(b, float(time))
    _pf.AddIds(b, ids_off)
    if rad_off is not None:
        _pf.AddRadii(b, rad_off)
    _pf.AddPositions(b, pos_off)
    _pf.AddVelocities(b, vel_off)
    if ang_off is not None:
        _pf.AddAngularVelocities(b, ang_off)
    if eid_off is not None:
        _pf.AddEngineId(b, eid_off)
    if tok_off is not None:
        _pf.AddToken(b, tok_off)
    b.Finish(_pf.End(b), file_identifier=FRAME_ID)
    return bytes(b.Output())


def decode_frame(buf: Buffer) -> Frame:
    data = _check(buf, FRAME_ID, "ParticleFrame")
    t = _pf.ParticleFrame.GetRootAs(data, 0)
    _check_version(t.SchemaVersion(), "ParticleFrame")
    ids = t.IdsAsNumpy() if not t.IdsIsNone() else np.zeros(0, np.uint32)
    n = ids.shape[0]
    empty3 = np.zeros(0, np.float32)
    pos = t.PositionsAsNumpy() if not t.PositionsIsNone() else empty3
    vel = t.VelocitiesAsNumpy() if not t.VelocitiesIsNone() else empty3
    radii = None
    if not t.RadiiIsNone():
        radii = t.RadiiAsNumpy()
        if radii.shape[0] != n:
            raise WireError(f"ParticleFrame: {radii.shape[0]} radii for {n} particles")
    ang = None
    if not t.AngularVelocitiesIsNone():
        ang = _vec3(t.AngularVelocitiesAsNumpy(), n, "angular_velocities")
    return Frame(job_id=_str(t.JobId()), step=t.Step(), time=t.Time(), ids=ids,
                 positions=_vec3(pos, n, "positions"), velocities=_vec3(vel, n, "velocities"),
                 radii=radii, angular_velocities=ang, engine_id=_str(t.EngineId()), token=_str(t.Token()))


# ----------------------------------------------------------------------------- statistics

# Statistics.impacts: the ImpactCounts fields in field order (proto/v1/stats.fbs).
IMPACT_FIELDS = ("pair_speed", "pair_restitution", "wall_speed", "wall_restitution")
_IMPACT_ADD = (_ic.AddPairSpeed, _ic.AddPairRestitution, _ic.AddWallSpeed, _ic.AddWallRestitution)


def _impact_columns() -> dict:
    from . import impacts
    return {f: impacts.columns(f.split("_", 1)[1]) for f in IMPACT_FIELDS}


def encode_stats(job_id: str, step: int, time: float,
                 values: Union[Mapping[str, float], Iterable[tuple]], engine_id: str = "", token: str = "",
                 impacts: Optional[Mapping] = None, mac: bytes = b"") -> bytes:
    items = list(values.items()) if isinstance(values, Mapping) else list(values)
    counts = None
    if impacts is not None:
        want = _impact_columns()
        counts = []
        for name in IMPACT_FIELDS:
            a = np.ascontiguousarray(impacts[name], dtype="<u8").reshape(-1)
            if a.shape[0] != want[name]:
                raise ValueError(f"impacts.{name}: {a.shape[0]} counts, want {want[name]}")
            counts.append(a)
    b = flatbuffers.Builder(128 + 48 * len(items) + (1200 if counts else 0))
    job = b.CreateString(job_id)
    # Each element: its name string, then its table; then the vector of their offsets.
    offs = []
    for name, value in items:
        name_off = b.CreateString(name)
        _nv.Start(b)
        _nv.AddName(b, name_off)
        _nv.AddValue(b, float(value))
        offs.append(_nv.End(b))
    _stats.StartValuesVector(b, len(offs))
    for off in reversed(offs):
        b.PrependUOffsetTRelative(off)
    values_off = b.EndVector()
    eid_off, tok_off = _opt_str(b, engine_id), _opt_str(b, token)
    imp_off = None
    if counts is not None:
        # The nested table (the last field): its vectors in field order, then the table.
        vec_offs = [b.CreateNumpyVector(a) for a in counts]
        _ic.Start(b)
        for add, off in zip(_IMPACT_ADD, vec_offs):
            add(b, off)
        imp_off = _ic.End(b)
    mac_off = b.CreateByteVector(bytes(mac)) if mac else None
    _stats.Start(b)
    _stats.AddSchemaVersion(b, SCHEMA_VERSION)
    _stats.AddJobId(b, job)
    _stats.AddStep(b, int(step))
    _stats.AddTime(b, float(time))
    _stats.AddValues(b, values_off)
    if eid_off is not None:
        _stats.AddEngineId(b, eid_off)
    if tok_off is not None:
        _stats.AddToken(b, tok_off)
    if imp_off is not None:
        _stats.AddImpacts(b, imp_off)
    if mac_off is not None:
        _stats.AddMac(b, mac_off)
    b.Finish(_stats.End(b), file_identifier=STATS_ID)
    return bytes(b.Output())


def decode_stats(buf: Buffer) -> Stats:
    data = _check(buf, STATS_ID, "Statistics")
    t = _stats.Statistics.GetRootAs(data, 0)
    _check_version(t.SchemaVersion(), "Statistics")
    values = {}
    for i in range(t.ValuesLength()):
        v = t.Values(i)
        values[_str(v.Name())] = v.Value()
    impacts = None
    im = t.Impacts()
    if im is not None:
        want = _impact_columns()
        impacts = {}
        for name in IMPACT_FIELDS:
            camel = "".join(p.title() for p in name.split("_"))
            a = (np.zeros(0, np.uint64) if getattr(im, f"{camel}IsNone")()
                 else getattr(im, f"{camel}AsNumpy")())
            if a.shape[0] != want[name]:
                raise WireError(f"Statistics.impacts.{name}: {a.shape[0]} counts, want {want[name]}")
            impacts[name] = a
    return Stats(job_id=_str(t.JobId()), step=t.Step(), time=t.Time(), values=values,
                 engine_id=_str(t.EngineId()), token=_str(t.Token()), impacts=impacts,
                 mac=b"" if t.MacIsNone() else t.MacAsNumpy().tobytes())


# ----------------------------------------------------------------------------- job status

def encode_status(job_id: str, state: int, progress: float = 0.0, eta_s: float = -1.0,
                  message: str = "", engine_id: str = "", token: str = "", mac: bytes = b"") -> bytes:
    if isinstance(state, str):
        state = job_state_from_name(state)
    b = flatbuffers.Builder(128 + len(message))
    job = b.CreateString(job_id)
    msg = b.CreateString(message)
    eid_off, tok_off = _opt_str(b, engine_id), _opt_str(b, token)
    mac_off = b.CreateByteVector(bytes(mac)) if mac else None
    _st.Start(b)
    _st.AddSchemaVersion(b, SCHEMA_VERSION)
    _st.AddJobId(b, job)
    _st.AddState(b, int(state))
    _st.AddProgress(b, float(progress))
    _st.AddEtaS(b, float(eta_s))
    _st.AddMessage(b, msg)
    if eid_off is not None:
        _st.AddEngineId(b, eid_off)
    if tok_off is not None:
        _st.AddToken(b, tok_off)
    if mac_off is not None:
        _st.AddMac(b, mac_off)
    b.Finish(_st.End(b), file_identifier=STATUS_ID)
    return bytes(b.Output())


def decode_status(buf: Buffer) -> Status:
    data = _check(buf, STATUS_ID, "JobStatus")
    t = _st.JobStatus.GetRootAs(data, 0)
    _check_version(t.SchemaVersion(), "JobStatus")
    state = t.State()
    if state not in JOB_STATE_NAMES:
        raise WireError(f"JobStatus: unknown state {state}")
    return Status(job_id=_str(t.JobId()), state=state, progress=t.Progress(), eta_s=t.EtaS(),
                  message=_str(t.Message()), engine_id=_str(t.EngineId()), token=_str(t.Token()),
                  mac=b"" if t.MacIsNone() else t.MacAsNumpy().tobytes())


# ----------------------------------------------------------------------------- message MACs

# Issue 27, finding 10: the assignment token travels in every status, statistic and frame,
# so every viewer (the recorder role) reads it; a token a viewer can read cannot
# authenticate a status. A status and a statistic also carry `mac`, an HMAC-SHA256 of their
# fields under a key derived from the assignment's control token, which only the service
# and the assigned engine hold (it is in the work reply only). The input is a fixed byte
# layout of the decoded fields (proto/keys.md, "Message MACs"), the same as
# engine/worker/message_mac.cpp: strings as u32 length + UTF-8, numbers little-endian.
MAC_KEY_LABEL = b"frazil/v1/message-mac"
MAC_SIZE = 32


def message_mac_key(control_token: str) -> bytes:
    """The MAC key of an assignment: HMAC-SHA256(control_token, "frazil/v1/message-mac")."""
    return hmac.new(control_token.encode(), MAC_KEY_LABEL, hashlib.sha256).digest()


def _mac_str(value: str) -> bytes:
    raw = value.encode("utf-8")
    return struct.pack("<I", len(raw)) + raw


def status_mac_input(job_id: str, state: int, progress: float, eta_s: float, message: str,
                     engine_id: str, token: str) -> bytes:
    if isinstance(state, str):
        state = job_state_from_name(state)
    return (STATUS_ID + _mac_str(job_id) + _mac_str(engine_id) + _mac_str(token)
            + struct.pack("<bdd", int(state), float(progress), float(eta_s)) + _mac_str(message))


def stats_mac_input(job_id: str, step: int, time: float, values: Union[Mapping[str, float], Iterable[tuple]],
                    engine_id: str, token: str, impacts: Optional[Mapping] = None) -> bytes:
    items = list(values.items()) if isinstance(values, Mapping) else list(values)
    parts = [STATS_ID, _mac_str(job_id), _mac_str(engine_id), _mac_str(token),
             struct.pack("<Qd", int(step), float(time)), struct.pack("<I", len(items))]
    for name, value in items:
        parts += [_mac_str(name), struct.pack("<d", float(value))]
    if impacts is None:
        parts.append(b"\x00")
    else:
        parts.append(b"\x01")
        for name in IMPACT_FIELDS:
            a = np.ascontiguousarray(impacts[name], dtype="<u8").reshape(-1)
            parts += [struct.pack("<I", a.shape[0]), a.tobytes()]
    return b"".join(parts)


def mac_of(key: bytes, data: bytes) -> bytes:
    return hmac.new(key, data, hashlib.sha256).digest()


def status_mac(control_token: str, job_id: str, state, progress: float, eta_s: float, message: str,
               engine_id: str, token: str) -> bytes:
    """The `mac` of a status (what an engine sends; tests that play an engine use it)."""
    return mac_of(message_mac_key(control_token),
                  status_mac_input(job_id, state, progress, eta_s, message, engine_id, token))


def stats_mac(control_token: str, job_id: str, step: int, time: float, values, engine_id: str, token: str,
              impacts: Optional[Mapping] = None) -> bytes:
    return mac_of(message_mac_key(control_token),
                  stats_mac_input(job_id, step, time, values, engine_id, token, impacts))


def status_authentic(st: Status, control_token: str) -> bool:
    """Whether st.mac is the status MAC of st's fields under this assignment's control token."""
    if not control_token or len(st.mac) != MAC_SIZE:
        return False
    want = status_mac(control_token, st.job_id, st.state, st.progress, st.eta_s, st.message, st.engine_id, st.token)
    return hmac.compare_digest(want, st.mac)


def stats_authentic(st: Stats, control_token: str) -> bool:
    if not control_token or len(st.mac) != MAC_SIZE:
        return False
    want = stats_mac(control_token, st.job_id, st.step, st.time, st.values, st.engine_id, st.token, st.impacts)
    return hmac.compare_digest(want, st.mac)


def job_state_from_name(name: str) -> int:
    for value, n in JOB_STATE_NAMES.items():
        if n == name:
            return value
    raise ValueError(f"unknown job state {name!r}")


# ----------------------------------------------------------------------------- engine announcement

def encode_announcement(engine_id: str, version: str, threads: int, host: str, commit: str = "") -> bytes:
    b = flatbuffers.Builder(128)
    eid = b.CreateString(engine_id)
    ver = b.CreateString(version)
    hst = b.CreateString(host)
    cmt = b.CreateString(commit) if commit else None
    _ea.Start(b)
    _ea.AddSchemaVersion(b, SCHEMA_VERSION)
    _ea.AddEngineId(b, eid)
    _ea.AddVersion(b, ver)
    _ea.AddThreads(b, int(threads))
    _ea.AddHost(b, hst)
    if cmt is not None:
        _ea.AddCommit(b, cmt)
    b.Finish(_ea.End(b), file_identifier=ENGINE_ID)
    return bytes(b.Output())


def decode_announcement(buf: Buffer) -> Announcement:
    data = _check(buf, ENGINE_ID, "EngineAnnouncement")
    t = _ea.EngineAnnouncement.GetRootAs(data, 0)
    _check_version(t.SchemaVersion(), "EngineAnnouncement")
    return Announcement(engine_id=_str(t.EngineId()), version=_str(t.Version()),
                        threads=t.Threads(), host=_str(t.Host()), commit=_str(t.Commit()))


# ----------------------------------------------------------------------------- job control

def encode_control(job_id: str, command: int, reason: str = "", token: str = "") -> bytes:
    if isinstance(command, str):
        command = control_command_from_name(command)
    b = flatbuffers.Builder(96 + len(reason))
    job = b.CreateString(job_id)
    rsn = b.CreateString(reason)
    tok_off = _opt_str(b, token)
    _jc.Start(b)
    _jc.AddSchemaVersion(b, SCHEMA_VERSION)
    _jc.AddJobId(b, job)
    _jc.AddCommand(b, int(command))
    _jc.AddReason(b, rsn)
    if tok_off is not None:
        _jc.AddToken(b, tok_off)
    b.Finish(_jc.End(b), file_identifier=CONTROL_ID)
    return bytes(b.Output())


def decode_control(buf: Buffer) -> Control:
    data = _check(buf, CONTROL_ID, "JobControl")
    t = _jc.JobControl.GetRootAs(data, 0)
    _check_version(t.SchemaVersion(), "JobControl")
    return Control(job_id=_str(t.JobId()), command=t.Command(), reason=_str(t.Reason()), token=_str(t.Token()))


def control_command_from_name(name: str) -> int:
    for value, n in CONTROL_COMMAND_NAMES.items():
        if n == name:
            return value
    raise ValueError(f"unknown control command {name!r}")


# ----------------------------------------------------------------------------- dispatch

_DECODERS = {
    FRAME_ID: decode_frame,
    STATS_ID: decode_stats,
    STATUS_ID: decode_status,
    ENGINE_ID: decode_announcement,
    CONTROL_ID: decode_control,
}


def identifier(buf: Buffer) -> bytes:
    """The 4-byte file identifier of a buffer (bytes 4..8)."""
    return bytes(buf[4:8])


def decode(buf: Buffer):
    """Decodes any v1 message by its file identifier."""
    fn = _DECODERS.get(identifier(buf))
    if fn is None:
        raise WireError(f"unknown file identifier {identifier(buf)!r}")
    return fn(buf)
