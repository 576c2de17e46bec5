"""Every proto/examples/wire/*.bin decodes to its .json and re-encodes to identical bytes.

The C++ test engine/transport/tests/wire_examples_test.cpp checks the same files, so the
two encoders are held to one canonical byte layout (proto/README.md).
"""
import json
import pathlib

import numpy as np
import pytest

from frazil_proto import codec

ROOT = pathlib.Path(__file__).resolve().parents[2]
WIRE = ROOT / "proto" / "examples" / "wire"
EXAMPLES = sorted(p.stem for p in WIRE.glob("*.bin"))


def load(name):
    return (WIRE / f"{name}.bin").read_bytes(), json.loads((WIRE / f"{name}.json").read_text())


def f32(values):
    return np.asarray(values, dtype=np.float64).astype(np.float32)


def test_examples_present():
    assert len(EXAMPLES) >= 10
    assert {p.stem for p in WIRE.glob("*.json")} == set(EXAMPLES)


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_roundtrip(name):
    data, d = load(name)
    assert len(data) == d["size_bytes"]
    assert codec.identifier(data) == d["file_identifier"].encode()
    msg = codec.decode(data)
    check = CHECKS[d["type"]]
    again = check(msg, d)
    assert again == data, f"{name}: re-encoding changed the bytes"


def check_frame(f, d):
    assert isinstance(f, codec.Frame)
    assert (f.job_id, f.step, f.time) == (d["job_id"], d["step"], d["time"])
    n = len(d["ids"])
    assert f.ids.dtype == np.uint32 and f.ids.tolist() == d["ids"]
    assert f.positions.shape == (n, 3) and f.positions.dtype == np.float32
    np.testing.assert_array_equal(f.positions.reshape(-1), f32(d["positions"]))
    np.testing.assert_array_equal(f.velocities.reshape(-1), f32(d["velocities"]))
    for field in ("radii", "angular_velocities"):
        got = getattr(f, field)
        if d[field] is None:
            assert got is None
        else:
            np.testing.assert_array_equal(got.reshape(-1), f32(d[field]))
    assert (f.engine_id, f.token) == (d.get("engine_id", ""), d.get("token", ""))
    return codec.encode_frame(f.job_id, f.step, f.time, f.ids, f.positions, f.velocities,
                              radii=f.radii, angular_velocities=f.angular_velocities,
                              engine_id=f.engine_id, token=f.token)


def check_stats(s, d):
    assert (s.job_id, s.step, s.time) == (d["job_id"], d["step"], d["time"])
    assert list(s.values.items()) == [(v["name"], v["value"]) for v in d["values"]]
    assert (s.engine_id, s.token) == (d.get("engine_id", ""), d.get("token", ""))
    if d.get("impacts") is None:
        assert s.impacts is None
    else:
        assert set(s.impacts) == set(codec.IMPACT_FIELDS) == set(d["impacts"])
        for name, counts in d["impacts"].items():
            assert s.impacts[name].dtype == np.uint64 and s.impacts[name].tolist() == counts, name
    check_mac(s, d, codec.stats_authentic)
    return codec.encode_stats(s.job_id, s.step, s.time, s.values, engine_id=s.engine_id, token=s.token,
                              impacts=s.impacts, mac=s.mac)


def check_status(s, d):
    assert s.job_id == d["job_id"] and s.state_name == d["state"]
    assert (s.progress, s.eta_s, s.message) == (d["progress"], d["eta_s"], d["message"])
    assert (s.engine_id, s.token) == (d.get("engine_id", ""), d.get("token", ""))
    check_mac(s, d, codec.status_authentic)
    return codec.encode_status(s.job_id, s.state, s.progress, s.eta_s, s.message,
                               engine_id=s.engine_id, token=s.token, mac=s.mac)


def check_mac(s, d, authentic):
    """The mac (issue 27, finding 10) is the HMAC of the fields under the example's control
    token, and no other token's; an example without one has none."""
    assert s.mac.hex() == d.get("mac", "")
    if "mac_control_token" in d:
        assert authentic(s, d["mac_control_token"])
        assert not authentic(s, "0" * len(d["mac_control_token"]))
        assert not authentic(s, d["token"])  # the token a viewer reads is not the key


