"""Session-wide rules of the test run, for every component's tests.

A CI run that is cut off at its time limit prints nothing of pytest's end-of-run summary,
so a failure there is known only by its letter in the progress line. Two rules make every
run say what failed, however it ends:

- each failure is printed the moment it happens (the test, the phase, the end of its
  report), not only in the summary at the end;
- past `FRAZIL_TEST_BUDGET_S` seconds of the session (default 3300) no further test
  starts: the run stops as failed, with its summary and its slowest tests, before an
  outside limit would kill it silently (CI allows 5400 s in all; the builds before pytest
  took 9 min here and may take three times that on a slower machine). A test that hangs
  is ended by pytest-timeout (`--timeout` in the Makefile), which prints every thread's
  stack and goes on with the next test; one stuck where no signal reaches Python (a native
  call that never returns) is ended `HARD_STOP_AFTER_S` later by faulthandler, which
  prints every thread's stack and stops the run.
"""
from __future__ import annotations

import faulthandler
import os
import sys
import time

import pytest

_START = time.monotonic()
_BUDGET_S = float(os.environ.get("FRAZIL_TEST_BUDGET_S", "3300"))
_REPORT_LINES = 40
HARD_STOP_AFTER_S = 120.0


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if not report.failed:
        return
    tr = _reporter
    if tr is None:
        return
    text = report.longreprtext.rstrip().splitlines()
    shown = text[-_REPORT_LINES:]
    tr.write_line("")
    tr.write_line(f"!! FAILED {report.nodeid} ({report.when}, {report.duration:.1f} s, "
                  f"{time.monotonic() - _START:.0f} s into the run); the end of its report:")
    if len(text) > len(shown):
        tr.write_line(f"   [... {len(text) - len(shown)} lines above, in the summary]")
    for line in shown:
        tr.write_line("   " + line[:300])


def pytest_runtest_setup(item: pytest.Item) -> None:
    spent = time.monotonic() - _START
    if spent > _BUDGET_S:
        pytest.exit(f"the run has taken {spent:.0f} s, past its budget of {_BUDGET_S:.0f} s "
                    f"(FRAZIL_TEST_BUDGET_S): stopped before {item.nodeid}", returncode=1)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem):
    timeout = float(item.config.getoption("timeout", None) or 0)
    if timeout > 0:
        faulthandler.dump_traceback_later(timeout + HARD_STOP_AFTER_S, exit=True, file=sys.__stderr__)
    try:
        yield
    finally:
        if timeout > 0:
            faulthandler.cancel_dump_traceback_later()


_reporter = None


@pytest.hookimpl(trylast=True)
def pytest_configure(config: pytest.Config) -> None:
    global _reporter
    _reporter = config.pluginmanager.getplugin("terminalreporter")
