"""What one running service holds: its settings, database, authenticator, metrics, the
Zenoh dispatcher and the recorder process. create_app (app.py) makes one per application
and keeps it at `app.state.ctx`; routes get it (or a part of it) through the typed
dependencies of api/deps.py, never from app.state directly."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Optional

from .auth import Authenticator
from .db import Database
from .dispatch import Dispatcher
from .metrics import Metrics
from .settings import Settings


@dataclass
class Context:
    settings: Settings
    db: Database
    auth: Authenticator
    metrics: Metrics
    dispatcher: Optional[Dispatcher] = None
    recorder: Optional[Any] = None           # app.RecorderSupervisor (the recorder, restarted when it exits)
    engine_stops: Optional[Any] = None       # job_files.EngineStops (what DELETE waits for)
    calibrations: Optional[Any] = None       # calibration_driver.CalibrationDriver (asks, tells, prunes)
    started: float = field(default_factory=time.time)
