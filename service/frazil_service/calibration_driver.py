"""The calibration driver (issue 31): one thread of the service that runs every calibration
study with Optuna's ask-and-tell interface, its trials being ordinary member jobs.

Each pass, for each calibration that is not over (models.Calibration):
- every trial Optuna holds as running is looked at through its job (member index = trial
  number): finished -> told its loss (calibration_loss.evaluate on the job's series);
  failed -> told failed; cancelled by the pruner -> told pruned; cancelled otherwise (the
  user) -> told failed. A running one reports its intermediate loss at the latest engine
  step of the statistics stream, and the pruner may stop it: its job is cancelled ("pruned:
  ..."), a cancellation the study records, not a failure;
- while fewer than `parallel` trials run and the budget is not spent, Optuna is asked for
  parameters and a member job is queued with them (study_members.insert: fair share, twins,
  any worker);
- once every trial has ended: the best parameters run once more at the base job's own size
  (the calibrated job; a twin of the best trial when the trials ran at that size, so it
  costs nothing) and, if asked, one run either side of the best point per parameter (the
  sensitivity table); when those end, the calibration is finished.

The optimiser's state is Optuna's journal in the service's database (calibration_journal.py),
and every decision above is read back from it and from the job rows, so a restarted service
resumes a calibration where it was: finished trials are never repeated, running ones go on
as the jobs they are. The samplers are made again after a restart with their seed moved on
by the trials already drawn, so that they do not draw the same numbers twice.
"""
from __future__ import annotations

import logging
import math
import threading
import time
import warnings
from typing import Optional

import optuna
from optuna.distributions import FloatDistribution
from optuna.trial import Trial, TrialState
from sqlalchemy import select

from . import calibration_journal, calibration_loss, calibration_spec, study_members
from . import queue as q
from . import studies as st
from .auth import Principal
from .impacts import impact_source
from .models import Calibration, Job, Study, User
from .results import NoResult, series_source

log = logging.getLogger("frazil.calibration")
warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)

POLL_S = 0.5
RUNNING, FINISHING, FINISHED, FAILED, CANCELLED = "running", "finishing", "finished", "failed", "cancelled"
ACTIVE = (RUNNING, FINISHING)
PRUNED_MESSAGE = "pruned by the calibration"


