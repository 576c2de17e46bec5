"""What one running service holds: its settings, database, authenticator, metrics, the
Zenoh dispatcher and the recorder process. create_app (app.py) makes one per application
and keeps it at `app.state.ctx`; routes get it (or a part of it) through the typed
dependencies of api/deps.py, never from app.state directly."""
from __future__ import annotations

import subprocess
import time
from dataclasses import dataclass, field
from typing import Optional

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
    recorder: Optional[subprocess.Popen] = None
    started: float = field(default_factory=time.time)
