"""Key-expression helpers follow proto/keys.md."""
import pathlib
import re

import pytest
import zenoh

from frazil_proto import keys


def test_job_keys():
    assert keys.job_frames("job-1") == "frazil/v1/jobs/job-1/frames"
    assert keys.job_stats("job-1") == "frazil/v1/jobs/job-1/stats"
    assert keys.job_status("job-1") == "frazil/v1/jobs/job-1/status"
    assert keys.job_control("job-1") == "frazil/v1/jobs/job-1/control"
    assert keys.job_latest_frame("job-1") == "frazil/v1/jobs/job-1/latest_frame"
    assert keys.job_wildcard("status") == "frazil/v1/jobs/*/status"


def test_engine_and_work_keys():
    assert keys.engine("e1") == "frazil/v1/engines/e1"
    assert keys.engine_jobs("e1") == "frazil/v1/engines/e1/jobs"
    assert keys.WORK_REQUEST == "frazil/v1/work/request"
    assert keys.work_request_selector("e1") == "frazil/v1/work/request?engine_id=e1"
    # With the worker's secret (proto/keys.md, assignment tokens); the C++ helper matches.
    assert keys.work_request_selector("e1", "ab12") == "frazil/v1/work/request?engine_id=e1;secret=ab12"
    with pytest.raises(ValueError):
        keys.work_request_selector("e1", "a;b")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "a*", "$x", "a?b", "a#b", ".hidden", "x" * 129])
def test_bad_ids_rejected(bad):
    with pytest.raises(ValueError):
        keys.job_frames(bad)


def test_parse():
    assert keys.parse_job_key("frazil/v1/jobs/j.2/stats") == ("j.2", "stats")
    assert keys.parse_engine_key("frazil/v1/engines/e1/jobs") == "e1"
    with pytest.raises(ValueError):
        keys.parse_job_key("frazil/v1/jobs/j/unknown")


def test_announce_keys_and_payload():
    from frazil_proto import announce
    assert keys.announce("job-1") == "frazil/v1/announce/jobs/job-1"
    assert keys.ANNOUNCE_WILDCARD == "frazil/v1/announce/jobs/*"
    assert keys.parse_announce_key("frazil/v1/announce/jobs/st-1.02") == "st-1.02"
    with pytest.raises(ValueError):
        keys.parse_announce_key("frazil/v1/announce/jobs/*")
    a = announce.Announcement("job-1", 8000, "running")
    assert announce.decode(announce.encode(a)) == a
    for bad in (b"[]", b"{", b'{"job_id": "a/b", "particles": 1, "state": "running"}',
                b'{"job_id": "j", "particles": -1, "state": "running"}',
                b'{"job_id": "j", "particles": 4294967295, "state": "running"}',
                b'{"job_id": "j", "particles": true, "state": "running"}', b" " * 2000):
        with pytest.raises(ValueError):
            announce.decode(bad)


def test_every_put_keys_qos_is_the_one_keys_md_gives():
    """keys.PUT_QOS is read back against the "QoS" column of proto/keys.md's table, so
    the two cannot drift; a sender that skips put_qos puts with Zenoh's dropping default."""
    table = (pathlib.Path(__file__).resolve().parents[2] / "proto" / "keys.md").read_text()
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5 or not cells[1].startswith("put"):
            continue
        m = re.match(r"^\**(block|drop)\**, priority (\d)", cells[4])
        assert m, f"keys.md: the QoS of {cells[0]} is not 'block|drop, priority N[, express]': {cells[4]!r}"
        rows[cells[0].strip("`")] = (m.group(1), int(m.group(2)), cells[4].endswith(", express"))
    assert rows == keys.PUT_QOS
    hpp = (pathlib.Path(__file__).resolve().parents[2] / "engine/transport/include/frazil/keys.hpp").read_text()
    twin = {m.group(4): ("block" if m.group(1) == "true" else "drop", int(m.group(2)), m.group(3) == "true")
            for m in re.finditer(r"inline constexpr Qos k\w+Qos\{(true|false), (\d), (true|false)\};\s*// (\S+)", hpp)}
    assert twin == keys.PUT_QOS, "engine/transport/include/frazil/keys.hpp's Qos lines differ from proto/keys.md"
    q = keys.put_qos(keys.job_control("job-1"))
    assert (q["congestion_control"], q["priority"], q["express"]) == (
        zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH, True)
    assert keys.put_qos(keys.job_frames("job-1"))["congestion_control"] == zenoh.CongestionControl.DROP
    with pytest.raises(ValueError, match="not a put key"):
        keys.put_qos(keys.job_latest_frame("job-1"))