def startup_trials(spec: dict) -> int:
    """The trials before the sampler models the loss: a third of the budget, 4 to 10."""
    return min(int(spec.get("startup_trials") or min(10, max(4, int(spec["trials"]) // 3))), int(spec["trials"]))


def startup_point(spec: dict, k: int) -> dict[str, float]:
    """Startup trial k of a Latin hypercube over the box (log scales in log space), from the
    seed: each parameter's range cut into n0 strata, one point in each. Spread evenly, it
    finds a narrow minimum more often than n0 independent draws (docs/calibration.md,
    "Samplers", has the measurement)."""
    import numpy as np
    n0 = startup_trials(spec)
    rng = np.random.default_rng(int(spec.get("seed", 0)))
    out = {}
    for p in spec["parameters"]:
        u = (rng.permutation(n0) + rng.random(n0)) / n0
        lo, hi = float(p["low"]), float(p["high"])
        if p.get("scale") == "log":
            out[p["field"]] = float(math.exp(math.log(lo) + u[k] * (math.log(hi) - math.log(lo))))
        else:
            out[p["field"]] = float(lo + u[k] * (hi - lo))
    return out


def make_sampler(spec: dict, drawn: int) -> optuna.samplers.BaseSampler:
    seed = int(spec.get("seed", 0)) + drawn
    n0 = startup_trials(spec)
    kind = spec.get("sampler", "tpe")
    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(n_startup_trials=n0, seed=seed,
                                            independent_sampler=optuna.samplers.RandomSampler(seed=seed))
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(n_startup_trials=n0, seed=seed, multivariate=True, constant_liar=True)


def make_pruner(spec: dict) -> optuna.pruners.BasePruner:
    if spec.get("pruner", "median") == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=0)
    return optuna.pruners.NopPruner()


def distributions(spec: dict) -> dict[str, FloatDistribution]:
    return {p["field"]: FloatDistribution(float(p["low"]), float(p["high"]), log=p.get("scale") == "log")
            for p in spec["parameters"]}


def params_label(params: dict[str, float]) -> str:
    return ", ".join(f"{k.rsplit('.', 1)[-1]} {v:.4g}" for k, v in params.items())


def run_seconds(job: Job) -> float:
    """The worker time a member took (its wall seconds, else started -> ended); none for a
    member that took a twin's results (twins.py: never dispatched, attempt 0)."""
    if not job.attempt:
        return 0.0
    if job.wall_seconds:
        return float(job.wall_seconds)
    if job.started_at and job.finished_at and job.state != q.FINISHED:
        return max(0.0, float(job.finished_at) - float(job.started_at))
    return 0.0


def run_data(settings, job: Job):
    """(series, impact statistics or None) of a member's run: result.h5 once it finished, the
    statistics stream's record while it runs. NoResult where there are none yet."""
    src = series_source(settings.job_dir(job.id))
    if src is None:
        raise NoResult("no series yet")
    series = src.read()
    isrc = impact_source(settings.job_dir(job.id))
    try:
        impacts = isrc.read() if isrc is not None else None
    except NoResult:
        impacts = None
    return series, impacts


def job_loss(settings, spec: dict, base_full: dict, job: Job) -> tuple[float, list[dict]]:
    """(loss, target values) of a member's whole run; LossError / NoResult where it has none."""
    series, impacts = run_data(settings, job)
    duration = calibration_spec.duration_of(job.filled_document or base_full)
    return calibration_loss.evaluate(spec["targets"], series, impacts, duration)


def target_window(spec: dict, duration: float) -> tuple[float, float]:
    """The first and last time any target looks at: before it every intermediate loss is 0,
    after it the intermediate loss is the final one."""
    first, last = math.inf, 0.0
    for t in spec["targets"]:
        if "curve" in t:
            times = [t["curve"]["time"][0], t["curve"]["time"][-1]]
        else:
            times = [float(t.get("time", duration))]
        first, last = min(first, *times), max(last, *times)
    return first, last


def report_rows(settings, spec: dict, base_full: dict, ost, tr, job: Job) -> Optional[float]:
    """Reports the trial's intermediate loss at each diagnostics row (its engine step) inside
    the targets' window that it has not reported yet, through the first row past the window;
    returns the latest one (None if nothing new). Every trial, pruned or finished, then has
    values at the same steps, which is what the median pruner compares."""
    try:
        series, impacts = run_data(settings, job)
    except NoResult:
        return None
    duration = calibration_spec.duration_of(job.filled_document or base_full)
    first, last = target_window(spec, duration)
    time_, steps = series.get("time"), series.get("step")
    if time_ is None or steps is None or not time_.size:
        return None
    done = max(tr.intermediate_values) if tr.intermediate_values else -1
    trial = Trial(ost, tr._trial_id)
    latest = None
    for k in range(time_.size):
        t, step = float(time_[k]), int(steps[k])
        if step <= done or t < first - 1e-12:
            continue
        latest = calibration_loss.evaluate(spec["targets"], series, impacts, duration, upto=t)[0]
        trial.report(latest, step)
        if t > last + 1e-12:
            break
    return latest


class CalibrationDriver:
    def __init__(self, ctx):
        self.ctx = ctx
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._studies: dict[str, optuna.Study] = {}
        self._closed: set[str] = set()

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "CalibrationDriver":
        self._thread = threading.Thread(target=self._loop, name="calibrations", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=30)

    def wake(self) -> None:
        self._wake.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception:  # noqa: BLE001 - one bad pass must not end the driver
                log.exception("calibration pass failed")
            self._wake.wait(POLL_S)
            self._wake.clear()

    def tick(self) -> None:
        with self.ctx.db.read() as s:
            rows = s.execute(select(Calibration.study_id, Calibration.state)).all()
        for sid, state in rows:
            if self._stop.is_set():
                return
            if state in ACTIVE:
                self.advance(sid)
            elif state == CANCELLED and sid not in self._closed:
                self._close_cancelled(sid)

    # ------------------------------------------------------------------ one calibration
    def _optuna(self, cal: Calibration) -> optuna.Study:
        ost = self._studies.get(cal.study_id)
        if ost is None:
            storage = calibration_journal.storage(self.ctx.db, cal.study_id)
            ost = optuna.create_study(storage=storage, study_name=cal.study_id, direction="minimize",
                                      load_if_exists=True, pruner=make_pruner(cal.spec))
            ost.sampler = make_sampler(cal.spec, len(ost.get_trials(deepcopy=False)))
            self._studies[cal.study_id] = ost
        return ost

    def _load(self, sid: str):
        with self.ctx.db.read() as s:
            cal = s.get(Calibration, sid)
            study = s.get(Study, sid)
            if cal is None or study is None:
                return None
            owner = s.get(User, study.owner_id)
            jobs = {j.study_index: j for j in s.execute(select(Job).where(Job.study_id == sid)).scalars()}
        return cal, study, Principal(id=owner.id, name=owner.name, is_admin=owner.is_admin), jobs

    def advance(self, sid: str) -> None:
        loaded = self._load(sid)
        if loaded is None:
            self._studies.pop(sid, None)
            return
        cal, study, user, jobs = loaded
        ost = self._optuna(cal)
        spec = cal.spec
        if cal.state == RUNNING:
            trials = ost.get_trials(deepcopy=False)
            for tr in trials:
                if tr.state == TrialState.RUNNING:
                    self._follow(ost, cal, study, user, tr, jobs.get(tr.number))
            trials = ost.get_trials(deepcopy=False)
            running = sum(1 for t in trials if t.state == TrialState.RUNNING)
            while running < int(spec["parallel"]) and len(trials) < int(spec["trials"]):
                if len(trials) < startup_trials(spec):
                    ost.enqueue_trial(startup_point(spec, len(trials)))
                trial = ost.ask(distributions(spec))
                if not self._submit(ost, cal, study, user, trial.number, trial.params) and self._ended(cal.study_id):
                    return  # cancelled (or deleted) meanwhile: ask for nothing more
                trials = ost.get_trials(deepcopy=False)
                running = sum(1 for t in trials if t.state == TrialState.RUNNING)
            if running == 0 and len(trials) >= int(spec["trials"]):
                self._finish_trials(ost, cal, study, user, jobs)
        elif cal.state == FINISHING:
            if not cal.calibrated_job_id:
                # Stopped between the state change and the calibrated run's record: again
                # (a member already stored is found, not queued twice).
                self._finish_trials(ost, cal, study, user, jobs)
            else:
                self._check_finished(cal, jobs)

    def _follow(self, ost, cal, study, user, tr, job: Optional[Job]) -> None:
        """One running trial: tell Optuna how its job ended, or report and maybe prune it."""
        settings = self.ctx.settings
        if job is None:
            # Asked, but its job was not stored (the service stopped in between): store it now.
            self._submit(ost, cal, study, user, tr.number, tr.params)
            return
        if job.state == q.FINISHED:
            try:
                report_rows(settings, cal.spec, cal.base_full, ost, tr, job)
                loss, values = job_loss(settings, cal.spec, cal.base_full, job)
            except (calibration_loss.LossError, NoResult) as e:
                self._tell_failed(ost, tr.number, f"no loss: {e}")
                return
            Trial(ost, tr._trial_id).set_user_attr("values", values)
            ost.tell(tr.number, loss if math.isfinite(loss) else 1e300)
            log.info("calibration %s: trial %d loss %.4g (%s)", cal.study_id, tr.number, loss, params_label(tr.params))
        elif job.state == q.FAILED:
            self._tell_failed(ost, tr.number, f"its job failed: {job.message}")
        elif job.state == q.CANCELLED:
            if job.message.startswith(PRUNED_MESSAGE):
                ost.tell(tr.number, state=TrialState.PRUNED)
            else:
                self._tell_failed(ost, tr.number, f"its job was cancelled: {job.message}")
        elif job.state == q.RUNNING and cal.spec.get("pruner", "median") != "none":
            self._maybe_prune(ost, cal, tr, job)

    def _maybe_prune(self, ost, cal, tr, job: Job) -> None:
        try:
            partial = report_rows(self.ctx.settings, cal.spec, cal.base_full, ost, tr, job)
        except calibration_loss.LossError:
            return
        if partial is None:
            return
        trial = Trial(ost, tr._trial_id)
        if not trial.should_prune():
            return
        step = max(ost.get_trials(deepcopy=False)[tr.number].intermediate_values)
        reason = (f"{PRUNED_MESSAGE} {cal.study_id} at step {step}: its loss so far, {partial:.4g}, is worse than "
                  "the median of the finished trials' at that step")
        tell = False
        with self.ctx.db.write() as s:
            row = s.get(Job, job.id)
            if row is not None and row.state in q.ACTIVE:
                tell = row.state == q.RUNNING
                q.transition(row, q.CANCELLED, message=reason)
        if tell and self.ctx.dispatcher is not None:
            self.ctx.dispatcher.cancel(job.id, reason)
        trial.set_user_attr("pruned_step", step)
        ost.tell(tr.number, state=TrialState.PRUNED)
        log.info("calibration %s: trial %d pruned at step %d (loss so far %.4g)", cal.study_id, tr.number, step, partial)

    def _tell_failed(self, ost, number: int, message: str) -> None:
        tr = ost.get_trials(deepcopy=False)[number]
        Trial(ost, tr._trial_id).set_user_attr("message", message[:500])
        ost.tell(number, state=TrialState.FAIL)

    def _submit(self, ost, cal, study, user, number: int, params: dict) -> bool:
        """Queues trial `number`'s member job; a trial whose document the engine refuses
        (or whose calibration ended meanwhile) is told failed."""
        spec = cal.spec
        doc = calibration_spec.trial_document(study.spec["base"], cal.base_full, params, spec.get("trial_patch"))
        label = f"trial {number}: {params_label(params)}"
        if self._add_member(cal, study, user, number, label, doc, want=RUNNING) is None:
            self._tell_failed(ost, number, self._last_error or "the calibration ended before it was queued")
            return False
        return True

    def _ended(self, sid: str) -> bool:
        with self.ctx.db.read() as s:
            row = s.get(Calibration, sid)
            return row is None or row.state != RUNNING

    _last_error: Optional[str] = None

    def _add_member(self, cal, study, user, index: int, label: str, doc: dict, want: str) -> Optional[str]:
        from fastapi import HTTPException
        from fastapi.exceptions import RequestValidationError

        from .api.admission import analyse_all_or_422, charge
        self._last_error = None
        try:
            facts = analyse_all_or_422(self.ctx, user, [doc], [("member", index)])[0]
        except RequestValidationError as e:
            self._last_error = "; ".join(f"{'.'.join(map(str, x['loc'][2:]))}: {x['msg']}" for x in e.errors())
            return None
        except HTTPException as e:
            self._last_error = str(e.detail)
            return None
        twin = None
        if not spec_rerun(cal.spec):
            with self.ctx.db.read() as s:
                from . import crud
                twin = crud.finished_twin(s, user, facts.content_hash)
        job_id = st.member_id(cal.study_id, index, cal.members)
        with self.ctx.db.write() as s:
            row = s.get(Calibration, cal.study_id)
            if row is None or row.state != want or s.get(Job, job_id) is not None:
                return None if s.get(Job, job_id) is None else job_id
            # The budget was charged against the quotas when the study was made (api/routes/
            # studies.py): each trial is charged, not checked again.
            charge([facts], self.ctx.settings)
            study_members.insert(self.ctx, s, user, cal.study_id, study.name,
                                 [study_members.NewMember(index, job_id, label, facts)],
                                 int(cal.spec.get("priority", 0)), {0: twin} if twin is not None else {}, time.time())
        self.ctx.metrics.jobs_submitted.inc(0 if twin is not None else 1)
        return job_id

    def _finish_trials(self, ost, cal, study, user, jobs) -> None:
        """Every trial ended: the calibrated run (and the sensitivity runs), or failed."""
        spec = cal.spec
        try:
            best = ost.best_trial
        except ValueError:
            self._set_state(cal.study_id, FAILED, "no trial completed: see the trial table's messages")
            return
        n = int(spec["trials"])
        doc = calibration_spec.trial_document(study.spec["base"], cal.base_full, best.params)
        sens = []
        step = spec.get("sensitivity")
        if step:
            for p in spec["parameters"]:
                lo, hi, log_ = float(p["low"]), float(p["high"]), p.get("scale") == "log"
                x = best.params[p["field"]]
                for side in (-1, 1):
                    if log_:
                        v = math.exp(math.log(x) + side * step * (math.log(hi) - math.log(lo)))
                    else:
                        v = x + side * step * (hi - lo)
                    sens.append({"field": p["field"], "side": side, "value": min(max(v, lo), hi)})
        with self.ctx.db.write() as s:
            row = s.get(Calibration, cal.study_id)
            if row is None or row.state not in ACTIVE:
                return
            row.state, row.updated_at = FINISHING, time.time()
            row.message = f"the calibrated run: trial {best.number}'s parameters at the base job's size"
        cal.state = FINISHING
        job_id = self._add_member(cal, study, user, n, f"calibrated: {params_label(best.params)}", doc, FINISHING)
        if job_id is None:
            self._set_state(cal.study_id, FAILED, f"the calibrated run could not be queued: {self._last_error}")
            return
        out = []
        for k, sv in enumerate(sens):
            params = {**best.params, sv["field"]: sv["value"]}
            d = calibration_spec.trial_document(study.spec["base"], cal.base_full, params)
            label = f"sensitivity: {sv['field'].rsplit('.', 1)[-1]} {'-' if sv['side'] < 0 else '+'} ({sv['value']:.4g})"
            jid = self._add_member(cal, study, user, n + 1 + k, label, d, FINISHING)
            if jid is not None:
                out.append({**sv, "job_id": jid})
        with self.ctx.db.write() as s:
            row = s.get(Calibration, cal.study_id)
            if row is not None:
                row.calibrated_job_id, row.sensitivity_jobs = job_id, out
        log.info("calibration %s: best trial %d loss %.4g (%s); calibrated run %s", cal.study_id, best.number,
                 best.value, params_label(best.params), job_id)

    def _check_finished(self, cal, jobs) -> None:
        if not cal.calibrated_job_id:
            return
        ids = [cal.calibrated_job_id, *(x["job_id"] for x in cal.sensitivity_jobs or [])]
        by_id = {j.id: j for j in jobs.values()}
        members = [by_id.get(i) for i in ids]
        if any(m is None or m.state not in q.TERMINAL for m in members):
            return
        main = members[0]
        if main.state == q.FINISHED:
            self._set_state(cal.study_id, FINISHED, "")
        else:
            self._set_state(cal.study_id, FAILED, f"the calibrated run {main.id} ended {main.state}: {main.message}")

    def _set_state(self, sid: str, state: str, message: str) -> None:
        with self.ctx.db.write() as s:
            row = s.get(Calibration, sid)
            if row is not None and row.state in ACTIVE:
                row.state, row.message, row.updated_at = state, message, time.time()
        if state not in ACTIVE:
            self._studies.pop(sid, None)
        log.info("calibration %s: %s %s", sid, state, message)

    def _close_cancelled(self, sid: str) -> None:
        """A cancelled calibration keeps its table: its running trials are told failed."""
        loaded = self._load(sid)
        if loaded is None:
            return
        cal, _, _, jobs = loaded
        ost = self._optuna(cal)
        for tr in ost.get_trials(deepcopy=False):
            if tr.state == TrialState.RUNNING:
                job = jobs.get(tr.number)
                self._tell_failed(ost, tr.number, "the study was cancelled" + (f" ({job.message})" if job else ""))
        self._studies.pop(sid, None)
        self._closed.add(sid)


def spec_rerun(spec: dict) -> bool:
    return bool(spec.get("rerun", False))
