"""A job's impact statistics per contact at first touch (proto/impacts.json), wherever they
are now: result.h5 /impacts once the run finished, else the service's record of the
Statistics stream (stream_series.py: one row per diagnostics row, each message's
Statistics.impacts), the way a job's series are found (results.py). Never the engine's
checkpoint: its private resume format.

The record has only the rows the service received: rows published while it was down are
missing there (a window's counts with them) and only result.h5 has every one.
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass
from typing import Optional

import numpy as np

from frazil_proto import impacts as impact_bins

from . import stream_series, untrusted_files
from .results import RESULT, NoResult, series_source

# The plot's phases: the run cut into thirds of its simulated time, each the sum of the
# diagnostics windows whose end falls in it (for the paper's cases roughly: before, during
# and after the bed forms; demo/figure3.py cuts by kinetic energy instead).
PHASES = ("early", "middle", "late")


@dataclass(frozen=True)
class ImpactSource:
    """`kind` RESULT (path: result.h5) or STREAM (path: the record in the job's folder)."""
    kind: str
    path: pathlib.Path

    def read(self) -> impact_bins.Impacts:
        """The rows; NoResult if there are none (an engine from before impact statistics)
        or the file cannot be read."""
        try:
            data = (read_result_impacts(self.path) if self.kind == RESULT
                    else stream_series.read_impacts(self.path.parent))
        except stream_series.RecordError as e:
            raise NoResult(str(e)) from None
        except (OSError, KeyError, ValueError) as e:  # UntrustedFileError is a ValueError
            raise NoResult(f"cannot read the impact statistics of {self.path.name}: {e}") from None
        if data is None:
            raise NoResult(f"{self.path.name} has no impact statistics (an engine from before them)")
        return data

    def mtime(self) -> float:
        return self.path.stat().st_mtime


def read_result_impacts(path: pathlib.Path) -> Optional[impact_bins.Impacts]:
    """result.h5 /impacts as frazil_proto.impacts.read lays it out, the file opened as a
    worker's, untrusted (untrusted_files.py; issue 27, findings 2 and 3): hard links only,
    unfiltered and fully stored, so no read makes more bytes than the file holds."""
    budget = path.stat().st_size
    with untrusted_files.open_file(path) as f:
        g = untrusted_files.member(f, impact_bins.GROUP)
        if g is None:
            return None

        def column(name: str, dtype):
            a = untrusted_files.read_dataset(g, name, max_bytes=budget, dtype=dtype, what=f"/impacts/{name}")
            if a is None:
                raise KeyError(f"/impacts/{name} is missing")
            return a

        return impact_bins.Impacts(time=column("time", np.float64),
                                   **{f"{k}_{q}": column(f"{k}/{q}", np.uint64)
                                      for k in impact_bins.KINDS for q in impact_bins.QUANTITIES})


def impact_source(job_dir: pathlib.Path) -> Optional[ImpactSource]:
    """Where the series are (results.series_source: result.h5, else the stream's record,
    else None): the impact statistics travel with them."""
    src = series_source(job_dir)
    return ImpactSource(src.kind, src.path) if src else None


def phases(time: np.ndarray) -> list[tuple[str, float, float, np.ndarray]]:
    """(name, t_from, t_to, row mask) for the early, middle and late third of the run; the
    first third includes t = 0 (the contacts in touch at the start)."""
    if time.size == 0:
        return []
    end = float(time[-1])
    cuts = [end * k / len(PHASES) for k in range(len(PHASES) + 1)]
    return [(name, cuts[k], cuts[k + 1], (time <= cuts[k + 1]) & ((time > cuts[k]) if k else True))
            for k, name in enumerate(PHASES)]
