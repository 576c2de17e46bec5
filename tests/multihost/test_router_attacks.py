"""The closed fabric through a real zenohd 1.10.2 router (docs/security.md): attacks from a
worker's host, with no certificate, a recorder's and an engine's, each failing while the
lab's own job runs on to its result."""
from __future__ import annotations

import json
import subprocess
import sys

import lab as lab_mod
from lab import sha256, wait_for
from test_lab import SLOW, node, running_on, submit

PROBE = lab_mod.ROOT / "tests" / "multihost" / "fabric_probe.py"


def probe(ns: str, conf, action: str, arg: str, payload: bytes = b"") -> dict:
    argv = ["ip", "netns", "exec", ns, sys.executable, str(PROBE), str(conf), action, arg]
    if payload:
        argv.append(payload.hex())
    r = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def config_for(src, path, endpoint, anonymous=False):
    conf = json.loads(src.read_text())
    conf["connect"]["endpoints"] = [endpoint]
    if anonymous:
        tls = conf["transport"]["link"]["tls"]
        del tls["connect_private_key"], tls["connect_certificate"]
    path.write_text(json.dumps(conf))
    return path


def test_attacks_through_the_router_fail_and_the_job_still_finishes(lab):
    attacker = lab.workers[1]  # a host of the lab, attacking a job that runs on the other
    with lab.http() as c:
        job_id = submit(c, SLOW)
        victim = running_on(lab, c, job_id)
        if victim == attacker.name:
            attacker = lab.workers[0]
        assert wait_for(lambda: lab.service_file(job_id, "checkpoint.h5").exists(), 120, 0.05), lab.logs()
        drops_before = lab.metric(c, "frazil_fabric_dropped_messages_total")
        root = lab.root
        recorder = config_for(root / "recorder" / "zenoh-recorder.json5", root / "p-recorder.json5",
                              attacker.endpoint)
        anonymous = config_for(root / "recorder" / "zenoh-recorder.json5", root / "p-anon.json5",
                               attacker.endpoint, anonymous=True)
        engine = config_for(attacker.dir / "fabric" / "zenoh-engine.json5", root / "p-engine.json5",
                            attacker.endpoint)
        files_sel = f"frazil/v1/engines/{victim}/files?job={job_id};seq=1;offset=0;length=4096"
        inputs_sel = (f"frazil/v1/jobs/{job_id}/inputs?engine_id={attacker.name};token=00;name=checkpoint.h5;"
                      "offset=0;length=4096")

        # No certificate: no session at all, or one that reaches nothing.
        r = probe(attacker.ns, anonymous, "get", f"frazil/v1/work/request?engine_id={attacker.name}")
        assert "open_error" in r or r["replies"] == [], r

        # A recorder's certificate: no work, no files of the worker, no inputs of the job.
        for sel in (f"frazil/v1/work/request?engine_id={attacker.name}", files_sel, inputs_sel):
            r = probe(attacker.ns, recorder, "get", sel)
            assert r.get("replies") == [], (sel, r)

        # An engine's certificate: the worker's files are the service's to ask for (the
        # router's access control), the job's inputs need its assignment's token.
        assert probe(attacker.ns, engine, "get", files_sel).get("replies") == []
        r = probe(attacker.ns, engine, "get", inputs_sel)
        assert all(not x["ok"] for x in r["replies"]), r
        # It poses as the victim engine to take its job, without a secret and with one of its
        # own: no work (an error reply says why), the job stays (issue 27, finding 1).
        for sel in (f"frazil/v1/work/request?engine_id={victim}",
                    f"frazil/v1/work/request?engine_id={victim};secret={'ab' * 16}"):
            r = probe(attacker.ns, engine, "get", sel)
            assert r["replies"] and all(not x["ok"] for x in r["replies"]), (sel, r)
        # A forged offer for the job: dropped, nothing fetched from the attacker.
        from frazil_proto import file_transfer as ft
        forged = ft.encode_offer(ft.Offer(job_id, attacker.name, "00" * 16, "result.h5", 10, "0" * 64, 1))
        probe(attacker.ns, engine, "put", f"frazil/v1/jobs/{job_id}/files", forged)
        assert wait_for(lambda: lab.metric(c, "frazil_fabric_dropped_messages_total") >= drops_before + 2, 20, 0.2)

        # Legitimate traffic still flows: the victim's job finishes, its result its own.
        j = lab.wait_state(c, job_id, timeout=240)
        assert j["engine_id"] == victim and j["lost"] == 0, j
        assert sha256(lab.service_file(job_id)) == sha256(lab.worker_file(node(lab, victim), job_id))
        assert not lab.worker_file(attacker, job_id).exists()
