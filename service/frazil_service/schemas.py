"""The REST API's models: defined once, in frazil_api (shipped by the client's distribution,
client/frazil_api), and re-exported here for the routes (issue 30: the client installs
without the service). What stays here is the service's own: the plot names, which come from
proto/diagnostics.json through frazil_proto, and a timestamp helper."""
from __future__ import annotations

import datetime as dt
import enum
import pathlib
from typing import Optional

from frazil_api import (  # noqa: F401 - re-exported for the routes
    MAX_PRIORITY, JobDocument, State, SeriesFormat, JobCreate, ContinueCreate, Lineage,
    JobPublic, RecordingState, JobDetail, Page, JobPage, Axis, StudyCreate, NewStudyMember, StudyMembersAdd,
    StudyMember, StudyPublic, StudyDetail, StudyPage, Preset, SummaryRow, StudySummary, SeriesOut,
    RecordPatch, Sharing, Provenance, ProvenanceSegment, MAX_TAGS, TAG_PATTERN,
    ImpactKindCounts, ImpactsOut, PackingOut, EngineOut, Me, Health, CalibrationOut,
)
from frazil_proto import diagnostics


# A plot for every series of result.h5 (proto/diagnostics.json) over time, and the
# restitution profile e(v0) of the job's model.
PlotName = enum.Enum("PlotName", {n: n for n in [*(k for k in diagnostics.series() if k != "time"), "cor_profile"]},
                     type=str, module=__name__)
CLASSIC_PLOTS = ("kinetic_energy", "mean_speed", "packing_fraction", "cor_profile")  # the paper's Figure 1 panels


def ts(value: Optional[float]) -> Optional[dt.datetime]:
    if value is None:
        return None
    return dt.datetime.fromtimestamp(value, dt.timezone.utc)

