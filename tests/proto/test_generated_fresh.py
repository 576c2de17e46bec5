"""The committed Python bindings are what proto/tools/generate.sh makes from proto/v1."""
import filecmp
import pathlib
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "proto" / "python" / "frazil_proto" / "v1"


def flatc_208() -> bool:
    flatc = shutil.which("flatc")
    if not flatc:
        return False
    out = subprocess.run([flatc, "--version"], capture_output=True, text=True).stdout
    return "2.0.8" in out


@pytest.mark.skipif(not flatc_208(), reason="flatc 2.0.8 not installed (Debian flatbuffers-compiler)")
def test_generated_python_is_fresh(tmp_path):
    out = tmp_path / "v1"
    subprocess.run([str(ROOT / "proto" / "tools" / "generate.sh"), str(out)], check=True, capture_output=True)
    fresh = sorted(p.name for p in out.iterdir())
    assert fresh == sorted(p.name for p in COMMITTED.iterdir() if p.suffix == ".py")
    _, mismatch, errors = filecmp.cmpfiles(out, COMMITTED, fresh, shallow=False)
    assert not mismatch and not errors, f"stale generated code: run proto/tools/generate.sh ({mismatch + errors})"
