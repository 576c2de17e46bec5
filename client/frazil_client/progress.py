"""Progress bars (rich) for jobs and studies while they run.

A job's ETA is the engine's own estimate (`eta_s`); a study's is rich's estimate from how
fast the study's progress moves, since queued members have none yet."""
from __future__ import annotations

import time
from datetime import timedelta
from typing import Optional, Sequence

from rich.console import Console
from rich.progress import BarColumn, Progress, ProgressColumn, TaskProgressColumn, TextColumn
from rich.text import Text

from .api import TERMINAL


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


def _new_progress(console: Optional[Console]) -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), TaskProgressColumn(), EtaColumn(),
                    console=console or Console(stderr=True), transient=False, refresh_per_second=4)


def watch(items: Sequence, progress: bool = True, timeout: Optional[float] = None, poll: float = 1.0,
          console: Optional[Console] = None) -> None:
    """Polls each Job or Study until it has ended; draws bars if `progress`."""
    from .api import Study
    end = None if timeout is None else time.monotonic() + timeout
    poll = max(poll, 0.05)
    bars = _new_progress(console) if progress else None
    tasks: dict[str, int] = {}

    def draw(item) -> None:
        if bars is None:
            return
        if isinstance(item, Study):
            info = item.info
            key = item.id
            if key not in tasks:
                tasks[key] = bars.add_task(f"{item.id} ({info.jobs} jobs)", total=1.0, estimate=True)
            bars.update(tasks[key], completed=info.progress, state=info.state)
            for m in info.members:
                k = m.id
                if k not in tasks:
                    tasks[k] = bars.add_task(f"  {m.label or m.id}", total=1.0)
                done = m.state.value == "finished"
                bars.update(tasks[k], completed=1.0 if done else m.progress, state=m.state.value)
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
        while True:
            pending = False
            for item in items:
                if item.info is None or not item.done:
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
