"""The REST models of calibration studies (issue 31): what `POST /v1/studies` takes in its
`calibrate` field, and what `GET /v1/studies/{id}` answers in `calibration`.

The names and choices (scales, spaces, impact statistics, samplers, pruners, the states) are
proto/calibration.json's, read here through the symlink calibration.json (package data, as
job.schema.json): one definition for the service, the client and the docs. What needs the
job document (is a parameter a number field of the schema, is a time inside the duration,
is a series one of result.h5's) is the service's to check (frazil_service.calibration_spec),
with a 422 that names the field.
"""
from __future__ import annotations

import enum
import functools
import importlib.resources
import json
import math
from typing import Annotated, Any, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator


@functools.lru_cache(maxsize=1)
def contract() -> dict:
    """proto/calibration.json as a dict."""
    return json.loads(importlib.resources.files(__package__).joinpath("calibration.json").read_text())


def _names(key: str) -> list[str]:
    return [x["name"] for x in contract()[key]]


Scale = enum.Enum("Scale", {n: n for n in contract()["parameter"]["scales"]}, type=str, module=__name__)
Space = enum.Enum("Space", {n: n for n in contract()["target"]["spaces"]}, type=str, module=__name__)
Sampler = enum.Enum("Sampler", {n: n for n in _names("samplers")}, type=str, module=__name__)
Pruner = enum.Enum("Pruner", {n: n for n in _names("pruners")}, type=str, module=__name__)
IMPACT_STATISTICS = tuple(_names("impact_statistics"))
MAX_PARAMETERS = int(contract()["parameter"]["max_parameters"])
MAX_TARGETS = int(contract()["target"]["max_targets"])
MAX_CURVE_POINTS = int(contract()["target"]["max_curve_points"])
CALIBRATION_STATES = tuple(contract()["states"]["calibration"])
TRIAL_STATES = tuple(contract()["states"]["trial"])
FIELD_PATH = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$"


def _finite(v: float, what: str) -> float:
    if v is None or not math.isfinite(v):
        raise ValueError(f"{what} must be a finite number")
    return v


class CalibrationParameter(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"field": "restitution.e", "low": 0.3, "high": 0.95},
                     {"field": "restitution.v_c", "low": 0.05, "high": 2, "scale": "log"}]})
    field: Annotated[str, Field(min_length=1, max_length=200, pattern=FIELD_PATH,
                                description="A number field of the job document, dotted (restitution.e).")]
    low: float = Field(description="Lower bound (inside the schema's).")
    high: float = Field(description="Upper bound, above low (inside the schema's).")
    scale: Scale = Field(Scale("linear"), description="linear, or log (low must then be positive).")

    @field_validator("low", "high")
    @classmethod
    def _bound(cls, v):
        return _finite(v, "a bound")

    @model_validator(mode="after")
    def _order(self):
        if not self.low < self.high:
            raise ValueError(f"{self.field}: the bounds [{self.low:g}, {self.high:g}] are empty or inverted: "
                             "give low < high")
        if self.scale.value == "log" and self.low <= 0:
            raise ValueError(f"{self.field}: a log scale needs low > 0 (got {self.low:g})")
        return self


class CalibrationCurve(BaseModel):
    """A measured curve: `time` and `value` arrays, or `csv` text with two columns (time,
    value; a header line is allowed). Times strictly increasing, at least two points."""
    model_config = ConfigDict(extra="forbid")
    time: Optional[list[float]] = Field(None, max_length=MAX_CURVE_POINTS)
    value: Optional[list[float]] = Field(None, max_length=MAX_CURVE_POINTS)
    csv: Optional[Annotated[str, Field(max_length=2_000_000)]] = Field(
        None, description="CSV text 'time,value' (as uploaded), instead of time and value.")

    @model_validator(mode="after")
    def _parse(self):
        if self.csv is not None:
            if self.time is not None or self.value is not None:
                raise ValueError("give either csv or time and value, not both")
            self.time, self.value = parse_curve_csv(self.csv)
            self.csv = None
        if self.time is None or self.value is None:
            raise ValueError("a curve needs time and value (or csv)")
        if len(self.time) != len(self.value):
            raise ValueError(f"time has {len(self.time)} points and value {len(self.value)}: give one value per time")
        if len(self.time) < 2:
            raise ValueError(f"a curve needs at least two points (got {len(self.time)})")
        for i, (t, v) in enumerate(zip(self.time, self.value)):
            if not (math.isfinite(t) and math.isfinite(v)):
                raise ValueError(f"point {i} (time {t}, value {v}) is not a finite number")
            if i and not t > self.time[i - 1]:
                raise ValueError(f"times must increase: point {i} (time {t:g}) is not after point {i - 1} "
                                 f"(time {self.time[i - 1]:g})")
        return self


