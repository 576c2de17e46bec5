#!/usr/bin/env python3
"""A stand-in for `frazil-engine serve`, used by the end-to-end tests only while the
engine has no `serve` subcommand yet (the fixture prefers the real worker).

It speaks the worker side of proto/keys.md ("The engine worker") over a real Zenoh
session and runs each job with the real engine binary (`frazil-engine run`, or
`frazil-engine resume` when the job folder holds a checkpoint), so the results, the
checkpoints and the resume-after-crash equality are the engine's own. Differences from
the real worker: no frames, statistics only once (the last row, at the end), progress
from the engine's stderr (every 2 s).

The engine child gets PR_SET_PDEATHSIG, so a SIGKILL of this process kills the run too,
as a SIGKILL of the real worker would.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import pathlib
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import zenoh

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "proto" / "python"))
from frazil_proto import codec, keys  # noqa: E402

PROGRESS = re.compile(r"step (\d+)/(\d+) \(([\d.]+)%\).*ETA (\S+)")


def _pdeathsig():
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _eta(text: str) -> float:
    m = re.fullmatch(r"(?:(\d+)h)?(?:(\d+)m)?(?:(\d+)s)?", text)
    if not m or text == "unknown":
        return -1.0
    h, mi, s = (int(g) if g else 0 for g in m.groups())
    return float(h * 3600 + mi * 60 + s)


class Worker:
    def __init__(self, args):
        self.args = args
        self.data = pathlib.Path(args.data)
        self.session = zenoh.open(zenoh.Config.from_file(args.zenoh))
        self.token = self.session.liveliness().declare_token(keys.engine(args.engine_id))
        self.ann = codec.encode_announcement(args.engine_id, "standin-0", args.threads, socket.gethostname())
        self.session.put(keys.engine(args.engine_id), self.ann)
        self.ann_q = self.session.declare_queryable(keys.engine(args.engine_id),
                                                    lambda q: q.reply(keys.engine(args.engine_id), self.ann))
        self.stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: self.stop.set())
        signal.signal(signal.SIGINT, lambda *_: self.stop.set())

    def status(self, job_id, state, progress=0.0, eta=-1.0, message=""):
        self.session.put(keys.job_status(job_id), codec.encode_status(job_id, state, progress, eta, message),
                         congestion_control=zenoh.CongestionControl.BLOCK, express=True)

    def loop(self):
        while not self.stop.is_set():
            env = None
            try:
                for r in self.session.get(keys.work_request_selector(self.args.engine_id), timeout=1.0):
                    if r.ok is not None and r.ok.payload.to_bytes():
                        env = json.loads(r.ok.payload.to_bytes())
            except Exception as e:  # noqa: BLE001
                print(f"standin: work request: {e}", file=sys.stderr)
            if env is None:
                self.stop.wait(self.args.poll_interval)
                continue
            self.run(env)
        self.session.close()

    def run(self, env):
        job_id, doc = env["job_id"], env["job"]
        d = self.data / "jobs" / job_id
        d.mkdir(parents=True, exist_ok=True)
        if (d / "result.h5").is_file():
            self.stats_and_finish(job_id, d)
            return
        if (d / "checkpoint.h5").is_file():
            argv = [self.args.engine_bin, "resume", str(d), "--threads", str(self.args.threads)]
        else:
            (d / "input.json").write_text(json.dumps(doc))
            argv = [self.args.engine_bin, "run", str(d / "input.json"), "--out", str(d), "--threads",
                    str(self.args.threads)]
        cancelled = threading.Event()
        proc = subprocess.Popen(argv, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                                preexec_fn=_pdeathsig)

        def on_control(sample):
            try:
                c = codec.decode_control(sample.payload.to_bytes())
            except codec.WireError:
                return
            if c.command == codec.ControlCommand.Cancel:
                cancelled.set()
                proc.send_signal(signal.SIGINT)

        sub = self.session.declare_subscriber(keys.job_control(job_id), on_control)
        last = {"progress": 0.0, "eta": -1.0, "line": ""}

        def read_err():
            for line in proc.stderr:
                last["line"] = line.strip() or last["line"]
                m = PROGRESS.search(line)
                if m:
                    last["progress"], last["eta"] = float(m.group(3)) / 100.0, _eta(m.group(4))

        t = threading.Thread(target=read_err, daemon=True)
        t.start()
        self.status(job_id, codec.JobState.Running, 0.0, -1.0)
        interrupted = False
        while proc.poll() is None:
            if self.stop.is_set() and not interrupted:
                interrupted = True
                proc.send_signal(signal.SIGTERM)
            time.sleep(0.1)
            if proc.poll() is None:
                self.status(job_id, codec.JobState.Running, last["progress"], last["eta"])
        t.join(timeout=5)
        sub.undeclare()
        rc = proc.returncode
        if rc == 0:
            self.stats_and_finish(job_id, d)
        elif rc == 3 and cancelled.is_set():
            self.status(job_id, codec.JobState.Cancelled, last["progress"], -1.0, "cancelled")
        elif rc == 3:
            self.status(job_id, codec.JobState.Queued, last["progress"], -1.0, "interrupted: SIGTERM")
        else:
            self.status(job_id, codec.JobState.Failed, last["progress"], -1.0, last["line"] or f"engine exit {rc}")

    def stats_and_finish(self, job_id, d):
        try:
            import h5py
            with h5py.File(d / "result.h5", "r") as f:
                values = {k: float(f["series"][k][-1]) for k in f["series"]}
            self.session.put(keys.job_stats(job_id),
                             codec.encode_stats(job_id, int(values.get("step", 0)), values.get("time", 0.0), values))
        except Exception as e:  # noqa: BLE001
            print(f"standin: stats of {job_id}: {e}", file=sys.stderr)
        self.status(job_id, codec.JobState.Finished, 1.0, 0.0)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--zenoh", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--engine-id", required=True)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--engine-bin", required=True)
    p.add_argument("--poll-interval", type=float, default=0.3)
    w = Worker(p.parse_args())
    w.loop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
