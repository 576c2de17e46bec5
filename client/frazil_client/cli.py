"""`frazil`: the command line of the Frazil client.

    frazil submit JOB.json [--watch]            frazil watch ID        (a job or a study)
    frazil study paper --size reduced [--watch] frazil list [--studies]
    frazil study sweep BASE.json --axis material.friction=0,0.1,0.3
    frazil cancel ID...   frazil fetch ID [--out DIR]   frazil plot ID SERIES...   frazil open ID
    frazil view ID        (the Rerun viewer on a job's or a study's live recording)
    frazil watch ID --view
    frazil continue ID --until T [--watch]      frazil branch ID [PATCH.json] [--at T] [--watch]
    frazil packings upload FILE.h5 [--name N]   frazil packings list   frazil packings rm ID...

The service and the token come from --url/--token, FRAZIL_URL/FRAZIL_TOKEN or the config
file (frazil_client/config.py). Exit status: 0 done, 1 a watched job or study did not
finish, 2 an error (the message says what to do).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
from typing import Any, Optional

from frazil_api import JOB_STATES
from rich.console import Console
from rich.table import Table

from .api import Client, FrazilError, Job, Study, is_study_id
from .live import LiveView, ViewerError
from .live import rerun_command as _rerun_command

out = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)


class UsageError(FrazilError):
    pass


def parse_axis(text: str) -> dict:
    """FIELD=V1,V2,...: each value JSON (0.3, true, {"model": "constant", "e": 0.5}), else a string."""
    field, eq, rhs = text.partition("=")
    if not eq or not field or not rhs:
        raise UsageError(f"--axis {text!r}: want FIELD=V1,V2,... e.g. --axis material.friction=0,0.1,0.3")
    try:
        values = json.loads(f"[{rhs}]")
    except json.JSONDecodeError:
        values = []
        for part in rhs.split(","):
            try:
                values.append(json.loads(part))
            except json.JSONDecodeError:
                values.append(part)
    return {"field": field.strip(), "values": values}


def show_job(j: Job) -> None:
    i = j.info
    line = f"{i.id} {i.state.value}"
    if i.state.value == "finished" and i.wall_seconds is not None:
        line += f" ({i.steps} steps, {i.particles} particles, {i.wall_seconds:.1f} s)"
    elif i.message:
        line += f": {i.message}"
    out.print(line)


def lineage_line(step: dict) -> str:
    """One generation of a job's lineage, as `frazil show` and `frazil branch` print it."""
    what = "continues" if step.get("kind") == "continue" else "branches from"
    t = step.get("parent_time")
    line = f"{step['job']} {what} {step['parent']}" + ("" if t is None else f" at t = {t:g} s")
    if step.get("patch"):
        line += " with patch " + json.dumps(step["patch"], separators=(",", ":"))
    return line


def show_study(s: Study) -> None:
    i = s.info
    counts = ", ".join(f"{k} {v}" for k, v in i.counts.items() if v)
    out.print(f"{i.id} {i.state} ({i.jobs} jobs: {counts})")


def start_view(item) -> LiveView:
    """The Rerun viewer on the item's live recording (`frazil view`, `watch --view`)."""
    try:
        return item.view()
    except FrazilError as e:
        if e.status == 404 and isinstance(item, Job):
            e.hint = ("no recording of this job: a recorder records jobs while the service runs one "
                      "(docs/viewer.md); `frazil list` shows your jobs")
        raise


def end_view(live: LiveView) -> int:
    """Waits for the stream's end, then for the viewer to be closed; the viewer's exit status."""
    if not live.done:
        err.print(f"live view of {live.what}: streaming until its recording is final", markup=False)
    live.wait()
    if live.viewer_closed:
        err.print(f"the viewer was closed before the recording of {live.what} was final "
                  f"({live.bytes} bytes shown)", markup=False)
    return live.sink.wait()


def watch_and_report(c: Client, item, poll: float, view: bool = False) -> int:
    from .progress import watch
    live = start_view(item) if view else None
    try:
        watch([item], progress=True, poll=poll, console=err)
    except BaseException:
        if live is not None:
            live.stop()
        raise
    if isinstance(item, Study):
        show_study(item)
        rc = 0 if item.state == "finished" else 1
    else:
        show_job(item)
        rc = 0 if item.state == "finished" else 1
    if live is not None:
        end_view(live)
    return rc


