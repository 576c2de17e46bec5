"""A lab's record of its runs through the client (issue 29), against a real service and a real
engine worker: `frazil list --where` / `Client.jobs(where=...)` on the filled document (a
default never submitted is found), ids never cut at any width, tags and notes on jobs and
studies, sharing with a second user (what a share grants and what it never does, and an
unshare at once), dedup (`frazil submit` answers with the finished job and runs nothing;
`--rerun` runs it, same bits), `frazil fetch` (job.json filled, submitted.json,
result.xdmf that opens next to result.h5), `frazil show` (provenance), the study summary's
axis columns and the member ETA of a study watch."""
from __future__ import annotations

import io
import json
import pathlib
import re
import subprocess
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pandas as pd
import pytest
from rich.console import Console

from frazil_api import JobPublic
from frazil_client import Client, FrazilError
from frazil_client.progress import watch
from svc_harness import ENGINE, TINY_JOB

# The friction is left out of DEFAULT_MU's document: the engine fills in 0.3 (the schema's
# default), and the record must know it (the issue: 12 jobs matched as submitted, 16 filled).
DEFAULT_MU = {**TINY_JOB, "name": "rec-default"}
MU0 = {**TINY_JOB, "name": "rec-mu0", "material": {"friction": 0.0}}
SWEEP_BASE = {**TINY_JOB, "name": "rec-sweep"}


def first_line(text: str) -> str:
    return text.strip().splitlines()[0].strip()


