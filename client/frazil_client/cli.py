"""`frazil`: the command line of the Frazil client.

    frazil submit JOB.json [--watch]            frazil watch ID        (a job or a study)
    frazil study paper --size reduced [--watch] frazil list [--studies]
    frazil study sweep BASE.json --axis material.friction=0,0.1,0.3
    frazil cancel ID...   frazil fetch ID [--out DIR]   frazil plot ID SERIES...   frazil open ID
    frazil view ID        (the Rerun viewer on a job's or a study's live recording)
    frazil watch ID --view
    frazil continue ID --until T [--watch]      frazil branch ID [PATCH.json] [--at T] [--watch]
    frazil packings upload FILE.h5 [--name N]   frazil packings list   frazil packings rm ID...
    frazil list --where 'material.friction==0.3' [--where ...] [--field PATH] [--tag T] [--shared]
    frazil tag ID --add T... [--remove T...]    frazil note ID TEXT
    frazil share ID USER... [--everyone] [--remove USER] [--list]
    frazil submit JOB.json --rerun              (run again what already finished with the same document)

The service and the token come from --url/--token, FRAZIL_URL/FRAZIL_TOKEN or the config
file (frazil_client/config.py). Exit status: 0 done, 1 a watched job or study did not
finish, 2 an error (the message says what to do).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import subprocess
import sys
from typing import Any, Optional

from frazil_api import JOB_STATES
from rich.console import Console
from rich.table import Table

from .api import Client, FrazilError, Job, Study, is_study_id, where_paths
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
    j = c.submit(a.job, priority=a.priority, rerun=a.rerun)
    out.print(j.id)
    if j.reused:
        # Dedup (issue 29): the service ran nothing; say which job answers and how to run anyway.
        i = j.info
        whose = "" if i.owner == c_me_name(c) else f" (by {i.owner}, shared with you)"
        ended = f" at {i.finished_at:%Y-%m-%d %H:%M}" if i.finished_at else ""
        err.print(f"{j.id}{whose} already ran this job (the same filled document and engine build) and "
                  f"finished{ended}: nothing ran now, its results are these. `frazil submit --rerun` runs it again.",
                  markup=False)
    return watch_and_report(c, j, a.poll) if a.watch else 0


def c_me_name(c: Client) -> str:
    try:
        return c.me().name
    except FrazilError:
        return ""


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
    if a.kind != "calibrate" and (a.param or a.target or a.trials is not None):
        raise UsageError("--param, --target and --trials belong to frazil study calibrate")
    if a.kind == "calibrate":
        return cmd_calibrate(c, a)
    if a.kind == "sweep":
        if not a.base:
            raise UsageError("frazil study sweep needs the base job: frazil study sweep BASE.json --axis FIELD=V1,V2")
        if not a.axis:
            raise UsageError("frazil study sweep needs at least one --axis FIELD=V1,V2,...")
        s = c.study(base=a.base, axes=[parse_axis(x) for x in a.axis], name=a.name, priority=a.priority,
                    size=a.size, rerun=a.rerun)
    else:
        if a.axis or a.base:
            raise UsageError(f"the preset study {a.kind!r} takes no base or --axis (use frazil study sweep)")
        s = c.study(preset=a.kind, size=a.size, name=a.name, priority=a.priority, rerun=a.rerun)
    out.print(s.id)
    if a.verbose:
        for m in s.members:
            out.print(f"  {m.id} {m.label or ''}")
    return watch_and_report(c, s, a.poll) if a.watch else 0


def cmd_calibrate(c: Client, a) -> int:
    from .calibration_args import parse_param, parse_target
    if not a.base:
        raise UsageError("frazil study calibrate needs the base job: frazil study calibrate BASE.json "
                         "--param restitution.e=0.3:0.95 --target packing_fraction@0.5=0.585+-0.005 --trials 40")
    if not a.param or not a.target or a.trials is None:
        raise UsageError("frazil study calibrate needs --param FIELD=LOW:HIGH, --target ... and --trials N")
    if a.axis:
        raise UsageError("a calibration takes --param, not --axis")
    s = c.calibrate(a.base, [parse_param(p) for p in a.param], [parse_target(x) for x in a.target], a.trials,
                    a.parallel, sampler=a.sampler, pruner=a.pruner, seed=a.seed, sensitivity=a.sensitivity,
                    name=a.name, priority=a.priority, rerun=a.rerun)
    out.print(s.id)
    if not a.watch:
        return 0
    rc = watch_and_report(c, s, a.poll)
    show_calibration(s)
    return rc


def show_calibration(s: Study) -> None:
    """The trial table and the best parameters of a calibration study."""
    s.refresh()
    cal = s.calibration
    if cal is None:
        return
    fields = [p["field"] for p in s.info.spec["calibrate"]["parameters"]]
    t = Table("trial", "state", *fields, "loss", "job", box=None)
    for r in cal.trials:
        t.add_row(str(r.number), r.state, *(f"{r.params.get(f, float('nan')):.5g}" for f in fields),
                  "" if r.loss is None else f"{r.loss:.4g}", r.job_id or "")
    out.print(t)
    if cal.best_params:
        best = ", ".join(f"{k} = {v:.5g}" for k, v in cal.best_params.items())
        out.print(f"best: {best} (loss {cal.best_loss:.4g}, trial {cal.best_trial}); "
                  f"{cal.trials_pruned} pruned, {cal.trials_failed} failed; calibrated run {cal.calibrated_job_id}")
        for v in cal.calibrated:
            ok = "within sigma" if v.within_sigma else "OUTSIDE sigma"
            out.print(f"  {v.name}: r^2 = {v.residual_squared:.3g} ({ok})" if v.residual_squared is not None
                      else f"  {v.name}: no value")
    else:
        out.print(f"no trial completed ({cal.state}: {cal.message})")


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


def terminal_width() -> int:
    return max(20, shutil.get_terminal_size((80, 24)).columns)


class Col:
    """A column of `frazil list`: its cells, how far it may be shortened (to `least`
    characters, with …; None: not at all, such a column is dropped instead) and its rank when
    the table is too wide (lower is dropped first). The id is kept whole and never dropped
    (issue 29: a cut id cannot be copied)."""

    def __init__(self, header: str, cells: list[str], rank: int, least: Optional[int] = None, keep: bool = False,
                 right: bool = False, short: Optional[str] = None):
        self.header, self.cells, self.rank, self.keep, self.right = header, cells, rank, keep, right
        self.short = short or header  # the header where the column is narrower than it
        self.width = max([len(header), *map(len, cells)])
        self.least = self.width if least is None or keep else min(least, self.width)

    def title(self) -> str:
        return self.header if len(self.header) <= self.width else cut(self.short, self.width)


def fit(cols: list[Col], width: int, gap: int = 2) -> list[Col]:
    """The columns that fit in `width`, with their widths: shorten a column a character at a
    time (each down to its least; a field's column to its short header first, then the
    widest), then drop the lowest-ranked column and start over, until the table fits or only
    the kept columns are left (which are then printed whole however wide: an id is never cut)."""
    cols = list(cols)

    def total() -> int:
        return sum(c.width for c in cols) + gap * (len(cols) - 1)

    while total() > width:
        shrink = [c for c in cols if c.width > c.least]
        # First the columns that lose nothing but a header's prefix (material.friction ->
        # friction), then the widest.
        shrink = [c for c in shrink if c.short != c.header] or shrink
        if shrink:
            max(shrink, key=lambda c: (c.width, -c.rank)).width -= 1
            continue
        drop = [c for c in cols if not c.keep]
        if not drop:
            break
        cols.remove(min(drop, key=lambda c: c.rank))
        for c in cols:  # give the columns left their room back, then shorten again
            c.width = max([len(c.header), *map(len, c.cells)])
    return cols


def cut(text: str, width: int) -> str:
    return text if len(text) <= width else text[:max(0, width - 1)] + "…"


def print_table(cols: list[Col], width: Optional[int] = None) -> None:
    cols = fit(cols, width or terminal_width())
    rows = len(cols[0].cells) if cols else 0

    def line(cells: list[str]) -> str:
        parts = []
        for c, text in zip(cols, cells):
            text = cut(text, c.width)
            parts.append(text.rjust(c.width) if c.right else text.ljust(c.width))
        return "  ".join(parts).rstrip()

    out.print(line([c.title() for c in cols]), markup=False)
    for n in range(rows):
        out.print(line([c.cells[n] for c in cols]), markup=False)


def cell(v: Any) -> str:
    """A queried field's value as `frazil list` shows it: strings bare, numbers as %g where
    that loses nothing, anything else as compact JSON."""
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    if isinstance(v, float) and float(f"{v:g}") == v:
        return f"{v:g}"
    return json.dumps(v, separators=(",", ":"))


def cmd_list(c: Client, a) -> int:
    if a.studies:
        if a.where or a.field or a.shared:
            raise UsageError("--where, --field and --shared query jobs: leave out --studies (studies take --tag)")
        page = c.studies(limit=a.limit, tag=a.tag)
        items = page.items
        raw_tags = [list(getattr(s, "tags", None) or []) for s in items]
        print_table([
            Col("id", [s.id for s in items], 100, keep=True),
            Col("name", [s.name for s in items], 50, least=8),
            Col("state", [s.state for s in items], 90),
            Col("jobs", [str(s.jobs) for s in items], 70, right=True),
            Col("progress", [f"{s.progress:.0%}" for s in items], 60, right=True),
            Col("tags", [",".join(t) for t in raw_tags], 40, least=6),
            Col("created", [f"{s.created_at:%Y-%m-%d %H:%M}" for s in items], 10)])
        if page.total > len(items):
            err.print(f"{len(items)} of {page.total} shown (--limit N for more)")
        return 0
    fields = list(dict.fromkeys([*where_paths(a.where or []), *(a.field or [])]))
    page = c._job_page_json(a.state, a.study, a.limit, 0, a.where, a.tag, fields or None, a.shared)
    items = page["items"]
    me = c_me_name(c) if a.shared else ""
    cols = [Col("id", [j["id"] for j in items], 100, keep=True),
            Col("name", [j.get("label") or j.get("name") or "" for j in items], 50, least=8),
            Col("state", [j["state"] for j in items], 90)]
    if a.shared:
        cols.append(Col("owner", [("" if j["owner"] == me else j["owner"]) for j in items], 55, least=6))
    # The queried fields rank next to the state: they are what was asked for.
    for n, path in enumerate(fields):
        # Narrowed, a field's column is headed by its last part (friction for material.friction)
        # and keeps room for it, so that the values asked for stay readable.
        last = path.rsplit(".", 1)[-1]
        cells = [cell((j.get("fields") or {}).get(path)) for j in items]
        cols.append(Col(path, cells, 85 - n, least=min(12, max([len(last), *map(len, cells)])), short=last))
    cols += [Col("progress", [f"{j['progress']:.0%}" for j in items], 45, least=4, right=True, short="done"),
             Col("eta", [("" if j.get("eta_s") is None or j["state"] != "running" else f"{j['eta_s']:.0f} s")
                         for j in items], 30, right=True),
             Col("tags", [",".join(j.get("tags") or []) for j in items], 40, least=6),
             Col("engine", [j.get("engine_id") or "" for j in items], 20, least=6),
             Col("created", [j["created_at"][:16].replace("T", " ") for j in items], 10)]
    print_table(cols)
    if page["total"] > len(items):
        err.print(f"{len(items)} of {page['total']} shown (--limit N for more)")
    return 0


def cmd_tag(c: Client, a) -> int:
    item = c.get(a.id)
    tags = item.tag(*(a.add or []), remove=a.remove or []) if (a.add or a.remove) else item.tags
    out.print(f"{item.id} tags: {', '.join(tags) if tags else '(none)'}", markup=False)
    return 0


def cmd_note(c: Client, a) -> int:
    item = c.get(a.id)
    text = item.note(a.text)
    out.print(f"{item.id} note: {text}" if text else f"{item.id} note: (none)", markup=False)
    return 0


def sharing_line(any_id: str, sh: dict) -> str:
    who = list(sh.get("users") or [])
    if sh.get("everyone"):
        who = ["everyone on the server", *who]
    return f"{any_id} shared with {', '.join(who)}" if who else f"{any_id} shared with no one"


def cmd_share(c: Client, a) -> int:
    item = c.get(a.id)
    if a.list and (a.users or a.remove or a.everyone is not None):
        raise UsageError("--list only shows the sharing: leave out the users, --everyone and --remove")
    if a.list or not (a.users or a.remove or a.everyone is not None):
        sh = item.sharing()
    else:
        sh = item.share(*a.users, everyone=a.everyone, remove=a.remove or [])
    out.print(sharing_line(item.id, sh), markup=False)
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


def provenance_lines(prov: Optional[dict]) -> list[str]:
    """How a job ran (issue 29), one line for the build and one per segment (the first run,
    then each resume or continuation): worker, host, instruction-set path, threads, steps
    and wall time."""
    if not prov:
        return ["provenance: none yet (it comes with the result)"]
    commit = prov.get("commit") or "?"
    line = f"engine {prov.get('engine_version') or '?'}, commit {commit}"
    if prov.get("build_info"):
        line += f", build {prov['build_info']}"
    if prov.get("wall_seconds") is not None:
        line += f", wall {prov['wall_seconds']:.1f} s"
    lines = [line]
    for n, seg in enumerate(prov.get("segments") or [], 1):
        steps = ""
        if seg.get("first_step") is not None and seg.get("last_step") is not None:
            steps = f", steps {seg['first_step']}-{seg['last_step']}"
        wall = "" if seg.get("wall_seconds") is None else f", {seg['wall_seconds']:.1f} s"
        lines.append(f"  segment {n} ({seg.get('kind') or 'run'}): worker {seg.get('worker_id') or '?'} on "
                     f"{seg.get('host') or '?'}, simd {seg.get('simd') or '?'}, {seg.get('threads') or '?'} "
                     f"threads{steps}{wall}")
    return lines


def record_lines(item) -> list[str]:
    """Tags, note and (for the owner) sharing of a job or a study."""
    tags = item.tags
    lines = [f"tags: {', '.join(tags) if tags else '(none)'}"]
    note = item._field("note")
    if note:
        lines.append(f"note: {note}")
    sh = item._field("sharing")
    if isinstance(sh, dict):
        lines.append(sharing_line(item.id, sh))
    return lines


def cmd_show(c: Client, a) -> int:
    """The state as JSON on stdout (the service's whole record: the filled document, the
    submitted one, provenance, tags, note, sharing, lineage); on stderr, for people: how it
    ran, its tags, note and sharing, and for a job made from another one its lineage back to a
    fresh job, one line a generation."""
    item = c.get(a.id)
    out.print_json(json.dumps(item._raw or item.info.model_dump(mode="json")))
    if isinstance(item, Job):
        for line in provenance_lines(item._field("provenance")):
            err.print(line, markup=False)
    for line in record_lines(item):
        err.print(line, markup=False)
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
    s.add_argument("--rerun", action="store_true",
                   help="run it even if a finished job (yours or shared with you) has the same filled document and "
                        "engine build; without it that job answers and nothing runs")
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

    s = sub.add_parser("study", help="a preset study (frazil study paper --size reduced), a sweep "
                                     "(frazil study sweep BASE.json --axis material.friction=0,0.1,0.3) or a "
                                     "calibration (frazil study calibrate BASE.json --param restitution.e=0.3:0.95 "
                                     "--target packing_fraction@0.5=0.585+-0.005 --trials 40 --parallel 2)")
    s.add_argument("kind", metavar="PRESET|sweep|calibrate", help="a preset's name (paper), sweep or calibrate")
    s.add_argument("base", nargs="?", metavar="BASE.json", help="sweep, calibrate: the base job document")
    s.add_argument("--param", action="append", metavar="FIELD=LOW:HIGH[:log]",
                   help="calibrate: a number field and its bounds (repeat for more), e.g. restitution.e=0.3:0.95")
    s.add_argument("--target", action="append", metavar="QUANTITY=VALUE+-SIGMA",
                   help="calibrate: a measurement (repeat for more): SERIES@TIME=VALUE+-SIGMA, "
                        "SERIES=CURVE.csv+-SIGMA[:log], STATISTIC[@TIME]=VALUE+-SIGMA; *WEIGHT at the end "
                        "(docs/calibration.md)")
    s.add_argument("--trials", type=int, help="calibrate: the budget of trials")
    s.add_argument("--parallel", type=int, default=1, help="calibrate: trials at once (default 1)")
    s.add_argument("--sampler", default="tpe", help="calibrate: tpe (default), cmaes or random")
    s.add_argument("--pruner", default="median", help="calibrate: median (default) or none")
    s.add_argument("--seed", type=int, default=0, help="calibrate: the sampler's seed (default 0)")
    s.add_argument("--sensitivity", type=float, metavar="STEP",
                   help="calibrate: after the calibrated run, each parameter moved STEP x its range either way "
                        "(the sensitivity table), e.g. 0.1")
    s.add_argument("--axis", action="append", metavar="FIELD=V1,V2,...",
                   help="sweep: a field and its values (JSON each); repeat for more axes, first outermost")
    s.add_argument("--size", help="preset size: tiny, reduced or paper")
    s.add_argument("--name")
    s.add_argument("--priority", type=int, default=0)
    s.add_argument("--watch", action="store_true")
    s.add_argument("-v", "--verbose", action="store_true", help="list the member jobs")
    s.add_argument("--rerun", action="store_true", help="run every member, even one that already ran (same filled "
                                                        "document and engine build); without it such a member "
                                                        "takes that job's results")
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

    s = sub.add_parser("list", help="your jobs (newest first), or --studies; --where queries any field of the "
                                    "filled document (defaults counted)")
    s.add_argument("--state", action="append", choices=JOB_STATES)
    s.add_argument("--study", help="only this study's members")
    s.add_argument("--studies", action="store_true", help="list studies instead of jobs")
    s.add_argument("--where", action="append", metavar="EXPR",
                   help="PATH OP VALUE with OP one of == != < <= > >=, or 'PATH in V1,V2' (e.g. "
                        "'material.friction==0.3', 'restitution.model in higa,constant'); repeat: all must hold; "
                        "each PATH becomes a column")
    s.add_argument("--field", action="append", metavar="PATH", help="a column for this field (e.g. time.duration)")
    s.add_argument("--tag", action="append", metavar="T", help="only those with this tag (repeat: all of them)")
    s.add_argument("--shared", action="store_true", help="also the jobs others shared with you")
    s.add_argument("--limit", type=int, default=50)
    s.set_defaults(fn=cmd_list)

    s = sub.add_parser("tag", help="a job's or study's tags: --add T..., --remove T... (none: show them)")
    s.add_argument("id")
    s.add_argument("--add", nargs="+", action="extend", metavar="T",
                   help="tags to add: 1-64 characters of letters, digits and _ . : - (at most 32)")
    s.add_argument("--remove", nargs="+", action="extend", metavar="T", help="tags to remove")
    s.set_defaults(fn=cmd_tag)

    s = sub.add_parser("note", help="set a job's or study's note ('' clears it)")
    s.add_argument("id")
    s.add_argument("text", metavar="TEXT")
    s.set_defaults(fn=cmd_note)

    s = sub.add_parser("share", help="share a job or study read-only with users (they can see, fetch, plot, branch "
                                     "and rerun it, never cancel or delete it); none given: show the sharing")
    s.add_argument("id")
    s.add_argument("users", nargs="*", metavar="USER", help="user names to add")
    s.add_argument("--everyone", action=argparse.BooleanOptionalAction, default=None,
                   help="with everyone on the server (--no-everyone takes that back)")
    s.add_argument("--remove", action="append", metavar="USER", help="unshare with this user (repeat)")
    s.add_argument("--list", action="store_true", help="only show who has it")
    s.set_defaults(fn=cmd_share)

    s = sub.add_parser("cancel", help="cancel jobs or studies")
    s.add_argument("ids", nargs="+", metavar="ID")
    s.set_defaults(fn=cmd_cancel)

    s = sub.add_parser("fetch", help="download a job's files (job.json: the filled document it ran, "
                                     "submitted.json, record.json, series.csv, result.h5, result.xdmf, "
                                     "recording.rrd), or a study's with each member's")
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

    s = sub.add_parser("show", help="a job's or study's full record as JSON; on stderr its provenance (engine "
                                    "commit, each segment's worker, host, SIMD path, threads, wall time), tags, "
                                    "note, sharing and lineage")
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
