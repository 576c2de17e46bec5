"""frazil-service fabric: the closed Zenoh fabric's credentials and configs (docs/security.md).

    fabric configs                 (re)write DATA/zenoh-engine.json5 and DATA/zenoh-recorder.json5
    fabric issue ROLE --out DIR    a certificate, key, CA and client config for another machine
    fabric rotate                  a new CA and new certificates (every old one stops working)
    fabric router-config --out F   a zenohd config (TLS listener, the roles' access control)
"""
from __future__ import annotations

import json
import pathlib
import shutil

# A router listens on QUIC (mutual TLS as well): fabric_config.SECURE_SCHEMES says why.
ROUTER_LISTEN = "quic/0.0.0.0:7447"


def _creds(settings):
    from . import private_data_dir
    from .fabric_credentials import FabricCredentials
    private_data_dir.prepare(settings.data_dir, None)
    return FabricCredentials(settings.fabric_dir)


def _configs(settings) -> list[pathlib.Path]:
    from .fabric_config import role_config_path
    from .fabric_credentials import FabricCredentials
    creds = FabricCredentials(settings.fabric_dir)
    return [role_config_path(settings, creds, "engine"), role_config_path(settings, creds, "recorder")]


def cmd_configs(args, settings_of) -> int:
    settings = settings_of(args)
    _creds(settings).ensure(settings.fabric_hosts or None)
    for path in _configs(settings):
        print(path)
    return 0


def cmd_issue(args, settings_of) -> int:
    from . import fabric_config
    settings = settings_of(args)
    creds = _creds(settings).ensure(settings.fabric_hosts or None)
    out = pathlib.Path(args.out)
    out.mkdir(mode=0o700, parents=True, exist_ok=True)
    files = creds.issue(args.role, out / f"{args.role}.pem", out / f"{args.role}.key", args.names or None)
    ca = out / "ca.pem"
    shutil.copyfile(creds.ca_certificate, ca)
    ca.chmod(0o600)
    files = type(files)(files.role, files.certificate, files.private_key, ca)
    connect = args.connect or list(settings.zenoh_connect) or fabric_config.default_connect(settings.zenoh_listen)
    if args.role == "router":
        conf = fabric_config.router(creds, fabric_config.tls_endpoints(args.listen or [ROUTER_LISTEN], "--listen"))
        conf["transport"]["link"]["tls"].update({"root_ca_certificate": str(ca.resolve()),
                                                 "listen_certificate": str(files.certificate.resolve()),
                                                 "listen_private_key": str(files.private_key.resolve())})
    else:
        conf = fabric_config.client(files, connect)
    path = fabric_config.write_config(out / f"zenoh-{args.role}.json5", conf)
    print(f"{files.certificate}\n{files.private_key}\n{ca}\n{path}")
    return 0


def cmd_rotate(args, settings_of) -> int:
    settings = settings_of(args)
    _creds(settings).rotate(settings.fabric_hosts or None)
    for path in _configs(settings):
        print(path)
    print("fabric: new CA and certificates; restart the service, and give every worker and recorder its new "
          "config (docs/security.md, rotating credentials)")
    return 0


def cmd_router_config(args, settings_of) -> int:
    from . import fabric_config
    settings = settings_of(args)
    creds = _creds(settings).ensure(args.names or settings.fabric_hosts or None)
    conf = fabric_config.router(creds, fabric_config.tls_endpoints(args.listen or [ROUTER_LISTEN], "--listen"))
    path = fabric_config.write_config(pathlib.Path(args.out), conf)
    print(path)
    return 0


def add_parser(sub, common, settings_of) -> None:
    f = sub.add_parser("fabric", help="credentials and configs of the closed Zenoh fabric (docs/security.md)")
    fsub = f.add_subparsers(dest="fabric_command", required=True)

    def wire(sp, fn):
        common(sp)
        sp.add_argument("--zenoh-listen", action="append", help="the service's listen endpoint (as for serve)")
        sp.add_argument("--zenoh-connect", action="append", help="the router endpoint (as for serve)")
        sp.set_defaults(fn=lambda args: fn(args, settings_of))

    c = fsub.add_parser("configs", help="write DATA/zenoh-engine.json5 and DATA/zenoh-recorder.json5")
    wire(c, cmd_configs)
    i = fsub.add_parser("issue", help="a certificate and client config for a worker, recorder or router elsewhere")
    i.add_argument("role", choices=["engine", "recorder", "router", "service"])
    i.add_argument("--out", required=True, help="folder to write ROLE.pem, ROLE.key, ca.pem, zenoh-ROLE.json5 to")
    i.add_argument("--name", action="append", dest="names",
                   help="a name or address of that machine (router: what clients dial); repeatable")
    i.add_argument("--connect", action="append", help="endpoint the client connects to (default: the service's)")
    i.add_argument("--listen", action="append", help=f"router only: its listen endpoint (default {ROUTER_LISTEN})")
    wire(i, cmd_issue)
    r = fsub.add_parser("rotate", help="a new CA and new certificates for every role")
    wire(r, cmd_rotate)
    rc = fsub.add_parser("router-config", help="a zenohd config enforcing the roles (several hosts)")
    rc.add_argument("--out", required=True)
    rc.add_argument("--listen", action="append", help=f"default {ROUTER_LISTEN}")
    rc.add_argument("--name", action="append", dest="names",
                    help="names and addresses clients use to reach the router; repeatable")
    wire(rc, cmd_router_config)
