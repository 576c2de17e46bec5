"""The command line's way of writing a calibration's parameters and targets (issue 31), as
`frazil study calibrate` and `Client.calibrate` take them:

    --param FIELD=LOW:HIGH[:log]            restitution.e=0.3:0.95, restitution.v_c=0.05:2:log
    --target SERIES@TIME=VALUE+-SIGMA       packing_fraction@0.5=0.585+-0.005
    --target SERIES=FILE.csv+-SIGMA[:log]   kinetic_energy=ke.csv+-0.05:log (a measured curve)
    --target STATISTIC[@TIME]=VALUE+-SIGMA  pair_speed_mean=0.21+-0.01 (an impact statistic)
    any target may end in *WEIGHT           packing_fraction@0.5=0.585+-0.005*2

The names of the impact statistics come from proto/calibration.json (frazil_api.calibration).
"""
from __future__ import annotations

import pathlib
from typing import Union

from frazil_api.calibration import IMPACT_STATISTICS, parse_curve_csv

from .errors import FrazilError


class CalibrationArgError(FrazilError):
    pass


def parse_param(text: str) -> dict:
    field, eq, rhs = text.partition("=")
    parts = rhs.split(":")
    hint = "want FIELD=LOW:HIGH or FIELD=LOW:HIGH:log, e.g. restitution.e=0.3:0.95"
    if not eq or not field.strip() or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] not in ("log", "linear")):
        raise CalibrationArgError(f"--param {text!r}: {hint}")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise CalibrationArgError(f"--param {text!r}: the bounds are not numbers; {hint}") from None
    out = {"field": field.strip(), "low": low, "high": high}
    if len(parts) == 3:
        out["scale"] = parts[2]
    return out


def parse_target(text: str, base_dir: Union[str, pathlib.Path] = ".") -> dict:
    hint = ("want SERIES@TIME=VALUE+-SIGMA, SERIES=FILE.csv+-SIGMA[:log] or STATISTIC[@TIME]=VALUE+-SIGMA, "
            "each optionally ending in *WEIGHT, e.g. packing_fraction@0.5=0.585+-0.005")
    lhs, eq, rhs = text.partition("=")
    if not eq or "+-" not in rhs:
        raise CalibrationArgError(f"--target {text!r}: {hint}")
    name, at, when = lhs.partition("@")
    value, _, rest = rhs.rpartition("+-")
    weight = None
    if "*" in rest:
        rest, _, w = rest.partition("*")
        weight = w
    sigma, _, space = rest.partition(":")
    out: dict = {}
    try:
        out["sigma"] = float(sigma)
        if weight is not None:
            out["weight"] = float(weight)
        if at:
            out["time"] = float(when)
    except ValueError:
        raise CalibrationArgError(f"--target {text!r}: sigma, weight and time must be numbers; {hint}") from None
    if space:
        if space not in ("log", "linear"):
            raise CalibrationArgError(f"--target {text!r}: the space is log or linear, not {space!r}")
        out["space"] = space
    name = name.strip()
    if name in IMPACT_STATISTICS:
        out["impacts"] = name
    else:
        out["series"] = name
    if value.lower().endswith(".csv"):
        if at:
            raise CalibrationArgError(f"--target {text!r}: a measured curve has its own times: drop @TIME")
        path = pathlib.Path(base_dir) / value
        try:
            csv = path.read_text()
        except OSError as e:
            raise CalibrationArgError(f"--target {text!r}: cannot read the curve {path}: {e.strerror}",
                                      hint="a CSV file of time,value rows (one header line allowed)") from None
        try:
            parse_curve_csv(csv)
        except ValueError as e:
            raise CalibrationArgError(f"--target {text!r}: {path}: {e}") from None
        out["curve"] = {"csv": csv}
    else:
        try:
            out["value"] = float(value)
        except ValueError:
            raise CalibrationArgError(f"--target {text!r}: the value {value!r} is neither a number nor a .csv file; "
                                      f"{hint}") from None
        if "series" in out and "time" not in out:
            raise CalibrationArgError(f"--target {text!r}: a series value needs its time: {name}@TIME=VALUE+-SIGMA")
    return out
