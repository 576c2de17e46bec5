"""/v1/jobs/{id}/impacts and /v1/jobs/{id}/plots/impacts.png: a job's impact statistics per
contact at first touch (proto/impacts.json) as JSON and as a plot. From result.h5 once the
run finished, else from the record of the statistics stream (impacts.py); 404 while
neither holds any. Included before the jobs router (api/main.py), whose
/plots/{name}.png would otherwise take impacts.png for a series name."""
from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response

from frazil_proto import impacts as impact_bins

from ... import plots
from ...impacts import ImpactSource, impact_source
from ...models import Job
from ...plot_cache import cached_png
from ...results import RESULT, NoResult
from ...schemas import ImpactKindCounts, ImpactsOut
from ...settings import Settings
from ..deps import CurrentUser, SessionDep, SettingsDep, visible_job

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

PNG = {"content": {"image/png": {}}, "description": "PNG image"}
NOT_YET = {404: {"description": "No such job, or no impact statistics for it yet"}}


def _source(job: Job, settings: Settings) -> ImpactSource:
    src = impact_source(settings.job_dir(job.id))
    if src is None:
        raise HTTPException(404, f"no impact statistics yet for job {job.id} (state {job.state})")
    return src


def _read(src: ImpactSource, job: Job) -> impact_bins.Impacts:
    try:
        return src.read()
    except NoResult as e:
        raise HTTPException(404, f"no impact statistics for job {job.id}: {e}") from None


def _kind(data: impact_bins.Impacts, kind: str) -> ImpactKindCounts:
    speed = data.counts(kind, "speed")
    return ImpactKindCounts(speed=speed.tolist(), restitution=data.counts(kind, "restitution").tolist(),
                            total=speed.sum(axis=1).tolist())


@router.get("/{job_id}/impacts", operation_id="get_job_impacts", response_model=ImpactsOut, responses=NOT_YET,
            summary="Impact statistics per contact at first touch: |v_n| and e histograms per diagnostics window "
                    "(result.h5 /impacts; before it exists: the statistics stream so far)")
def get_impacts(job_id: str, user: CurrentUser, s: SessionDep, settings: SettingsDep):
    job = visible_job(s, job_id, user)
    src = _source(job, settings)
    data = _read(src, job)
    d = impact_bins.definition()
    return ImpactsOut(
        job_id=job_id, source=src.kind, window=d["window"], speed_unit=d["speed"]["unit"],
        speed_edges=impact_bins.speed_edges().tolist(), speed_labels=impact_bins.speed_labels(),
        restitution_edges=impact_bins.restitution_edges().tolist(),
        restitution_labels=impact_bins.restitution_labels(),
        windows=data.windows, time=data.time.tolist(), pair=_kind(data, "pair"), wall=_kind(data, "wall"))


@router.get("/{job_id}/plots/impacts.png", operation_id="get_job_impacts_plot", response_class=Response,
            responses={200: PNG, **NOT_YET},
            summary="Impact-speed and e distributions at first touch, pair and wall, early / middle / late in the run")
def get_impacts_plot(job_id: str, user: CurrentUser, s: SessionDep, settings: SettingsDep):
    job = visible_job(s, job_id, user)
    label = job.label or job.name
    src = _source(job, settings)
    # Cached beside the series plots once it comes from result.h5 (the stream's still grows);
    # no series is named "impacts" (proto/diagnostics.json), so the name is free.
    cache = settings.job_dir(job_id) / "plots" / "impacts.png" if src.kind == RESULT else None

    def render() -> bytes:
        return plots.impacts_plot(_read(src, job), title=f"{job_id} ({label}): impacts at first touch")

    return Response(cached_png(cache, src.mtime() if cache else None, render), media_type="image/png")
