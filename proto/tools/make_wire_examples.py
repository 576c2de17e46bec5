#!/usr/bin/env python3
"""Writes proto/examples/wire/*.bin (v1 messages) and a .json description of each.

The examples are the cross-language contract test: the C++ test (engine/transport/tests/
wire_examples_test.cpp) and the Python test (tests/proto/test_wire_examples.py) both decode
every .bin, compare its fields with the .json, re-encode the fields with their own encoder
and require identical bytes. Regenerate (and commit) after a schema change:

    python3 proto/tools/make_wire_examples.py     # needs numpy and flatbuffers

Content is fixed (seeded), so running it twice gives the same files. Float32 arrays are
written to JSON as the exact double value of each float32, so a reader parsing the JSON
to double and casting to float32 gets the identical value.
"""
from __future__ import annotations

import json
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "proto" / "python"))

from frazil_proto import codec  # noqa: E402

OUT = ROOT / "proto" / "examples" / "wire"


def f32_list(a) -> list:
    return [float(x) for x in np.asarray(a, dtype=np.float32).reshape(-1)]


def particles(n: int, seed: int):
    rng = np.random.default_rng(seed)
    ids = np.arange(100, 100 + n, dtype=np.uint32)
    radii = rng.uniform(0.004, 0.006, n).astype(np.float32)
    pos = rng.uniform(0.0, 0.1, (n, 3)).astype(np.float32)
    vel = rng.normal(0.0, 0.5, (n, 3)).astype(np.float32)
    ang = rng.normal(0.0, 20.0, (n, 3)).astype(np.float32)
    return ids, radii, pos, vel, ang


# The sender and its assignment's token (proto/keys.md); examples with and without them.
ENGINE, TOKEN = "engine-a1b2", "4f1c9e0b7a2d6e3f5b8c1d0a9e7f6b5c"
CONTROL_TOKEN = "c0ffee00d15ea5e0b1ab0000deadbeef"


def assigned(with_token):
    return {"engine_id": ENGINE, "token": TOKEN} if with_token else {}


def frame_example(job_id, step, time, n, seed, with_radii, with_ang, with_token=False):
    ids, radii, pos, vel, ang = particles(n, seed)
    data = codec.encode_frame(job_id, step, time, ids, pos, vel,
                              radii=radii if with_radii else None,
                              angular_velocities=ang if with_ang else None, **assigned(with_token))
    desc = {
        "type": "ParticleFrame", "file_identifier": "FZFR", "schema_version": 1,
        "job_id": job_id, "step": step, "time": time,
        "ids": [int(i) for i in ids],
        "radii": f32_list(radii) if with_radii else None,
        "positions": f32_list(pos),
        "velocities": f32_list(vel),
        "angular_velocities": f32_list(ang) if with_ang else None,
        **assigned(with_token),
    }
    return data, desc


