"""frazil-service: serve | users add NAME [--admin] | users list | users token NAME | bench."""
from __future__ import annotations

import argparse
import logging
import os
import pathlib
import sys
from typing import Optional


def _settings(args) -> "Settings":  # noqa: F821
    from .settings import Settings
    over = {}
    if getattr(args, "data", None):
        over["data_dir"] = pathlib.Path(args.data)
    if getattr(args, "database_url", None):
        over["database_url"] = args.database_url
    if getattr(args, "host", None):
        over["host"] = args.host
    if getattr(args, "port", None):
        over["port"] = args.port
    if getattr(args, "zenoh_listen", None):
        over["zenoh_listen"] = args.zenoh_listen
    if getattr(args, "zenoh_connect", None):
        over["zenoh_connect"] = args.zenoh_connect
    if getattr(args, "no_record", False):
        over["record"] = False
    return Settings(**over)


def cmd_serve(args) -> int:
    import uvicorn

    from . import private_data_dir
    from .app import create_app
    settings = _settings(args)
    os.umask(private_data_dir.UMASK)  # DATA is the service account's only (docs/security.md)
    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    app = create_app(settings)
    from .auth import open_bind_refusal
    refusal = open_bind_refusal(settings.auth, settings.host, app.state.ctx.auth)
    if refusal:
        print(f"frazil-service: {refusal}", file=sys.stderr)
        return 2
    logging.getLogger("frazil.service").info(
        "data dir %s, database %s, http://%s:%d (docs at /docs)", settings.data_dir.resolve(),
        settings.db_url.split("@")[-1], settings.host, settings.port)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=args.log_level,
                access_log=args.access_log, timeout_graceful_shutdown=5)
    return 0


def _db(args):
    from . import private_data_dir
    from .db import Database
    s = _settings(args)
    # users add may be the first command a lab runs: DATA and frazil.db are private from
    # the start, as serve makes them (issue 27, finding 16).
    os.umask(private_data_dir.UMASK)
    private_data_dir.prepare(s.data_dir, private_data_dir.sqlite_file_of(s.db_url))
    db = Database(s.db_url)
    db.migrate()
    return db


def cmd_users_add(args) -> int:
    from .auth import UserError, add_user
    db = _db(args)
    try:
        token = add_user(db, args.name, admin=args.admin)
    except UserError as e:
        print(f"frazil-service: {e}", file=sys.stderr)
        return 2
    print(token)
    print(f"user '{args.name}'{' (admin)' if args.admin else ''} added; the token above is shown only once "
          "(use it as: Authorization: Bearer <token>)", file=sys.stderr)
    return 0


def cmd_users_token(args) -> int:
    from .auth import UserError, rotate_token
    try:
        print(rotate_token(_db(args), args.name))
    except UserError as e:
        print(f"frazil-service: {e}", file=sys.stderr)
        return 2
    print(f"new token for '{args.name}'; the old one no longer works", file=sys.stderr)
    return 0


def cmd_users_list(args) -> int:
    from .auth import list_users
    import datetime as dt
    for u in list_users(_db(args)):
        created = dt.datetime.fromtimestamp(u.created_at, dt.timezone.utc).strftime("%Y-%m-%d %H:%M")
        kind = "built-in (open mode)" if u.token_hash is None else ("admin" if u.is_admin else "user")
        print(f"{u.name:24s} {kind:22s} {created}")
    return 0


def cmd_bench(args) -> int:
    from .bench import main as bench_main
    return bench_main(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="frazil-service", description="Frazil job service")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("--data", help="data dir (FRAZIL_DATA_DIR, default ./frazil-data)")
        sp.add_argument("--database-url", help="SQLAlchemy URL (FRAZIL_DATABASE_URL; default SQLite in the data dir)")

    s = sub.add_parser("serve", help="run the service (uvicorn)")
    common(s)
    s.add_argument("--host", help="bind address (default 127.0.0.1)")
    s.add_argument("--port", type=int, help="HTTP port (default 8000)")
    s.add_argument("--zenoh-listen", action="append", help="Zenoh endpoint to listen on (default tls/127.0.0.1:7447; TLS only)")
    s.add_argument("--zenoh-connect", action="append", help="Zenoh router endpoint to connect to instead")
    s.add_argument("--no-record", action="store_true", help="do not start the frazil-record recorder")
    s.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    s.add_argument("--access-log", action="store_true", help="log every HTTP request")
    s.set_defaults(fn=cmd_serve)

    u = sub.add_parser("users", help="manage users and tokens")
    usub = u.add_subparsers(dest="users_command", required=True)
    a = usub.add_parser("add", help="add a user and print its token (once)")
    common(a)
    a.add_argument("name")
    a.add_argument("--admin", action="store_true", help="may see and cancel every job; no quotas")
    a.set_defaults(fn=cmd_users_add)
    t = usub.add_parser("token", help="replace a user's token and print the new one")
    common(t)
    t.add_argument("name")
    t.set_defaults(fn=cmd_users_token)
    ls = usub.add_parser("list", help="list users")
    common(ls)
    ls.set_defaults(fn=cmd_users_list)

    from .fabric_cli import add_parser as add_fabric_parser
    add_fabric_parser(sub, common, _settings)

    b = sub.add_parser("bench", help="measure jobs/s accepted, submit-to-first-frame, polling clients held")
    from .bench import add_arguments
    add_arguments(b)
    b.set_defaults(fn=cmd_bench)
    return p


def main(argv: Optional[list[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.fn(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
