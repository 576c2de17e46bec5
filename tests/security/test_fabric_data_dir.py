"""Finding 8 of issue 15, the data dir readable by every local account: DATA is 0700 and
what the service, its workers and the recorder write there is 0600 (folders 0700), so an
account that cannot read DATA has neither the data nor the fabric's credentials."""
from __future__ import annotations

import os
import shutil
import stat
import subprocess

import pytest
import zenoh

import fabric_testbed
from fabric_attacks import submit
from svc_harness import TINY_JOB


def modes(root):
    for dirpath, dirs, files in os.walk(root):
        for name in dirs + files:
            p = os.path.join(dirpath, name)
            if name.endswith(".log"):
                continue  # the test harness's own logs
            yield p, stat.S_IMODE(os.lstat(p).st_mode)


def test_data_dir_is_private_and_its_credentials_unreadable_to_others(cluster):
    c = cluster.client()
    cluster.add_worker("w1")
    job_id = submit(c, TINY_JOB)
    cluster.wait_state(c, job_id, timeout=120)
    data = cluster.data
    assert stat.S_IMODE(data.stat().st_mode) == 0o700
    for sub in ("jobs", "fabric", f"jobs/{job_id}"):
        assert stat.S_IMODE((data / sub).stat().st_mode) == 0o700, sub
    made = {os.path.relpath(p, data): m for p, m in modes(data)}
    for name in ("frazil.db", "fabric/ca.key", "fabric/engine.key", "fabric/recorder.key", "fabric/service.key",
                 "zenoh-engine.json5", "zenoh-recorder.json5", f"jobs/{job_id}/result.h5",
                 f"jobs/{job_id}/checkpoint.h5"):
        assert name in made, sorted(made)
    loose = {p: oct(m) for p, m in made.items() if m & 0o077}
    assert not loose, f"readable by group or others: {loose}"
    # Another local account (nobody) can read none of it, so it has no certificate to join with.
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.fail("setpriv (util-linux) is needed to act as another account")
    # pytest's own tmp folders are 0700: let others traverse them (only) for this check, so
    # that DATA's own mode is what stops them.
    opened = []
    for parent in data.parents:
        if str(parent) in ("/", "/tmp"):
            break
        mode = stat.S_IMODE(parent.stat().st_mode)
        opened.append((parent, mode))
        parent.chmod(mode | 0o001)
    try:
        for target in (data / "fabric" / "engine.key", data / "frazil.db", data / "zenoh-engine.json5"):
            r = subprocess.run([setpriv, "--reuid=65534", "--regid=65534", "--clear-groups", "cat", str(target)],
                               capture_output=True, text=True)
            assert r.returncode != 0 and "Permission denied" in r.stderr, (target, r)
        r = subprocess.run([setpriv, "--reuid=65534", "--regid=65534", "--clear-groups", "ls", str(data.parent)],
                           capture_output=True, text=True)
        assert r.returncode != 0  # the parent itself is not readable, only traversable
        r = subprocess.run([setpriv, "--reuid=65534", "--regid=65534", "--clear-groups", "stat", str(data)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr  # the check reached DATA: its 0700 is what refused
    finally:
        for parent, mode in opened:
            parent.chmod(mode)
    # The service goes on serving its own worker.
    nxt = submit(c, TINY_JOB)
    assert cluster.wait_state(c, nxt, timeout=120)["engine_id"] == "w1"


def test_a_certificate_of_another_ca_cannot_join(cluster):
    """An account that makes its own CA and certificate (with the right role name) is refused,
    as is plain TCP and TLS without a client certificate; the service's own config works."""
    endpoint = cluster.service.endpoint
    foreign = fabric_testbed.client_config("engine", endpoint, fabric_testbed.credentials())
    for conf in (foreign, fabric_testbed.anonymous_config(endpoint),
                 {"mode": "client", "connect": {"endpoints": [endpoint.replace("tls/", "tcp/")]},
                  "scouting": {"multicast": {"enabled": False}}}):
        with pytest.raises(zenoh.ZError):
            zenoh.open(fabric_testbed.zenoh_config(conf))
    own = zenoh.open(zenoh.Config.from_file(str(cluster.data / "zenoh-recorder.json5")))
    try:
        from frazil_proto import codec, keys
        states: list[str] = []
        own.declare_subscriber(keys.job_wildcard("status"),
                               lambda s: states.append(codec.decode_status(s.payload.to_bytes()).state_name))
        c = cluster.client()
        cluster.add_worker("w1")
        job_id = submit(c, TINY_JOB)
        cluster.wait_state(c, job_id, timeout=120)
        from svc_harness import wait_for
        assert wait_for(lambda: "finished" in states, 10), states
    finally:
        own.close()
