"""The `frazil` command line against a real service and a real engine worker: submit,
watch, list, fetch, plot, studies (preset and sweep), cancel, open, settings and errors."""
from __future__ import annotations

import json
import pathlib
import struct
import sys

import h5py
import numpy as np
import pytest

from svc_harness import TINY_JOB, wait_for

RERUN = pathlib.Path(sys.executable).parent / "rerun"
LONG_JOB = {"name": "long", "insertion": {"grid": [10, 10, 10]}, "time": {"duration": 20.0},
            "output": {"diagnostics_every": 200, "snapshot_interval": 1.0, "checkpoint_interval": 1.0}}


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n", data[:16]
    return struct.unpack(">II", data[16:24])


def first_line(text: str) -> str:
    return text.strip().splitlines()[0].strip()


def test_submit_watch_list_fetch_plot(lab, job_file, tmp_path):
    r = lab.frazil("submit", job_file, "--watch", "--poll", "0.2")
    assert r.returncode == 0, r.stdout + r.stderr
    job_id = first_line(r.stdout)
    assert job_id.startswith("job-")
    assert f"{job_id} finished" in r.stdout, r.stdout
    assert "100%" in r.stderr, r.stderr  # the bar reached its end

    r = lab.frazil("list")
    assert r.returncode == 0 and job_id in r.stdout and "finished" in r.stdout, r.stdout + r.stderr

    out = tmp_path / "got"
    r = lab.frazil("fetch", job_id, "--out", out)
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} == {"job.json", "submitted.json", "record.json", "series.csv", "result.h5",
                                               "result.xdmf"}
    info = json.loads((out / "record.json").read_text())
    assert info["id"] == job_id and info["state"] == "finished" and info["job"]["insertion"]["grid"] == [4, 4, 3]
    assert json.loads((out / "job.json").read_text()) == info["job"]  # the filled document, as frazil-engine run writes it
    with h5py.File(out / "result.h5", "r") as f:
        ke = f["series/kinetic_energy"][:]
        t = f["series/time"][:]
    csv = np.genfromtxt(out / "series.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(csv["time"], t)
    np.testing.assert_array_equal(csv["kinetic_energy"], ke)
    assert len(t) > 3

    r = lab.frazil("plot", job_id, "kinetic_energy", "coordination_number", "--out", tmp_path / "plots")
    assert r.returncode == 0, r.stderr
    a = (tmp_path / "plots" / f"{job_id}-kinetic_energy.png").read_bytes()
    b = (tmp_path / "plots" / f"{job_id}-coordination_number.png").read_bytes()
    assert png_size(a) == png_size(b) == (700, 450) and a != b

    r = lab.frazil("show", job_id)
    assert r.returncode == 0 and json.loads(r.stdout)["steps"] == info["steps"]


def test_sweep_study_watch_and_fetch(lab, job_file, tmp_path):
    r = lab.frazil("study", "sweep", job_file, "--axis", "material.friction=0,0.3", "--name", "mu", "--watch",
                   "--poll", "0.2")
    assert r.returncode == 0, r.stdout + r.stderr
    study_id = first_line(r.stdout)
    assert study_id.startswith("st-") and f"{study_id} finished (2 jobs: finished 2)" in r.stdout, r.stdout
    with lab.client() as c:
        study = c.get_study(study_id)
        frictions = [c.job(m.id).info.job["material"]["friction"] for m in study.members]
    assert frictions == [0, 0.3]
    out = tmp_path / "study"
    r = lab.frazil("fetch", study_id, "--out", out)
    assert r.returncode == 0, r.stderr
    rows = (out / "summary.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("job_id")
    for m in study.members:
        assert (out / m.id / "result.h5").is_file()


def test_paper_study_preset_and_watch(lab):
    r = lab.frazil("study", "paper", "--size", "tiny", "-v")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    study_id = lines[0].strip()
    assert len(lines) == 11 and "Higa e_max 0.89, v_c 0.5 m/s, friction 0.3" in r.stdout, r.stdout  # the 10 members, with their labels
    r = lab.frazil("watch", study_id, "--poll", "0.3", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"{study_id} finished (10 jobs: finished 10)" in r.stdout
    r = lab.frazil("plot", study_id, "kinetic_energy", "cor_profile", "--out", ".", cwd=lab.cluster.data)
    assert r.returncode == 0, r.stderr
    assert png_size((lab.cluster.data / f"{study_id}-kinetic_energy.png").read_bytes()) == (700, 450)


def test_cancel_running_and_queued_jobs_and_a_study(lab, tmp_path):
    long = tmp_path / "long.json"
    long.write_text(json.dumps(LONG_JOB))
    running = first_line(lab.frazil("submit", long).stdout)
    queued = first_line(lab.frazil("submit", long).stdout)
    with lab.client() as c:
        assert wait_for(lambda: c.job(running).state == "running", 60), c.job(running)
        assert c.job(queued).state == "queued"
        r = lab.frazil("cancel", running, queued)
        assert r.returncode == 0, r.stderr
        assert f"{running} cancelled" in r.stdout and f"{queued} cancelled" in r.stdout, r.stdout
        assert c.job(running).state == c.job(queued).state == "cancelled"
        # watching an ended job that did not finish exits 1
        r = lab.frazil("watch", running)
        assert r.returncode == 1 and f"{running} cancelled" in r.stdout, r.stdout + r.stderr
        # a whole study
        r = lab.frazil("study", "sweep", long, "--axis", "material.friction=0,0.1,0.3")
        study_id = first_line(r.stdout)
        r = lab.frazil("cancel", study_id)
        assert r.returncode == 0 and f"{study_id} cancelled" in r.stdout, r.stdout + r.stderr
        assert {m.state.value for m in c.get_study(study_id).members} == {"cancelled"}
        # a cancelled job cannot be cancelled again: the service's 409, said plainly
        r = lab.frazil("cancel", running)
        assert r.returncode == 2 and "already cancelled" in r.stderr, r.stderr


def test_bad_token_no_token_and_unreachable_service(lab):
    r = lab.frazil("list", env=lab.env(FRAZIL_TOKEN="not-a-token"))
    assert r.returncode == 2 and "invalid token" in r.stderr and "FRAZIL_TOKEN" in r.stderr, r.stderr
    r = lab.frazil("list", env=lab.env(FRAZIL_TOKEN=None))
    assert r.returncode == 2 and "wants a token" in r.stderr and "frazil-service users add" in r.stderr, r.stderr
    dead = lab.env(FRAZIL_URL="http://127.0.0.1:9")
    r = lab.frazil("list", env=dead)
    assert r.returncode == 2 and "cannot reach the Frazil service at http://127.0.0.1:9" in r.stderr, r.stderr
    assert "FRAZIL_URL" in r.stderr
    r = lab.frazil("watch", "job-000000000000")
    assert r.returncode == 2 and "no job 'job-000000000000'" in r.stderr and "frazil list" in r.stderr, r.stderr


def test_bad_jobs_are_refused_naming_the_field(lab, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**TINY_JOB, "insertion": {"grid": [4, 0, 3]}}))
    r = lab.frazil("submit", bad)
    assert r.returncode == 2 and "insertion.grid" in r.stderr, r.stderr
    bad.write_text('{"insertion": {"grid": [4, 4, 3]},')
    r = lab.frazil("submit", bad)
    assert r.returncode == 2 and "is not JSON: line 1" in r.stderr, r.stderr
    r = lab.frazil("submit", tmp_path / "missing.json")
    assert r.returncode == 2 and "cannot read the job file" in r.stderr, r.stderr
    r = lab.frazil("study", "sweep", bad, "--axis", "material.friction")
    assert r.returncode == 2 and "want FIELD=V1,V2" in r.stderr, r.stderr
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps(TINY_JOB))
    r = lab.frazil("study", "sweep", ok, "--axis", "material.friction=0,-1")
    assert r.returncode == 2 and "material.friction" in r.stderr, r.stderr
    r = lab.frazil("study", "paper", "--size", "huge")
    assert r.returncode == 2 and "huge" in r.stderr, r.stderr