def parse_curve_csv(text: str) -> tuple[list[float], list[float]]:
    """CSV text -> (times, values): two columns, comma (or semicolon, tab) separated, one
    optional header line; every error names its line."""
    times, values = [], []
    seen_line = False
    for n, line in enumerate(text.replace("\r", "").split("\n"), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        first, seen_line = not seen_line, True
        parts = [p.strip() for p in s.replace(";", ",").replace("\t", ",").split(",")]
        if len(parts) < 2:
            raise ValueError(f"CSV line {n}: {s[:40]!r} has one column, needs two (time,value)")
        try:
            t, v = float(parts[0]), float(parts[1])
        except ValueError:
            if first:
                continue  # a header line
            raise ValueError(f"CSV line {n}: {s[:40]!r} is not two numbers (time,value)") from None
        times.append(t)
        values.append(v)
        if len(times) > MAX_CURVE_POINTS:
            raise ValueError(f"more than {MAX_CURVE_POINTS} points")
    return times, values


class CalibrationTarget(BaseModel):
    """One measurement: `series` at `time`, `series` along a `curve`, or `impacts` (a
    statistic of the impact histograms) up to `time` (default the run's end)."""
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"series": "packing_fraction", "time": 0.5, "value": 0.585, "sigma": 0.005},
        {"series": "kinetic_energy", "curve": {"csv": "time,value\n0.08,1.1\n0.1,0.93\n"}, "sigma": 0.05,
         "space": "log"},
        {"impacts": "pair_speed_mean", "value": 0.2, "sigma": 0.01}]})
    series: Optional[Annotated[str, Field(max_length=64)]] = Field(None, description="A series of result.h5 "
                                                                   "(proto/diagnostics.json).")
    impacts: Optional[Annotated[str, Field(max_length=64)]] = Field(None, description="An impact statistic: " + ", ".join(IMPACT_STATISTICS) + ".")
    time: Optional[float] = Field(None, description="s: when (a point target; an impacts target: up to when).")
    curve: Optional[CalibrationCurve] = Field(None, description="A measured curve of the series.")
    value: Optional[float] = Field(None, description="The measured value (not with a curve).")
    sigma: float = Field(gt=0, description="Its uncertainty (in log space: relative, e.g. 0.05 for 5 %).")
    weight: float = Field(1.0, ge=0, description="Its weight in the loss.")
    space: Space = Field(Space("linear"), description="linear, or log (residuals of logarithms; values > 0).")
    name: Optional[Annotated[str, Field(max_length=100)]] = Field(None, description="Its label (default from "
                                                                   "the quantity).")

    @field_validator("time", "value", "sigma", "weight")
    @classmethod
    def _num(cls, v):
        return v if v is None else _finite(v, "a number")

    @model_validator(mode="after")
    def _kind(self):
        if (self.series is None) == (self.impacts is None):
            raise ValueError("a target names one quantity: series (with time or curve) or impacts")
        if self.impacts is not None:
            if self.impacts not in IMPACT_STATISTICS:
                raise ValueError(f"impacts: unknown statistic {self.impacts!r} (have: {', '.join(IMPACT_STATISTICS)})")
            if self.curve is not None:
                raise ValueError("an impacts target takes a value, not a curve")
        elif (self.time is None) == (self.curve is None):
            raise ValueError(f"series {self.series!r}: give time (a value at a time) or curve (a measured curve)")
        if self.curve is None and self.value is None:
            raise ValueError("value: the measured value is missing")
        if self.curve is not None and self.value is not None:
            raise ValueError("a curve target takes its values from the curve, not value")
        if self.space.value == "log":
            bad = [v for v in (self.curve.value if self.curve else [self.value]) if v <= 0]
            if bad:
                raise ValueError(f"log space needs positive measured values (got {bad[0]:g})")
        return self

    def label(self) -> str:
        if self.name:
            return self.name
        if self.impacts:
            return self.impacts + (f"@{self.time:g}" if self.time is not None else "")
        return f"{self.series}(t)" if self.curve is not None else f"{self.series}@{self.time:g}"


