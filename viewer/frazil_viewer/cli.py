"""The `frazil-record` command (docs/viewer.md).

    frazil-record --zenoh CONFIG.json5 (--job ID | --study ID | --all) --data DIR [--connect URL]
    frazil-record convert RESULT.h5 -o OUT.rrd [--recording-id ID] [--connect URL]
    frazil-record inspect FILE.rrd [--series]
    frazil-record bench [--particles N] [--frames N] [--stats-per-frame N] [--keep DIR]
"""
from __future__ import annotations

import argparse
import json
import logging
import pathlib
import signal
import sys
import threading

from . import __version__, colormap

log = logging.getLogger("frazil_viewer")

SUBCOMMANDS = ("convert", "inspect", "bench")


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, stream=sys.stderr,
                        format="frazil-record: %(levelname)s %(message)s")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speed-max", type=float, default=colormap.SPEED_MAX,
                   help=f"m/s at the top of the viridis speed colour scale (default {colormap.SPEED_MAX:g})")
    p.add_argument("-v", "--verbose", action="store_true")


def record_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="frazil-record",
        description="Record Frazil jobs from Zenoh to Rerun .rrd files (DIR/jobs/{id}/recording.rrd), "
                    "optionally streaming live to a Rerun viewer. Other commands: "
                    "'frazil-record convert|inspect|bench --help'.")
    p.add_argument("--version", action="version", version=f"frazil-record {__version__}")
    p.add_argument("--zenoh", required=True, metavar="CONFIG.json5", help="Zenoh configuration file")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--job", metavar="ID", help="record one job")
    which.add_argument("--study", metavar="ID", help="record every job of a study (ids ID.<nn>)")
    which.add_argument("--all", action="store_true", help="record every job, one after another, until stopped")
    p.add_argument("--data", required=True, metavar="DIR", type=pathlib.Path,
                   help="where recordings go: DIR/jobs/{id}/recording.rrd (job documents and the snapshots "
                        "that complete a recording come from the service over Zenoh)")
    p.add_argument("--connect", metavar="URL",
                   help="also stream live to a Rerun viewer, e.g. rerun+http://HOST:9876/proxy")
    p.add_argument("--linger", type=float, default=1.0, metavar="S",
                   help="close a finished job's file after S seconds without its messages (default 1)")
    p.add_argument("--fill-timeout", type=float, default=None, metavar="S",
                   help="before a finished job's recording is made final, wait at most S seconds for the "
                        "service to hold its result.h5, whose snapshots fill in the frames the live stream "
                        "dropped (default 300)")
    p.add_argument("--exit-when-done", action="store_true",
                   help="with --job: exit once that job's recording is closed")
    _common(p)
    return p


def cmd_record(argv) -> int:
    args = record_parser().parse_args(argv)
    _setup_logging(args.verbose)
    from .live import FILL_TIMEOUT_S, LiveRecorder, Scope
    scope = Scope("job", args.job) if args.job else Scope("study", args.study) if args.study else Scope("all")
    recorder = LiveRecorder(scope, args.data, zenoh_config=args.zenoh, connect=args.connect,
                            speed_max=args.speed_max, linger_s=args.linger,
                            fill_timeout_s=FILL_TIMEOUT_S if args.fill_timeout is None else args.fill_timeout)
    stop = threading.Event()

    def on_signal(signum, _frame):
        log.info("signal %d: closing the recordings", signum)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        recorder.start()
    except Exception as exc:  # a bad configuration file, an endpoint that cannot be opened
        print(f"frazil-record: cannot start Zenoh with {args.zenoh}: {exc}", file=sys.stderr)
        return 2
    if args.exit_when_done and args.job:
        def watch():
            while not stop.is_set():
                if args.job in recorder.closed:
                    stop.set()
                stop.wait(0.1)
        threading.Thread(target=watch, daemon=True).start()
    try:
        recorder.run(stop)
    finally:
        recorder.close()
    c = recorder.counters
    log.info("stopped: %d jobs recorded, %d messages, %d skipped, %d frames dropped",
             c.opened, c.messages, c.skipped, c.dropped_frames)
    return 0


def cmd_convert(argv) -> int:
    p = argparse.ArgumentParser(prog="frazil-record convert",
                                description="Make the recording of a job offline from its result.h5.")
    p.add_argument("result", type=pathlib.Path, metavar="RESULT.h5")
    p.add_argument("-o", "--out", type=pathlib.Path, required=True, metavar="OUT.rrd")
    p.add_argument("--recording-id", metavar="ID",
                   help="default: the result's folder name (DATA/jobs/{id}/result.h5 gives the live id)")
    p.add_argument("--connect", metavar="URL", help="also stream to a Rerun viewer")
    _common(p)
    args = p.parse_args(argv)
    _setup_logging(args.verbose)
    from .convert import convert
    try:
        r = convert(args.result, args.out, recording_id=args.recording_id, speed_max=args.speed_max,
                    connect=args.connect)
    except (OSError, KeyError, ValueError) as exc:
        print(f"frazil-record convert: {args.result}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: recording {r['recording_id']}, {r['frames']} frames, {r['stats']} statistics rows, "
          f"{len(r['series'])} series")
    return 0


def cmd_inspect(argv) -> int:
    p = argparse.ArgumentParser(prog="frazil-record inspect",
                                description="Summarise a .rrd with rerun's chunk API (rerun.chunk.RrdReader).")
    p.add_argument("rrd", type=pathlib.Path)
    p.add_argument("--series", action="store_true", help="print every series as JSON")
    args = p.parse_args(argv)
    from .readback import format_summary, summarize
    s = summarize(args.rrd)
    print(format_summary(s))
    if args.series:
        print(json.dumps({k: {"time": t.tolist(), "value": v.tolist()} for k, (t, v) in s.series.items()}))
    return 0


def cmd_bench(argv) -> int:
    p = argparse.ArgumentParser(prog="frazil-record bench",
                                description="Feed codec-built frames through the recording path; print figures.")
    p.add_argument("--particles", type=int, default=135_000)
    p.add_argument("--frames", type=int, default=100, help="frames (default 100 = 1 s simulated)")
    p.add_argument("--stats-per-frame", type=int, default=10)
    p.add_argument("--keep", type=pathlib.Path, metavar="DIR", help="write into DIR and keep the .rrd")
    p.add_argument("--json", action="store_true", help="print the figures as JSON too")
    p.add_argument("--over-zenoh", action="store_true",
                   help="publish the frames over Zenoh sessions on 127.0.0.1 to the recorder")
    _common(p)
    args = p.parse_args(argv)
    _setup_logging(args.verbose)
    logging.getLogger("frazil_viewer").setLevel(logging.WARNING)
    from .bench import format_result, run
    r = run(args.particles, args.frames, args.stats_per_frame, out_dir=args.keep, keep=args.keep is not None,
            speed_max=args.speed_max, over_zenoh=args.over_zenoh)
    print(format_result(r))
    if args.json:
        print(json.dumps(r))
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in SUBCOMMANDS:
        return {"convert": cmd_convert, "inspect": cmd_inspect, "bench": cmd_bench}[argv[0]](argv[1:])
    return cmd_record(argv)


if __name__ == "__main__":
    sys.exit(main())
