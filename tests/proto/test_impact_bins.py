"""frazil_proto.impacts: the bins of proto/impacts.json as Python computes them. The values
below are those engine/tests/test_impact_histogram.cpp (BinsAreThoseOfProtoImpactsJson)
requires of the engine, so both sides bin a speed and an e alike; the edges themselves are
compared bit for bit with what the engine writes into result.h5 (tests/service/test_contract.py)."""
from __future__ import annotations

import math

import numpy as np

from frazil_proto import impacts


def test_edges_and_columns_follow_the_definition():
    se, re_ = impacts.speed_edges(), impacts.restitution_edges()
    assert se.shape == (51,) and se[0] == 1e-4 and se[-1] == 10.0 and np.all(np.diff(se) > 0)
    assert re_.shape == (21,) and re_[0] == 0.0 and re_[10] == 0.5 and re_[-1] == 1.0
    assert (impacts.speed_columns(), impacts.restitution_columns()) == (52, 20)
    assert len(impacts.speed_labels()) == 52 and impacts.speed_labels()[0] == "<0.0001"
    assert impacts.speed_labels()[-1] == ">=10" and impacts.restitution_labels()[-1] == "[0.95, 1]"
    assert impacts.FIELDS == ("pair_speed", "pair_restitution", "wall_speed", "wall_restitution")


def test_a_speed_and_an_e_go_where_the_engine_puts_them():
    for v, col in ((0.0, 0), (0.99e-4, 0), (1e-4, 1), (0.5, 37), (9.99, 50), (10.0, 51), (1e3, 51), (math.nan, 0)):
        assert impacts.speed_column(v) == col, v
    for e, b in ((0.0, 0), (0.049, 0), (0.05, 1), (0.62, 12), (1.0, 19), (math.nan, 0)):
        assert impacts.restitution_bin(e) == b, e
