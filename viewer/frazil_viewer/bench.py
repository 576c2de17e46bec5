"""`frazil-record bench`: what the bridge records per second for large frames.

Builds ParticleFrame and Statistics buffers with frazil_proto.codec (a 135,000-particle bed
by default: a jittered lattice, speeds of a few tenths of m/s, every frame different) and
feeds them to LiveRecorder.handle, the path a Zenoh sample takes after the network:
decode, colour, slice, log to the .rrd file sink. Time runs from the first message to the
closed, flushed file. Zenoh itself is not in the loop (tests/proto measures the transport).

Printed: frames/s, MB/s of wire input and of .rrd output, .rrd bytes per frame, and the .rrd
size per simulated second at the default frame interval (0.01 s of simulated time per frame,
with `stats_per_frame` statistics messages per frame: 10 for diagnostics every 200 steps of
5e-6 s). No thresholds: these are figures to report, not tests.
"""
from __future__ import annotations

import json
import pathlib
import shutil
import tempfile
import time
from typing import Optional

import numpy as np

from frazil_proto import announce, codec, keys

from . import colormap
from .live import LiveRecorder, Scope

FRAME_INTERVAL = 0.01   # s of simulated time per frame (frazil-engine serve --frame-interval default)
STAT_NAMES = (
    "kinetic_energy_translational", "kinetic_energy_rotational", "kinetic_energy", "potential_energy",
    "elastic_energy_normal", "elastic_energy_tangential", "total_energy", "mean_speed", "max_speed",
    "bed_height_max", "bed_height_p99", "packing_fraction", "packing_fraction_p99", "contacts",
    "wall_contacts", "coordination_number", "max_overlap", "max_overlap_relative", "ground_force",
    "weight", "work_gravity", "dissipated_normal_damping", "dissipated_tangential_damping",
    "dissipated_friction_slip", "dissipated_tangential_stiffness", "dissipated_rolling",
    "energy_residual", "energy_residual_relative", "neighbor_rebuilds", "pairs_listed",
)


