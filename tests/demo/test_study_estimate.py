"""The demo's ETA (demo/study_estimate.py): the estimate per case, corrected as cases go."""
from __future__ import annotations

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "demo"))
from study_estimate import COST_PROFILE, CaseClock, cost_done, estimate, remaining  # noqa: E402


def test_cost_profile_runs_from_nothing_to_everything():
    for fr, prof in COST_PROFILE.items():
        assert prof[0] == 0.0 and prof[-1] == 1.0 and prof == sorted(prof), fr
        assert cost_done(0.0, fr) == 0.0 and cost_done(1.0, fr) == 1.0 and cost_done(1.7, fr) == 1.0
        assert cost_done(0.05, fr) == pytest.approx(0.5 * prof[1])


def test_before_anything_runs_the_eta_is_the_estimate():
    est = estimate([(1000, 100, True), (1000, 100, False)] * 3, "paper", 1, 100.0)
    clocks = [CaseClock(est.by_friction[fr], fr) for fr in (True, False) * 3]
    assert remaining(clocks, 1, now=0.0) == pytest.approx(est.seconds)
    # Two workers: the longest-first spread of the estimate.
    est2 = estimate([(1000, 100, True), (1000, 100, False)] * 3, "paper", 2, 100.0)
    assert remaining(clocks, 2, now=0.0) == pytest.approx(est2.seconds)


def test_finished_cases_rescale_the_rest():
    # Three cases of 100 s predicted on one worker; the first took 150 s: 300 s to go.
    clocks = [CaseClock(100.0, True, progress=1.0, started=0.0, ended=150.0, done=True),
              CaseClock(100.0, True), CaseClock(100.0, True)]
    assert remaining(clocks, 1, now=150.0) == pytest.approx(300.0)
    # A failed case (progress below 1) says nothing about the time.
    clocks[0].progress = 0.4
    assert remaining(clocks, 1, now=150.0) == pytest.approx(200.0)


def test_a_running_case_counts_its_cost_not_its_steps():
    # Half the steps done, but (on the profile) only part of the cost: more than half to go.
    fr = False
    behind = cost_done(0.5, fr)
    c = CaseClock(100.0, fr, progress=0.5, started=0.0)
    left = remaining([c], 1, now=100.0 * behind)  # on schedule so far
    assert left == pytest.approx(100.0 * (1 - behind))
    # Twice as slow as the estimate so far: the rest twice as long too.
    slow = remaining([CaseClock(100.0, fr, progress=0.5, started=0.0)], 1, now=200.0 * behind)
    assert behind >= 0.2 and slow == pytest.approx(200.0 * (1 - behind))
    assert left > 60.0  # at half the steps, most of a settle's time is still to come
