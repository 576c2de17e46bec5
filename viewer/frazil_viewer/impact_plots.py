"""Impact statistics in a recording (proto/impacts.json): bar charts that change over time.

Every statistics message that carries impact statistics (codec.Stats.impacts: the window
since the previous message) is logged at its time as four rr.BarChart entities,

| path | bars |
|---|---|
| `stats/impacts/pair_speed` | 52: new particle-particle contacts by |v_n| (underflow, 50 log bins 1e-4 to 10 m/s, overflow) |
| `stats/impacts/pair_restitution` | 20: by the e chosen for them, bins of 0.05 over [0, 1] |
| `stats/impacts/wall_speed`, `stats/impacts/wall_restitution` | the same for particle-wall contacts |

and `stats/impacts/bins` (static TextDocument) says which bar is which bin. Scrubbing the
timeline shows the window ending there. Only APIs that rerun-sdk 0.23 and 0.46 both have:
rr.BarChart, rr.TextDocument and the streams' log / set_time (recording.py's _Streams).
"""
from __future__ import annotations

from typing import Optional

import numpy as np
import rerun as rr

from frazil_proto import codec
from frazil_proto import impacts as proto

ROOT = "stats/impacts"
BINS = f"{ROOT}/bins"


def entity(field: str) -> str:
    """The entity path of one of codec.IMPACT_FIELDS (pair_speed, ...)."""
    return f"{ROOT}/{field}"


def entities() -> list[str]:
    return [entity(f) for f in codec.IMPACT_FIELDS]


def _bins_text() -> str:
    s, r = proto.speed_labels(), proto.restitution_labels()
    lines = ["# Impact statistics at first touch", "",
             "One bar chart per statistics message: the contacts first touched since the previous one "
             "(proto/impacts.json).", "",
             "**Speed bars** (`*_speed`, |v_n| in m/s): " + ", ".join(f"{k}: {t}" for k, t in enumerate(s)), "",
             "**Restitution bars** (`*_restitution`, e): " + ", ".join(f"{k}: {t}" for k, t in enumerate(r))]
    return "\n".join(lines)


class ImpactCharts:
    """A recording's impact bar charts: the bin legend once, then each window's counts."""

    def __init__(self) -> None:
        self.windows = 0  # statistics messages with impact statistics logged

    def log(self, out: rr.RecordingStream, stats: codec.Stats) -> bool:
        """Logs `stats.impacts` (if any) into `out`, whose time the caller has set to the
        message's; the bin legend with the first. Returns whether anything was logged."""
        counts: Optional[dict] = stats.impacts
        if counts is None:
            return False
        if not self.windows:
            out.log(BINS, rr.TextDocument(_bins_text(), media_type=rr.MediaType.MARKDOWN), static=True)
        for field in codec.IMPACT_FIELDS:
            out.log(entity(field), rr.BarChart(np.asarray(counts[field], dtype=np.uint64)))
        self.windows += 1
        return True


def row(data: Optional[proto.Impacts], k: int) -> Optional[dict]:
    """Row k of a result's /impacts as codec.Stats.impacts (None without impact statistics)."""
    if data is None:
        return None
    return {f: data.counts(*f.split("_", 1))[k] for f in codec.IMPACT_FIELDS}


def views() -> list:
    """Bar chart views of the four entities, for a blueprint (layout.default_blueprint puts
    them in the tabs beside "All series"; rrb.BarChartView is in rerun 0.23 and 0.46)."""
    import rerun.blueprint as rrb
    titles = {"pair_speed": "New pair contacts by |v_n| (bars: <1e-4, 50 log bins to 10 m/s, >=10)",
              "pair_restitution": "New pair contacts by e (20 bins over [0, 1])",
              "wall_speed": "New wall contacts by |v_n|",
              "wall_restitution": "New wall contacts by e"}
    return [rrb.BarChartView(name=titles[f], origin=f"/{entity(f)}") for f in codec.IMPACT_FIELDS]
