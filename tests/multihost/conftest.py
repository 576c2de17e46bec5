"""The multi-host lab (lab.py): a fresh router, service and two workers per test, each in a
network namespace of its own, torn down even when the test fails."""
from __future__ import annotations

import pytest

import lab as lab_mod


@pytest.fixture
def lab(tmp_path, request):
    why = lab_mod.have_root_and_netns()
    if why:
        pytest.skip(f"the multi-host lab {why}")
    assert lab_mod.ZENOHD.is_file(), f"{lab_mod.ZENOHD} is missing: `make zenohd` builds it (make test does)"
    assert lab_mod.ENGINE.is_file(), f"{lab_mod.ENGINE} is missing: run `make build`"
    env = getattr(request, "param", None) or {}
    the_lab = lab_mod.Lab(tmp_path, workers=2, service_env=env)
    try:
        yield the_lab.start()
    finally:
        if request.node.rep_call_failed if hasattr(request.node, "rep_call_failed") else False:
            print(the_lab.logs())
        the_lab.close()


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.when == "call":
        item.rep_call_failed = rep.failed
