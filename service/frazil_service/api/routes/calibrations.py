"""/v1/studies/{id}/trials and the calibration plots (issue 31), and the making of a
calibration study (POST /v1/studies with `calibrate`, answered by create_study in
studies.py): its spec checked against the base job (calibration_spec.py), its budget against
the quotas, then the study and its calibration row stored; the driver (calibration_driver.py)
asks Optuna for the trials and queues them."""
from __future__ import annotations

import time

from fastapi import APIRouter, HTTPException, Response
from fastapi.exceptions import RequestValidationError

from ... import calibration_report, calibration_spec, crud
from ... import queue as q
from ... import studies as st
from ...jobdoc import load_schema
from ...models import Calibration, Study
from ...schemas import CalibrationOut, SeriesFormat, StudyCreate
from ..admission import analyse_all_or_422, check_quota
from ..deps import CtxDep, CurrentUser, visible_study

router = APIRouter(prefix="/v1/studies", tags=["studies"])
PNG = {"content": {"image/png": {}}, "description": "PNG image"}


def _422(loc, msg: str) -> RequestValidationError:
    return RequestValidationError([{"type": "calibration", "loc": tuple(loc), "msg": msg, "input": None}])


def create_calibration(body: StudyCreate, user, ctx) -> tuple[Study, Calibration]:
    """Checks and stores a calibration study (nothing is queued here); 422 / 429 otherwise."""
    settings = ctx.settings
    if body.preset is not None or body.axes or body.size is not None:
        field = "preset" if body.preset is not None else ("axes" if body.axes else "size")
        raise _422(["body", field], "a calibration study takes a base job and `calibrate`, no preset, size or axes")
    spec_in = body.calibrate
    base = body.base or {}
    base_facts = analyse_all_or_422(ctx, user, [base], [("body", "base")])[0]
    try:
        spec = calibration_spec.check(spec_in, load_schema(str(settings.job_schema)), base_facts.full)
    except st.StudyError as e:
        raise _422(e.loc, e.msg) from None
    spec["priority"] = body.priority
    spec["rerun"] = body.rerun
    members = spec_in.trials + 1 + (2 * len(spec_in.parameters) if spec_in.sensitivity else 0)
    if members > settings.max_study_jobs:
        raise _422(["body", "calibrate", "trials"], f"{spec_in.trials} trials make {members} member jobs, more than "
                   f"max_study_jobs = {settings.max_study_jobs}")
    # The corners of the box, at the trials' size: the engine's own checks (time step,
    # overlaps) on the extremes before anything runs.
    corners = [calibration_spec.trial_document(base, base_facts.full, {p.field: getattr(p, side) for p in spec_in.parameters},
                                               spec_in.trial_patch) for side in ("low", "high")]
    trial_facts = analyse_all_or_422(ctx, user, corners, [("body", "calibrate", "parameters", side)
                                                          for side in ("low", "high")])
    study_id = q.new_study_id()
    name = (body.name or str(base.get("name", "calibration")))[:200]
    now = time.time()
    with ctx.db.write() as s:
        # The whole budget is charged against the quotas now, as if every trial were queued
        # at once (the calibrated run too); `parallel` of them count as queued jobs.
        check_quota(s, user, settings, [trial_facts[1]] * spec_in.trials + [base_facts],
                    jobs=min(spec_in.parallel, spec_in.trials) + 1)
        study = Study(id=study_id, owner_id=user.id, name=name, preset=None, size=None,
                      spec={"base": base, "calibrate": spec}, created_at=now, note="", shared_everyone=False)
        s.add(study)
        s.flush()
        cal = Calibration(study_id=study_id, state="running", spec=spec, base_full=base_facts.full, members=members,
                          calibrated_job_id=None, sensitivity_jobs=None, message="", updated_at=now)
        s.add(cal)
    if ctx.calibrations is not None:
        ctx.calibrations.wake()
    return study, cal


def _calibration(ctx, study_id: str, user):
    with ctx.db.read() as s:
        study = visible_study(s, study_id, user)
        cal = s.get(Calibration, study_id)
        if cal is None:
            raise HTTPException(404, f"study {study_id} is not a calibration study (it has no trials)")
        members = crud.study_members(s, study_id)
    return study, cal, calibration_report.report(ctx, cal, members)


@router.get("/{study_id}/trials", operation_id="get_calibration_trials", response_model=CalibrationOut,
            summary="A calibration study's trial table, best parameters and calibrated run",
            responses={200: {"content": {"text/csv": {}}}, 404: {"description": "No such study, or not a calibration"}})
def trials(study_id: str, user: CurrentUser, ctx: CtxDep, format: SeriesFormat = SeriesFormat.json):
    study, _, out = _calibration(ctx, study_id, user)
    if format == SeriesFormat.csv:
        return Response(calibration_report.trials_csv(out), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{study_id}-trials.csv"'})
    return out


@router.get("/{study_id}/plots/calibration/convergence.png", operation_id="get_calibration_convergence_plot",
            response_class=Response, responses={200: PNG}, summary="Loss against trial, with the best so far")
def convergence_plot(study_id: str, user: CurrentUser, ctx: CtxDep):
    study, _, out = _calibration(ctx, study_id, user)
    return Response(calibration_report.convergence_png(out, f"{study.name}: convergence"), media_type="image/png")


@router.get("/{study_id}/plots/calibration/targets.png", operation_id="get_calibration_targets_plot",
            response_class=Response, responses={200: PNG},
            summary="Each target of the calibrated run (else the best trial) against its measurement")
def targets_plot(study_id: str, user: CurrentUser, ctx: CtxDep):
    study, _, out = _calibration(ctx, study_id, user)
    return Response(calibration_report.targets_png(out, f"{study.name}: targets of the best run"),
                    media_type="image/png")
