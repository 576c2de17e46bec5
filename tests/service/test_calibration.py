"""Calibration studies through the whole service (issue 31): a real service, two real engine
workers on loopback Zenoh, a real SQLite file. A hidden restitution is recovered from a run's
own series; hopeless trials are pruned from the statistics stream; a restart in the middle
resumes without repeating a finished trial; a cancel stops the running trials and keeps the
table. The 422s and the quota are in test_calibration_validation.py."""
from __future__ import annotations

import signal

import httpx
import numpy as np
import pytest

from svc_harness import Cluster, wait_for

HIDDEN_E = 0.62


def base_job(duration: float = 0.25, e: float = 0.5) -> dict:
    """About 2,000 spheres (20 x 20 x 5) dropped from 2 cm: by 0.08-0.11 s the bed's first
    layers hit the ground and bounce, which is where e shows in the kinetic energy; the run
    goes on to 0.25 s, so that a trial hopeless by then is stopped with time to spare."""
    return {"name": "calibration bed", "restitution": {"model": "constant", "e": e},
            "insertion": {"grid": [20, 20, 5], "base_height": 0.02}, "time": {"duration": duration},
            "output": {"diagnostics_every": 200, "snapshot_interval": duration, "checkpoint_interval": duration}}


@pytest.fixture(scope="module")
def lab(tmp_path_factory, real_worker):
    assert real_worker, "the engine binary with `serve` is needed (FRAZIL_ENGINE_BIN)"
    c = Cluster(tmp_path_factory.mktemp("calibration"), True).start()
    client = c.client()
    c.add_worker("cal-w1", client=client)
    c.add_worker("cal-w2", client=client)
    yield c, client
    c.close()


@pytest.fixture(scope="module")
def measured(lab):
    """The hidden run's own series at the measured times: the 'measurement'."""
    c, client = lab
    job = client.post("/v1/jobs", json={"job": base_job(e=HIDDEN_E)}).json()
    c.wait_state(client, job["id"], timeout=120)
    s = client.get(f"/v1/jobs/{job['id']}/series").json()["series"]
    t = np.array(s["time"], float)
    times = np.round(np.arange(0.08, 0.1101, 0.005), 4)
    ke = np.interp(times, t, np.array(s["kinetic_energy"], float))
    pf = float(np.interp(0.12, t, np.array(s["packing_fraction"], float)))
    return {"times": times.tolist(), "ke": ke.tolist(), "pf": pf}


def targets(m: dict) -> list[dict]:
    # The kinetic energy while the first layers bounce pins e (a few per cent per 0.02 of e);
    # the packing fraction at 0.12 s barely moves with it: the sensitivity table shows both.
    csv = "time,kinetic_energy\n" + "".join(f"{t},{v}\n" for t, v in zip(m["times"], m["ke"]))
    return [{"series": "kinetic_energy", "curve": {"csv": csv}, "sigma": 0.05, "space": "log"},
            {"series": "packing_fraction", "time": 0.12, "value": m["pf"], "sigma": 0.02}]


def calibrate(client, base: dict, tg: list[dict], **over) -> dict:
    spec = {"parameters": [{"field": "restitution.e", "low": 0.3, "high": 0.95}], "targets": tg,
            "trials": 12, "parallel": 2, **over}
    r = client.post("/v1/studies", json={"name": "calibrate e", "base": base, "calibrate": spec})
    assert r.status_code == 201, r.text
    return r.json()


def wait_study(c, client, sid: str, states=("finished",), timeout: float = 300.0) -> dict:
    last = {}

    def done():
        nonlocal last
        last = client.get(f"/v1/studies/{sid}").json()
        return last.get("state") in states

    assert wait_for(done, timeout, 0.25), f"study {sid} stuck: {str(last)[:3000]}\n{c.logs()}"
    return last


def test_a_calibration_recovers_a_hidden_restitution(lab, measured):
    c, client = lab
    study = calibrate(client, base_job(), targets(measured), sensitivity=0.1)
    assert study["state"] == "running" and study["calibration"]["trials_planned"] == 12
    out = wait_study(c, client, study["id"])
    cal = out["calibration"]
    e = cal["best_params"]["restitution.e"]
    assert abs(e - HIDDEN_E) <= 0.05, f"best e {e:.4f}, hidden {HIDDEN_E}: {cal['trials']}"
    assert cal["state"] == "finished" and cal["trials_done"] == 12 and len(cal["trials"]) == 12
    # The calibrated run's targets agree with the measurement within the stated uncertainty.
    assert cal["calibrated_job_id"] and all(v["within_sigma"] for v in cal["calibrated"]), cal["calibrated"]
    calibrated = client.get(f"/v1/jobs/{cal['calibrated_job_id']}").json()
    assert calibrated["state"] == "finished" and calibrated["label"].startswith("calibrated")
    # Trials are ordinary member jobs: listed with the study's jobs, each on a real worker.
    jobs = client.get("/v1/jobs", params={"study": study["id"], "limit": 100}).json()["items"]
    trial_jobs = {t["job_id"] for t in cal["trials"]}
    assert trial_jobs <= {j["id"] for j in jobs}
    # Why these targets pin e: one step of 0.1 x the range (0.065) moves the kinetic-energy curve by
    # more than its sigma, the packing fraction by much less.
    sens = {r["target"]: r for r in cal["sensitivity"]}
    assert sens["kinetic_energy(t)"]["sigmas_per_step"] > 1.0, cal["sensitivity"]
    assert abs(sens["packing_fraction@0.12"]["sigmas_per_step"]) < sens["kinetic_energy(t)"]["sigmas_per_step"]
    # The convergence plot and the targets plot are PNGs; the trial table is CSV too.
    for plot in ("convergence", "targets"):
        r = client.get(f"/v1/studies/{study['id']}/plots/calibration/{plot}.png")
        assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
    csv = client.get(f"/v1/studies/{study['id']}/trials", params={"format": "csv"}).text.splitlines()
    assert csv[0].startswith("number,state,restitution.e,loss") and len(csv) == 13


