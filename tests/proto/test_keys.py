"""Key-expression helpers follow proto/keys.md."""
import pytest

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
