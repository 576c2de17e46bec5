"""Progress bars (rich) for jobs and studies while they run.

The bars follow the item's events (Server-Sent Events, issue 28): each state change and
progress as it happens, with no request per update; only where the service refuses the
stream (an older service, a proxy, the cap on streams) do they read the item every `poll`
seconds. A job's ETA is the engine's own estimate (`eta_s`); a study's is the service's
(`eta_s` of its `study` events), else rich's estimate from how fast its progress moves; each
member bar shows the member's own `eta_s`, read from the study detail when the study's
progress moves (its stream carries no member progress)."""
from __future__ import annotations

import time
from datetime import timedelta
from typing import Optional, Sequence

from rich.console import Console
from rich.progress import BarColumn, Progress, ProgressColumn, TaskProgressColumn, TextColumn
from rich.text import Text

from frazil_api import TERMINAL, StudyDetail

from .errors import StreamRefused


class EtaColumn(ProgressColumn):
    def render(self, task) -> Text:
        eta = task.fields.get("eta")
        if eta is None and task.fields.get("estimate"):
            eta = task.time_remaining
        if task.finished or task.fields.get("state") in TERMINAL:
            return Text(task.fields.get("state", ""), style="progress.remaining")
        if eta is None:
            return Text(f"{task.fields.get('state', '')} eta -:--:--", style="progress.remaining")
        return Text(f"{task.fields.get('state', '')} eta {timedelta(seconds=int(eta))}", style="progress.remaining")


def member_eta(study, member) -> Optional[float]:
    """A study member's seconds left: its `eta_s` (the model's field, else the study detail's
    JSON where the model has none), for a running member only."""
    if member.state.value != "running":
        return None
    eta = getattr(member, "eta_s", None)
    if eta is None and "eta_s" not in type(member).model_fields:
        raw = getattr(study, "_raw", None) or {}
        eta = next((m.get("eta_s") for m in raw.get("members", []) if m.get("id") == member.id), None)
    return eta


def _new_progress(console: Optional[Console]) -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), TaskProgressColumn(), EtaColumn(),
                    console=console or Console(stderr=True), transient=False, refresh_per_second=4)


def _apply(item, ev: dict, etas: dict) -> None:
    """One event into the item's `info` as last read, so that its state, progress and `done`
    are current between reads."""
    kind, data = ev["event"], ev["data"]
    if not isinstance(data, dict):
        return
    info = item.info
    if kind == "study":
        item.info = info.model_copy(update={k: data[k] for k in ("counts", "progress") if k in data})
        etas[item.id] = data.get("eta_s")
        return
    if kind not in ("state", "progress") or not data.get("job_id"):
        return
    members = getattr(info, "members", None)
    rows = list(members) if members is not None else [info]
    for n, row in enumerate(rows):
        if row.id != data["job_id"]:
            continue
        fields = type(row).model_fields
        update = {k: data[k] for k in ("progress", "eta_s", "engine_id", "message") if k in data and k in fields}
        if data.get("state"):
            update["state"] = type(row.state)(data["state"])
            if data["state"] == "finished":
                update["progress"] = 1.0
        rows[n] = row.model_copy(update=update)
    item.info = info.model_copy(update={"members": rows}) if members is not None else rows[0]


# A study's stream says when its progress moved (`study` events) but carries no member's
# progress or ETA: on such an event the bars read the study again, at most this often (s).
MEMBER_READ_S = 1.0


def _follow_events(item, draw, etas: dict, end: Optional[float], timeout: Optional[float],
                   member_bars: bool = False) -> None:
    rest = None if end is None else max(0.0, end - time.monotonic())
    study = member_bars and isinstance(item.info, StudyDetail)
    read_at = time.monotonic()
    try:
        for ev in item.events(timeout=rest):
            _apply(item, ev, etas)
            if (study and ev["event"] == "study" and time.monotonic() - read_at >= MEMBER_READ_S
                    and any(m.state.value == "running" for m in item.info.members)):
                # Each member's progress and eta_s (and the study's state), from the study
                # detail (issue 29: member bars showed no ETA).
                read_at = time.monotonic()
                item.refresh()
            draw(item)
            if ev["event"] == "end":
                break
    except TimeoutError:
        raise TimeoutError(f"{item.id} still running after {timeout} s") from None
    item.refresh()  # the whole state once at the end (message, wall time, recording)
    draw(item)


def watch(items: Sequence, progress: bool = True, timeout: Optional[float] = None, poll: float = 1.0,
          console: Optional[Console] = None, events: bool = True) -> None:
    """Follows each Job or Study until it has ended; draws bars if `progress`. One item is
    followed by its events (unless `events` is False); several, or one whose service
    refuses the stream, are read every `poll` seconds."""
    end = None if timeout is None else time.monotonic() + timeout
    poll = max(poll, 0.05)
    bars = _new_progress(console) if progress else None
    tasks: dict[str, int] = {}
    etas: dict[str, Optional[float]] = {}

    def draw(item) -> None:
        if bars is None:
            return
        if isinstance(item.info, StudyDetail):  # a Study (api.py), known by its model: no import of api
            info = item.info
            key = item.id
            if key not in tasks:
                tasks[key] = bars.add_task(f"{item.id} ({info.jobs} jobs)", total=1.0, estimate=True)
            bars.update(tasks[key], completed=info.progress, state=info.state, eta=etas.get(key))
            for m in info.members:
                k = m.id
                if k not in tasks:
                    tasks[k] = bars.add_task(f"  {m.label or m.id}", total=1.0)
                done = m.state.value == "finished"
                # Each member's own ETA (its eta_s in the study detail and its progress events,
                # issue 29): a bar without one said nothing of how long that case has left.
                bars.update(tasks[k], completed=1.0 if done else m.progress, state=m.state.value,
                            eta=member_eta(item, m))
        else:
            info = item.info
            if item.id not in tasks:
                tasks[item.id] = bars.add_task(item.id, total=1.0)
            done = info.state.value == "finished"
            bars.update(tasks[item.id], completed=1.0 if done else info.progress, state=info.state.value,
                        eta=info.eta_s)

    if bars is not None:
        bars.start()
    try:
        for item in items:
            # Read once where the item looks ended: what was last read may be stale (a study
            # that a continuation or a new member joined since).
            if item.info is None or item.done:
                item.refresh()
        if events and len(items) == 1 and not items[0].done:
            draw(items[0])
            try:
                _follow_events(items[0], draw, etas, end, timeout, member_bars=bars is not None)
                return
            except StreamRefused:
                pass  # an older service, or a proxy that refuses the stream: poll
        while True:
            pending = False
            for item in items:
                if not item.done:
                    item.refresh()
                draw(item)
                pending = pending or not item.done
            if not pending:
                return
            if end is not None and time.monotonic() > end:
                raise TimeoutError(f"{', '.join(i.id for i in items)} still running after {timeout} s")
            time.sleep(poll)
    finally:
        if bars is not None:
            bars.stop()
