"""What a calibration study shows (issue 31): its trial table, best parameters, calibrated
run's targets against their measurements, sensitivity table and worker time, read from its
row, Optuna's journal (calibration_journal.py) and the member jobs; and its two plots, the
convergence (loss against trial, best so far) and the targets of the best run against
their measurements."""
from __future__ import annotations

import io
import math
from typing import Optional

import numpy as np
from matplotlib.figure import Figure
from optuna.trial import TrialState

from frazil_api import CalibrationOut, CalibrationTrial, SensitivityRow

from . import calibration_journal, calibration_loss, plots
from . import queue as q
from .calibration_driver import ACTIVE, job_loss, run_seconds
from .models import Calibration, Job
from .results import NoResult

STATE_NAMES = {TrialState.RUNNING: "running", TrialState.WAITING: "running", TrialState.COMPLETE: "complete",
               TrialState.PRUNED: "pruned", TrialState.FAIL: "fail"}


def links(study_id: str) -> dict[str, str]:
    base = f"/v1/studies/{study_id}"
    return {"trials": f"{base}/trials", "trials_csv": f"{base}/trials?format=csv",
            "convergence_plot": f"{base}/plots/calibration/convergence.png",
            "targets_plot": f"{base}/plots/calibration/targets.png"}


def frozen_trials(db, study_id: str) -> list:
    storage = calibration_journal.storage(db, study_id)
    try:
        oid = storage.get_study_id_from_name(study_id)
    except KeyError:
        return []  # the driver has not opened it yet
    return storage.get_all_trials(oid, deepcopy=False)


def trial_rows(trials, member_ids: dict[int, str]) -> list[CalibrationTrial]:
    out = []
    for t in trials:
        state = STATE_NAMES.get(t.state, str(t.state).lower())
        loss = t.value if t.state == TrialState.COMPLETE else None
        if t.state == TrialState.PRUNED and t.intermediate_values:
            loss = t.intermediate_values[max(t.intermediate_values)]
        out.append(CalibrationTrial(number=t.number, state=state, params=dict(t.params),
                                    loss=loss if loss is None or math.isfinite(loss) else None,
                                    job_id=member_ids.get(t.number), step=t.user_attrs.get("pruned_step"),
                                    message=t.user_attrs.get("message", "")))
    return out


def best_of(trials):
    done = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None]
    return min(done, key=lambda t: (t.value, t.number)) if done else None


def _sensitivity(settings, cal: Calibration, by_id: dict[str, Job], best_values: list[dict]) -> list[SensitivityRow]:
    rows = []
    runs = {(x["field"], x["side"]): x for x in cal.sensitivity_jobs or []}
    for p in cal.spec["parameters"]:
        minus, plus = runs.get((p["field"], -1)), runs.get((p["field"], 1))
        if minus is None or plus is None:
            continue
        vals = {}
        for side, run in (("minus", minus), ("plus", plus)):
            job = by_id.get(run["job_id"])
            if job is None or job.state != q.FINISHED:
                continue
            try:
                vals[side] = job_loss(settings, cal.spec, cal.base_full, job)[1]
            except (calibration_loss.LossError, NoResult):
                continue
        for k, t in enumerate(cal.spec["targets"]):
            def scalar(values):
                if values is None:
                    return None
                v = values[k]["simulated"]
                if isinstance(v, list):  # a curve: its root mean square over the points
                    arr = np.array([x for x in v if x is not None], float)
                    return float(np.sqrt(np.mean(arr ** 2))) if arr.size else None
                return v
            vm, vp = scalar(vals.get("minus")), scalar(vals.get("plus"))
            vb = scalar(best_values) if best_values else None
            spp = None
            if "minus" in vals and "plus" in vals:
                spp = _sigmas_per_step(t, vals["minus"][k], vals["plus"][k])
            rows.append(SensitivityRow(parameter=p["field"], target=t["name"], step=(plus["value"] - minus["value"]) / 2,
                                       value_minus=vm, value_best=vb, value_plus=vp, sigmas_per_step=spp))
    return rows


def _sigmas_per_step(target: dict, minus: dict, plus: dict) -> Optional[float]:
    """How many of the target's sigmas one step moves it: (plus - minus) / (2 sigma); a
    curve: the root mean square of that over its points (log space: of the logarithms)."""
    log = target.get("space") == "log"
    a, b = minus.get("simulated"), plus.get("simulated")
    if a is None or b is None:
        return None
    a = np.atleast_1d(np.array(a, dtype=float))
    b = np.atleast_1d(np.array(b, dtype=float))
    if log:
        a, b = np.log(np.maximum(a, calibration_loss.TINY)), np.log(np.maximum(b, calibration_loss.TINY))
    d = (b - a) / (2.0 * float(target["sigma"]))
    return float(np.sqrt(np.nanmean(d ** 2))) if a.size > 1 else float(d[0])


