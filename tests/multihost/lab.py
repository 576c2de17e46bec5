"""A small lab out of Linux network namespaces: a zenohd router, the service and workers,
each in a namespace of its own, joined only through the router (docs/service.md,
"Several hosts"). Needs root (CI runs as root).

    router ns   10.213.K.1 on the veth to node K (zenohd listens on quic/0.0.0.0:7447)
    node K      10.213.K.2 (K = 1: the service, 2.. the workers), its own loopback

Every node is a star point of the router: a node reaches another only through zenohd,
whose access control is the fabric's (fabric_config.router). Each process runs in its
namespace with the other nodes' folders covered by an empty read-only tmpfs, so a worker
sees its own data dir and nothing of the service's DATA or of the other workers'. No
traffic leaves the namespaces the lab made: the test talks to the service's REST port by
entering the service's namespace on its own thread (setns).

Names carry the test process id, and everything (processes, namespaces, veths with them)
is removed at close, which the fixture calls even when a test fails; an atexit hook is a
second line.
"""
from __future__ import annotations

import atexit
import contextlib
import ctypes
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import threading
import time
from typing import Optional

import httpx

ROOT = pathlib.Path(__file__).resolve().parents[2]
for p in (ROOT / "proto" / "python", ROOT / "service", ROOT / "tests", ROOT / "tests" / "service"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import svc_harness  # noqa: E402
from frazil_proto.file_transfer import sha256_file as sha256  # noqa: E402,F401  (the tests use lab.sha256)
from svc_harness import ENGINE, wait_for  # noqa: E402

BUILD = ROOT / os.environ.get("FRAZIL_BUILD_DIR", "build")
ZENOHD = pathlib.Path(os.environ.get("FRAZIL_ZENOHD_BIN", BUILD / "transport" / "cargo" / "release" / "zenohd"))
ZENOH_PORT = 7447
HTTP_PORT = 8000
WORKER_LEASE_MS = 3000
CLONE_NEWNET = 0x40000000

_libc = ctypes.CDLL(None, use_errno=True)


def have_root_and_netns() -> Optional[str]:
    """None when the lab can be built here, else why not."""
    if os.geteuid() != 0:
        return "needs root (ip netns)"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip)"
    return None


def sh(*argv: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(list(argv), capture_output=True, text=True, timeout=60)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: rc {r.returncode}: {r.stderr.strip()}")
    return r


@contextlib.contextmanager
def in_netns(name: str):
    """The calling thread in network namespace `name` (sockets made meanwhile stay there)."""
    home = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    target = os.open(f"/run/netns/{name}", os.O_RDONLY)
    try:
        if _libc.setns(target, CLONE_NEWNET) != 0:
            raise OSError(ctypes.get_errno(), f"setns {name}")
        yield
    finally:
        _libc.setns(home, CLONE_NEWNET)
        os.close(home)
        os.close(target)


class Node:
    def __init__(self, lab: "Lab", index: int, role: str, name: str):
        self.lab, self.index, self.role, self.name = lab, index, role, name
        self.ns = f"fz{lab.tag}{name}"
        self.addr = f"10.213.{index}.2"
        self.router_addr = f"10.213.{index}.1"
        self.dir = lab.root / name
        self.dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        self.veth_router, self.veth_node = f"fz{lab.tag}r{index}", f"fz{lab.tag}n{index}"
        self.procs: list[subprocess.Popen] = []

    @property
    def endpoint(self) -> str:
        """The router as this node dials it."""
        return f"quic/{self.router_addr}:{ZENOH_PORT}"

    def popen(self, argv: list[str], log: pathlib.Path, env: Optional[dict] = None) -> subprocess.Popen:
        """argv inside this node's namespace, the other nodes' folders covered."""
        hide = " && ".join(f"mount -t tmpfs -o ro,size=4k,mode=000 none {n.dir}" for n in self.lab.all_nodes
                           if n is not self)
        script = f"{hide} && exec \"$@\"" if hide else 'exec "$@"'
        cpus = self.lab.cpus.get(self.name)
        if cpus:  # benchmarks: each node on cores of its own, as on its own host
            argv = ["taskset", "-c", cpus, *argv]
        p = subprocess.Popen(["ip", "netns", "exec", self.ns, "sh", "-c", script, "sh", *argv],
                             stdout=open(log, "a"), stderr=subprocess.STDOUT,
                             env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})
        self.procs.append(p)
        return p

    def link(self, up: bool) -> None:
        """Cuts (or restores) this node's only link, on both ends."""
        state = "up" if up else "down"
        sh("ip", "-n", self.ns, "link", "set", self.veth_node, state)
        sh("ip", "-n", self.lab.router.ns, "link", "set", self.veth_router, state)