def ok(r: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert r.returncode == 0, r.stdout + r.stderr
    return r


def refused(r: subprocess.CompletedProcess, *words: str) -> subprocess.CompletedProcess:
    assert r.returncode == 2, r.stdout + r.stderr
    for w in words:
        assert w in r.stderr, (w, r.stderr)
    return r


def column(stdout: str, header: str, job_id: str) -> str:
    """The cell of `frazil list` on the row of job_id, in the column whose heading contains
    `header` (a narrowed column is headed by the last part of its path)."""
    lines = stdout.splitlines()
    start = next(m.start() for m in re.finditer(r"\S+", lines[0]) if header in m.group())
    row = next(line for line in lines if line.startswith(job_id))
    return row[start:].split("  ")[0].strip()


@pytest.fixture(scope="module")
def ran(lab):
    """Two finished jobs of ada's: friction by default (0.3) and friction 0."""
    with lab.client() as c:
        a = c.submit(DEFAULT_MU, rerun=True).wait(poll=0.2, timeout=120)
        b = c.submit(MU0, rerun=True).wait(poll=0.2, timeout=120)
    return a.id, b.id


@pytest.fixture(scope="module")
def sweep(lab):
    with lab.client() as c:
        s = c.study(base=SWEEP_BASE, axes={"material.friction": [0.1, 0.2]}, name="rec sweep")
        s.wait(poll=0.2, timeout=180)
        assert s.state == "finished", s.info
    return s.id


@pytest.fixture(scope="module")
def bob(lab) -> str:
    """A second user of the same lab server: the other side of every share."""
    return lab.cluster.add_user("bob")


def test_list_where_finds_a_default_never_submitted(lab, ran):
    a, b = ran
    r = ok(lab.frazil("list", "--where", "material.friction==0.3", "--field", "time.duration"))
    assert a in r.stdout and b not in r.stdout, r.stdout
    header = r.stdout.splitlines()[0]
    assert "material.friction" in header and "time.duration" in header, header
    assert column(r.stdout, "material.friction", a) == "0.3" and column(r.stdout, "time.duration", a) == "0.03"
    # numeric comparisons and `in`, several where's all holding
    r = ok(lab.frazil("list", "--where", "material.friction < 0.1"))
    assert b in r.stdout and a not in r.stdout, r.stdout
    r = ok(lab.frazil("list", "--where", "material.friction in 0,0.3", "--where", "name==rec-mu0"))
    assert b in r.stdout and a not in r.stdout, r.stdout
    # a path the job schema does not define: the service's 422, naming it
    refused(lab.frazil("list", "--where", "material.frictoin==0.3"), "material.frictoin")
    refused(lab.frazil("list", "--where", "material.friction~0.3"), "material.friction~0.3")

    with lab.client() as c:
        df = c.jobs(where=["material.friction==0.3"], fields=["time.duration"])
        assert isinstance(df, pd.DataFrame) and df.index.name == "id"
        assert a in df.index and b not in df.index and df.attrs["total"] == len(df)
        assert list(df.columns[-2:]) == ["material.friction", "time.duration"]
        # numbers as numbers: a float column, compared as numbers
        assert df["material.friction"].dtype == np.float64 and df["time.duration"].dtype == np.float64
        assert df.loc[a, "material.friction"] == 0.3 and df.loc[a, "time.duration"] == 0.03
        assert df.loc[a, "state"] == "finished" and isinstance(df.loc[a, "created_at"], pd.Timestamp)
        # a mapping: equality, a list value `in`
        only_b = c.jobs(where={"material.friction": [0.0], "name": "rec-mu0"})
        assert list(only_b.index) == [b] and only_b.loc[b, "material.friction"] == 0.0
        # a string field stays a string (restitution.model)
        both = c.jobs(where={"name": ["rec-default", "rec-mu0"]}, fields=["restitution.model"])
        assert set(both.index) == {a, b} and set(both["restitution.model"]) == {"constant"}, both
        # the typed page and the iteration, with the fields on each item
        page = c.job_page(where=["material.friction==0.3"], limit=1)
        assert page.total == len(df) and len(page.items) == 1 and isinstance(page.items[0], JobPublic)
        assert page.items[0].fields == {"material.friction": 0.3}
        assert [j.id for j in c.iter_jobs(where=["material.friction==0.3"], page_size=1)] == list(df.index)
        with pytest.raises(FrazilError) as e:
            c.jobs(where={"material.nope": 1})
        assert e.value.status == 422 and "material.nope" in e.value.message


@pytest.mark.parametrize("width", [80, 60])
def test_list_never_cuts_an_id(lab, ran, sweep, width):
    a, _ = ran
    with lab.client() as c:
        c.job(a).update(tags=["a-rather-long-tag-for-this-narrow-table", "paper:fig1"])
        ids = list(c.jobs().index)
        study_ids = [s.id for s in c.studies().items]
        members = [m.id for m in c.get_study(sweep).members]
    assert set(members) <= set(ids) and any("." in i for i in ids)  # member ids (st-….00) are the longest
    env = lab.env(COLUMNS=str(width))
    for args in (("list",), ("list", "--where", "material.friction>=0", "--field", "time.duration",
                             "--field", "restitution.model"), ("list", "--studies")):
        r = ok(lab.frazil(*args, env=env))
        lines = r.stdout.splitlines()
        assert all(len(line) <= width for line in lines), (width, r.stdout)
        want = study_ids if "--studies" in args else ids
        got = [line.split()[0] for line in lines[1:]]
        assert set(want) <= set(got), (args, want, r.stdout)  # each id whole, as the first cell of its row
        assert "…" not in " ".join(got)
    # the queried field keeps a column at 80 (what was asked for goes last)
    r = ok(lab.frazil("list", "--where", "material.friction==0.3", env=lab.env(COLUMNS="80")))
    assert "friction" in r.stdout.splitlines()[0] and column(r.stdout, "friction", a) == "0.3", r.stdout


def test_tags_and_notes_on_jobs_and_studies(lab, ran, sweep):
    a, b = ran
    with lab.client() as c:
        c.job(a).update(tags=["old", "paper:fig1"])
        c.job(b).update(tags=[])
    r = ok(lab.frazil("tag", a, "--add", "mu", "paper:fig1", "--remove", "old"))
    assert f"{a} tags: mu, paper:fig1" in r.stdout, r.stdout  # the service keeps them sorted
    r = ok(lab.frazil("tag", a, "--remove", "paper:fig1"))
    assert f"{a} tags: mu" in r.stdout, r.stdout
    ok(lab.frazil("tag", b, "--add", "mu", "zero"))
    r = ok(lab.frazil("list", "--tag", "mu"))
    assert a in r.stdout and b in r.stdout
    r = ok(lab.frazil("list", "--tag", "mu", "--tag", "zero"))  # all of them
    assert b in r.stdout and a not in r.stdout, r.stdout
    refused(lab.frazil("tag", a, "--add", "no spaces"), "tags")
    r = ok(lab.frazil("tag", a))
    assert f"{a} tags: mu" in r.stdout
    r = ok(lab.frazil("note", a, "friction by default: the bed of the e sweep"))
    assert f"{a} note: friction by default: the bed of the e sweep" in r.stdout
    r = ok(lab.frazil("show", a))
    rec = json.loads(r.stdout)
    assert rec["tags"] == ["mu"] and rec["note"] == "friction by default: the bed of the e sweep"
    assert "tags: mu" in r.stderr and "note: friction by default" in r.stderr, r.stderr
    # a study
    r = ok(lab.frazil("tag", sweep, "--add", "sweep"))
    assert f"{sweep} tags: sweep" in r.stdout
    ok(lab.frazil("note", sweep, "friction 0.1 and 0.2 on the tiny bed"))
    r = ok(lab.frazil("list", "--studies", "--tag", "sweep"))
    assert sweep in r.stdout and len(r.stdout.strip().splitlines()) == 2, r.stdout
    r = ok(lab.frazil("list", "--studies", "--tag", "nothing-has-this"))
    assert sweep not in r.stdout
    with lab.client() as c:
        job = c.job(b)
        assert job.tag("extra", remove=["zero"]) == ["extra", "mu"] and job.tags == ["extra", "mu"]
        assert job.note("case mu 0") == "case mu 0" and c.job(b).note() == "case mu 0"
        info = job.update(tags=[], note="")
        assert info.tags == [] and info.note == ""
        st = c.get_study(sweep)
        assert st.tags == ["sweep"] and st.note() == "friction 0.1 and 0.2 on the tiny bed"
        assert st.tag("fig2") == ["fig2", "sweep"]
        assert [s.id for s in c.studies(tag="fig2").items] == [sweep]
        with pytest.raises(FrazilError) as e:
            job.update(tags=[f"t{i}" for i in range(33)])  # at most 32
        assert e.value.status == 422 and job.refresh().tags == []


def test_share_with_a_second_user(lab, ran, sweep, bob, tmp_path):
    a, b = ran
    benv = lab.env(FRAZIL_TOKEN=bob)
    refused(lab.frazil("show", a, env=benv), f"no job '{a}'")  # isolation is the default
    r = ok(lab.frazil("share", a, "bob"))
    assert f"{a} shared with bob" in r.stdout, r.stdout
    r = ok(lab.frazil("share", a, "--list"))
    assert f"{a} shared with bob" in r.stdout
    refused(lab.frazil("share", a, "nobody-here"), "nobody-here")

    # bob sees it, lists it with --shared (not among his own), fetches it
    r = ok(lab.frazil("show", a, env=benv))
    assert json.loads(r.stdout)["id"] == a
    r = ok(lab.frazil("list", "--shared", env=benv))
    assert a in r.stdout and b not in r.stdout and "ada" in r.stdout, r.stdout
    assert a not in ok(lab.frazil("list", env=benv)).stdout
    ok(lab.frazil("fetch", a, "--out", tmp_path / "bob", env=benv))
    assert (tmp_path / "bob" / "result.h5").is_file()
    # ... and reruns it: the same document answers with ada's finished job, nothing runs
    r = ok(lab.frazil("submit", tmp_path / "bob" / "job.json", env=benv))
    assert first_line(r.stdout) == a and "nothing ran" in r.stderr and "ada" in r.stderr, r.stdout + r.stderr
    # never changes it: no tag, no note, no share, no cancel, no delete
    refused(lab.frazil("tag", a, "--add", "mine", env=benv))
    refused(lab.frazil("note", a, "mine", env=benv))
    refused(lab.frazil("share", a, "ada", env=benv))
    refused(lab.frazil("cancel", a, env=benv))
    with lab.client() as c_ada, Client(lab.url, bob) as c_bob:
        tags = c_ada.job(a).tags
        job = c_bob.job(a)
        with pytest.raises(FrazilError) as e:
            job.delete()
        assert e.value.status in (403, 404)
        with pytest.raises(FrazilError) as e:
            job.share("bob")
        assert e.value.status in (403, 404)
        assert c_ada.job(a).state == "finished" and c_ada.job(a).tags == tags
        # unshared: gone at bob's next request
        assert c_ada.job(a).share(remove=["bob"]) == {"users": [], "everyone": False}
        with pytest.raises(FrazilError) as e:
            c_bob.job(a)
        assert e.value.status == 404
        assert a not in c_bob.jobs(shared=True).index
        # everyone on the server, and taken back
        r = ok(lab.frazil("share", a, "--everyone"))
        assert f"{a} shared with everyone on the server" in r.stdout
        assert a in c_bob.jobs(shared=True).index
        r = ok(lab.frazil("share", a, "--no-everyone"))
        assert f"{a} shared with no one" in r.stdout
        assert a not in c_bob.jobs(shared=True).index
        # a study: its members come with it, nothing else of ada's does
        st = c_ada.get_study(sweep)
        assert st.share("bob") == {"users": ["bob"], "everyone": False}
        members = [m.id for m in st.members]
        assert [m.id for m in c_bob.get_study(sweep).members] == members
        assert c_bob.job(members[0]).state == "finished"
        with pytest.raises(FrazilError) as e:
            c_bob.job(b)
        assert e.value.status == 404
        r = ok(lab.frazil("show", sweep, env=benv))
        assert json.loads(r.stdout)["id"] == sweep
        refused(lab.frazil("tag", sweep, "--add", "mine", env=benv))
        st.share(remove=["bob"])
        with pytest.raises(FrazilError) as e:
            c_bob.job(members[0])
        assert e.value.status == 404


def test_submit_answers_with_the_finished_job_and_reruns_on_request(lab, ran, tmp_path):
    a, _ = ran
    doc = tmp_path / "a.json"
    doc.write_text(json.dumps(DEFAULT_MU))
    with lab.client() as c:
        before = c.job_page().total
        r = ok(lab.frazil("submit", doc))
        assert first_line(r.stdout) == a, r.stdout
        assert f"{a} already ran this job" in r.stderr and "nothing ran" in r.stderr and "--rerun" in r.stderr, r.stderr
        # key order and number formatting do not matter: the filled form is what is compared
        reordered = {"time": {"duration": 3e-2}, **{k: v for k, v in DEFAULT_MU.items() if k != "time"},
                     "material": {"friction": 0.30}}
        again = c.submit(reordered)
        assert again.reused and again.id == a
        assert c.job_page().total == before  # no new job: nothing ran
        r = ok(lab.frazil("submit", doc, "--rerun", "--watch", "--poll", "0.2"))
        fresh = first_line(r.stdout)
        assert fresh != a and f"{fresh} finished" in r.stdout and "nothing ran" not in r.stderr, r.stdout + r.stderr
        assert c.job_page().total == before + 1
        rerun = c.submit(DEFAULT_MU, rerun=True)
        assert not rerun.reused and rerun.id not in (a, fresh)
        rerun.wait(poll=0.2)
        # the rerun is the same run, bit for bit
        with c.job(a).result(tmp_path / "a.h5") as fa, c.job(fresh).result(tmp_path / "f.h5") as ff:
            for name in fa["series"]:
                assert fa[f"series/{name}"][()].tobytes() == ff[f"series/{name}"][()].tobytes(), name
            last = sorted(fa["snapshots"], key=int)[-1]
            np.testing.assert_array_equal(fa[f"snapshots/{last}/positions"][()], ff[f"snapshots/{last}/positions"][()])


def xdmf_references(path: pathlib.Path) -> list[tuple[str, str, tuple[int, ...]]]:
    """(file, dataset, dimensions) of every HDF DataItem of an XDMF file."""
    refs = []
    for item in ET.parse(path).iter("DataItem"):
        if item.get("Format") == "HDF":
            file, _, dataset = item.text.strip().partition(":")
            refs.append((file, dataset, tuple(int(d) for d in item.get("Dimensions").split())))
    return refs


def test_fetch_writes_the_record_and_result_xdmf(lab, ran, tmp_path):
    a, _ = ran
    out = tmp_path / "a"
    r = ok(lab.frazil("fetch", a, "--out", out))
    names = {p.name for p in out.iterdir()}
    assert names == {"job.json", "submitted.json", "record.json", "series.csv", "result.h5", "result.xdmf"}, names
    filled = json.loads((out / "job.json").read_text())
    submitted = json.loads((out / "submitted.json").read_text())
    record = json.loads((out / "record.json").read_text())
    # job.json is what the engine ran: every default filled in, the seed, the schema version
    assert filled["material"]["friction"] == 0.3 and filled["insertion"]["seed"] == 1 and "schema_version" in filled
    assert "material" not in submitted and submitted["insertion"] == DEFAULT_MU["insertion"]
    assert record["id"] == a and record["job"] == filled and record["provenance"]["segments"]
    # result.xdmf opens next to the fetched result.h5: each reference resolves, shape and all
    refs = xdmf_references(out / "result.xdmf")
    assert refs and {f for f, _, _ in refs} == {"result.h5"}, refs[:3]
    with h5py.File(out / "result.h5", "r") as f:
        for _, dataset, dims in refs:
            assert dataset in f, dataset
            assert f[dataset].shape == dims, (dataset, f[dataset].shape, dims)
    # an unknown series name is refused, with the known ones
    with lab.client() as c:
        with pytest.raises(FrazilError) as e:
            c.job(a).series(["kinetic_energy", "packing_fracton"])
        said = e.value.message + json.dumps(e.value.problem)
        assert e.value.status == 422 and "packing_fracton" in e.value.message and "packing_fraction" in said, said


def test_show_prints_how_the_job_ran(lab, ran):
    a, _ = ran
    version = subprocess.run([str(ENGINE), "--version"], capture_output=True, text=True, timeout=30).stdout
    sha = re.search(r"git ([0-9a-f]{7,40})", version)
    assert sha, version
    r = ok(lab.frazil("show", a))
    prov = json.loads(r.stdout)["provenance"]
    seg = prov["segments"][0]
    assert seg["worker_id"] == "w1" and seg["threads"] >= 1 and seg["simd"], prov
    assert sha.group(1) in r.stderr and f"commit {prov['commit']}" in r.stderr, r.stderr
    want = (f"segment 1 ({seg['kind']}): worker w1 on {seg['host']}, simd {seg['simd']}, {seg['threads']} threads")
    assert want in r.stderr, r.stderr
    assert "shared with no one" in r.stderr  # the owner sees the sharing


def test_study_summary_has_a_numeric_column_per_axis(lab, sweep, tmp_path):
    with lab.client() as c:
        st = c.get_study(sweep)
        df = st.summary()
    assert df.attrs["axes"] == ["material.friction"] and list(df.columns[:2]) == ["label", "material.friction"]
    assert df["material.friction"].dtype == np.float64 and list(df["material.friction"]) == [0.1, 0.2]
    assert list(df.index) == [m.id for m in st.members]
    ok(lab.frazil("fetch", sweep, "--out", tmp_path / "s"))
    head = (tmp_path / "s" / "summary.csv").read_text().splitlines()
    assert "material.friction" in head[0].split(",") and len(head) == 3


def test_study_watch_shows_each_member_eta(lab):
    """The member bars of a study watch carry their own ETA (the member eta_s of the study
    detail): recorded on a terminal console, a running member's line shows `running eta
    H:MM:SS`, which it never did. Each member runs for seconds on an idle machine: 0.4 s of
    simulated time ran in about a second, and a fresh CI machine finished it before the watch,
    which reads member ETAs once a second, saw one (3 s runs for several seconds there); the
    engine's first ETA comes after half a second of measuring, its status once a second, and
    the service takes it in with its next flush."""
    slow = {**TINY_JOB, "name": "eta", "insertion": {"grid": [8, 8, 6], "base_height": 0.03},
            "time": {"duration": 3.0}, "output": {"diagnostics_every": 200, "snapshot_interval": 0.5,
                                                  "checkpoint_interval": 0.5}}
    buf = io.StringIO()
    with lab.client() as c:
        st = c.study(base=slow, axes={"material.friction": [0.05]}, name="eta")  # one member bar is enough
        watch([st], progress=True, timeout=300, poll=0.2,
              console=Console(file=buf, force_terminal=True, width=160, color_system=None))
        assert st.state == "finished", st.info
    text = buf.getvalue()
    member = re.compile(r"friction 0\.05[^\n\r]*running eta \d+:\d\d:\d\d")
    assert member.search(text), text[-3000:]
