"""A job's folder in the service's DATA (DATA/jobs/{id}/, proto/keys.md "Job files"):
placing its input file at submission, and removing the folder with the job."""
from __future__ import annotations

import contextlib
import shutil
from typing import Iterator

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
