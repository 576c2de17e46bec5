"""Configuration: environment variables FRAZIL_*, or keyword arguments in tests.

Every setting has a default that needs no set-up on a laptop: SQLite under ./frazil-data,
Zenoh listening on tls/127.0.0.1:7447 (mutual TLS with credentials the service makes under
DATA/fabric on first start; docs/security.md), authentication on only once a user exists.
"""
from __future__ import annotations

import os
import pathlib
from typing import Literal, Optional

from frazil_api import job_schema_path
from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict
from typing_extensions import Annotated

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]


def _physical_memory_bytes() -> int:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 16 << 30


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FRAZIL_", extra="ignore")

    # --- storage
    data_dir: pathlib.Path = Field(default=pathlib.Path("frazil-data"),
                                   description="Data dir shared with the engine workers: frazil.db, jobs/{id}/.")
    database_url: Optional[str] = Field(default=None, description="SQLAlchemy URL; default sqlite:///DATA/frazil.db. "
                                        "PostgreSQL: postgresql+psycopg://user:pass@host/db")

    # --- HTTP
    host: str = "127.0.0.1"
    port: int = 8000
    max_request_bytes: int = Field(default=1 << 20, description="Largest accepted request body (413 above).")

    # --- auth: auto = open (local admin) while no user with a token exists
    auth: Literal["auto", "on", "off"] = "auto"

    # --- Zenoh
    zenoh: bool = Field(default=True, description="Open the Zenoh session (off: REST only, nothing is dispatched).")
    # TLS only: the fabric is closed (mutual TLS + access control by role, docs/security.md).
    zenoh_listen: Annotated[list[str], NoDecode] = Field(default_factory=lambda: ["tls/127.0.0.1:7447"])
    zenoh_connect: Annotated[list[str], NoDecode] = Field(default_factory=list,
                                                          description="Router endpoints; when set, the service "
                                                          "connects to them instead of listening.")
    zenoh_mode: Literal["peer", "client"] = "peer"
    zenoh_config: Optional[pathlib.Path] = Field(default=None, description="A full Zenoh JSON5 config; overrides the above "
                                                 "(then its TLS and access control are the admin's).")
    fabric_hosts: Annotated[list[str], NoDecode] = Field(default_factory=list,
                                                         description="Host names and addresses clients use to reach "
                                                         "the listening peer (the certificates' subjectAltName); default "
                                                         "localhost, 127.0.0.1 and this host's name.")

    # --- dispatch
    max_attempts: int = Field(default=3, ge=1, description="Engine losses a job survives before it fails.")
    reattach_grace_s: float = Field(default=15.0, ge=0,
                                    description="After start-up, how long a running job's engine may take to "
                                    "reappear before the job is re-queued.")
    lost_grace_s: float = Field(default=1.0, ge=0,
                                description="After an engine's token vanishes, how long a last status may take to "
                                "arrive before its running job is re-queued as lost.")
    stats_flush_s: float = Field(default=0.5, gt=0, description="Progress and statistics are written at most this often.")
    transfer_rate: float = Field(default=0, ge=0, description="Bytes/s at most that the service fetches from workers "
                                 "without DATA (0: no limit beyond one chunk in flight at background priority).")

    # --- recording (viewer package)
    record: bool = True
    record_command: str = "frazil-record"

    # --- live streams (issue 28): recording follow, study recording, events
    max_streams_per_user: int = Field(default=8, ge=1,
                                      description="Follow and event streams one user may hold open at once, all "
                                      "together (429 above).")
    stream_idle_s: float = Field(default=600.0, gt=0,
                                 description="A stream with nothing new for this long ends (heartbeats do not count).")
    stream_send_timeout_s: float = Field(default=30.0, gt=0,
                                         description="A reader that does not take a chunk within this long is cut off.")

    # --- quotas (non-admin users) and limits
    max_queued_jobs: int = Field(default=1000, ge=1, description="Queued + running jobs per user.")
    max_particle_steps: float = Field(default=2e11, gt=0,
                                      description="Charged particle-steps summed over a user's queued + running jobs: "
                                      "steps x (particles + cell_step_weight x the neighbour-search grid's cells).")
    # Issue 27, finding 13: a step's time follows the dense cell grid too (4 particles in
    # a 300 m domain cost thousands of times more per particle-step). Measured 2026-12-24
    # (AMD EPYC, one thread): 3.7e-11 s per cell-step against 4.1e-9 s per particle-step
    # of a bed in flight (the cheapest), so a cell-step is charged 0.01 particle-step.
    cell_step_weight: float = Field(default=0.01, ge=0, description="Particle-steps charged per cell-step.")
    max_job_wall_s: float = Field(default=3 * 86400.0, gt=0,
                                  description="Wall time one run of a job may take on a worker; the service cancels "
                                  "a job running longer (issue 27, finding 13).")
    max_output_bytes: float = Field(default=float(64 << 30), gt=0,
                                    description="Expected output bytes (snapshots, checkpoints, series) summed over "
                                    "a user's jobs that still have files (issue 27, finding 12).")
    max_study_jobs: int = Field(default=500, ge=1)
    max_priority: int = 10
    worker_memory_bytes: int = Field(default_factory=_physical_memory_bytes,
                                     description="Memory of one worker machine: jobs needing more than 80% are rejected.")

    # The job schema as frazil_api ships it (package data: proto/job.schema.json itself in a
    # checkout), so an installed service validates against the schema outside a checkout too.
    job_schema: pathlib.Path = Field(default_factory=job_schema_path)
    engine_bin: Optional[pathlib.Path] = Field(default=None, description="frazil-engine, whose `validate` makes every "
                                               "check of a job beyond the schema; default: on PATH, else build/bin.")

    # --- uploaded packings (POST /v1/packings)
    max_upload_bytes: int = Field(default=256 << 20, description="Largest packing upload (413 above).")
    max_packing_particles: int = Field(default=10_000_000, ge=1, description="Most particles in one packing.")
    # Issue 27, finding 11: a 1.9 KB upload declaring 2 M particles was kept as 112 MB.
    max_packing_expansion: float = Field(default=16.0, ge=1,
                                         description="The packing kept may be at most this many times the upload's "
                                         "bytes (float32 doubles, compression gains the rest).")
    max_packing_bytes: float = Field(default=float(4 << 30), gt=0,
                                     description="Bytes of the packings one user keeps, all together.")

    @field_validator("zenoh_listen", "zenoh_connect", "fabric_hosts", mode="before")
    @classmethod
    def _split(cls, v):
        if isinstance(v, str):
            v = v.strip()
            if v.startswith("["):
                import json
                return json.loads(v)
            return [e.strip() for e in v.split(",") if e.strip()]
        return v

    @property
    def db_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'frazil.db').resolve()}"

    def engine_command(self) -> str:
        if self.engine_bin is not None:
            return str(self.engine_bin)
        import shutil
        return shutil.which("frazil-engine") or str(REPO_ROOT / "build" / "bin" / "frazil-engine")

    @property
    def packings_dir(self) -> pathlib.Path:
        return self.data_dir / "packings"

    @property
    def jobs_dir(self) -> pathlib.Path:
        return self.data_dir / "jobs"

    def job_dir(self, job_id: str) -> pathlib.Path:
        return self.jobs_dir / job_id

    @property
    def fabric_dir(self) -> pathlib.Path:
        """The fabric's CA and role certificates (0700; docs/security.md)."""
        return self.data_dir / "fabric"

    def zenoh_endpoints(self) -> list[str]:
        return list(self.zenoh_connect) or list(self.zenoh_listen)
