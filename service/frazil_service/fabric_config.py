"""Zenoh configurations of the closed fabric: mutual TLS plus access control by role.

Who may send what is one table, `TRAFFIC` (proto/keys.md, "Who may send what"); the
access-control rules of the listening side (the service's embedded peer, or a zenohd
router) are derived from it, so the two cannot drift. Each line says: role A sends to
roles B on key K, as a publication, a query (B answers) or a liveliness token (B
watches). For each, A needs the *ingress* permission for what it sends and B the
*egress* permission for what it receives; declarations (subscribers, queryables) flow
the other way. Anything not in the table is denied (`default_permission: deny`), and a
peer whose certificate names no role (or that has no certificate) cannot connect at all.

The ACL cannot know which job an engine holds (job ids are made at run time): binding a
status to its assignment is the service's check (assignments.py, per-assignment token).
"""
from __future__ import annotations

import json
import pathlib
from typing import Iterable, Optional

from frazil_proto import keys

from .fabric_credentials import ROLES, FabricCredentials, RoleFiles, common_name

P = keys.PREFIX
STATUS, STATS, FRAMES = keys.job_wildcard("status"), keys.job_wildcard("stats"), keys.job_wildcard("frames")
CONTROL, LATEST_FRAME = keys.job_wildcard("control"), keys.job_wildcard("latest_frame")
ENGINE, ENGINE_JOBS = keys.ENGINES_WILDCARD, f"{P}/engines/*/jobs"
ANNOUNCE = f"{P}/announce/**"
FILES, INPUTS, ENGINE_FILES = keys.job_wildcard("files"), keys.job_wildcard("inputs"), f"{P}/engines/*/files"

# (kind, sender, receivers, key expression)
TRAFFIC = (
    # engines: their job's stream, their announcement and liveliness, and work queries
    ("put", "engine", ("service", "recorder"), STATUS),
    ("put", "engine", ("service", "recorder"), STATS),
    ("put", "engine", ("service", "recorder"), FRAMES),
    ("put", "engine", ("service",), ENGINE),
    ("liveliness", "engine", ("service",), ENGINE),
    ("query", "engine", ("service",), keys.WORK_REQUEST),
    # files over the fabric (workers without the service's DATA): offers, the service's
    # fetches from the worker, and the worker's fetches of a job's inputs
    ("put", "engine", ("service",), FILES),
    ("query", "service", ("engine",), ENGINE_FILES),
    ("query", "engine", ("service",), INPUTS),
    # the service: pushed jobs, control, announcements, and the engines' announcements
    ("put", "service", ("engine",), ENGINE_JOBS),
    ("put", "service", ("engine",), CONTROL),
    ("put", "service", ("recorder",), ANNOUNCE),
    # The recorder asks the service to vouch for a job before recording it
    # (frazil/v1/announce/jobs/{id}, a queryable of the service).
    ("query", "recorder", ("service",), ANNOUNCE),
    ("query", "service", ("engine",), ENGINE),
    ("query", "service", ("engine",), LATEST_FRAME),
    # the recorder (or a viewer): subscribes, asks for the latest frame, and may ask for
    # radii (SendRadii). The engine honours a Cancel only with the job's control token,
    # which only the service has, so this put cannot stop a job.
    ("query", "recorder", ("engine",), LATEST_FRAME),
    ("put", "recorder", ("engine",), CONTROL),
)


def permissions() -> dict[str, dict[str, dict[str, set[str]]]]:
    """role -> flow ('ingress': what the role may send, 'egress': what it may receive) ->
    message -> key expressions."""
    perm: dict = {r: {"ingress": {}, "egress": {}} for r in ROLES}

    def allow(role, flow, message, key):
        perm[role][flow].setdefault(message, set()).add(key)

    for kind, sender, receivers, key in TRAFFIC:
        for r in receivers:
            if kind == "put":
                allow(sender, "ingress", "put", key)
                allow(r, "egress", "put", key)
                allow(r, "ingress", "declare_subscriber", key)
                allow(sender, "egress", "declare_subscriber", key)
            elif kind == "query":
                allow(sender, "ingress", "query", key)
                allow(r, "egress", "query", key)
                allow(r, "ingress", "reply", key)
                allow(sender, "egress", "reply", key)
                allow(r, "ingress", "declare_queryable", key)
                allow(sender, "egress", "declare_queryable", key)
            elif kind == "liveliness":
                allow(sender, "ingress", "liveliness_token", key)
                allow(r, "egress", "liveliness_token", key)
                allow(r, "ingress", "declare_liveliness_subscriber", key)
                allow(r, "ingress", "liveliness_query", key)
                allow(r, "egress", "reply", key)
            else:  # pragma: no cover - the table above
                raise ValueError(kind)
    return perm


