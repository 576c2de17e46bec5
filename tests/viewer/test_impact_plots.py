"""Impact statistics in a recording (viewer/frazil_viewer/impact_plots.py): bar charts over time,
from live statistics messages and from a real result.h5 through `convert`."""
from __future__ import annotations

import h5py
import numpy as np

from frazil_proto import codec
from frazil_proto import impacts as proto

from frazil_viewer import impact_plots, readback
from frazil_viewer.recording import JobRecording


def counts(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return {f: rng.integers(0, 9, proto.columns(f.split("_", 1)[1])).astype(np.uint64) for f in codec.IMPACT_FIELDS}


def test_statistics_with_impacts_become_bar_charts_over_time(tmp_path):
    path = tmp_path / "imp.rrd"
    rec = JobRecording("imp-0001", path)
    rec.log_stats(codec.Stats("imp-0001", 0, 0.0, {"kinetic_energy": 1.0}))          # none: nothing logged
    assert rec.impacts.windows == 0
    rec.log_stats(codec.Stats("imp-0001", 100, 5e-4, {"kinetic_energy": 0.5}, impacts=counts(1)))
    rec.log_stats(codec.Stats("imp-0001", 200, 1e-3, {"kinetic_energy": 0.25}, impacts=counts(2)))
    assert rec.impacts.windows == 2
    rec.close()
    s = readback.summarize(path, with_series=False)
    for ent in impact_plots.entities():
        assert ent in s.entities, sorted(s.entities)
        assert ent not in s.static_entities, ent    # on the timelines: it changes over time
    assert impact_plots.BINS in s.static_entities
    # Each window's bars at its own time: the chart changes as the timeline moves.
    rec_back = readback.load(path)
    for field in codec.IMPACT_FIELDS:
        col = rec_back.column(impact_plots.entity(field), "TensorData", static=False)
        assert col.times.tolist() == [5e-4, 1e-3] and col.steps.tolist() == [100, 200], field
        bars = [v.as_py()[0]["buffer"] for v in col.values]
        assert bars == [counts(1)[field].tolist(), counts(2)[field].tolist()], field


def test_a_converted_result_carries_its_impact_rows(tiny_result, tmp_path):
    from frazil_viewer.convert import convert
    with h5py.File(tiny_result, "r") as f:
        assert "impacts" in f and f["impacts/pair/speed"].shape == (len(f["series/time"]), 52)
    out = tmp_path / "conv.rrd"
    convert(tiny_result, out)
    s = readback.summarize(out, with_series=False)
    assert set(impact_plots.entities()) <= set(s.entities)
