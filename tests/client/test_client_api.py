"""The Python API (`frazil_client.Client`) against a real service and a real engine worker."""
from __future__ import annotations

import h5py
import numpy as np
import pandas as pd
import pytest

from frazil_client import Client, FrazilError, Job, Study
from frazil_client.api import JobFailed
from frazil_api import ImpactsOut, JobDetail, StudyDetail
from svc_harness import TINY_JOB


def test_submit_wait_series_result(lab, tmp_path):
    with lab.client() as c:
        job = c.submit(TINY_JOB)
        assert isinstance(job, Job) and isinstance(job.info, JobDetail)  # the service's own model
        assert job.wait(progress=True, poll=0.2) is job and job.state == "finished"
        df = job.series()
        assert isinstance(df, pd.DataFrame) and df.index.name == "time" and df.attrs["source"] == "result"
        assert {"kinetic_energy", "mean_speed", "packing_fraction", "step"} <= set(df.columns)
        assert df.index.is_monotonic_increasing and df["step"].dtype == np.int64
        with job.result(tmp_path / "r.h5") as f:
            assert isinstance(f, h5py.File)
            np.testing.assert_array_equal(f["series/time"][:], df.index.to_numpy())
            np.testing.assert_array_equal(f["series/kinetic_energy"][:], df["kinetic_energy"].to_numpy())
            assert isinstance(job.impacts(), ImpactsOut) and job.impacts().source == "result"
            for kind, q in (("pair", "speed"), ("wall", "restitution")):
                fr = job.impacts_frame(kind, q)  # a row per window, a column per bin: result.h5's counts
                np.testing.assert_array_equal(fr.to_numpy(), f[f"impacts/{kind}/{q}"][:])
                np.testing.assert_array_equal(fr.index.to_numpy(), f["impacts/time"][:])
                # speed: 51 edges, 52 columns (under- and overflow); e: 21 edges, 20 columns
                assert fr.attrs["source"] == "result" and len(fr.attrs["edges"]) == fr.shape[1] + (1 if q != "speed" else -1)
            with pytest.raises(ValueError, match="kind"):
                job.impacts_frame("floor")
        ds = job.dataset(tmp_path / "d.h5")  # xarray (h5netcdf): time is the coordinate of every series
        assert list(ds.coords) == ["time"] and ds["kinetic_energy"].dims == ("time",)
        assert set(ds.data_vars) == set(df.columns)
        np.testing.assert_array_equal(ds["time"].to_numpy(), df.index.to_numpy())
        np.testing.assert_array_equal(ds["mean_speed"].to_numpy(), df["mean_speed"].to_numpy())
        only = job.series(["kinetic_energy"])
        assert list(only.columns) == ["step", "kinetic_energy"]
        assert job.plot("mean_speed").startswith(b"\x89PNG")
        done = c.jobs(state=["finished"])  # a DataFrame by id (issue 29); job_page() the typed page
        assert job.id in done.index and (done["state"] == "finished").all()
        assert c.job_page(state=["finished"]).total == len(done)


def test_polling_an_unchanged_job_is_a_304(lab):
    with lab.client() as c:
        # rerun: a job that runs and is read to its end (the same tiny job finished above, and
        # would be answered as it is, issue 29)
        job = c.submit(TINY_JOB, rerun=True).wait(poll=0.2)
        r1 = c.request("GET", f"/v1/jobs/{job.id}")
        etag = r1.headers["etag"]
        r2 = c.request("GET", f"/v1/jobs/{job.id}", headers={"If-None-Match": etag}, expect=(304,))
        assert r2.content == b"" and r2.headers["etag"] == etag
        before = job.info
        assert job.refresh() is before  # kept, not re-read
        r3 = c.request("GET", f"/v1/jobs/{job.id}", headers={"If-None-Match": '"other"'})
        assert r3.status_code == 200 and r3.json()["id"] == job.id


def test_study_sweep_members_summary_series(lab):
    with lab.client() as c:
        study = c.study(base=TINY_JOB, axes={"material.friction": [0.0, 0.3]}, name="mu")
        assert isinstance(study, Study) and isinstance(study.info, StudyDetail)
        assert [m.label for m in study.members] == ["friction 0", "friction 0.3"]
        study.wait(progress=True, poll=0.2)
        assert study.state == "finished"
        summary = study.summary()
        assert list(summary.index) == [m.id for m in study.members]
        assert (summary["state"] == "finished").all()
        series = study.series(["kinetic_energy"])
        assert len(series) == 2 and all(len(df) > 3 for df in series.values())
        jobs = study.jobs()
        assert [j.info.job["material"]["friction"] for j in jobs] == [0.0, 0.3]


def test_cancel_and_failed_wait(lab):
    long = {**TINY_JOB, "insertion": {"grid": [10, 10, 10]}, "time": {"duration": 20.0}}
    with lab.client() as c:
        job = c.submit(long)
        job.cancel()
        assert job.state == "cancelled"
        with pytest.raises(JobFailed, match="cancelled"):
            job.wait()
        assert job.wait(check=False).state == "cancelled"


def test_errors_name_the_field_and_say_what_to_do(lab):
    with lab.client() as c:
        with pytest.raises(FrazilError) as e:
            c.submit({**TINY_JOB, "insertion": {"grid": [4, 0, 3]}})
        assert e.value.status == 422 and e.value.field.startswith("insertion.grid"), e.value
        with pytest.raises(FrazilError) as e:
            c.study(preset="paper", size="huge")
        assert e.value.status == 422 and "huge" in e.value.message
        with pytest.raises(FrazilError) as e:
            c.job("job-000000000000")
        assert e.value.status == 404 and "frazil list" in e.value.hint
    with Client(lab.url, "wrong") as bad:
        with pytest.raises(FrazilError) as e:
            bad.jobs()
        assert e.value.status == 401 and "FRAZIL_TOKEN" in e.value.hint
    with Client("http://127.0.0.1:9", "x") as dead:
        with pytest.raises(FrazilError) as e:
            dead.me()
        assert e.value.status == 0 and "cannot reach" in e.value.message
