"""`frazil study calibrate` and `Client.calibrate` against a real service and worker (issue
31): a calibration made from the command line and from Python, watched to its end, its
trial table as a table and as a DataFrame; bad parameters and targets told apart before
and by the service."""
from __future__ import annotations

import json

import numpy as np

from svc_harness import TINY_JOB


def measured(lab, tmp_path):
    """A run of the tiny job: its kinetic energy as a CSV curve, its mean speed at 0.02 s."""
    c = lab.client()
    j = c.submit({**TINY_JOB, "material": {"friction": 0.2}}, rerun=True)
    j.wait()
    s = j.series(["kinetic_energy", "mean_speed"])
    times = [0.005, 0.01, 0.015, 0.02, 0.025]
    ke = np.interp(times, s.index, s["kinetic_energy"])
    csv = tmp_path / "ke.csv"
    csv.write_text("time,kinetic_energy\n" + "".join(f"{t},{v}\n" for t, v in zip(times, ke)))
    return csv, float(np.interp(0.02, s.index, s["mean_speed"]))


def test_calibrate_from_the_command_line(lab, job_file, tmp_path):
    csv, speed = measured(lab, tmp_path)
    r = lab.frazil("study", "calibrate", job_file, "--param", "material.friction=0:0.6",
                   "--target", f"kinetic_energy={csv.name}+-0.2:log",
                   "--target", f"mean_speed@0.02={speed}+-{0.05 * speed}*0.5",
                   "--trials", "3", "--pruner", "none", "--watch", "--poll", "0.2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr + r.stdout
    lines = r.stdout.splitlines()
    assert lines[0].startswith("st-")
    assert sum(1 for ln in lines if " complete " in f" {ln} ") == 3, r.stdout
    assert any(ln.startswith("best: material.friction = ") for ln in lines), r.stdout
    sid = lines[0].strip()
    shown = json.loads(lab.frazil("show", sid).stdout)
    assert shown["calibration"]["state"] == "finished" and len(shown["calibration"]["trials"]) == 3


def test_calibrate_from_python_and_the_trial_table(lab, tmp_path):
    csv, speed = measured(lab, tmp_path)
    c = lab.client()
    s = c.calibrate(TINY_JOB, {"material.friction": (0.0, 0.6)},
                    [f"kinetic_energy={csv}+-0.2:log", {"series": "mean_speed", "time": 0.02, "value": speed,
                                                         "sigma": 0.05 * speed}],
                    trials=3, parallel=2, pruner="none", seed=1)
    assert s.state == "running" and s.calibration.trials_planned == 3
    s.wait(timeout=180)
    assert s.state == "finished"
    df = s.trials()
    assert list(df.index) == [0, 1, 2] and list(df.columns[:2]) == ["state", "material.friction"]
    assert (df["state"] == "complete").all() and df["loss"].notna().all()
    assert df.attrs["best_loss"] == df["loss"].min() and df.attrs["calibrated_job_id"]
    assert s.refresh().calibration.best_params["material.friction"] == df.loc[df["loss"].idxmin(), "material.friction"]
    png = s.plot("calibration/convergence")
    assert png[:4] == b"\x89PNG"


def test_bad_calibration_arguments_say_what_is_wrong(lab, job_file, tmp_path):
    r = lab.frazil("study", "calibrate", job_file, "--param", "restitution.e=0.3", "--target",
                   "packing_fraction@0.01=0.5+-0.01", "--trials", "3")
    assert r.returncode != 0 and "FIELD=LOW:HIGH" in r.stderr, r.stderr
    r = lab.frazil("study", "calibrate", job_file, "--param", "restitution.e=0.3:0.9", "--target",
                   "packing_fraction=0.5+-0.01", "--trials", "3")
    assert r.returncode != 0 and "needs its time" in r.stderr, r.stderr
    r = lab.frazil("study", "calibrate", job_file, "--param", "restitution.colour=0:1", "--target",
                   "packing_fraction@0.01=0.5+-0.01", "--trials", "3")
    assert r.returncode != 0 and "restitution.colour" in r.stderr and "calibrate.parameters[0].field" in r.stderr, r.stderr
    r = lab.frazil("study", "calibrate", job_file, "--param", "restitution.e=0.3:0.9", "--target",
                   "packing_fraction@9=0.5+-0.01", "--trials", "3")
    assert r.returncode != 0 and "outside the job's duration" in r.stderr, r.stderr