def make_bed(n: int, radius: float = 0.015, seed: int = 1):
    """A loose cubic lattice of n spheres (side 2.1 R) over a square footprint, z up."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n / 24.0)))   # about 24 layers, like a 135k seed bed's depth
    spacing = 2.1 * radius
    i = np.arange(n)
    x = (i % side) * spacing + radius
    y = ((i // side) % side) * spacing + radius
    z = (i // (side * side)) * spacing + radius
    pos = np.stack([x, y, z], axis=1).astype(np.float32)
    pos += rng.uniform(-0.02 * radius, 0.02 * radius, pos.shape).astype(np.float32)
    return pos, np.full(n, radius, np.float32), side * spacing


def _over_zenoh(recorder: LiveRecorder, job_id: str, buffers: list, frames: int) -> float:
    """Publishes the buffers from a listening peer to the recorder's own session (a peer
    connected to it on 127.0.0.1), the recorder processing on its thread as in
    `frazil-record`; returns the wall time until the recorder has handled the last one."""
    import socket
    import threading

    import zenoh

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{sock.getsockname()[1]}"
    base = {"mode": "peer", "scouting": {"multicast": {"enabled": False}}}
    engine = zenoh.open(zenoh.Config.from_json5(json.dumps({**base, "listen": {"endpoints": [endpoint]}})))
    recorder.session = zenoh.open(zenoh.Config.from_json5(json.dumps({**base, "connect": {"endpoints": [endpoint]}})))
    recorder._own_session = True
    recorder.start()
    # Blocking congestion control for frames too, unlike the engine: the figure is what
    # the recorder keeps up with, so the transport must not drop for it.
    pubs = {t: engine.declare_publisher(keys.job(job_id, t), congestion_control=zenoh.CongestionControl.BLOCK)
            for t in ("frames", "stats", "status")}
    deadline = time.monotonic() + 10
    while not all(p.matching_status.matching for p in pubs.values()) and time.monotonic() < deadline:
        time.sleep(0.01)
    stop = threading.Event()
    worker = threading.Thread(target=recorder.run, args=(stop,), daemon=True)
    worker.start()
    t0 = time.perf_counter()
    for topic, data in buffers:
        pubs[topic].put(data)

    def handled() -> int:
        job = recorder.jobs.get(job_id)
        return (job.rec.frames if job else 0) + recorder.counters.dropped_frames

    while handled() < frames and time.perf_counter() - t0 < 600:
        time.sleep(0.002)
    wall = time.perf_counter() - t0
    stop.set()
    worker.join()
    for p in pubs.values():
        p.undeclare()
    engine.close()
    return wall


def run(particles: int = 135_000, frames: int = 100, stats_per_frame: int = 10,
        out_dir: Optional[pathlib.Path] = None, keep: bool = False,
        speed_max: float = colormap.SPEED_MAX, over_zenoh: bool = False) -> dict:
    job_id = "bench-" + str(particles)
    pos0, radii, size = make_bed(particles)
    rng = np.random.default_rng(2)
    ids = np.arange(particles, dtype=np.uint32)
    # Every frame different: a random walk of the bed with speeds ~0.3 m/s.
    buffers = []
    pos = pos0.copy()
    steps_per_frame = int(round(FRAME_INTERVAL / 5e-6))
    for k in range(frames):
        vel = rng.normal(0.0, 0.3, pos.shape).astype(np.float32)
        pos = pos + vel * np.float32(1e-4)
        t, step = k * FRAME_INTERVAL, k * steps_per_frame
        for j in range(stats_per_frame):
            ts = t + j * FRAME_INTERVAL / stats_per_frame
            values = [(name, float(rng.random())) for name in STAT_NAMES]
            buffers.append(("stats", codec.encode_stats(job_id, step + j * steps_per_frame // stats_per_frame, ts, values)))
        buffers.append(("frames", codec.encode_frame(job_id, step, t, ids, pos, vel,
                                                     radii=radii if k == 0 else None)))
    buffers.append(("status", codec.encode_status(job_id, codec.JobState.Finished, 1.0)))
    wire_bytes = sum(len(b) for _, b in buffers)

    tmp = pathlib.Path(out_dir) if out_dir else pathlib.Path(tempfile.mkdtemp(prefix="frazil-bench-"))
    job_dir = tmp / "jobs" / job_id
    job_dir.mkdir(parents=True, exist_ok=True)
    (job_dir / "job.json").write_text(json.dumps({"name": "bench", "domain": {"size_x": size, "size_y": size},
                                                  "restitution": {"model": "constant", "e": 0.5}}))
    recorder = LiveRecorder(Scope("job", job_id), tmp, speed_max=speed_max, linger_s=0.0,
                            max_pending_frames=10**6 if over_zenoh else 8)
    recorder.vouch(announce.Announcement(job_id, particles, "running"))      # the bench made the data
    if over_zenoh:
        t_logged = _over_zenoh(recorder, job_id, buffers, frames)
        t0 = time.perf_counter()
        recorder.close()
        wall = t_logged + time.perf_counter() - t0
    else:
        t0 = time.perf_counter()
        for topic, data in buffers:
            recorder.handle(topic, keys.job(job_id, topic), data)
        t_logged = time.perf_counter() - t0
        recorder.close()
        wall = time.perf_counter() - t0
    rrd = job_dir / "recording.rrd"
    size_bytes = rrd.stat().st_size
    out = {
        "path_measured": "zenoh 127.0.0.1 + recorder" if over_zenoh else "recorder (decode, colour, slice, log)",
        "particles": particles,
        "frames": frames,
        "stats_messages": frames * stats_per_frame,
        "seconds": wall,
        "seconds_until_logged": t_logged,
        "frames_per_s": frames / wall,
        "wire_MB": wire_bytes / 1e6,
        "wire_MB_per_s": wire_bytes / 1e6 / wall,
        "rrd_MB": size_bytes / 1e6,
        "rrd_MB_per_s": size_bytes / 1e6 / wall,
        "rrd_bytes_per_frame": size_bytes / frames,
        "simulated_seconds": frames * FRAME_INTERVAL,
        "rrd_MB_per_simulated_s": size_bytes / 1e6 / (frames * FRAME_INTERVAL),
        "realtime_factor": frames * FRAME_INTERVAL / wall,
        "skipped": recorder.counters.skipped,
        "dropped_frames": recorder.counters.dropped_frames,
        "path": str(rrd) if keep else None,
    }
    if not keep and out_dir is None:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def format_result(r: dict) -> str:
    return "\n".join([
        f"bench: {r['particles']} particles, {r['frames']} frames + {r['stats_messages']} statistics messages "
        f"({r['simulated_seconds']:g} s simulated at {FRAME_INTERVAL:g} s per frame)",
        f"  path: {r['path_measured']}",
        f"  recorded in {r['seconds']:.2f} s (logging done after {r['seconds_until_logged']:.2f} s, the rest is the flush)",
        f"  frames/s        {r['frames_per_s']:.1f}",
        f"  wire input      {r['wire_MB']:.1f} MB, {r['wire_MB_per_s']:.1f} MB/s",
        f"  .rrd written    {r['rrd_MB']:.1f} MB, {r['rrd_MB_per_s']:.1f} MB/s, {r['rrd_bytes_per_frame'] / 1e6:.2f} MB per frame",
        f"  .rrd per simulated second at the default frame interval: {r['rrd_MB_per_simulated_s']:.0f} MB",
        f"  real-time factor {r['realtime_factor']:.2f} (simulated s recorded per wall s); "
        f"{r['dropped_frames']} frames dropped, {r['skipped']} messages skipped",
    ])
