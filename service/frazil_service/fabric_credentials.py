"""The Zenoh fabric's credentials: one certificate authority and one certificate per role.

Zenoh's own mutual TLS authenticates every peer (docs/security.md); its access control
matches a peer by its certificate's common name (CN), so the CN *is* the role:

    frazil-service   the service (puts jobs and control, answers work requests)
    frazil-engine    an engine worker
    frazil-recorder  the recorder or a viewer (subscribes, queries latest_frame)
    frazil-router    a zenohd router (listens; relays)

Files live in DATA/fabric/ (mode 0700), each 0600, so a local account that cannot read
DATA cannot join the fabric. They are made with the openssl CLI (Debian `openssl`, in
scripts/setup-system.sh), ECDSA P-256 as in /work/shared/docs/recipes.md; nothing of
the protocol is ours. Made once, on first start; `frazil-service fabric rotate` (or
deleting the folder) makes a new CA and new certificates.
"""
from __future__ import annotations

import os
import pathlib
import shutil
import socket
import subprocess
import tempfile
from dataclasses import dataclass
from typing import Iterable, Optional

ROLES = ("service", "engine", "recorder", "router")
CA_CN = "frazil-fabric-ca"
CA_DAYS = 3650
CERT_DAYS = 825


def common_name(role: str) -> str:
    if role not in ROLES:
        raise ValueError(f"unknown fabric role {role!r} (one of {', '.join(ROLES)})")
    return f"frazil-{role}"


class CredentialError(RuntimeError):
    pass


@dataclass(frozen=True)
class RoleFiles:
    role: str
    certificate: pathlib.Path
    private_key: pathlib.Path
    ca: pathlib.Path


def _openssl() -> str:
    exe = shutil.which("openssl")
    if exe is None:
        raise CredentialError("the openssl command is needed to make the Zenoh fabric's certificates "
                              "(Debian package openssl; scripts/setup-system.sh installs it)")
    return exe


def _run(*args: str, cwd: pathlib.Path) -> None:
    r = subprocess.run([_openssl(), *args], cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        raise CredentialError(f"openssl {args[0]} failed: {r.stderr.strip()[-400:]}")


def default_hosts() -> list[str]:
    """Names a client may use to reach the listening peer; verify_name_on_connect checks them."""
    hosts = ["localhost", "127.0.0.1"]
    try:
        name = socket.gethostname()
        if name and name not in hosts:
            hosts.append(name)
    except OSError:
        pass
    return hosts


def _san(hosts: Iterable[str]) -> str:
    import ipaddress
    parts = []
    for h in hosts:
        try:
            ipaddress.ip_address(h)
            parts.append(f"IP:{h}")
        except ValueError:
            parts.append(f"DNS:{h}")
    return ",".join(parts)


def _private(path: pathlib.Path) -> None:
    os.chmod(path, 0o600)


class FabricCredentials:
    """DATA/fabric/: ca.pem, ca.key, and ROLE.pem / ROLE.key for each role."""

    def __init__(self, directory: pathlib.Path):
        self.dir = pathlib.Path(directory)

    @property
    def ca_certificate(self) -> pathlib.Path:
        return self.dir / "ca.pem"

    @property
    def ca_key(self) -> pathlib.Path:
        return self.dir / "ca.key"

    def role(self, role: str) -> RoleFiles:
        common_name(role)
        return RoleFiles(role, self.dir / f"{role}.pem", self.dir / f"{role}.key", self.ca_certificate)

    def complete(self) -> bool:
        return self.ca_certificate.is_file() and all(
            self.role(r).certificate.is_file() and self.role(r).private_key.is_file() for r in ROLES)

    def ensure(self, hosts: Optional[Iterable[str]] = None) -> "FabricCredentials":
        """Makes what is missing (a CA first, then each role's certificate); keeps what exists."""
        hosts = list(hosts) if hosts else default_hosts()
        self.dir.mkdir(parents=True, exist_ok=True)
        os.chmod(self.dir, 0o700)
        if not (self.ca_certificate.is_file() and self.ca_key.is_file()):
            for r in ROLES:  # certificates of another CA would not verify
                for p in (self.role(r).certificate, self.role(r).private_key):
                    p.unlink(missing_ok=True)
            self._make_ca()
        for r in ROLES:
            f = self.role(r)
            if not (f.certificate.is_file() and f.private_key.is_file()):
                self.issue(r, f.certificate, f.private_key, hosts)
        return self

    def rotate(self, hosts: Optional[Iterable[str]] = None) -> "FabricCredentials":
        """A new CA and new certificates for every role: every old certificate stops working."""
        if self.dir.is_dir():
            for p in self.dir.iterdir():
                if p.suffix in (".pem", ".key", ".srl"):
                    p.unlink()
        return self.ensure(hosts)

    def _make_ca(self) -> None:
        with tempfile.TemporaryDirectory(dir=self.dir) as tmp:
            t = pathlib.Path(tmp)
            _run("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
                 "-keyout", "ca.key", "-out", "ca.pem", "-days", str(CA_DAYS), "-subj", f"/CN={CA_CN}",
                 "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
                 cwd=t)
            for name in ("ca.key", "ca.pem"):
                _private(t / name)
                os.replace(t / name, self.dir / name)

    def issue(self, role: str, cert_out: pathlib.Path, key_out: pathlib.Path,
              hosts: Optional[Iterable[str]] = None) -> RoleFiles:
        """A key and a CA-signed certificate with CN frazil-ROLE (for another machine too)."""
        cn = common_name(role)
        hosts = list(hosts) if hosts else default_hosts()
        cert_out, key_out = pathlib.Path(cert_out), pathlib.Path(key_out)
        with tempfile.TemporaryDirectory(dir=self.dir) as tmp:
            t = pathlib.Path(tmp)
            (t / "ext.cnf").write_text(f"subjectAltName={_san(hosts)}\n"
                                       "extendedKeyUsage=serverAuth,clientAuth\n"
                                       "basicConstraints=CA:FALSE\n")
            _run("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
                 "-keyout", "role.key", "-out", "role.csr", "-subj", f"/CN={cn}", cwd=t)
            _run("x509", "-req", "-in", "role.csr", "-CA", str(self.ca_certificate.resolve()),
                 "-CAkey", str(self.ca_key.resolve()), "-CAcreateserial", "-CAserial", "ca.srl",
                 "-out", "role.pem", "-days", str(CERT_DAYS), "-extfile", "ext.cnf", cwd=t)
            for name, dest in (("role.key", key_out), ("role.pem", cert_out)):
                _private(t / name)
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(t / name), str(dest))
        return RoleFiles(role, cert_out, key_out, self.ca_certificate)