def cmd_submit(c: Client, a) -> int:
    j = c.submit(a.job, priority=a.priority)
    out.print(j.id)
    return watch_and_report(c, j, a.poll) if a.watch else 0


def cmd_continue(c: Client, a) -> int:
    j = c.job(a.id).continue_(a.until, name=a.name, priority=a.priority)
    out.print(j.id)
    return watch_and_report(c, j, a.poll) if a.watch else 0


def cmd_branch(c: Client, a) -> int:
    parent = c.job(a.id)
    j = parent.branch(a.patch, at=a.at, priority=a.priority)
    out.print(j.id)
    if j.lineage is not None:
        err.print(lineage_line({"job": j.id, **j.lineage}), markup=False)
    return watch_and_report(c, j, a.poll) if a.watch else 0


def cmd_packings_upload(c: Client, a) -> int:
    if a.name is not None and len(a.files) > 1:
        raise UsageError("--name names one packing: upload one file at a time with --name")
    for f in a.files:
        p = c.upload_packing(f, name=a.name)
        out.print(f"{p.id} {p.name} ({p.particles} particles, {', '.join(p.datasets)})")
    return 0


def cmd_packings_list(c: Client, a) -> int:
    t = Table("id", "name", "particles", "datasets", "bytes", "created", box=None)
    for p in c.packings():
        t.add_row(p.id, p.name, str(p.particles), ",".join(p.datasets), str(p.bytes),
                  f"{p.created_at:%Y-%m-%d %H:%M}")
    out.print(t)
    return 0


def cmd_packings_rm(c: Client, a) -> int:
    for pid in a.ids:
        try:
            c.delete_packing(pid)
        except FrazilError as e:
            if e.status == 404:
                e.hint = "`frazil packings list` shows your packings"
            raise
        out.print(f"{pid} deleted")
    return 0


def cmd_study(c: Client, a) -> int:
    if a.kind == "sweep":
        if not a.base:
            raise UsageError("frazil study sweep needs the base job: frazil study sweep BASE.json --axis FIELD=V1,V2")
        if not a.axis:
            raise UsageError("frazil study sweep needs at least one --axis FIELD=V1,V2,...")
        s = c.study(base=a.base, axes=[parse_axis(x) for x in a.axis], name=a.name, priority=a.priority,
                    size=a.size)
    else:
        if a.axis or a.base:
            raise UsageError(f"the preset study {a.kind!r} takes no base or --axis (use frazil study sweep)")
        s = c.study(preset=a.kind, size=a.size, name=a.name, priority=a.priority)
    out.print(s.id)
    if a.verbose:
        for m in s.members:
            out.print(f"  {m.id} {m.label or ''}")
    return watch_and_report(c, s, a.poll) if a.watch else 0


def cmd_watch(c: Client, a) -> int:
    return watch_and_report(c, c.get(a.id), a.poll, view=a.view)


def cmd_view(c: Client, a) -> int:
    """The job's (or study's) recording, live, piped into the viewer's standard input."""
    item = c.get(a.id)
    live = start_view(item)
    try:
        return end_view(live)
    except BaseException:
        live.stop()
        raise


def cmd_list(c: Client, a) -> int:
    if a.studies:
        page = c.studies(limit=a.limit)
        t = Table("id", "name", "state", "jobs", "progress", "created", box=None)
        for s in page.items:
            t.add_row(s.id, s.name, s.state, str(s.jobs), f"{s.progress:.0%}", f"{s.created_at:%Y-%m-%d %H:%M}")
        out.print(t)
        return 0
    page = c.jobs(state=a.state, study=a.study, limit=a.limit)
    t = Table("id", "name", "state", "progress", "eta", "engine", "created", box=None)
    for j in page.items:
        eta = "" if j.eta_s is None or j.state.value != "running" else f"{j.eta_s:.0f} s"
        t.add_row(j.id, j.label or j.name, j.state.value, f"{j.progress:.0%}", eta, j.engine_id or "",
                  f"{j.created_at:%Y-%m-%d %H:%M}")
    out.print(t)
    if page.total > len(page.items):
        err.print(f"{len(page.items)} of {page.total} shown (--limit N for more)")
    return 0


def cmd_cancel(c: Client, a) -> int:
    for i in a.ids:
        item = c.get(i)
        item.cancel()
        if isinstance(item, Study):
            show_study(item)
        else:
            show_job(item)
    return 0