def test_settings_from_the_config_file(lab, tmp_path):
    cfg = tmp_path / "client.toml"
    cfg.write_text(f'url = "{lab.url}"\ntoken = "{lab.token}"\n')
    cfg.chmod(0o600)
    env = lab.env(FRAZIL_URL=None, FRAZIL_TOKEN=None, FRAZIL_CONFIG=str(cfg))
    r = lab.frazil("list", "--studies", env=env)
    assert r.returncode == 0, r.stderr
    cfg.chmod(0o644)
    r = lab.frazil("list", env=env)
    assert r.returncode == 2 and f"chmod 600 {cfg}" in r.stderr, r.stderr
    cfg.write_text('url = "ftp://x"\n')
    r = lab.frazil("list", env=env)
    assert r.returncode == 2 and "must start with http://" in r.stderr, r.stderr
    cfg.write_text('urll = "http://x"\n')
    r = lab.frazil("list", env=env)
    assert r.returncode == 2 and "unknown key 'urll'" in r.stderr, r.stderr
    r = lab.frazil("list", env=lab.env(FRAZIL_URL=None, FRAZIL_TOKEN=None, FRAZIL_CONFIG=str(tmp_path / "no.toml")))
    assert r.returncode == 2 and "does not exist" in r.stderr, r.stderr


def test_open_hands_the_recording_to_rerun(lab, job_file, tmp_path):
    """The recording the recorder wrote, downloaded and given to the viewer command:
    here `rerun rrd verify` (footerless, as live recordings are: --check-footers=false), which
    fails on anything but a valid recording."""
    assert RERUN.is_file(), f"{RERUN}: the viewer package (rerun-sdk) is needed"
    lab.cluster.add_recorder()
    # --rerun: the same tiny job finished earlier in this module, before there was a recorder
    # (without it the service would answer with that job, issue 29, and record nothing)
    job_id = first_line(lab.frazil("submit", job_file, "--rerun", "--watch", "--poll", "0.2").stdout)
    with lab.client() as c:
        assert wait_for(lambda: (c.job(job_id).info.recording or False) and c.job(job_id).info.recording.final, 60)
    dest = tmp_path / "x.rrd"
    r = lab.frazil("open", job_id, "--out", dest, env=lab.env(FRAZIL_RERUN=f"{RERUN} rrd verify --check-footers=false"))
    assert r.returncode == 0, r.stdout + r.stderr
    got = dest.read_bytes()
    info = lab.cluster.client(lab.token).get(f"/v1/jobs/{job_id}").json()["recording"]
    assert len(got) == info["bytes"] > 1000 and got == (lab.cluster.data / "jobs" / job_id / "recording.rrd").read_bytes()
    dest.write_bytes(b"XXXX" + got[4:])  # the same command refuses a file that is not a recording
    r = lab.frazil("open", job_id, "--out", tmp_path / "y.rrd", env=lab.env(FRAZIL_RERUN=f"{RERUN} rrd verify --check-footers=false {dest}"))
    assert r.returncode != 0, r.stdout + r.stderr
