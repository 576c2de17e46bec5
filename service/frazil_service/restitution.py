"""A job's restitution profiles and labels: the engine's (issue 30).

The engine is the only implementation of e(v0). Its validator reports each job's profiles
at admission ({"pair": {"model", "label", "speeds", "e"}, "wall": ...}, the wall only where
its model differs; jobdoc.py), stored in Job.restitution (migration 0007). The COR plots,
the study members' labels and the viewer (through announce/jobs/{id}/document) read them
from there; a job admitted before 0007 has none, and the engine is asked for them then.
"""
from __future__ import annotations

from .branch import filled_document
from .jobdoc import engine_restitution, wall_profile

__all__ = ["of_job", "wall_profile", "label_of"]


def of_job(settings, job) -> dict:
    """The job's profiles: as stored at admission, or (older jobs) the engine's now."""
    if isinstance(job.restitution, dict) and "pair" in job.restitution:
        return job.restitution
    return engine_restitution(filled_document(settings, job), settings.engine_command())


def label_of(profiles: dict, field: str) -> str:
    """The engine's label of the model a study axis sets: `restitution` or `wall.restitution`."""
    return (wall_profile(profiles) if field.startswith("wall.") else profiles["pair"])["label"]