def test_hopeless_trials_are_pruned_and_the_study_still_finishes(lab, measured):
    c, client = lab
    # Runs of 0.3 s, the targets all before 0.12 s: a trial that is hopeless by then stops.
    study = calibrate(client, base_job(duration=0.3), targets(measured), trials=6, parallel=1, seed=0)
    out = wait_study(c, client, study["id"])
    cal = out["calibration"]
    pruned = [t for t in cal["trials"] if t["state"] == "pruned"]
    assert pruned, f"no trial pruned: {cal['trials']}"
    for t in pruned:
        job = client.get(f"/v1/jobs/{t['job_id']}").json()
        assert job["state"] == "cancelled" and job["message"].startswith("pruned by the calibration"), job
        assert t["step"] is not None and t["loss"] is not None
        # Stopped early: well before the end of its 0.3 s.
        series = client.get(f"/v1/jobs/{t['job_id']}/series").json()["series"]
        assert max(series["time"]) < 0.27
    assert cal["trials_pruned"] == len(pruned) and cal["state"] == "finished" and cal["best_params"]
    assert cal["worker_seconds"]["pruned"] > 0


def test_a_restart_mid_calibration_resumes_without_repeating_a_trial(lab, measured):
    c, client = lab
    study = calibrate(client, base_job(duration=0.15), targets(measured), trials=4, parallel=1, pruner="none", seed=5)
    sid = study["id"]
    assert wait_for(lambda: client.get(f"/v1/studies/{sid}").json()["calibration"]["trials_done"] >= 2, 120, 0.1)
    before = {t["number"]: t for t in client.get(f"/v1/studies/{sid}").json()["calibration"]["trials"]
              if t["state"] == "complete"}
    c.service.kill(signal.SIGKILL)
    c.service.start()
    client2 = httpx.Client(base_url=c.service.url, timeout=30)
    try:
        out = wait_study(c, client2, sid)
        cal = out["calibration"]
        assert [t["number"] for t in cal["trials"]] == list(range(4))
        for n, t in before.items():  # the trials told before the restart, as they were
            assert cal["trials"][n]["params"] == t["params"] and cal["trials"][n]["loss"] == t["loss"]
        jobs = client2.get("/v1/jobs", params={"study": sid, "limit": 100}).json()["items"]
        trial_jobs = [j for j in jobs if (j.get("label") or "").startswith("trial")]
        assert len(trial_jobs) == 4 and len({j["id"] for j in trial_jobs}) == 4
        assert all(j["attempt"] <= 2 for j in trial_jobs)  # the one running at the kill may run again
        assert cal["state"] == "finished" and cal["trials_done"] == 4
    finally:
        client2.close()


def test_cancelling_a_calibration_stops_its_trials_and_keeps_the_table(lab, measured):
    c, client = lab
    study = calibrate(client, base_job(duration=0.4), targets(measured), trials=8, parallel=2, pruner="none")
    sid = study["id"]
    assert wait_for(lambda: client.get(f"/v1/studies/{sid}").json()["calibration"]["trials_done"] >= 1, 120, 0.1)
    r = client.post(f"/v1/studies/{sid}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "cancelled"

    def settled():
        cal = client.get(f"/v1/studies/{sid}").json()["calibration"]
        return all(t["state"] != "running" for t in cal["trials"])

    assert wait_for(settled, 30, 0.2)
    cal = client.get(f"/v1/studies/{sid}").json()["calibration"]
    assert cal["state"] == "cancelled" and any(t["state"] == "complete" for t in cal["trials"])
    assert len(cal["trials"]) < 8, [(t["number"], t["state"], t["message"]) for t in cal["trials"]]
    jobs = client.get("/v1/jobs", params={"study": sid, "limit": 100}).json()["items"]
    assert all(j["state"] in ("finished", "cancelled") for j in jobs), jobs
    n = len(jobs)
    import time
    time.sleep(2.0)  # the driver asks for nothing more
    assert len(client.get("/v1/jobs", params={"study": sid, "limit": 100}).json()["items"]) == n
    # Legitimate work still flows after the cancel: a plain job runs.
    job = client.post("/v1/jobs", json={"job": base_job(duration=0.02)}).json()
    c.wait_state(client, job["id"], timeout=60)