def cmd_fetch(c: Client, a) -> int:
    dest = pathlib.Path(a.out or a.id)
    for p in c.get(a.id).fetch(dest):
        out.print(str(p))
    return 0


def cmd_plot(c: Client, a) -> int:
    item = c.get(a.id)
    dest = pathlib.Path(a.out)
    dest.mkdir(parents=True, exist_ok=True)
    for name in a.series:
        p = dest / f"{a.id}-{name}.png"
        p.write_bytes(item.plot(name))
        out.print(str(p))
    return 0


def rerun_command() -> list[str]:
    try:
        return _rerun_command()
    except ViewerError as e:
        raise UsageError(str(e)) from None


def cmd_open(c: Client, a) -> int:
    if is_study_id(a.id):
        raise UsageError(f"{a.id} is a study: open one of its jobs (frazil watch {a.id} lists them)")
    job = c.job(a.id)
    path = job.recording(a.out)
    out.print(str(path))
    if a.no_viewer:
        return 0
    argv = [*rerun_command(), str(path)]
    try:
        return subprocess.run(argv).returncode
    except OSError as e:
        raise UsageError(f"cannot start the viewer {argv[0]}: {e.strerror}; set FRAZIL_RERUN") from None


def cmd_show(c: Client, a) -> int:
    """The state as JSON on stdout (its `lineage` field included); for a job made from
    another one, its lineage back to a fresh job on stderr, one line a generation."""
    item = c.get(a.id)
    out.print_json(json.dumps(item.info.model_dump(mode="json")))
    if isinstance(item, Job):
        for step in item.ancestry():
            err.print(lineage_line(step), markup=False)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="frazil", description="Frazil client: jobs and studies on a Frazil service.",
                                epilog="Settings: --url/--token, else FRAZIL_URL/FRAZIL_TOKEN, else the config file "
                                       "($FRAZIL_CONFIG or ~/.config/frazil/client.toml: url = \"...\", "
                                       "token = \"...\").")
    p.add_argument("--url", help="the service (default: FRAZIL_URL, the config file, http://127.0.0.1:8000)")
    p.add_argument("--token", help="API token (default: FRAZIL_TOKEN, the config file)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def watched(sp):
        sp.add_argument("--poll", type=float, default=1.0, help="seconds between status reads (default 1)")

    s = sub.add_parser("submit", help="submit a job document (JSON file, - for stdin)")
    s.add_argument("job", metavar="JOB.json")
    s.add_argument("--priority", type=int, default=0, help="-10..10, orders your own jobs")
    s.add_argument("--watch", action="store_true", help="follow it to the end with a progress bar")
    watched(s)
    s.set_defaults(fn=cmd_submit)

    s = sub.add_parser("continue", help="continue a finished job to a later end time: a new job that resumes "
                                        "from its final checkpoint, contacts' history included")
    s.add_argument("id", metavar="ID")
    s.add_argument("--until", type=float, required=True, metavar="T", help="the new end time (s), past the job's end")
    s.add_argument("--name", help="the new job's name (default: the parent's, with the new end)")
    s.add_argument("--priority", type=int, default=0)
    s.add_argument("--watch", action="store_true")
    watched(s)
    s.set_defaults(fn=cmd_continue)

    s = sub.add_parser("branch", help="a new job from a finished job's particles, its document changed by a "
                                      "merge patch (JSON file, - for stdin)")
    s.add_argument("id", metavar="ID")
    s.add_argument("patch", nargs="?", metavar="PATCH.json",
                   help='RFC 7396 merge patch on the parent\'s document, e.g. {"material": {"friction": 0.1}, '
                        '"time": {"duration": 0.1}} (default: none)')
    s.add_argument("--at", type=float, metavar="T", help="start from the parent's snapshot at this time (s); "
                                                          "default: its final state, with the contacts' history")
    s.add_argument("--priority", type=int, default=0)
    s.add_argument("--watch", action="store_true")
    watched(s)
    s.set_defaults(fn=cmd_branch)

    s = sub.add_parser("packings", help="your packings (HDF5 particle files for insertion.packing): "
                                        "upload FILE.h5, list, rm ID")
    psub = s.add_subparsers(dest="action", required=True, metavar="ACTION")
    ps = psub.add_parser("upload", help="upload HDF5 files (positions N x 3; optional radii, velocities, "
                                        "angular_velocities; touching allowed up to 0.01 R); prints each one's id")
    ps.add_argument("files", nargs="+", metavar="FILE.h5")
    ps.add_argument("--name", help="the packing's name (default: the file's name without .h5)")
    ps.set_defaults(fn=cmd_packings_upload)
    ps = psub.add_parser("list", help="your packings")
    ps.set_defaults(fn=cmd_packings_list)
    ps = psub.add_parser("rm", help="delete packings (jobs made from them keep their copy)")
    ps.add_argument("ids", nargs="+", metavar="ID")
    ps.set_defaults(fn=cmd_packings_rm)

    s = sub.add_parser("study", help="a preset study (frazil study paper --size reduced) or a sweep "
                                     "(frazil study sweep BASE.json --axis material.friction=0,0.1,0.3)")
    s.add_argument("kind", metavar="PRESET|sweep", help="a preset's name (paper) or sweep")
    s.add_argument("base", nargs="?", metavar="BASE.json", help="sweep: the base job document")
    s.add_argument("--axis", action="append", metavar="FIELD=V1,V2,...",
                   help="sweep: a field and its values (JSON each); repeat for more axes, first outermost")
    s.add_argument("--size", help="preset size: tiny, reduced or paper")
    s.add_argument("--name")
    s.add_argument("--priority", type=int, default=0)
    s.add_argument("--watch", action="store_true")
    s.add_argument("-v", "--verbose", action="store_true", help="list the member jobs")
    watched(s)
    s.set_defaults(fn=cmd_study)

    s = sub.add_parser("watch", help="a progress bar with ETA for a job or a whole study, until it ends "
                                     "(by the service's events; --poll is for a service without them)")
    s.add_argument("id")
    s.add_argument("--view", action="store_true", help="and the Rerun viewer on its live recording (frazil view)")
    watched(s)
    s.set_defaults(fn=cmd_watch)

    s = sub.add_parser("view", help="the Rerun viewer on a job's or a study's recording, live from the start "
                                    "(piped into `rerun -`; FRAZIL_RERUN: the viewer's command)")
    s.add_argument("id")
    s.set_defaults(fn=cmd_view)

    s = sub.add_parser("list", help="your jobs (newest first), or --studies")
    s.add_argument("--state", action="append", choices=JOB_STATES)
    s.add_argument("--study", help="only this study's members")
    s.add_argument("--studies", action="store_true", help="list studies instead of jobs")
    s.add_argument("--limit", type=int, default=50)
    s.set_defaults(fn=cmd_list)

    s = sub.add_parser("cancel", help="cancel jobs or studies")
    s.add_argument("ids", nargs="+", metavar="ID")
    s.set_defaults(fn=cmd_cancel)

    s = sub.add_parser("fetch", help="download a job's files (job.json, series.csv, result.h5, recording.rrd), "
                                     "or a study's with each member's")
    s.add_argument("id")
    s.add_argument("--out", metavar="DIR", help="default: ./ID")
    s.set_defaults(fn=cmd_fetch)

    s = sub.add_parser("plot", help="PNG plots of series over time (kinetic_energy, mean_speed, ..., cor_profile)")
    s.add_argument("id")
    s.add_argument("series", nargs="+", metavar="SERIES")
    s.add_argument("--out", default=".", metavar="DIR", help="where ID-SERIES.png go (default .)")
    s.set_defaults(fn=cmd_plot)

    s = sub.add_parser("open", help="download a job's recording and open it in Rerun (FRAZIL_RERUN: the viewer)")
    s.add_argument("id")
    s.add_argument("--out", metavar="FILE", help="where the .rrd goes (default: the cache)")
    s.add_argument("--no-viewer", action="store_true", help="only download it")
    s.set_defaults(fn=cmd_open)

    s = sub.add_parser("show", help="a job's or study's full state as JSON; for a continued or branched "
                                    "job, its lineage (parent, parent's time, patch) on stderr")
    s.add_argument("id")
    s.set_defaults(fn=cmd_show)
    return p


def main(argv: Optional[list[str]] = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        with Client(a.url, a.token) as c:
            return a.fn(c, a)
    except FrazilError as e:
        err.print(f"frazil: error: {e.message}", markup=False)
        if e.hint:
            err.print(f"  {e.hint}", markup=False)
        return 2
    except TimeoutError as e:
        err.print(f"frazil: {e}", markup=False)
        return 1
    except KeyboardInterrupt:
        err.print("frazil: interrupted (the job goes on; frazil watch ID follows it again)")
        return 130


if __name__ == "__main__":
    sys.exit(main())
