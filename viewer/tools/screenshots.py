#!/usr/bin/env python3
"""Makes docs/figures/viewer_blueprint.png and viewer_slice.png from a real recording.

    python viewer/tools/screenshots.py [--result RESULT.h5] [--out docs/figures] [--keep DIR]

1. Runs the real engine on a small settling job (12 x 12 x 8 = 1,152 particles, 0.4 s,
   Higa restitution e_max 0.89, v_c 0.5 m/s, a snapshot every 0.01 s, the default frame
   interval), unless --result names a result.h5.
2. Converts it with `frazil-record convert` (the same entity paths and blueprint as a live
   recording).
3. Opens it in the Rerun viewer of the rerun-sdk wheel under Xvfb; the viewer renders on
   the CPU through Vulkan on llvmpipe. The cameras are the blueprint's own (layout.py,
   `eye_controls`: rerun 0.46 blueprints set the 3D eye). It waits for the loading notices
   to fade, then, as a person would with the mouse: sets the time cursor to 0.2 s (the
   paper's Figure 2c-d time) on the time bar, which no blueprint sets, grabs the screen
   (viewer_blueprint.png), maximises the slice view and grabs again (viewer_slice.png).

Needs Debian's xvfb, mesa-vulkan-drivers, xdotool and imagemagick (docs/viewer.md).
Not part of `make test`. The mouse positions are for the 1600 x 1000 window and the
default blueprint of frazil_viewer/layout.py: change them together.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
W, H = 1600, 1000
SCREEN = "4000x3000x24"          # larger than the window: the pointer can wait off it
AWAY = (3900, 2900)

JOB = {
    "name": "settle-12x12x8-higa",
    "insertion": {"grid": [12, 12, 8]},
    "restitution": {"model": "higa", "e_max": 0.89, "v_c": 0.5},
    "time": {"duration": 0.4},
    "output": {"snapshot_interval": 0.01},
}
T_SHOT = 0.2                     # s, where the time cursor goes
T_END = JOB["time"]["duration"]

# The collapsed time panel's scrubber spans x = 334..1390 at y = 982 (0 .. T_END).
SCRUB_X0, SCRUB_X1, SCRUB_Y = 334, 1390, 982
SLICE_MAXIMISE = (943, 40)       # the slice view's maximise button


def sh(*args, **kw):
    return subprocess.run([str(a) for a in args], check=True, **kw)


def xdo(*args):
    sh("xdotool", *args)


def click(x, y):
    xdo("mousemove", x, y)
    time.sleep(0.3)
    xdo("mousedown", 1)
    time.sleep(0.15)
    xdo("mouseup", 1)
    time.sleep(0.3)


def grab(out: pathlib.Path):
    xdo("mousemove", *AWAY)          # no hover highlight in the picture
    time.sleep(1.0)
    sh("import", "-window", "root", "-crop", f"{W}x{H}+0+0", "+repage", out)
    print(f"wrote {out}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_display() -> int:
    n = 90
    while pathlib.Path(f"/tmp/.X11-unix/X{n}").exists() or pathlib.Path(f"/tmp/.X{n}-lock").exists():
        n += 1
    return n


def tool(name: str, module: str = "") -> list:
    """The command for `name`: next to this Python first, then PATH, then `python -m module`."""
    exe = shutil.which(name, path=str(pathlib.Path(sys.executable).parent)) or shutil.which(name)
    if exe:
        return [exe]
    if module:
        return [sys.executable, "-m", module]
    sys.exit(f"screenshots: {name} not found (see docs/viewer.md for the packages)")


def make_result(work: pathlib.Path) -> pathlib.Path:
    engine = ROOT / "build" / "bin" / "frazil-engine"
    job = work / "settle.json"
    job.write_text(json.dumps(JOB))
    sh(engine, "validate", job, stdout=subprocess.DEVNULL)
    out = work / "jobs" / "settle-higa"
    print(f"running {JOB['name']} with {engine} (a few minutes on 2 cores)")
    sh(engine, "run", job, "--out", out, "--quiet")
    return out / "result.h5"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--result", type=pathlib.Path, help="use this result.h5 instead of running the job")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "figures")
    ap.add_argument("--keep", type=pathlib.Path, help="work in DIR and keep it (the .rrd stays there)")
    ap.add_argument("--wait", type=float, default=14.0, help="s for the viewer to load and its notices to fade")
    args = ap.parse_args()
    for exe in ("Xvfb", "xdotool", "import"):
        tool(exe)
    work = args.keep or pathlib.Path(tempfile.mkdtemp(prefix="frazil-shots-"))
    work.mkdir(parents=True, exist_ok=True)
    result = args.result or make_result(work)
    rrd = work / "settle.rrd"
    sh(*tool("frazil-record", "frazil_viewer"), "convert", result, "-o", rrd)
    args.out.mkdir(parents=True, exist_ok=True)

    display = free_display()
    env = dict(os.environ, DISPLAY=f":{display}",
               HOME=str(work / "home"), XDG_DATA_HOME=str(work / "home" / "share"))  # no saved viewer state
    (work / "home" / "share").mkdir(parents=True, exist_ok=True)
    os.environ["DISPLAY"] = env["DISPLAY"]
    xvfb = subprocess.Popen(["Xvfb", f":{display}", "-screen", "0", SCREEN, "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    viewer = None
    try:
        time.sleep(1.0)
        xdo("mousemove", *AWAY)
        viewer = subprocess.Popen(tool("rerun", "rerun") + ["--bind", "127.0.0.1", "--port", str(free_port()),
                                   "--window-size", f"{W}x{H}", str(rrd)], env=env,
                                  stdout=subprocess.DEVNULL, stderr=open(work / "viewer.log", "w"))
        time.sleep(args.wait)
        click(round(SCRUB_X0 + (SCRUB_X1 - SCRUB_X0) * T_SHOT / T_END), SCRUB_Y)
        grab(args.out / "viewer_blueprint.png")
        click(*SLICE_MAXIMISE)
        grab(args.out / "viewer_slice.png")
    finally:
        if viewer is not None:
            viewer.terminate()
            viewer.wait(20)
        xvfb.terminate()
        xvfb.wait(20)
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