def access_control(roles: Iterable[str]) -> dict:
    """The `access_control` section for a listening node whose remote peers are `roles`."""
    perm = permissions()
    rules, subjects, policies = [], [], []
    for role in roles:
        subjects.append({"id": role, "cert_common_names": [common_name(role)]})
        ids = []
        for flow in ("ingress", "egress"):
            for message, key_set in sorted(perm[role][flow].items()):
                rid = f"{role}-{flow}-{message}"
                rules.append({"id": rid, "messages": [message], "flows": [flow], "permission": "allow",
                              "key_exprs": sorted(key_set)})
                ids.append(rid)
        policies.append({"id": role, "rules": ids, "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _tls_listen(files: RoleFiles) -> dict:
    return {"root_ca_certificate": str(files.ca.resolve()), "listen_private_key": str(files.private_key.resolve()),
            "listen_certificate": str(files.certificate.resolve()), "enable_mtls": True}


def _tls_connect(files: RoleFiles) -> dict:
    return {"root_ca_certificate": str(files.ca.resolve()), "connect_private_key": str(files.private_key.resolve()),
            "connect_certificate": str(files.certificate.resolve()), "verify_name_on_connect": True,
            # enable_mtls on the connecting side too: without it zenoh-link-tls sends no certificate.
            "enable_mtls": True}


def _base(mode: str) -> dict:
    return {"mode": mode, "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}


def listening_peer(creds: FabricCredentials, listen: list[str]) -> dict:
    """The service's embedded peer: TLS only, mutual, with the ACL for engines and recorders."""
    conf = _base("peer")
    conf["listen"] = {"endpoints": list(listen)}
    conf["transport"] = {"link": {"tls": _tls_listen(creds.role("service"))}}
    conf["access_control"] = access_control(("engine", "recorder"))
    return conf


def router(creds: FabricCredentials, listen: list[str]) -> dict:
    """A zenohd router for several hosts: it enforces the same rules for every role."""
    conf = _base("router")
    conf["listen"] = {"endpoints": list(listen)}
    conf["transport"] = {"link": {"tls": _tls_listen(creds.role("router"))}}
    conf["access_control"] = access_control(("service", "engine", "recorder"))
    return conf


def client(files: RoleFiles, connect: list[str]) -> dict:
    """A worker, the recorder, a viewer, or the service behind a router: a client (it
    listens nowhere and talks to no one but the listening side, which applies the ACL)."""
    conf = _base("client")
    conf["connect"] = {"endpoints": list(connect)}
    conf["listen"] = {"endpoints": []}
    conf["transport"] = {"link": {"tls": _tls_connect(files)}}
    return conf


def write_config(path: pathlib.Path, conf: dict) -> pathlib.Path:
    """Written 0600 (it names the key files; the service's own carries the ACL)."""
    import os
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(conf, indent=2) + "\n")
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)
    return path


# Both are mutual TLS with the same certificates and access control. QUIC is what a router
# (several hosts) listens on: zenoh's TLS link reads and writes one rustls stream from two
# tasks at once (eclipse-zenoh/zenoh#2557, open), which under heavy two-way traffic (file
# transfers through a router) corrupted a worker's TLS state here; QUIC keeps separate
# streams for each direction. docs/security.md.
SECURE_SCHEMES = ("tls/", "quic/")


def tls_endpoints(endpoints: list[str], what: str) -> list[str]:
    bad = [e for e in endpoints if not e.startswith(SECURE_SCHEMES)]
    if bad:
        raise ValueError(f"{what}: {', '.join(bad)}: the fabric is mutual TLS only (use tls/HOST:PORT or "
                         "quic/HOST:PORT; see docs/security.md)")
    return endpoints


def default_connect(listen: list[str]) -> list[str]:
    return [e.replace("0.0.0.0", "127.0.0.1").replace("[::]", "127.0.0.1") for e in listen]



# ------------------------------------------------------------------ the service's own configs

def service_session(settings, creds: FabricCredentials) -> dict:
    """The service's own session: the listening peer with the ACL, or (FRAZIL_ZENOH_CONNECT)
    a client of a zenohd router that enforces the same rules."""
    if settings.zenoh_connect:
        return client(creds.role("service"), tls_endpoints(settings.zenoh_connect, "FRAZIL_ZENOH_CONNECT"))
    return listening_peer(creds, tls_endpoints(settings.zenoh_listen, "FRAZIL_ZENOH_LISTEN"))


def role_config_path(settings, creds: FabricCredentials, role: str = "recorder") -> pathlib.Path:
    """DATA/zenoh-ROLE.json5: the Zenoh config of a worker (role engine) or of the recorder
    or a viewer (role recorder), with that role's certificate (0600, like DATA itself)."""
    creds.ensure(settings.fabric_hosts or None)
    connect = list(settings.zenoh_connect) or default_connect(settings.zenoh_listen)
    return write_config(settings.data_dir / f"zenoh-{role}.json5", client(creds.role(role), connect))