def examples():
    yield "frame_first", *frame_example("job-0001", 0, 0.0, 6, 1, True, True)
    yield "frame_later", *frame_example("job-0001", 2500, 0.0125, 6, 2, False, True)
    yield "frame_assigned", *frame_example("job-0001", 2600, 0.013, 2, 5, False, True, with_token=True)
    yield "frame_no_rotation", *frame_example("job-0002", 40, 2.0e-4, 3, 3, False, False)
    yield "frame_empty", *frame_example("job-0003", 7, 3.5e-5, 0, 4, True, False)

    stats = [
        ("kinetic_energy_translational", 1.25e-3),
        ("kinetic_energy_rotational", 3.5e-5),
        ("mean_speed", 0.4375),
        ("max_speed", 2.125),
        ("packing_fraction", 0.5812),
        ("coordination_number", 4.75),
        ("max_overlap", 1.2e-6),
        ("energy_ledger/gravity_work", -0.0123),
        ("energy_ledger/damping_dissipated", 4.56e-3),
        ("energy_ledger/friction_dissipated", 7.8e-4),
        ("energy_ledger/elastic_stored", 1.0e-7),
        ("energy_ledger/residual", -2.5e-12),
    ]
    yield "stats", codec.encode_stats("job-0001", 2500, 0.0125, stats), {
        "type": "Statistics", "file_identifier": "FZST", "schema_version": 1,
        "job_id": "job-0001", "step": 2500, "time": 0.0125,
        "values": [{"name": k, "value": v} for k, v in stats],
    }
    yield "stats_empty", codec.encode_stats("job-0001", 0, 0.0, []), {
        "type": "Statistics", "file_identifier": "FZST", "schema_version": 1,
        "job_id": "job-0001", "step": 0, "time": 0.0, "values": [],
    }
    # Impact statistics (proto/impacts.json): a window with pair and wall contacts.
    rng = np.random.default_rng(7)
    impacts = {
        "pair_speed": rng.integers(0, 40, 52).astype(np.uint64),
        "pair_restitution": rng.integers(0, 40, 20).astype(np.uint64),
        "wall_speed": rng.integers(0, 5, 52).astype(np.uint64),
        "wall_restitution": rng.integers(0, 5, 20).astype(np.uint64),
    }
    impacts["pair_speed"][0] = 2**40 + 3  # a count beyond 32 bits
    yield "stats_impacts", codec.encode_stats("job-0001", 2500, 0.0125, stats[:2], impacts=impacts,
                                              **assigned(True)), {
        "type": "Statistics", "file_identifier": "FZST", "schema_version": 1,
        "job_id": "job-0001", "step": 2500, "time": 0.0125,
        "values": [{"name": k, "value": v} for k, v in stats[:2]], **assigned(True),
        "impacts": {k: [int(x) for x in v] for k, v in impacts.items()},
    }
    mac = codec.stats_mac(CONTROL_TOKEN, "job-0001", 2500, 0.0125, stats[:2], ENGINE, TOKEN, impacts)
    yield "stats_signed", codec.encode_stats("job-0001", 2500, 0.0125, stats[:2], impacts=impacts,
                                             **assigned(True), mac=mac), {
        "type": "Statistics", "file_identifier": "FZST", "schema_version": 1,
        "job_id": "job-0001", "step": 2500, "time": 0.0125,
        "values": [{"name": k, "value": v} for k, v in stats[:2]], **assigned(True),
        "impacts": {k: [int(x) for x in v] for k, v in impacts.items()},
        "mac": mac.hex(), "mac_control_token": CONTROL_TOKEN,
    }
    yield "stats_assigned", codec.encode_stats("job-0001", 2500, 0.0125, stats[:2], **assigned(True)), {
        "type": "Statistics", "file_identifier": "FZST", "schema_version": 1,
        "job_id": "job-0001", "step": 2500, "time": 0.0125,
        "values": [{"name": k, "value": v} for k, v in stats[:2]], **assigned(True),
    }

    for name, state, progress, eta, msg in [
        ("status_queued", "queued", 0.0, -1.0, ""),
        ("status_running", "running", 0.375, 42.5, "step 2500 of 20000"),
        ("status_failed", "failed", 0.5, -1.0, "NaN in velocities at step 10001 (particle 17)"),
        ("status_cancelled", "cancelled", 0.25, -1.0, "cancelled by user"),
        ("status_finished", "finished", 1.0, 0.0, "ok"),
    ]:
        yield name, codec.encode_status("job-0001", state, progress, eta, msg), {
            "type": "JobStatus", "file_identifier": "FZJS", "schema_version": 1,
            "job_id": "job-0001", "state": state, "progress": progress, "eta_s": eta, "message": msg,
        }
    yield "status_assigned", codec.encode_status("job-0001", "running", 0.5, 10.0, "", **assigned(True)), {
        "type": "JobStatus", "file_identifier": "FZJS", "schema_version": 1,
        "job_id": "job-0001", "state": "running", "progress": 0.5, "eta_s": 10.0, "message": "", **assigned(True),
    }

    # Signed by the assignment (proto/keys.md, "Message MACs"; issue 27, finding 10): the
    # mac is HMAC-SHA256 under the key derived from CONTROL_TOKEN; both suites check it.
    msg = "NaN in velocities at step 10001 (particle 17)"
    mac = codec.status_mac(CONTROL_TOKEN, "job-0001", "failed", 0.5, -1.0, msg, ENGINE, TOKEN)
    yield "status_signed", codec.encode_status("job-0001", "failed", 0.5, -1.0, msg, **assigned(True), mac=mac), {
        "type": "JobStatus", "file_identifier": "FZJS", "schema_version": 1,
        "job_id": "job-0001", "state": "failed", "progress": 0.5, "eta_s": -1.0, "message": msg, **assigned(True),
        "mac": mac.hex(), "mac_control_token": CONTROL_TOKEN,
    }

    yield "engine", codec.encode_announcement("engine-a1b2", "0.1.0+g5472268", 2, "worker-1.local", "5472268"), {
        "type": "EngineAnnouncement", "file_identifier": "FZEA", "schema_version": 1,
        "engine_id": "engine-a1b2", "version": "0.1.0+g5472268", "threads": 2, "host": "worker-1.local",
        "commit": "5472268",
    }
    # An engine built before the commit field: readers take it as "".
    yield "engine_no_commit", codec.encode_announcement("engine-a1b2", "0.1.0", 2, "worker-1.local"), {
        "type": "EngineAnnouncement", "file_identifier": "FZEA", "schema_version": 1,
        "engine_id": "engine-a1b2", "version": "0.1.0", "threads": 2, "host": "worker-1.local",
    }

    yield "control_cancel", codec.encode_control("job-0001", "cancel", "cancelled by user"), {
        "type": "JobControl", "file_identifier": "FZCT", "schema_version": 1,
        "job_id": "job-0001", "command": "cancel", "reason": "cancelled by user",
    }
    yield "control_cancel_token", codec.encode_control("job-0001", "cancel", "cancelled by user",
                                                       token=CONTROL_TOKEN), {
        "type": "JobControl", "file_identifier": "FZCT", "schema_version": 1,
        "job_id": "job-0001", "command": "cancel", "reason": "cancelled by user", "token": CONTROL_TOKEN,
    }
    yield "control_send_radii", codec.encode_control("job-0001", "send_radii", ""), {
        "type": "JobControl", "file_identifier": "FZCT", "schema_version": 1,
        "job_id": "job-0001", "command": "send_radii", "reason": "",
    }


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for old in list(OUT.glob("*.bin")) + list(OUT.glob("*.json")):
        old.unlink()
    names = []
    for name, data, desc in examples():
        (OUT / f"{name}.bin").write_bytes(data)
        desc = {"name": name, "size_bytes": len(data), **desc}
        (OUT / f"{name}.json").write_text(json.dumps(desc, indent=1) + "\n")
        names.append(name)
    print(f"make_wire_examples: wrote {len(names)} examples to {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
