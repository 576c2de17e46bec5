"""A worker played by a holder of the engine certificate (issue 27, findings 2 to 5): it asks
the service for work like a real worker (its own engine id and secret, a liveliness
token), then offers files of its own making on the job's `files` key and serves them from
its queryable on engines/{id}/files, as frazil-engine serve does (engine/worker/
file_shelf.cpp). The files the tests make are HDF5 files written with h5py."""
from __future__ import annotations

import hashlib
import json
import pathlib
import secrets
import threading
import zlib
from typing import Optional

import h5py
import numpy as np
import zenoh

import fabric_testbed
from frazil_proto import codec, keys
from frazil_proto import file_transfer as ft
from svc_harness import wait_for


def session(cluster, role: str = "engine"):
    conf = fabric_testbed.client_config(role, cluster.service.endpoint, cluster.service.credentials())
    return zenoh.open(fabric_testbed.zenoh_config(conf))


class FakeWorker:
    def __init__(self, cluster, engine_id: str):
        self.engine_id = engine_id
        self.s = session(cluster)
        self.secret = secrets.token_hex(16)
        self.alive = self.s.liveliness().declare_token(keys.engine(engine_id))
        self.files: dict[int, bytes] = {}   # seq -> the bytes served for that offer
        self.served = 0                     # chunk requests answered
        self.seq = 0
        self.env: Optional[dict] = None
        self._lock = threading.Lock()
        self.q = self.s.declare_queryable(keys.engine_files(engine_id), self._serve)

    def _serve(self, query) -> None:
        p = query.parameters
        seq, offset, length = int(p.get("seq") or -1), int(p.get("offset") or 0), int(p.get("length") or 0)
        with self._lock:
            body = self.files.get(seq)
            self.served += 1
        if body is None:
            query.reply_err(b"no such offer")
        else:
            query.reply(query.key_expr, ft.pack_chunk(body[offset:offset + length]))

    def take_job(self, timeout: float = 30.0) -> dict:
        def ask():
            for r in self.s.get(keys.work_request_selector(self.engine_id, self.secret), timeout=5.0):
                if r.ok is not None and r.ok.payload.to_bytes():
                    self.env = json.loads(r.ok.payload.to_bytes())
                    return True
            return False
        assert wait_for(ask, timeout, 0.3), f"{self.engine_id} got no job"
        return self.env

    def status(self, state: str, progress: float = 0.5, message: str = "") -> None:
        e = self.env
        mac = codec.status_mac(e["control_token"], e["job_id"], state, progress, -1.0, message, self.engine_id,
                               e["token"]) if hasattr(codec, "status_mac") else b""
        kw = {"mac": mac} if mac else {}
        self.s.put(keys.job_status(e["job_id"]), codec.encode_status(e["job_id"], state, progress, -1.0, message,
                                                                       engine_id=self.engine_id, token=e["token"], **kw),
                   congestion_control=zenoh.CongestionControl.BLOCK)

    def offer(self, name: str, data: bytes, size: Optional[int] = None, sha256: Optional[str] = None,
              serve: Optional[bytes] = None) -> int:
        """Offers `name` (declared size and digest: those of data unless given) and serves
        `serve` (default data) for it."""
        self.seq += 1
        with self._lock:
            self.files[self.seq] = data if serve is None else serve
        o = ft.Offer(self.env["job_id"], self.engine_id, self.env["token"], name,
                     len(data) if size is None else size, sha256 or hashlib.sha256(data).hexdigest(), self.seq)
        self.s.put(keys.job_files(self.env["job_id"]), ft.encode_offer(o),
                   congestion_control=zenoh.CongestionControl.BLOCK)
        return self.seq

    def close(self) -> None:
        for x in (self.q, self.alive):
            try:
                x.undeclare()
            except Exception:  # noqa: BLE001
                pass
        self.s.close()


# ----------------------------------------------------------------------------- the files it offers

def engine_like_result(path: pathlib.Path, rows: int = 10, particles: int = 48) -> pathlib.Path:
    """A result.h5 laid out as the engine's (docs/engine.md), small and plausible."""
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "frazil-result"
        f.attrs["wall_seconds"] = 1.0
        g = f.create_group("series")
        g.create_dataset("time", data=np.linspace(0, 0.03, rows))
        g.create_dataset("step", data=np.arange(rows, dtype=float))
        g.create_dataset("kinetic_energy", data=np.full(rows, 7.0))
        s = f.create_group("snapshots/0")
        s.attrs["time"] = 0.0
        for n in ("positions", "velocities", "angular_velocities"):
            s.create_dataset(n, data=np.zeros((particles, 3)))
        s.create_dataset("radii", data=np.full(particles, 0.01))
    return path


def linked_result(path: pathlib.Path, victim_result: pathlib.Path) -> pathlib.Path:
    """Finding 2: /series and /snapshots are external links to another job's result.h5 (the
    relative name a worker would use, ../<job>/result.h5, and the absolute one)."""
    rel = f"../{victim_result.parent.name}/result.h5"
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "frazil-result"
        f["series"] = h5py.ExternalLink(rel, "/series")
        f["snapshots"] = h5py.ExternalLink(str(victim_result), "/snapshots")
    return path


def soft_linked_result(path: pathlib.Path) -> pathlib.Path:
    with h5py.File(path, "w") as f:
        f.create_dataset("data", data=np.arange(10.0))
        g = f.create_group("series")
        g["time"] = h5py.SoftLink("/data")
    return path


def gzip_bomb_result(path: pathlib.Path, chunks: int = 90, chunk_rows: int = 1 << 23) -> tuple[pathlib.Path, int]:
    """Finding 3: /series/time and /series/kinetic_energy each gzip-filtered twice over
    (deflate on deflate, as HDF5 allows), every chunk 64 MiB of zeros stored in a few
    hundred bytes: 11.8 GB from a file of well under 1.6 MB. Returns (path, decompressed
    bytes)."""
    raw = zlib.compress(zlib.compress(np.zeros(chunk_rows).tobytes(), 9), 9)
    rows = chunks * chunk_rows
    with h5py.File(path, "w") as f:
        g = f.create_group("series")
        for name in ("time", "kinetic_energy"):
            dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
            dcpl.set_chunk((chunk_rows,))
            dcpl.set_deflate(9)
            dcpl.set_deflate(9)
            space = h5py.h5s.create_simple((rows,), (rows,))
            dsid = h5py.h5d.create(g.id, name.encode(), h5py.h5t.IEEE_F64LE, space, dcpl=dcpl)
            for k in range(chunks):
                dsid.write_direct_chunk((k * chunk_rows,), raw)
            dsid.close()
    return path, 2 * rows * 8


def fill_bomb_result(path: pathlib.Path, rows: int = 10 ** 9) -> pathlib.Path:
    """A bomb without compression: a dataset of 8 GB that was never written reads as its
    fill value; the file is a few KB."""
    with h5py.File(path, "w") as f:
        g = f.create_group("series")
        g.create_dataset("time", shape=(rows,), dtype="<f8", chunks=(1 << 16,))
        g.create_dataset("kinetic_energy", shape=(rows,), dtype="<f8", chunks=(1 << 16,))
    return path


def rss_peak_kb(pid: int) -> int:
    """VmHWM of a process: its peak resident memory since it started."""
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise AssertionError("no VmHWM")
