"""Fixtures of the viewer-bridge tests (helpers: viewer_support.py).

Makes proto/python, viewer/ and this folder importable without installing them.
"""
from __future__ import annotations

import pathlib
import sys

import pytest

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[1]
for p in (ROOT / "proto" / "python", ROOT / "viewer", HERE, ROOT / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from viewer_support import TINY_JOB, run_engine  # noqa: E402


@pytest.fixture(scope="session")
def tiny_result(tmp_path_factory) -> pathlib.Path:
    """A real result.h5 of the tiny job, made by the real engine, in DATA/jobs/tiny-0001/."""
    data = tmp_path_factory.mktemp("engine-data")
    return run_engine(TINY_JOB, data / "jobs" / "tiny-0001")