def report(ctx, cal: Calibration, members: list[Job]) -> CalibrationOut:
    settings = ctx.settings
    n = int(cal.spec["trials"])
    by_index = {j.study_index: j for j in members}
    by_id = {j.id: j for j in members}
    trials = frozen_trials(ctx.db, cal.study_id)
    rows = trial_rows(trials, {i: j.id for i, j in by_index.items() if i is not None and i < n})
    best = best_of(trials)
    worker = {"complete": 0.0, "pruned": 0.0, "fail": 0.0, "running": 0.0, "calibrated": 0.0}
    for r in rows:
        job = by_id.get(r.job_id) if r.job_id else None
        if job is not None:
            worker[r.state] = worker.get(r.state, 0.0) + run_seconds(job)
    calibrated = []
    main = by_id.get(cal.calibrated_job_id) if cal.calibrated_job_id else None
    if main is not None:
        worker["calibrated"] = run_seconds(main)
    source = main if main is not None and main.state == q.FINISHED else (
        by_index.get(best.number) if best is not None else None)
    values = None
    if source is not None and source.state == q.FINISHED:
        try:
            values = job_loss(settings, cal.spec, cal.base_full, source)[1]
            calibrated = values
        except (calibration_loss.LossError, NoResult):
            values = None
    sens = _sensitivity(settings, cal, by_id, values) if cal.sensitivity_jobs else []
    ended = sum(1 for r in rows if r.state != "running")
    return CalibrationOut(
        state=cal.state, message=cal.message or "", trials_planned=n, trials_done=ended,
        trials_pruned=sum(1 for r in rows if r.state == "pruned"),
        trials_failed=sum(1 for r in rows if r.state == "fail"),
        best_params=dict(best.params) if best is not None else None,
        best_loss=best.value if best is not None else None, best_trial=best.number if best is not None else None,
        calibrated_job_id=cal.calibrated_job_id, calibrated=calibrated, trials=rows, sensitivity=sens,
        worker_seconds={k: round(v, 3) for k, v in worker.items()}, links=links(cal.study_id))


def progress(cal: Calibration, out: CalibrationOut) -> float:
    """The study's progress: trials ended over the budget, the calibrated run the last tenth."""
    if cal.state not in ACTIVE:
        return 1.0
    return min(0.9 * out.trials_done / max(out.trials_planned, 1), 0.99)


# ----------------------------------------------------------------------------- plots

def convergence_png(out: CalibrationOut, title: str) -> bytes:
    with plots._lock:
        return _convergence(out, title)


def _convergence(out: CalibrationOut, title: str) -> bytes:
    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    best, xs_best, ys_best = math.inf, [], []
    marks = {"complete": ("o", "C0", "trial"), "pruned": ("x", "C3", "pruned (loss so far)"),
             "fail": ("s", "0.6", "failed")}
    seen = set()
    for r in out.trials:
        if r.loss is None or r.state not in marks:
            continue
        m, c, lab = marks[r.state]
        ax.plot([r.number], [max(r.loss, 1e-12)], m, color=c, label=None if r.state in seen else lab)
        seen.add(r.state)
        if r.state == "complete":
            best = min(best, r.loss)
            xs_best.append(r.number)
            ys_best.append(max(best, 1e-12))
    if xs_best:
        ax.step(xs_best, ys_best, where="post", color="k", lw=1.2, label="best so far")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("loss  sum w r^2")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    if seen or xs_best:
        ax.legend(fontsize=8)
    return plots._png(fig)


def targets_png(out: CalibrationOut, title: str) -> bytes:
    with plots._lock:
        return _targets(out, title)


def _targets(out: CalibrationOut, title: str) -> bytes:
    vals = out.calibrated
    n = max(len(vals), 1)
    fig = Figure(figsize=(4.2 * n, 3.8), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)
    for ax, v in zip(axes[0], vals):
        if v.kind == "curve":
            t = np.array(v.time, float)
            m = np.array(v.measured, float)
            s = np.array([np.nan if x is None else x for x in v.simulated], float)
            ax.plot(t, m, "o", ms=3, color="k", label="measured")
            ax.plot(t, s, "-", color="C0", label="best run")
            ax.set_xlabel("time (s)")
        else:
            ax.errorbar([0], [v.measured], yerr=[v.sigma], fmt="o", color="k", capsize=4, label="measured +- sigma")
            if v.simulated is not None:
                ax.plot([0], [v.simulated], "D", color="C0", label="best run")
            ax.set_xticks([])
        r2 = "" if v.residual_squared is None else f"  r^2 = {v.residual_squared:.3g}"
        ax.set_title(f"{v.name}{r2}", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    if not vals:
        axes[0][0].text(0.5, 0.5, "no finished run yet", ha="center", va="center", transform=axes[0][0].transAxes)
    fig.suptitle(title, fontsize=10)
    return plots._png(fig)


def trials_csv(out: CalibrationOut) -> str:
    fields = [p for p in (out.trials[0].params if out.trials else {})]
    buf = io.StringIO()
    buf.write(",".join(["number", "state", *fields, "loss", "job_id", "step"]) + "\n")
    for r in out.trials:
        cells = [str(r.number), r.state, *(f"{r.params.get(f, '')}" for f in fields),
                 "" if r.loss is None else repr(r.loss), r.job_id or "", "" if r.step is None else str(r.step)]
        buf.write(",".join(cells) + "\n")
    return buf.getvalue()