class Lab:
    def __init__(self, tmp: pathlib.Path, workers: int = 2, service_env: Optional[dict] = None):
        self.tag = f"{os.getpid() % 100000}"
        self.root = pathlib.Path(tmp) / "lab"
        self.root.mkdir(mode=0o700, parents=True, exist_ok=True)
        self.nodes: dict[str, Node] = {}
        self.router = Node(self, 0, "router", "r")
        self.router.addr = ""
        self.service = self._add("service", "s")
        self.workers = [self._add("worker", f"w{i + 1}") for i in range(workers)]
        self.service_env = service_env or {}
        self.cpus: dict[str, str] = {}  # node name -> taskset core list (bench/file_transfer.py)
        self.router_proc = self.service_proc = None
        self.worker_procs: dict[str, subprocess.Popen] = {}
        self._built = False
        atexit.register(self.close)

    @property
    def all_nodes(self) -> list[Node]:
        return [self.router, *self.nodes.values()]

    def _add(self, role: str, name: str) -> Node:
        n = Node(self, len(self.nodes) + 1, role, name)
        self.nodes[name] = n
        return n

    # ------------------------------------------------------------------ network

    def build(self) -> "Lab":
        r = self.router
        for n in self.all_nodes:
            sh("ip", "netns", "add", n.ns)
            sh("ip", "-n", n.ns, "link", "set", "lo", "up")
        self._built = True
        for n in self.nodes.values():
            sh("ip", "link", "add", n.veth_router, "netns", r.ns, "type", "veth", "peer", "name", n.veth_node,
               "netns", n.ns)
            sh("ip", "-n", r.ns, "addr", "add", f"{n.router_addr}/24", "dev", n.veth_router)
            sh("ip", "-n", n.ns, "addr", "add", f"{n.addr}/24", "dev", n.veth_node)
            n.link(True)
        return self

    # ------------------------------------------------------------------ credentials and processes

    def service_cli(self, *args: str) -> str:
        r = subprocess.run([*svc_harness.service_argv(), *args, "--data", str(self.service_data)],
                           capture_output=True, text=True, timeout=120, env={**os.environ, **self.service_env})
        if r.returncode != 0:
            raise RuntimeError(f"frazil-service {' '.join(args)}: {r.stderr}")
        return r.stdout

    @property
    def service_data(self) -> pathlib.Path:
        return self.service.dir / "data"

    def prepare(self) -> "Lab":
        """The fabric's credentials, made by the service's own CLI as an admin would: the
        router's (named by every address it is dialled on), each worker's, the service's."""
        names = [a for n in self.nodes.values() for a in ("--name", n.router_addr)]
        self.service_cli("fabric", "issue", "router", "--out", str(self.router.dir / "fabric"), *names,
                         "--listen", f"quic/0.0.0.0:{ZENOH_PORT}")
        for w in self.workers:
            self.service_cli("fabric", "issue", "engine", "--out", str(w.dir / "fabric"), "--connect", w.endpoint)
            # A short lease, so that a cut link is noticed in 3 s rather than 10 (the tests
            # wait out the lease).
            cfg = w.dir / "fabric" / "zenoh-engine.json5"
            conf = json.loads(cfg.read_text())
            conf.setdefault("transport", {}).setdefault("link", {}).setdefault("tx", {})["lease"] = WORKER_LEASE_MS
            cfg.write_text(json.dumps(conf, indent=2))
        # A recorder and an engine certificate for the attack tests, kept out of every node.
        self.service_cli("fabric", "issue", "recorder", "--out", str(self.root / "recorder"),
                         "--connect", self.service.endpoint)
        return self

    def start_router(self) -> None:
        self.router_log = self.router.dir / "zenohd.log"
        self.router_proc = self.router.popen([str(ZENOHD), "-c", str(self.router.dir / "fabric" / "zenoh-router.json5")],
                                             self.router_log, env={"RUST_LOG": "warn"})
        ok = wait_for(lambda: self.router_proc.poll() is not None or self._listening(self.router.ns, ZENOH_PORT), 30)
        assert ok and self.router_proc.poll() is None, f"zenohd did not start:\n{self.router_log.read_text()[-3000:]}"

    def stop_router(self) -> None:
        svc_harness.stop_process(self.router_proc, signal.SIGKILL)

    @staticmethod
    def _listening(ns: str, port: int) -> bool:
        r = sh("ip", "netns", "exec", ns, "ss", "-Huln", f"sport = :{port}", check=False)  # QUIC: UDP
        return bool(r.stdout.strip())

    def start_service(self, timeout: float = 60.0) -> None:
        self.service_log = self.service.dir / "service.log"
        env = {"FRAZIL_RECORD": "false", "FRAZIL_STATS_FLUSH_S": "0.2", "FRAZIL_REATTACH_GRACE_S": "8",
               "FRAZIL_ZENOH_CONNECT": self.service.endpoint, **self.service_env}
        self.service_proc = self.service.popen(
            [*svc_harness.service_argv(), "serve", "--host", "127.0.0.1", "--port", str(HTTP_PORT),
             "--data", str(self.service_data), "--no-record"], self.service_log, env=env)

        def up():
            if self.service_proc.poll() is not None:
                raise AssertionError(f"service exited:\n{self.service_log.read_text()[-3000:]}")
            try:
                with in_netns(self.service.ns):
                    return httpx.get(f"http://127.0.0.1:{HTTP_PORT}/healthz", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        assert wait_for(up, timeout, 0.2), f"service did not come up:\n{self.service_log.read_text()[-3000:]}"

    def stop_service(self, sig=signal.SIGKILL) -> None:
        svc_harness.stop_process(self.service_proc, sig)

    def start_worker(self, w: Node, threads: int = 1) -> subprocess.Popen:
        (w.dir / "data").mkdir(mode=0o700, exist_ok=True)
        p = w.popen([str(ENGINE), "serve", "--zenoh", str(w.dir / "fabric" / "zenoh-engine.json5"),
                     "--data", str(w.dir / "data"), "--engine-id", w.name, "--threads", str(threads),
                     "--poll-interval", "0.2"], w.dir / "worker.log")
        self.worker_procs[w.name] = p
        return p

    def start(self) -> "Lab":
        self.build().prepare()
        self.start_router()
        self.start_service()
        for w in self.workers:
            self.start_worker(w)
        with self.http() as c:
            assert wait_for(lambda: {w.name for w in self.workers} <= {e["engine_id"] for e in c.get("/v1/engines").json()},
                            60, 0.2), f"workers not seen:\n{self.logs()}"
        return self

    # ------------------------------------------------------------------ the service's REST, from its namespace

    @contextlib.contextmanager
    def http(self):
        """An httpx client whose sockets live in the service's namespace (made on this thread)."""
        with in_netns(self.service.ns):
            c = httpx.Client(base_url=f"http://127.0.0.1:{HTTP_PORT}", timeout=30)
            try:
                yield c
            finally:
                c.close()

    def wait_state(self, c: httpx.Client, job_id: str, states=("finished",), timeout: float = 120) -> dict:
        last = {}

        def done():
            nonlocal last
            last = c.get(f"/v1/jobs/{job_id}").json()
            return last.get("state") in states

        assert wait_for(done, timeout, 0.2), f"job {job_id} stuck: {last}\n{self.logs()}"
        return last

    def worker_file(self, w: Node, job_id: str, name: str = "result.h5") -> pathlib.Path:
        return w.dir / "data" / "jobs" / job_id / name

    def service_file(self, job_id: str, name: str = "result.h5") -> pathlib.Path:
        return self.service_data / "jobs" / job_id / name

    def metric(self, c: httpx.Client, name: str, **labels) -> float:
        total = 0.0
        for line in c.get("/metrics").text.splitlines():
            if not line.startswith(name):
                continue
            if all(f'{k}="{v}"' in line for k, v in labels.items()):
                total += float(line.rsplit(" ", 1)[1])
        return total

    def logs(self) -> str:
        out = []
        for n in self.all_nodes if self._built else []:
            for f in sorted(n.dir.glob("*.log")):
                out.append(f"--- {n.name}/{f.name}\n{f.read_text(errors='replace')[-3000:]}")
        return "\n".join(out)

    # ------------------------------------------------------------------ teardown

    def close(self) -> None:
        for n in self.all_nodes:
            for p in n.procs:
                svc_harness.stop_process(p, signal.SIGKILL, timeout=10)
            n.procs.clear()
        if self._built:
            for n in self.all_nodes:
                sh("ip", "netns", "del", n.ns, check=False)
            self._built = False