def check_announcement(a, d):
    assert (a.engine_id, a.version, a.threads, a.host, a.commit) == \
        (d["engine_id"], d["version"], d["threads"], d["host"], d.get("commit", ""))
    return codec.encode_announcement(a.engine_id, a.version, a.threads, a.host, a.commit)


def check_control(c, d):
    assert c.job_id == d["job_id"] and codec.CONTROL_COMMAND_NAMES[c.command] == d["command"]
    assert c.reason == d["reason"]
    assert c.token == d.get("token", "")
    return codec.encode_control(c.job_id, c.command, c.reason, token=c.token)


CHECKS = {
    "ParticleFrame": check_frame,
    "Statistics": check_stats,
    "JobStatus": check_status,
    "EngineAnnouncement": check_announcement,
    "JobControl": check_control,
}


def test_frame_decode_is_zero_copy():
    data, _ = load("frame_first")
    f = codec.decode_frame(data)
    # The arrays view the received buffer: nothing was copied.
    for a in (f.ids, f.positions, f.velocities, f.radii, f.angular_velocities):
        assert not a.flags.owndata
        assert a.base is not None
    assert np.shares_memory(f.positions, np.frombuffer(data, dtype=np.uint8))


def test_wrong_identifier_rejected():
    data, _ = load("stats")
    with pytest.raises(codec.WireError):
        codec.decode_frame(data)
    with pytest.raises(codec.WireError):
        codec.decode(b"\x00" * 16)


def test_schema_version_checked():
    # A buffer without schema_version (0) must not be read as v1.
    import flatbuffers
    from frazil_proto.v1 import JobStatus as st
    b = flatbuffers.Builder(64)
    job = b.CreateString("j")
    st.Start(b)
    st.AddJobId(b, job)
    b.Finish(st.End(b), file_identifier=codec.STATUS_ID)
    with pytest.raises(codec.WireError, match="schema_version 0"):
        codec.decode_status(bytes(b.Output()))


def test_frame_length_mismatch_rejected():
    with pytest.raises(ValueError):
        codec.encode_frame("j", 1, 0.1, [1, 2], np.zeros(5), np.zeros(6))


def test_large_frame_roundtrip():
    n = 100_000
    rng = np.random.default_rng(7)
    pos = rng.random((n, 3), dtype=np.float32)
    data = codec.encode_frame("big", 10, 1.0, np.arange(n, dtype=np.uint32), pos, pos * 2)
    f = codec.decode_frame(data)
    np.testing.assert_array_equal(f.positions, pos)
    assert f.radii is None and f.angular_velocities is None


def test_impact_counts_of_the_wrong_length_are_refused():
    good = {f: np.zeros(52 if f.endswith("speed") else 20, np.uint64) for f in codec.IMPACT_FIELDS}
    bad = dict(good, wall_restitution=np.zeros(19, np.uint64))
    with pytest.raises(ValueError, match="wall_restitution"):
        codec.encode_stats("j", 1, 0.0, {}, impacts=bad)
    # A buffer another encoder built with 19 restitution counts: refused when decoded.
    import flatbuffers
    from frazil_proto.v1 import ImpactCounts as ic
    from frazil_proto.v1 import Statistics as st
    b = flatbuffers.Builder(256)
    job = b.CreateString("j")
    st.StartValuesVector(b, 0)
    vals = b.EndVector()
    offs = [b.CreateNumpyVector(bad[f].astype("<u8")) for f in codec.IMPACT_FIELDS]
    ic.Start(b)
    for add, off in zip((ic.AddPairSpeed, ic.AddPairRestitution, ic.AddWallSpeed, ic.AddWallRestitution), offs):
        add(b, off)
    imp = ic.End(b)
    st.Start(b)
    st.AddSchemaVersion(b, 1)
    st.AddJobId(b, job)
    st.AddValues(b, vals)
    st.AddImpacts(b, imp)
    b.Finish(st.End(b), file_identifier=codec.STATS_ID)
    with pytest.raises(codec.WireError, match="wall_restitution"):
        codec.decode_stats(bytes(b.Output()))
    assert codec.decode_stats(codec.encode_stats("j", 1, 0.0, {}, impacts=good)).impacts["pair_speed"].shape == (52,)
