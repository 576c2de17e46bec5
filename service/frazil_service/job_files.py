"""A job's folder in the service's DATA (DATA/jobs/{id}/, proto/keys.md "Job files"):
placing its input file at submission, and removing the folder with the job, once the
job's engine has stopped writing it (EngineStops)."""
from __future__ import annotations

import contextlib
import hmac
import shutil
import threading
import time
from collections import OrderedDict
from typing import Callable, Iterator

from frazil_proto import codec, keys
from frazil_proto import file_transfer as ft

from .errors import FieldError
from .jobdoc import JobFacts
from .packings import place_input
from .settings import Settings


@contextlib.contextmanager
def placed_inputs(settings: Settings, jobs: list[tuple[str, JobFacts]]) -> Iterator[None]:
    """Puts each job's staged input at DATA/jobs/{id}/input.h5 (and a continuation's start
    at DATA/jobs/{id}/checkpoint.h5) before its row is committed (a worker may take it at
    once), and takes the folders away again if the commit fails."""
    placed = []
    try:
        for job_id, facts in jobs:
            if facts.input_file is not None or facts.checkpoint_file is not None:
                placed.append(job_id)
            try:
                if facts.input_file is not None:
                    place_input(settings, job_id, facts.input_file)
                if facts.checkpoint_file is not None:
                    place_input(settings, job_id, facts.checkpoint_file, ft.CHECKPOINT_FILE)
            except FileNotFoundError:
                # Deleted between the check and now: the parent job or the packing.
                raise FieldError(409, "the job or packing this job starts from was deleted meanwhile; "
                                      "nothing was submitted") from None
        yield
    except BaseException:
        for job_id in placed:
            delete_job_files(settings, job_id)
        raise


def delete_job_files(settings: Settings, job_id: str) -> None:
    d = settings.job_dir(job_id)
    if d.is_dir():
        shutil.rmtree(d, ignore_errors=True)


# ----------------------------------------------------------------------------- deleting a running job

# How long DELETE waits for a running job's engine to stop (it stops after the current step
# and writes a checkpoint first: well under this for the jobs a worker can hold).
STOP_WAIT_S = 20.0
_STOP_MEMORY_S = 600.0            # how long an engine's last word about a job is kept
_MAX_STOPS = 4096


class EngineStops:
    """The last status of each assignment that ended on its engine (Cancelled, Failed,
    Finished, or Queued when interrupted), as the engine said it on `jobs/*/status`.

    Issue 27, finding 14: deleting a running job removed its folder while the worker was
    still writing it, so the worker's last checkpoint re-created the folder (particles owned
    by no job), or the recorder died. DELETE now cancels first and removes the folder only
    once the engine said it stopped. A stop counts only with the assignment's engine id and
    token (which an engine certificate cannot read: the same binding as the dispatcher's,
    docs/security.md), so nobody else can hurry a deletion along. The dispatcher ignores
    these statuses (the job has ended in the database); this subscriber only remembers them."""

    def __init__(self, session):
        self._cv = threading.Condition()
        self._said: "OrderedDict[str, tuple[str, str, float]]" = OrderedDict()  # job -> (engine, token, at)
        self._sub = None
        if session is not None:
            self._sub = session.declare_subscriber(keys.job_wildcard("status"), self._on_status)

    def _on_status(self, sample) -> None:
        try:
            job_id, topic = keys.parse_job_key(str(sample.key_expr))
            st = codec.decode_status(sample.payload.to_bytes())
        except Exception:  # noqa: BLE001  (the dispatcher counts bad messages; never raise in Zenoh's thread)
            return
        if topic != "status" or st.job_id != job_id or st.state == codec.JobState.Running or not st.token:
            return
        self.said_stopped(job_id, st.engine_id, st.token)

    def said_stopped(self, job_id: str, engine_id: str, token: str) -> None:
        now = time.monotonic()
        with self._cv:
            self._said[job_id] = (engine_id, token, now)
            self._said.move_to_end(job_id)
            while self._said and (len(self._said) > _MAX_STOPS
                                  or now - next(iter(self._said.values()))[2] > _STOP_MEMORY_S):
                self._said.popitem(last=False)
            self._cv.notify_all()

    def _stopped(self, job_id: str, engine_id: str, token: str) -> bool:
        said = self._said.get(job_id)
        return said is not None and said[0] == engine_id and hmac.compare_digest(said[1].encode(), token.encode())

    def wait(self, job_id: str, engine_id: str, token: str, timeout: float,
             engine_alive: Callable[[str], bool]) -> bool:
        """Whether the engine (engine_id, token) stopped job_id, or is gone (its liveliness
        token lost: it can write nothing more), within `timeout` seconds."""
        end = time.monotonic() + timeout
        with self._cv:
            while True:
                if self._stopped(job_id, engine_id, token) or not engine_alive(engine_id):
                    return True
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(min(left, 0.2))

    def close(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:  # noqa: BLE001  the session may be closing
                pass
            self._sub = None