class CalibrationSpec(BaseModel):
    """POST /v1/studies `calibrate`: which fields to vary, what to match, how many trials."""
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "parameters": [{"field": "restitution.e", "low": 0.3, "high": 0.95}],
        "targets": [{"series": "packing_fraction", "time": 0.5, "value": 0.585, "sigma": 0.005}],
        "trials": 40, "parallel": 2}]})
    parameters: list[CalibrationParameter] = Field(min_length=1, max_length=MAX_PARAMETERS)
    targets: list[CalibrationTarget] = Field(min_length=1, max_length=MAX_TARGETS)
    trials: int = Field(ge=1, le=1000, description="The budget: trials in all (pruned and failed ones count).")
    parallel: int = Field(1, ge=1, le=64, description="Trials queued or running at once.")
    sampler: Sampler = Field(Sampler("tpe"), description="tpe (default), cmaes or random (proto/calibration.json).")
    pruner: Pruner = Field(Pruner("median"), description="median (default) or none.")
    seed: int = Field(0, ge=0, le=2 ** 31 - 1, description="The sampler's seed.")
    startup_trials: Optional[int] = Field(None, ge=1, le=1000, description="Trials sampled at random before the "
                                          "sampler models the loss (default: a quarter of the budget, 3 to 10).")
    sensitivity: Optional[float] = Field(None, gt=0, le=0.5, description="After the calibrated run: each parameter "
                                         "moved by this share of its range (log scale: of its log range) either "
                                         "way from the best point, one at a time: the sensitivity table.")
    trial_patch: Optional[dict[str, Any]] = Field(None, description="A merge patch on the base job for the trials "
                                                  "only (a smaller bed, a shorter run); the calibrated run is the "
                                                  "base job's own size.")

    @model_validator(mode="after")
    def _unique(self):
        fields = [p.field for p in self.parameters]
        for i, f in enumerate(fields):
            if f in fields[:i]:
                raise ValueError(f"parameter {f!r} is given twice")
        return self


class CalibrationTargetValue(BaseModel):
    """One target of one run: what it measured and what the run gave."""
    name: str
    kind: str = Field(description="point, curve or impacts")
    measured: Union[float, list[float], None] = None
    simulated: Union[float, list[Optional[float]], None] = None
    time: Union[float, list[float], None] = None
    sigma: float
    weight: float
    residual_squared: Optional[float] = Field(None, description="r^2 of docs/calibration.md (a curve's: its mean)")
    within_sigma: Optional[bool] = Field(None, description="|r| <= 1 (a curve: its root mean square)")


class CalibrationTrial(BaseModel):
    number: int
    state: str = Field(description=", ".join(TRIAL_STATES))
    params: dict[str, float]
    loss: Optional[float] = Field(None, description="The loss (a pruned trial: its last intermediate loss)")
    job_id: Optional[str] = None
    step: Optional[int] = Field(None, description="A pruned trial: the engine step where it was stopped")
    message: str = ""


class SensitivityRow(BaseModel):
    parameter: str
    target: str
    step: float = Field(description="How far the parameter was moved either way")
    value_minus: Optional[float] = None
    value_best: Optional[float] = None
    value_plus: Optional[float] = None
    sigmas_per_step: Optional[float] = Field(None, description="(value_plus - value_minus) / (2 sigma): how many "
                                             "of the target's uncertainties one step moves it (a curve: its "
                                             "root mean square residual change)")


class CalibrationOut(BaseModel):
    state: str = Field(description=", ".join(CALIBRATION_STATES))
    message: str = ""
    trials_planned: int
    trials_done: int
    trials_pruned: int
    trials_failed: int
    best_params: Optional[dict[str, float]] = None
    best_loss: Optional[float] = None
    best_trial: Optional[int] = None
    calibrated_job_id: Optional[str] = None
    calibrated: list[CalibrationTargetValue] = Field(default_factory=list, description="Each target for the "
                                                     "calibrated run (else the best trial)")
    trials: list[CalibrationTrial] = Field(default_factory=list)
    sensitivity: list[SensitivityRow] = Field(default_factory=list)
    worker_seconds: dict[str, float] = Field(default_factory=dict, description="Worker wall seconds by trial "
                                             "state (complete, pruned, fail) and the calibrated run")
    links: dict[str, str] = Field(default_factory=dict)
