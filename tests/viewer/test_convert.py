"""`frazil-record convert` on a real result.h5, read back with rerun's own API and CLI."""
from __future__ import annotations

import subprocess

import h5py

from viewer_support import check_recording, record_cmd, rerun_cli, subprocess_env

from frazil_viewer import readback


def test_convert_matches_result(tiny_result, tmp_path):
    out = tmp_path / "out.rrd"
    r = subprocess.run(record_cmd() + ["convert", str(tiny_result), "-o", str(out)], capture_output=True,
                       text=True, env=subprocess_env(), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "5 frames" in r.stdout
    s = check_recording(out, tiny_result, recording_id="tiny-0001")
    assert len(s.frame_times) == 5 and len(s.series["kinetic_energy"][0]) == 21
    texts = readback.read_texts(out)
    assert texts[0].startswith("converted from result.h5") and texts[-1] == "finished"


def test_rerun_cli_reads_the_file(tiny_result, tmp_path):
    rerun = rerun_cli()
    out = tmp_path / "out.rrd"
    from frazil_viewer.convert import convert
    convert(tiny_result, out)
    v = subprocess.run(rerun + ["rrd", "verify", str(out)], capture_output=True, text=True, timeout=120)
    assert v.returncode == 0, v.stderr
    p = subprocess.run(rerun + ["rrd", "print", str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert '"frazil"' in p.stdout and "tiny-0001" in p.stdout


def test_convert_rejects_other_files(tmp_path):
    bad = tmp_path / "x.h5"
    with h5py.File(bad, "w") as f:
        f.attrs["format"] = "something-else"
    r = subprocess.run(record_cmd() + ["convert", str(bad), "-o", str(tmp_path / "o.rrd")], capture_output=True,
                       text=True, env=subprocess_env(), timeout=60)
    assert r.returncode == 2 and "not a frazil-result file" in r.stderr
